"""``homdisc export``."""

from __future__ import annotations

from pathlib import Path

import typer

from . import EXIT_CHECK_FAILED, app, fail, guarded
from .options import OUT_OPT, SPEC_ARG


@app.command()
@guarded
def export(
    spec: Path = SPEC_ARG,
    out: Path = OUT_OPT,
    scheme: str = typer.Option(
        "consistent", "--scheme", help="Controller to export: consistent or explicit."
    ),
    precision: str = typer.Option(
        "double", "--precision", help="Arithmetic of the generated code: double or single."
    ),
    prefix: str | None = typer.Option(
        None, "--prefix",
        help="C name prefix NAME (files NAME.h, NAME.c, NAME_test.c; entry NAME_control). "
        "Default: the spec's name.",
    ),
    verify: bool = typer.Option(
        False, "--verify",
        help="Compile with the system C compiler and check against the Python reference "
        "(1e4 states, ‖x‖ from 1e-300 to 1e300, and the spec's closed loop); prints the "
        "max relative error and ns per call. Exit 1 if a check fails.",
    ),
) -> None:
    """Generate the sampled-time controller as dependency-free C99.

    Writes NAME.h, NAME.c (entry point int NAME_control(const double x[N], double u[M])
    returning a status code; all matrices for the spec's h baked in as static const
    tables; only <math.h>), NAME_test.c (a harness) and README.md; with --verify also
    verify.json.
    """
    from ..config import load_spec
    from ..export import run_export

    s = load_spec(spec)
    summary, code = run_export(s, out, scheme=scheme, precision=precision, prefix=prefix,
                               verify=verify, source=str(spec))
    typer.echo(f"export: {summary['entry_point']} ({scheme}, {precision})")
    v = summary.get("verify")
    if v is not None:
        from ..export.verify import VerifyReport

        for line in VerifyReport(**v).summary_lines():
            typer.echo(line)
    typer.echo(f"wrote {out}/: " + ", ".join(summary["files"]))
    if code:
        fail("verification failed (see verify.json)", EXIT_CHECK_FAILED)
