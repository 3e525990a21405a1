"""The ``homdisc`` command line (typer). Thin: no math, no tables here.

Layout: this module holds the typer ``app``, the error guard, the exit codes and
``--version``; each command is one module that registers itself on ``app``
(``design``, ``certify``, ``simulate``, ``batch``, ``schema``); options shared by
several commands are in :mod:`homdisc_cli.cli.options`; the tables and number formatting
the commands print are in :mod:`homdisc_cli.output.tables`; the work is done by the app layer
(``homdisc_cli.app.design`` / ``app_certify`` / ``app_simulate``, ``homdisc_cli.batch``).

Adding a command (``export``, ``tune``, ...): create ``cli/<name>.py``::

    from . import app, guarded
    from .options import OUT_OPT, SPEC_ARG

    @app.command()
    @guarded
    def export(spec: Path = SPEC_ARG, out: Path = OUT_OPT) -> None:
        s = load_spec(spec)
        result = my_app_module.run(s, out)     # compute first, then write (OutputDir)
        ...

and add its module name to the import list at the bottom of this file.

``@guarded`` (below ``@app.command()``) turns a :class:`HomdiscError`, a
pydantic ``ValidationError``, a YAML error or an ``OSError`` into one line
``error: <reason>`` on stderr and exit code 2 (no traceback). Use
``fail(msg, EXIT_CHECK_FAILED)`` when the command ran but the checked property
failed (exit 1). Anything else is a bug: one line ``internal error: ...; please
report`` and exit code 3 (``homdisc --debug ...`` or ``HOMDISC_DEBUG=1`` shows the
traceback). Python warnings raised while a command runs are collected, not printed
(``--debug`` prints them). When standard output cannot be written (``> /dev/full``, a
closed pipe) after the command's files were written, the command keeps its exit code
and says so on stderr.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import warnings
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

import typer
import yaml
from pydantic import ValidationError

from .. import __version__
from ..app.runs import EXIT_ERROR, EXIT_FAILED, EXIT_OK
from ..app.runs import EXIT_INTERNAL as _EXIT_INTERNAL
from ..core.text import one_line
from ..errors import HomdiscError

__all__ = ["app", "main", "guarded", "fail", "error_message", "console",
           "EXIT_OK", "EXIT_CHECK_FAILED", "EXIT_BAD_INPUT", "EXIT_INTERNAL"]

EXIT_CHECK_FAILED = EXIT_FAILED  # the command ran, the property checked does not hold
EXIT_BAD_INPUT = EXIT_ERROR  # bad input or usage (typer's own usage errors also exit 2)
EXIT_INTERNAL = _EXIT_INTERNAL  # a bug in homdisc (an unexpected exception); please report

#: ``homdisc --debug``: tracebacks and warnings are shown
_DEBUG = {"on": os.environ.get("HOMDISC_DEBUG", "") not in ("", "0")}

app = typer.Typer(
    name="homdisc",
    no_args_is_help=True,
    add_completion=False,
    rich_markup_mode="markdown",
    pretty_exceptions_enable=False,
    help=(
        "Consistent discretization of finite/fixed-time homogeneous controllers "
        "(Polyakov, Efimov, Ping): design the controller, certify and simulate its "
        "sampled-time schemes, from a YAML spec. Exit codes: 0 ok, 1 a checked "
        "property failed, 2 bad input (or a request over the resource limits), 3 internal "
        "error (please report; --debug shows the traceback)."
    ),
)

F = TypeVar("F", bound=Callable[..., Any])


def fail(message: Any, code: int = EXIT_BAD_INPUT) -> NoReturn:
    """Print ``error: <message>`` (one line) to stderr and exit with ``code``.

    Parameters
    ----------
    message : Any
        The reason (made one line).
    code : int, optional
        Exit code (default 2, bad input).

    Raises
    ------
    typer.Exit
        Always.
    """
    typer.echo(f"error: {one_line(message)}", err=True)
    raise typer.Exit(code)


def error_message(exc: BaseException) -> str:
    """One-line description of an expected (user-facing) error.

    Parameters
    ----------
    exc : BaseException
        A HomdiscError, pydantic ValidationError, YAML error or OSError.

    Returns
    -------
    str
    """
    if isinstance(exc, ValidationError):
        e = exc.errors()[0]
        loc = ".".join(str(p) for p in e.get("loc", ())) or "input"
        return one_line(f"{loc}: {e.get('msg', 'invalid')}")
    if isinstance(exc, yaml.YAMLError):
        return one_line(f"invalid YAML: {exc}")
    if isinstance(exc, OSError):
        where = exc.filename or ""
        what = exc.strerror or str(exc)
        return one_line(f"{where}: {what}" if where else what)
    return one_line(as_flags(str(exc)))


#: the app layer names its parameters ("t_final: ..."); on the command line they are flags
PARAM_FLAGS = {
    "t_final": "--t-final", "intersample": "--intersample", "fmt": "--format",
    "schemes": "--scheme", "runs": "--runs", "budget": "--budget", "stages": "--stages",
    "jobs": "--jobs", "timeout": "--timeout", "scheduler": "--scheduler",
    "prefix": "--prefix", "precision": "--precision", "scheme": "--scheme",
}


def as_flags(message: str) -> str:
    """A message that starts with an app-layer parameter name (``t_final: …``) names the
    command-line flag instead (``--t-final: …``).

    Parameters
    ----------
    message : str

    Returns
    -------
    str
    """
    head, sep, rest = message.partition(":")
    name = head.split(" ")[0]
    if sep and name in PARAM_FLAGS:
        return PARAM_FLAGS[name] + head[len(name):] + sep + rest
    return message


class _SafeStdout:
    """Standard output that never raises: a failed write (disk full, closed pipe) is
    remembered and the rest of the output is dropped (fd 1 is pointed at /dev/null so
    the interpreter's final flush cannot fail either)."""

    def __init__(self, stream: Any):
        self.failed: OSError | None = None
        if stream is None:  # no standard output at all (closed before we started)
            stream = open(os.devnull, "w")  # noqa: SIM115
        self._s = stream

    def _fail(self, e: OSError) -> None:
        if self.failed is None:
            self.failed = e
        try:
            if self._s is sys.__stdout__:
                fd = os.open(os.devnull, os.O_WRONLY)
                os.dup2(fd, self._s.fileno())
                os.close(fd)
        except (OSError, ValueError, AttributeError):
            pass

    def write(self, data: Any) -> int:
        if self.failed is not None:
            return len(data)
        try:
            return self._s.write(data)
        except OSError as e:
            self._fail(e)
            return len(data)

    def flush(self) -> None:
        if self.failed is not None:
            return
        try:
            self._s.flush()
        except OSError as e:
            self._fail(e)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._s, name)


