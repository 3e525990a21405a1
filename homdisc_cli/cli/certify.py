"""``homdisc certify``."""

from __future__ import annotations

from pathlib import Path

import typer

from ..verified import DEFAULTS as VDEFAULTS
from . import app, guarded
from . import options as opt


@app.command()
@guarded
def certify(
    spec: Path = opt.SPEC_OR_DIR_ARG,
    out: Path = opt.OUT_OPT,
    delta_points: int | None = typer.Option(
        None, "--delta-points", min=2, help="δ grid points on (0, r*] (spec: certify.delta_points)."
    ),
    sphere_points: int | None = typer.Option(
        None, "--sphere-points", min=1, help="Unit-sphere samples (spec: certify.sphere_points)."
    ),
    k_max: int | None = typer.Option(
        None, "--k-max", min=1, help="Largest k tried for k* (spec: certify.k_max)."
    ),
    seed: int | None = typer.Option(
        None, "--seed", min=0, help="Seed of the sphere samples (spec: certify.seed)."
    ),
    verified: bool = typer.Option(
        False, "--verified",
        help="Also prove the k* = 1 condition on all of (0, r*] by ball arithmetic "
        "(needs the extra: pip install 'homdisc[verified]'); exit 0 only if proven.",
    ),
    precision: int | None = typer.Option(
        None, "--bits", min=53, metavar="BITS", show_default=False,
        help=f"--verified: working precision of the ball arithmetic in bits (default "
        f"{VDEFAULTS['precision']}).",
    ),
    precision_old: int | None = typer.Option(
        None, "--precision", min=53, hidden=True,  # the 0.2 name (export's --precision is
        # double|single): still accepted
    ),
    time_budget: float | None = typer.Option(
        None, "--time-budget", min=0.001, metavar="S", show_default=False,
        help=f"--verified: time budget of the proof in s (default "
        f"{VDEFAULTS['time_budget']:g}).",
    ),
    max_boxes: int | None = typer.Option(
        None, "--max-boxes", min=1, metavar="N", show_default=False,
        help=f"--verified: most boxes evaluated, δ-intervals for k = 1 and δ × sphere "
        f"boxes for k > 1 together (default {VDEFAULTS['max_boxes']}).",
    ),
    refine_margin: bool = typer.Option(
        False, "--refine-margin",
        help="--verified: once everything is decided, spend the rest of the time budget "
        "sharpening the proven margin (without it the proof stops when decided).",
    ),
    workers: int | None = typer.Option(
        None, "--workers", min=0, metavar="N", show_default=False,
        help="--verified: processes evaluating the k > 1 boxes (default 0: one per CPU); "
        "the verdict and the box counts do not depend on it.",
    ),
    gains: Path | None = opt.GAINS_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
    allow_large: bool = opt.ALLOW_LARGE_OPT,
) -> None:
    """Certify the consistent discretization (Theorem 5, Remark 3).

    Prints ĥ, the radius and r*, the k* = 1 test (λ_min(Δ(δ)) on the δ grid) and the
    k* found from the sampled trajectories Θ_k(δ,v)v with its margin, what this means for
    every sampling period h and which states the grid stands for at the spec's h; writes
    certificate.json, lambda_min.csv/png and theta_worst.csv/png. Exit 0: the condition
    holds on the grid; 1: no k* ≤ k_max found; 2: bad input or a plant outside
    Assumptions 1-2.

    With --verified the k* = 1 condition (Remark 3) is also proven or disproven for every
    δ in (0, r*] by ball arithmetic (r* itself proven), and where it fails
    ‖Θ_k(δ,v)v‖_d < 1 is tried for k = 2..k_max (verified.kstar); certificate.json gains a
    "verified" section, verified_cover.png shows the covering, and the verdict says
    "proven" only when everything is proven. Exit 0 then means proven (with k = 1 or
    some k <= k_max), 1 not proven.
    """
    from ..app.certify import failure_hint, run_certify
    from ..output.tables import certificate_table

    vopts = None
    if verified:
        from ..verified.app import verified_options

        bits = precision if precision is not None else precision_old
        vopts = verified_options(bits, time_budget, max_boxes, refine_margin or None, workers)
    rep = opt.Report(quiet, as_json, no_progress)
    s = opt.load(spec, sets, gains, allow_large=allow_large)
    run = run_certify(
        s, out, delta_points=delta_points, sphere_points=sphere_points, k_max=k_max,
        seed=seed, progress=rep.progress, verified=vopts, allow_large=allow_large,
    )
    cert = run.certificate
    rep.print(certificate_table(cert, f"certify: {s.name}"))
    rep.print(cert["verdict"])
    if cert.get("all_h"):
        rep.print(cert["all_h"]["statement"])
    rep.echo(f"wrote {out}/ ({run.wall_time_s:.2f} s)")
    rep.summary(cert)
    if run.exit_code and verified:
        opt.check_failed(f"{s.source}: the consistency condition is not proven (see the "
                     f"verified section of {out / 'certificate.json'})")
    if run.exit_code:
        hint = failure_hint(run.certificate, str(spec))
        opt.check_failed(f"{s.source}: the certificate does not hold on the grid (no k* ≤ k_max "
                     f"found); see {out / 'certificate.json'}"
                     + (f"; try: {hint}" if hint else ""))
