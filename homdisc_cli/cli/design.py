"""``homdisc design``."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app, console, guarded
from .options import ALLOW_LARGE_OPT, OUT_OPT, SPEC_ARG


@app.command()
@guarded
def design(spec: Path = SPEC_ARG, out: Path = OUT_OPT,
           allow_large: bool = ALLOW_LARGE_OPT) -> None:
    """Design the homogeneous controller (Theorem 3).

    Writes gains.json and gains.yaml (mu, rho, G0, Gd, K0, K, P, X, Y, alpha,
    beta, lmi_residual, n_tilde; per block under `blocks` for multi-input).
    """
    from ..app_design import run_design
    from ..config import load_spec
    from ..tables import design_table

    s = load_spec(spec, allow_large=allow_large)
    run = run_design(s, out, allow_large=allow_large)
    con = console()
    con.print(design_table(f"design: {s.name}", run.gains))
    con.print("wrote " + ", ".join(str(out / f) for f in run.files))
    if run.exit_code:
        raise typer.Exit(run.exit_code)