def _internal(exc: BaseException) -> str:
    return one_line(f"internal error: {type(exc).__name__}: {exc}; please report it (with "
                    "the spec and the command line; homdisc --debug shows the traceback)")


def guarded(fn: F) -> F:
    """Decorator for every command: expected errors → one line on stderr, exit 2; a bug
    → one line, exit 3 (see the module docstring).

    Parameters
    ----------
    fn : callable
        The command function.

    Returns
    -------
    callable
        The wrapped command.
    """

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        debug = _DEBUG["on"]
        out = _SafeStdout(sys.stdout)
        sys.stdout = out  # type: ignore[assignment]
        code: int | None = None
        try:
            with warnings.catch_warnings(record=True) as caught:
                try:
                    return fn(*args, **kwargs)
                except typer.Exit as e:
                    code = e.exit_code
                    raise
                except (HomdiscError, ValidationError, yaml.YAMLError, OSError) as exc:
                    code = EXIT_BAD_INPUT
                    fail(error_message(exc), EXIT_BAD_INPUT)
                except KeyboardInterrupt as exc:  # SIGINT; SIGTERM/SIGHUP in batch
                    code = 128 + int(getattr(exc, "signum", 2))
                    if _DEBUG.get("hard_exit"):
                        # the console script: exit now with 128 + signal (a native solver
                        # interrupted by the signal may otherwise re-raise it at exit)
                        typer.echo("error: interrupted", err=True)
                        with contextlib.suppress(Exception):
                            sys.stdout.flush()
                            sys.stderr.flush()
                        os._exit(code)
                    fail("interrupted", code)
                except MemoryError:
                    code = EXIT_BAD_INPUT
                    fail("not enough memory for this request (reduce the problem size)",
                         EXIT_BAD_INPUT)
                except Exception as exc:  # a bug: one line, its own exit code
                    code = EXIT_INTERNAL
                    if debug:
                        import traceback

                        traceback.print_exc()
                    fail(_internal(exc), EXIT_INTERNAL)
                finally:
                    if debug:
                        for w in caught:
                            typer.echo(f"warning: {w.category.__name__}: {w.message} "
                                       f"({w.filename}:{w.lineno})", err=True)
        finally:
            out.flush()
            sys.stdout = out._s
            if out.failed is not None:
                e = out.failed
                typer.echo(f"warning: standard output: {e.strerror or e} (the output "
                           f"was not printed; exit code {0 if code is None else code} "
                           "is the command's)", err=True)

    return wrapper  # type: ignore[return-value]


