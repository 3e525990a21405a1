"""``run_batch``: cases -> executor -> per-case outputs and the batch reports."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from ..core.text import one_line
from ..errors import HomdiscError, SpecError
from .cases import make_cases, parse_stages
from .executors import _dask_client, _run_dask, _run_local, job_count
from .reports import junit_xml, summary_csv, summary_md
from .worker import EXIT_ERROR, EXIT_FAILED, EXIT_OK, CaseOptions


class BatchResult(dict):
    """``summary.json`` content: ``{"totals": {...}, "cases": [rows]}`` (a dict)."""

    @property
    def exit_code(self) -> int:
        return int(self["totals"]["exit_code"])


#: names of the batch reports in ``OUT`` (a case directory never takes one of them)
REPORT_NAMES: tuple[str, ...] = ("summary.json", "summary.csv", "summary.md", "junit.xml")


class BatchInterrupted(KeyboardInterrupt):
    """SIGTERM / SIGHUP during a batch (SIGINT is KeyboardInterrupt itself); ``signum``
    gives the exit code 128 + signum."""

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = signum


def _write_case(od: Any, row: dict[str, Any], files: dict[str, bytes]) -> None:
    """Write one finished case into the batch's staging folder (``OUT/<case>/`` once the
    batch commits)."""
    from ..output.outdir import json_text

    d = row["dir"]
    for name, data in files.items():
        od.write_now(f"{d}/{name}", data)
    od.write_now(f"{d}/case.json", json_text(row))


def _not_run_row(case: dict[str, Any], stages: Sequence[str], why: str) -> dict[str, Any]:
    return {"name": case["name"], "dir": case["dir"], "source": case.get("source"),
            "params": case.get("params", {}), "status": "error", "exit_code": EXIT_ERROR,
            "stages": {s: {"status": "skipped"} for s in stages}, "error": why,
            "wall_time_s": None}


def run_batch(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    stages: str | Sequence[str] | None = None,
    jobs: int | None = None,
    scheduler: str | None = None,
    fail_on_divergence: bool = False,
    progress: bool = True,
    on_case: Callable[[dict[str, Any]], None] | None = None,
    timeout: float | None = None,
    allow_large: bool = False,
    overrides: Sequence[str] | None = None,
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
    timeout : float, optional
        Seconds per case (``--timeout``): a case that runs longer becomes an error
        mentioning the timeout; the batch goes on.
    allow_large : bool, optional
        Skip the resource estimates of each stage (``--allow-large``).
    overrides : sequence of str, optional
        ``--set KEY=VALUE`` assignments applied to every case (after the sweep expansion),
        validated like the file.

    Returns
    -------
    BatchResult
        The ``summary.json`` content; ``.exit_code``.

    Raises
    ------
    HomdiscError
        Only for usage problems (bad ``stages``/``jobs``, an unreachable scheduler, an
        unusable output directory); a bad case is a row with status ``error``.

    Notes
    -----
    Integrity: the whole batch is built in a hidden folder beside ``out_dir`` (cases as
    they finish) and swapped in at the end, so ``out_dir`` never mixes two runs; its
    previous contents stay until then. Files you added to ``out_dir`` (also inside case
    folders) are kept. ``out_dir`` is locked while the batch runs. Spec files inside
    ``out_dir`` are never read as cases. On Ctrl-C / SIGTERM the workers are stopped, the
    reports are written for the cases that finished (the others are errors "interrupted")
    and committed, then the interrupt propagates. ``jobs`` is capped by the cores, the
    memory and the number of cases.
    """
    import signal

    from ..output.outdir import OutputDir, OutputError

    t0 = time.perf_counter()
    st = parse_stages(stages)
    if jobs is not None and jobs < 1:
        raise SpecError(f"jobs: must be >= 1, got {jobs}")
    if timeout is not None and not (timeout > 0 and timeout < 1e9):
        raise SpecError(f"timeout: must be a positive number of seconds, got {timeout}")
    out_root = Path(out_dir)
    if out_root.exists() and not out_root.is_dir():
        raise OutputError(f"{out_root}: exists and is not a directory")
    late: list[int] = []
    tmp_root: str | None = None
    od = OutputDir(out_root, command="batch")  # locks OUT now: a second batch fails here
    try:
        cases = make_cases(paths, exclude=out_root, reserved=REPORT_NAMES)
        if not any(c.get("found", True) for c in cases):  # nothing to run: OUT untouched
            why = "; ".join(str(c["error"]) for c in cases[:3]) or \
                f"{', '.join(str(p) for p in paths) or 'batch'}: nothing given"
            raise SpecError(
                f"no spec files to run ({why}; spec files inside the output directory "
                f"{out_root} are never read as cases)"
            )
        # every destination checked before any case runs: a user's file or symlink where a
        # case folder or a report goes is refused, naming it
        od.check_names([f"{c['dir']}/case.json" for c in cases] + list(REPORT_NAMES))
        requested = jobs
        jobs = job_count(jobs, len(cases))
        tmp_root = _make_tmp_root()
        options = CaseOptions(fail_on_divergence=bool(fail_on_divergence), timeout=timeout,
                              allow_large=bool(allow_large), tmp_root=tmp_root)
        client = _dask_client(scheduler) if scheduler else None  # before anything runs
    except BaseException:
        od.close()
        _remove_tmp_root(tmp_root)
        raise
    if overrides:  # --set: applied to every case (after the sweep expansion)
        from ..spec.overrides import apply_overrides

        for c in cases:
            if c.get("error") is None and c.get("data") is not None:
                try:
                    c["data"] = apply_overrides(c["data"], overrides,
                                                str(c.get("source") or c["name"]))
                except HomdiscError as e:
                    c["error"] = one_line(e)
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
            _write_case(od, row, files)
        except (OSError, HomdiscError) as e:
            row.update(status="error", exit_code=EXIT_ERROR,
                       error=one_line(f"writing outputs: {e}"))
        rows_by_dir[row["dir"]] = row
        if bar is not None:
            from rich.markup import escape

            bar.update(task, advance=1, description=escape(f"{row['name']}: {row['status']}"))
        if on_case is not None:
            on_case(row)

    def _on_signal(signum: int, frame: Any) -> None:
        raise BatchInterrupted(signum)

    handlers = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            handlers[sig] = signal.signal(sig, _on_signal)
    interrupted: KeyboardInterrupt | None = None
    try:
        try:
            if client is not None:
                _run_dask(cases, st, options, client, on_done)
            else:
                _run_local(cases, st, options, jobs, on_done)
        except KeyboardInterrupt as e:  # Ctrl-C, or SIGTERM/SIGHUP (BatchInterrupted)
            interrupted = e
        finally:
            if bar is not None:
                bar.stop()
        # from here on a further Ctrl-C / SIGTERM waits until the reports are committed
        late = _defer_signals(handlers)
        rows = [rows_by_dir[c["dir"]] if c["dir"] in rows_by_dir else
                _not_run_row(c, st, "interrupted: the batch was stopped before this case "
                             "finished") for c in cases] if interrupted else \
            [rows_by_dir[c["dir"]] for c in cases if c["dir"] in rows_by_dir]
        result = _finish(od, rows, st, jobs, requested, scheduler, fail_on_divergence,
                         timeout, t0, interrupted)
    except BaseException:
        od.close()
        raise
    finally:
        for sig, h in handlers.items():
            signal.signal(sig, h)
        _remove_tmp_root(tmp_root)
    if interrupted is not None:
        raise interrupted
    if late:
        if late[0] == signal.SIGINT:
            raise KeyboardInterrupt
        raise BatchInterrupted(late[0])
    return result


