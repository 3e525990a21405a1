"""``homdisc simulate``."""

from __future__ import annotations

from pathlib import Path

import typer

from ..registry import SCHEMES
from . import EXIT_CHECK_FAILED, app, guarded
from . import options as opt


@app.command()
@guarded
def simulate(
    spec: Path = opt.SPEC_OR_DIR_ARG,
    out: Path = opt.OUT_OPT,
    scheme: list[str] | None = typer.Option(
        None, "--scheme", "-s",
        help=f"Schemes to simulate, a comma list and/or repeated: {', '.join(SCHEMES)} "
        "(-s explicit,consistent). Default: the spec's simulation.schemes.",
    ),
    explicit_vs_consistent: bool = typer.Option(
        False, "--explicit-vs-consistent",
        help="Compare the explicit and the consistent schemes (the paper's figures).",
    ),
    overlay: bool = typer.Option(
        False, "--overlay", help="Draw all schemes on shared axes (instead of one column each)."
    ),
    fmt: str = typer.Option("png", "--format", help="Figure format: png or pdf."),
    fail_on_divergence: bool = opt.fail_on_divergence_opt(
        "Exit 1 when a simulated scheme diverges."
    ),
    t_final: float | None = typer.Option(
        None, "--t-final", help="Horizon in seconds (overrides simulation.t_final)."
    ),
    intersample: int | None = typer.Option(
        None, "--intersample",
        help="Exact points recorded inside each sample for smooth plots "
        "(overrides simulation.intersample).",
    ),
    runs: int | None = typer.Option(
        None, "--runs", min=1,
        help="Monte Carlo: simulate N runs at once (initial states from simulation.x0_set "
        "and/or independent noise realisations; run 1 is the nominal one). Writes "
        "runs_<scheme>.csv, runs.png and percentiles under `runs` in summary.json "
        "(overrides simulation.runs).",
    ),
    allow_large: bool = opt.ALLOW_LARGE_OPT,
    gains: Path | None = opt.GAINS_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
) -> None:
    """Simulate the sampled-time schemes in closed loop with the plant.

    Writes trajectory_<scheme>.csv (t,x1..xn,u1..um), summary.json (per scheme:
    settling_time, final_norm, max_norm, residual_amplitude, diverged, diverged_at,
    time_to_unit_ball; the theory's times under `theory`) and comparison.png|pdf (one
    column per scheme, or shared axes with --overlay). A divergence is reported, not
    raised; with --fail-on-divergence it makes the exit code 1.
    """
    from ..app.simulate import run_simulate
    from ..output.tables import num, runs_table, simulate_table, theory_lines

    rep = opt.Report(quiet, as_json, no_progress)
    s = opt.load(spec, sets, gains, allow_large=allow_large)
    run = run_simulate(
        s, out, schemes=opt.comma_list(scheme), fmt=fmt, fail_on_divergence=fail_on_divergence,
        intersample=intersample, t_final=t_final, explicit_vs_consistent=explicit_vs_consistent,
        overlay=overlay, progress=rep.progress, allow_large=allow_large, runs=runs,
    )
    for w in run.warnings:
        rep.warn(w)
    rep.print(simulate_table(f"simulate: {s.name} (h = {num(run.h)} s)", run.summary))
    for line in theory_lines(run.summary):
        rep.print(line)
    if run.runs:
        rep.print(runs_table(f"Monte Carlo: {s.name}", run.summary["runs"]))
    rep.echo(f"wrote {out}/: " + ", ".join(run.files))
    rep.summary(run.summary)
    if run.exit_code:
        div = ", ".join(k for k, d in run.diverged.items() if d)
        opt.check_failed(f"{s.source}: diverged: {div} (--fail-on-divergence)", EXIT_CHECK_FAILED)
