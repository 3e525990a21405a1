"""``homdisc export``."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app, guarded
from . import options as opt


@app.command()
@guarded
def export(
    spec: Path = opt.SPEC_OR_DIR_ARG,
    out: Path = opt.OUT_OPT,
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
    gains: Path | None = opt.GAINS_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
    no_progress: bool = opt.NO_PROGRESS_OPT,
    allow_large: bool = opt.ALLOW_LARGE_OPT,
) -> None:
    """Generate the sampled-time controller as dependency-free C99.

    Writes NAME.h, NAME.c (entry point int NAME_control(const double x[N], double u[M])
    returning a status code; all matrices for the spec's h baked in as static const
    tables; only <math.h>), NAME_test.c (a harness) and README.md; with --verify also
    verify.json.
    """
    from ..export import run_export

    rep = opt.Report(quiet, as_json, no_progress)
    s = opt.load(spec, sets, gains, allow_large=allow_large)
    summary, code = run_export(s, out, scheme=scheme, precision=precision, prefix=prefix,
                               verify=verify, source=s.source, allow_large=allow_large)
    rep.echo(f"export: {summary['entry_point']} ({scheme}, {precision})")
    v = summary.get("verify")
    if v is not None:
        from ..export.verify import VerifyReport

        for line in VerifyReport(**v).summary_lines():
            rep.echo(line)
    rep.echo(f"wrote {out}/: " + ", ".join(summary["files"]))
    rep.summary(summary)
    if code:
        opt.check_failed(f"{s.source}: the exported controller failed verification "
                     f"(see {out / 'verify.json'})")
