"""``homdisc batch``."""

from __future__ import annotations

from pathlib import Path

import typer

from . import app, guarded
from . import options as opt


@app.command()
@guarded
def batch(
    paths: list[str] = typer.Argument(
        ..., help="Spec files, directories (their *.yaml / *.yml) or globs.", show_default=False
    ),
    out: Path = opt.OUT_OPT,
    stages: list[str] = typer.Option(
        ["design,certify,simulate"], "--stages",
        help="Stages to run per case, a comma list and/or repeated: design, certify, "
        "simulate (the default), tune (into the case's tune/ folder), export (C code, "
        "verified when a C compiler exists, into export/).",
    ),
    jobs: int | None = typer.Option(
        None, "--jobs", "-j", help="Local worker processes (default: all cores; 1 = "
        "in-process); at most the number of cores, of cases, and what half the memory holds."
    ),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Dask scheduler address (needs the `dask` extra)."
    ),
    fail_on_divergence: bool = opt.fail_on_divergence_opt(
        "A diverging simulation fails its case (exit 1)."
    ),
    no_progress: bool = opt.NO_PROGRESS_OPT,
    timeout: float | None = typer.Option(
        None, "--timeout", min=0.001,
        help="Seconds per case; a case that runs longer is stopped and reported as an "
        "error mentioning the timeout (the batch goes on).",
    ),
    allow_large: bool = opt.ALLOW_LARGE_OPT,
    sets: list[str] | None = opt.SET_OPT,
    quiet: bool = opt.QUIET_OPT,
    as_json: bool = opt.JSON_OPT,
) -> None:
    """Run design + certify + simulate for many specs (and sweeps), in parallel.

    Writes OUT/<case>/ per case, OUT/summary.{csv,json,md} and OUT/junit.xml
    (one testcase per case). Exit 2 if any case errored (bad spec, stage error),
    else 1 if any certificate fails (or, with --fail-on-divergence, a simulation
    diverges), else 0. A sweep also gets sweep_<param>.png: every metric against each
    swept parameter. --set applies to every case.
    """
    from ..batch import run_batch

    rep = opt.Report(quiet, as_json, no_progress)
    result = run_batch(
        paths, out, stages=",".join(opt.comma_list(stages) or []), jobs=jobs, scheduler=scheduler,
        fail_on_divergence=fail_on_divergence, progress=rep.progress, timeout=timeout,
        allow_large=allow_large, overrides=sets,
    )
    t = result["totals"]
    rep.summary(result)
    rep.echo(
        f"{t['cases']} case(s): {t['ok']} ok, {t['failed']} failed, {t['error']} error "
        f"({t['wall_time_s']:.1f} s); wrote {out / 'summary.md'}, {out / 'junit.xml'}"
    )
    for row in result["cases"]:
        if row["status"] != "ok":
            msg = str(row.get("error") or row.get("failure"))
            named = msg.startswith((row["name"], str(row.get("source"))))
            where = "" if named else f"{row['name']}: "
            typer.echo(f"{row['status']}: {where}{msg}", err=True)
    if result.exit_code:
        raise typer.Exit(result.exit_code)
