"""Argument and option declarations shared by several commands."""

from __future__ import annotations

from pathlib import Path

import typer

SPEC_ARG = typer.Argument(..., help="YAML spec file (see `homdisc schema`).", show_default=False)
OUT_OPT = typer.Option(Path("out"), "--out", "-o", help="Output directory (created on success).")
NO_PROGRESS_OPT = typer.Option(False, "--no-progress", help="No progress bar.")


def fail_on_divergence_opt(help: str) -> typer.models.OptionInfo:
    """``--fail-on-divergence`` with a command-specific help text."""
    return typer.Option(False, "--fail-on-divergence", help=help)
ALLOW_LARGE_OPT = typer.Option(
    False, "--allow-large",
    help="Run even when the estimated memory, time or output size exceeds the limits "
    "(a quarter of the memory, 15 min, half the free disk; see the README).",
)


# ---------------------------------------------------------------------------- common options
# Every command takes --quiet, --no-progress, --json and (where it reads a spec) --set.

QUIET_OPT = typer.Option(
    False, "--quiet", "-q",
    help="Print nothing on stdout (no tables, no progress); errors and warnings still go to "
    "stderr, and --json still prints its summary.",
)
JSON_OPT = typer.Option(
    False, "--json", help="Print the run's summary as JSON on stdout (instead of the tables)."
)
SET_OPT = typer.Option(
    None, "--set", metavar="KEY=VALUE",
    help="Override a spec field, validated like the file (repeatable; values are YAML): "
    "--set simulation.t_final=20 --set 'simulation.x0=[2, 0, 0]'.",
)
GAINS_OPT = typer.Option(
    None, "--gains",
    help="Use the frozen design in this gains.json (or a directory written by `homdisc "
    "design`) instead of designing again; checked against the spec's A, B, mu, rho and the "
    "linear matrix inequality.",
)
SPEC_OR_DIR_ARG = typer.Argument(
    ..., show_default=False,
    help="YAML spec file (see `homdisc schema`), or a directory written by `homdisc design` "
    "(its frozen.yaml is used).",
)


def comma_list(values: list[str] | str | None) -> list[str] | None:
    """``-s a,b -s c`` -> ["a", "b", "c"] (None stays None): every option that takes a list
    takes comma lists, repeated or not."""
    if values is None:
        return None
    if isinstance(values, str):
        values = [values]
    out = [p.strip() for v in values for p in str(v).split(",") if p.strip()]
    return out or None


def load(spec: Path, sets: list[str] | None = None, gains: Path | None = None,
         allow_large: bool = False):
    """The spec of a command: the file (or a design directory's frozen.yaml), with the
    ``--set`` overrides, and with the design of ``--gains`` when given."""
    from ..spec.config import load_spec

    s = load_spec(spec, overrides=sets or None, allow_large=allow_large)
    if gains is not None:
        from ..spec.frozen import apply_gains

        s = apply_gains(s, gains)
    return s


class Report:
    """Where a command's output goes: tables and ``wrote ...`` lines unless ``--quiet`` or
    ``--json``; with ``--json`` the summary as JSON on stdout; progress bars only when
    neither ``--quiet`` nor ``--no-progress`` (and stderr is a terminal)."""

    def __init__(self, quiet: bool = False, json: bool = False, no_progress: bool = False):
        self.quiet, self.as_json = bool(quiet), bool(json)
        self.progress = not (quiet or no_progress or json)
        self._con = None

    @property
    def human(self) -> bool:
        return not (self.quiet or self.as_json)

    def print(self, *items) -> None:
        if not self.human:
            return
        if self._con is None:
            from . import console

            self._con = console()
        for it in items:
            self._con.print(it)

    def echo(self, text: str) -> None:
        if self.human:
            typer.echo(text)

    def summary(self, obj) -> None:
        if self.as_json:
            import sys

            from ..output.outdir import json_text

            sys.stdout.write(json_text(obj))

    @staticmethod
    def warn(text: str) -> None:
        typer.echo(f"warning: {text}", err=True)


def check_failed(message: str, code: int = 1):
    """Exit 1 (the command ran, the checked property does not hold): one line on stderr
    that names the file and is not called an error."""
    from ..core.text import one_line

    typer.echo(one_line(message), err=True)
    raise typer.Exit(code)
