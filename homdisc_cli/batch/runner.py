"""``run_batch``: cases -> executor -> per-case outputs and the batch reports."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..errors import HomdiscError, SpecError
from ..tables import one_line
from .cases import make_cases, parse_stages
from .executors import _dask_client, _run_dask, _run_local
from .reports import junit_xml, summary_csv, summary_md
from .worker import EXIT_ERROR, EXIT_FAILED, EXIT_OK, CaseOptions


class BatchResult(dict):
    """``summary.json`` content: ``{"totals": {...}, "cases": [rows]}`` (a dict)."""

    @property
    def exit_code(self) -> int:
        return int(self["totals"]["exit_code"])


def _write_case(out_root: Path, row: dict[str, Any], files: dict[str, bytes]) -> None:
    from ..output import OutputDir, json_text

    d = out_root / row["dir"]
    # a previous run's directory of the same case (it has our case.json) is replaced
    if d.is_dir() and (d / "case.json").is_file():
        shutil.rmtree(d)
    od = OutputDir(d)
    for name, data in files.items():
        od.add_bytes(name, data)
    od.text("case.json", json_text(row))
    od.commit()


def run_batch(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    stages: str | Sequence[str] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    fail_on_divergence: bool = False,
    progress: bool = True,
    on_case: Callable[[dict[str, Any]], None] | None = None,
) -> BatchResult:
    """Run the batch (see the package docstring).

    Parameters
    ----------
    paths : sequence of str or Path
        Spec files, directories or globs.
    out_dir : str or Path
        Output directory (per-case subdirectories and the reports).
    stages : str or sequence of str, optional
        Stages to run per case (default: all).
    jobs : int, optional
        Local worker processes (default: all cores; 1 = in this process).
    scheduler : str, optional
        Address of a Dask scheduler (instead of local processes).
    fail_on_divergence : bool, optional
        A diverging simulation fails its case.
    progress : bool, optional
        Show a progress bar on stderr.
    on_case : callable, optional
        Called with each finished case's row.

    Returns
    -------
    BatchResult
        The ``summary.json`` content; ``.exit_code``.

    Raises
    ------
    HomdiscError
        Only for usage problems (bad ``stages``/``jobs``, an unreachable scheduler, an
        unusable output directory); a bad case is a row with status ``error``.
    """
    from ..output import OutputDir, OutputError, json_text

    t0 = time.perf_counter()
    st = parse_stages(stages)
    if jobs is None:
        jobs = os.cpu_count() or 1
    if jobs < 1:
        raise SpecError(f"--jobs: must be >= 1, got {jobs}")
    out_root = Path(out_dir)
    if out_root.exists() and not out_root.is_dir():
        raise OutputError(f"{out_root}: exists and is not a directory")
    cases = make_cases(paths)
    options = CaseOptions(fail_on_divergence=bool(fail_on_divergence))
    client = _dask_client(scheduler) if scheduler else None  # connect before anything runs
    rows_by_dir: dict[str, dict[str, Any]] = {}

    bar = None
    if progress and cases:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
        )

        bar = Progress(TextColumn("batch"), BarColumn(), MofNCompleteColumn(),
                       TimeElapsedColumn(), TextColumn("{task.description}"),
                       console=Console(stderr=True), transient=False)
        task = bar.add_task("", total=len(cases))
        bar.start()

    def on_done(case: dict[str, Any], row: dict[str, Any], files: dict[str, bytes]) -> None:
        try:
            _write_case(out_root, row, files)
        except (OSError, HomdiscError) as e:
            row.update(status="error", exit_code=EXIT_ERROR,
                       error=one_line(f"writing outputs: {e}"))
        rows_by_dir[row["dir"]] = row
        if bar is not None:
            from rich.markup import escape

            bar.update(task, advance=1, description=escape(f"{row['name']}: {row['status']}"))
        if on_case is not None:
            on_case(row)

    try:
        if client is not None:
            _run_dask(cases, st, options, client, on_done)
        else:
            _run_local(cases, st, options, jobs, on_done)
    finally:
        if bar is not None:
            bar.stop()

    rows = [rows_by_dir[c["dir"]] for c in cases if c["dir"] in rows_by_dir]
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "failed", "error")}
    if not rows or counts["error"]:
        code = EXIT_ERROR
    elif counts["failed"]:
        code = EXIT_FAILED
    else:
        code = EXIT_OK
    totals = {
        "cases": len(rows), **counts, "exit_code": code, "stages": st,
        "jobs": None if scheduler else jobs, "scheduler": scheduler,
        "fail_on_divergence": bool(fail_on_divergence),
        "wall_time_s": time.perf_counter() - t0,
    }
    result = BatchResult(totals=totals, cases=rows)
    od = OutputDir(out_root)
    od.text("summary.json", json_text(result))
    od.text("summary.csv", summary_csv(rows))
    od.text("summary.md", summary_md(rows, totals))
    od.text("junit.xml", junit_xml(rows, totals))
    od.commit()
    return result
