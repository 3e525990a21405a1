"""The ``homdisc`` command line (typer). Thin: no math, no tables here.

Layout: this module holds the typer ``app``, the error guard, the exit codes and
``--version``; each command is one module that registers itself on ``app``
(``design``, ``certify``, ``simulate``, ``batch``, ``schema``); options shared by
several commands are in :mod:`homdisc_cli.cli.options`; the tables and number formatting
the commands print are in :mod:`homdisc_cli.tables`; the work is done by the app layer
(``homdisc_cli.app_design`` / ``app_certify`` / ``app_simulate``, ``homdisc_cli.batch``).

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
failed (exit 1). Anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NoReturn, TypeVar

import typer
import yaml
from pydantic import ValidationError

from .. import __version__
from ..errors import HomdiscError
from ..runs import EXIT_ERROR, EXIT_FAILED, EXIT_OK
from ..tables import one_line

__all__ = ["app", "main", "guarded", "fail", "error_message", "console",
           "EXIT_OK", "EXIT_CHECK_FAILED", "EXIT_BAD_INPUT"]

EXIT_CHECK_FAILED = EXIT_FAILED  # the command ran, the property checked does not hold
EXIT_BAD_INPUT = EXIT_ERROR  # bad input or usage (typer's own usage errors also exit 2)

app = typer.Typer(
    name="homdisc",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    help=(
        "Consistent discretization of finite/fixed-time homogeneous controllers "
        "(Polyakov, Efimov, Ping): design the controller, certify and simulate its "
        "sampled-time schemes, from a YAML spec. Exit codes: 0 ok, 1 a checked "
        "property failed, 2 bad input."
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
    return one_line(exc)


def guarded(fn: F) -> F:
    """Decorator for every command: expected errors → one line on stderr, exit 2.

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
        try:
            return fn(*args, **kwargs)
        except (HomdiscError, ValidationError, yaml.YAMLError, OSError) as exc:
            fail(error_message(exc), EXIT_BAD_INPUT)
        except KeyboardInterrupt:
            fail("interrupted", 130)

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
) -> None:
    """homdisc command line."""


def main() -> None:
    """Console-script entry point (``homdisc``)."""
    app(prog_name="homdisc")


# The commands: each module registers its command(s) on ``app`` when imported. The
# order here is the order of ``homdisc --help``. New commands: add the module here.
from . import design, schema, batch, simulate, certify, tune, export  # noqa: E402, F401, I001