_TMP_PREFIX = "homdisc-batch-"


def _make_tmp_root() -> str:
    """The batch's private scratch folder ``$TMPDIR/homdisc-batch-<pid>-…`` (the workers'
    case folders go inside; removed when the batch ends). Folders of earlier batches whose
    process is gone (killed with -9) are removed first."""
    import os
    import tempfile

    base = tempfile.gettempdir()
    try:
        names = os.listdir(base)
    except OSError:
        names = []
    for name in names:
        if not name.startswith(_TMP_PREFIX):
            continue
        pid_text = name[len(_TMP_PREFIX):].split("-", 1)[0]
        if not pid_text.isdigit():
            continue
        path = os.path.join(base, name)
        try:
            st = os.lstat(path)
            if st.st_uid != os.getuid() or not os.path.isdir(path) or os.path.islink(path):
                continue
            os.kill(int(pid_text), 0)  # still running: leave it
        except ProcessLookupError:
            _remove_tmp_root(path)
        except (OSError, ValueError):
            continue
    return tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{os.getpid()}-")


def _remove_tmp_root(path: str | None) -> None:
    if path:
        import shutil

        shutil.rmtree(path, ignore_errors=True)


def _defer_signals(handlers: dict[Any, Any]) -> list[int]:
    """Make SIGINT/SIGTERM/SIGHUP only record themselves (main thread): the list gets the
    signal numbers; the caller raises after the commit. The previous handlers go into
    ``handlers`` so the caller's ``finally`` restores them."""
    import signal

    late: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        return late

    def record(signum: int, frame: Any) -> None:
        late.append(signum)

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        prev = signal.signal(sig, record)
        handlers.setdefault(sig, prev)
    return late


def _finish(od, rows, st, jobs, requested, scheduler, fail_on_divergence, timeout, t0,
            interrupted) -> BatchResult:
    """Totals and the four reports, then commit the batch's folder."""
    from ..output.outdir import json_text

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
        "timeout_s": timeout,
        "interrupted": interrupted is not None,
    }
    if requested is not None and not scheduler and requested != jobs:
        totals["jobs_requested"] = requested
    result = BatchResult(totals=totals, cases=rows)
    od.text("summary.json", json_text(result))
    od.text("summary.csv", summary_csv(rows))
    od.text("summary.md", summary_md(rows, totals))
    od.text("junit.xml", junit_xml(rows, totals))
    from .sweep_plots import sweep_figures

    for fname, fig in sweep_figures(rows):
        od.figure(fname, fig, dpi=110)
    od.commit()
    return result
