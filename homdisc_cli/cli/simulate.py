"""``homdisc simulate``."""

from __future__ import annotations

from pathlib import Path

import typer

from ..registry import SCHEMES
from . import EXIT_CHECK_FAILED, app, console, fail, guarded
from .options import ALLOW_LARGE_OPT, OUT_OPT, SPEC_ARG, fail_on_divergence_opt


@app.command()
@guarded
def simulate(
    spec: Path = SPEC_ARG,
    out: Path = OUT_OPT,
    scheme: list[str] | None = typer.Option(
        None, "--scheme", "-s",
        help=f"Scheme to simulate (repeatable): {', '.join(SCHEMES)}. "
        "Default: the spec's simulation.schemes.",
    ),
    explicit_vs_consistent: bool = typer.Option(
        False, "--explicit-vs-consistent",
        help="Compare the explicit and the consistent schemes (the paper's figures).",
    ),
    fmt: str = typer.Option("png", "--format", help="Figure format: png or pdf."),
    fail_on_divergence: bool = fail_on_divergence_opt(
        "Exit 1 when a simulated scheme diverges."
    ),
    t_final: float | None = typer.Option(
        None, "--t-final", help="Horizon (overrides simulation.t_final)."
    ),
    intersample: int | None = typer.Option(
        None, "--intersample",
        help="Exact points recorded inside each sample for smooth plots "
        "(overrides simulation.intersample).",
    ),
    allow_large: bool = ALLOW_LARGE_OPT,
) -> None:
    """Simulate the sampled-time schemes in closed loop with the plant.

    Writes trajectory_<scheme>.csv (t,x1..xn,u1..um), summary.json (per scheme:
    settling_time, final_norm, max_norm, residual_amplitude, diverged, diverged_at)
    and comparison.png|pdf (one column per scheme). A divergence is reported, not
    raised; with --fail-on-divergence it makes the exit code 1.
    """
    from ..app_simulate import run_simulate
    from ..config import load_spec
    from ..tables import num, simulate_table

    s = load_spec(spec, allow_large=allow_large)
    run = run_simulate(
        s, out, schemes=scheme, fmt=fmt, fail_on_divergence=fail_on_divergence,
        intersample=intersample, t_final=t_final, explicit_vs_consistent=explicit_vs_consistent,
        allow_large=allow_large,
    )
    for w in run.warnings:
        typer.echo(f"warning: {w}", err=True)
    con = console()
    con.print(simulate_table(f"simulate: {s.name} (h = {num(run.h)})", run.summary))
    typer.echo(f"wrote {out}/: " + ", ".join(run.files))
    if run.exit_code:
        fail("diverged: " + ", ".join(s for s, d in run.diverged.items() if d),
             EXIT_CHECK_FAILED)
