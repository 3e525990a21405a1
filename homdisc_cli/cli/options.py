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
