"""``homdisc design``."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app, guarded
from . import options as opt


@app.command()
@guarded
def design(
    spec: Path = opt.SPEC_OR_DIR_ARG,
    out: Path = opt.OUT_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
    allow_large: bool = opt.ALLOW_LARGE_OPT,
) -> None:
    """Design the homogeneous controller (Theorem 3).

    Writes gains.json and gains.yaml (mu, rho, G0, Gd, K0, K, P, X, Y, alpha,
    beta, lmi_residual, n_tilde; per block under `blocks` for multi-input) and
    frozen.yaml (the spec with the designed X, Y filled in). Give OUT to certify,
    simulate, ... in place of the spec to reuse this design without solving again.
    """
    from ..app.design import run_design
    from ..output.progress import progress_bar
    from ..output.tables import design_table

    rep = opt.Report(quiet, as_json, no_progress)
    s = opt.load(spec, sets, allow_large=allow_large)
    with progress_bar(rep.progress, "design", "solving the linear matrix inequality"):
        run = run_design(s, out, allow_large=allow_large)
    rep.print(design_table(f"design: {s.name}", run.gains))
    tf = run.gains.get("transform")
    if tf is not None:
        from ..core.text import mat, vec

        rep.echo(f"blocks: auto: designed in z = T⁻¹x with blocks {vec(tf['blocks'])}, input "
                 f"order {vec(tf['input_order'])}, T = {mat(tf['T'])} (cond {tf['cond_T']:.3g}); "
                 "every other stage runs in your coordinates x (T in gains.json)")
    rep.echo("wrote " + ", ".join(str(out / f) for f in run.files))
    rep.summary(run.gains)
    if run.exit_code:
        raise typer.Exit(run.exit_code)
