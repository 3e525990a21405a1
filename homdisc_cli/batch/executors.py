"""Executors: run cases in this process, in local worker processes, or on Dask."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ..errors import HomdiscError
from ..tables import one_line
from .worker import EXIT_ERROR, _run_task, _worker_init, run_case


def _crash_row(case: dict[str, Any], stages: Sequence[str], exc: BaseException):
    row = {
        "name": case["name"], "dir": case["dir"], "source": case.get("source"),
        "params": case.get("params", {}), "status": "error", "exit_code": EXIT_ERROR,
        "stages": {st: {"status": "skipped"} for st in stages},
        "error": one_line(f"worker failed: {type(exc).__name__}: {exc}"),
        "wall_time_s": None,
    }
    return row, {}


def _run_local(cases, stages, options, jobs, on_done):
    if jobs <= 1 or len(cases) <= 1:
        for c in cases:
            on_done(c, *run_case(c, stages, options))
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("spawn")
    ex = ProcessPoolExecutor(max_workers=min(jobs, len(cases)), mp_context=ctx,
                             initializer=_worker_init)
    try:
        futs = {ex.submit(_run_task, (c, list(stages), options)): c for c in cases}
        for fut in as_completed(futs):
            c = futs[fut]
            try:
                row, files = fut.result()
            except Exception as e:  # BrokenProcessPool (a worker died), pickling, ...
                row, files = _crash_row(c, stages, e)
            on_done(c, row, files)
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def _dask_client(scheduler: str):
    """A ``distributed.Client`` connected to ``scheduler`` (HomdiscError if Dask is missing
    or the scheduler cannot be reached)."""
    try:
        from distributed import Client
    except ImportError:
        raise HomdiscError(
            "--scheduler needs Dask: install the optional extra, pip install 'homdisc[dask]'"
        ) from None
    try:
        return Client(scheduler, timeout="20s")
    except (OSError, TimeoutError, ValueError) as e:
        raise HomdiscError(f"--scheduler {scheduler}: cannot connect: {one_line(e)}") from None


def _run_dask(cases, stages, options, client, on_done):
    from distributed import as_completed

    try:
        futs = client.map(_run_task, [(c, list(stages), options) for c in cases], pure=False)
        by_key = {f.key: c for f, c in zip(futs, cases, strict=True)}
        for fut in as_completed(futs):
            c = by_key[fut.key]
            try:
                row, files = fut.result()
            except Exception as e:
                row, files = _crash_row(c, stages, e)
            on_done(c, row, files)
    finally:
        client.close()