def console() -> Any:
    """A rich console on stdout (imported lazily).

    Returns
    -------
    rich.console.Console
    """
    from rich.console import Console

    return Console(highlight=False, soft_wrap=False)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"homdisc {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version and exit."
    ),
    debug: bool = typer.Option(
        False, "--debug", help="Show tracebacks of internal errors and Python warnings "
        "(also HOMDISC_DEBUG=1)."
    ),
) -> None:
    """homdisc command line."""
    _DEBUG["on"] = debug or os.environ.get("HOMDISC_DEBUG", "") not in ("", "0")


def _reopen_closed_std_streams() -> None:
    """A closed fd 0/1/2 (``homdisc ... >&-``) gets /dev/null: the output is dropped like
    on a broken pipe (an ordinary exit), and no file this run opens can land on fd 1 and
    receive the terminal output."""
    for fd, name, mode in ((0, "stdin", "r"), (1, "stdout", "w"), (2, "stderr", "w")):
        try:
            os.fstat(fd)
        except OSError:
            with contextlib.suppress(OSError):
                nfd = os.open(os.devnull, os.O_RDWR)
                if nfd != fd:
                    os.dup2(nfd, fd)
                    os.close(nfd)
        if getattr(sys, name) is None:
            with contextlib.suppress(OSError):
                setattr(sys, name, open(fd, mode, closefd=False))  # noqa: SIM115


def main() -> None:
    """Console-script entry point (``homdisc``): usage errors (an unknown option, a value
    out of range) are one line ``error: ...`` on stderr with exit 2, like every other bad
    input."""
    _DEBUG["hard_exit"] = True
    _reopen_closed_std_streams()
    try:
        rv = app(prog_name="homdisc", standalone_mode=False)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(130)
    except _usage_errors() as e:
        ctx = getattr(e, "ctx", None)
        if type(e).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())  # `homdisc` alone: the help, as --help shows it
            sys.exit(getattr(e, "exit_code", EXIT_BAD_INPUT))
        where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"error: {one_line(e.format_message())}{where}", err=True)
        sys.exit(getattr(e, "exit_code", EXIT_BAD_INPUT))
    sys.exit(rv if isinstance(rv, int) else 0)


def _usage_errors() -> tuple[type[BaseException], ...]:
    """The exception classes of command-line usage errors: click's ClickException, and
    typer's own base class where typer vendors click (typer >= 0.2x)."""
    out: list[type[BaseException]] = []
    base = getattr(typer, "TyperException", None)
    if isinstance(base, type):
        out.append(base)
    try:
        from click import ClickException

        out.append(ClickException)
    except ImportError:  # pragma: no cover - typer without click
        pass
    return tuple(out)


def _hide_flag_types() -> None:
    """On/off flags show no value type in ``--help`` (typer prints ``<bool>`` for them,
    although they take no value)."""
    from typer.core import TyperOption

    if getattr(TyperOption.display_type_rich, "_homdisc", False):
        return
    shown = TyperOption.display_type_rich

    def display_type_rich(self, ctx):
        if getattr(self, "is_flag", False) and self.metavar is None:
            return None
        return shown(self, ctx)

    display_type_rich._homdisc = True  # type: ignore[attr-defined]
    TyperOption.display_type_rich = display_type_rich  # type: ignore[method-assign]


_hide_flag_types()


# The commands: each module registers its command(s) on ``app`` when imported. The
# order here is the order of ``homdisc --help``. New commands: add the module here.
from . import design, schema, batch, simulate, certify, tune, export  # noqa: E402, F401, I001
