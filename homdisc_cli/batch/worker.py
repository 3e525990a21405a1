"""Running one case (in this process, a worker process or a Dask worker)."""

from __future__ import annotations

import os
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from ..app.runs import EXIT_ERROR, EXIT_FAILED, EXIT_OK, StageRun
from ..core.text import one_line
from ..errors import HomdiscError
from .sweeps import dir_name

if TYPE_CHECKING:
    from ..spec.models import Spec



@dataclass(frozen=True)
class CaseOptions:
    """Options of the batch that every case's stages see (picklable: sent to workers).

    Parameters
    ----------
    fail_on_divergence : bool
        A diverging simulation makes the case ``failed``.
    timeout : float or None
        Seconds per case (``--timeout``); the case becomes an error mentioning it.
    allow_large : bool
        ``--allow-large``: skip the resource estimates of :mod:`homdisc_cli.spec.budget`.
    tmp_root : str or None
        The batch's private temporary folder (removed by the batch when it ends, also
        when workers are killed); cases make their scratch folders inside it.
    """

    fail_on_divergence: bool = False
    timeout: float | None = None
    allow_large: bool = False
    tmp_root: str | None = None


def _design(spec: Spec, out: Path, options: CaseOptions) -> StageRun:
    from ..app.design import run_design

    return run_design(spec, out, allow_large=options.allow_large)


def _certify(spec: Spec, out: Path, options: CaseOptions) -> StageRun:
    from ..app.certify import run_certify

    return run_certify(spec, out, progress=False, allow_large=options.allow_large)


def _simulate(spec: Spec, out: Path, options: CaseOptions) -> StageRun:
    from ..app.simulate import run_simulate

    return run_simulate(spec, out, fail_on_divergence=options.fail_on_divergence,
                        allow_large=options.allow_large)


def _tune(spec: Spec, out: Path, options: CaseOptions) -> StageRun:
    from ..app.tune import run_tune

    # its own subfolder: tune writes a certificate.json of the tuned design
    return run_tune(spec, out / "tune", allow_large=options.allow_large)


def _export(spec: Spec, out: Path, options: CaseOptions) -> StageRun:
    from ..export.app import run_export

    # compiled and checked against the Python reference when a C compiler exists (the
    # report says "skipped" otherwise); the closed loop needs the spec's simulation
    return run_export(spec, out / "export", verify=True, timing=False,
                      allow_large=options.allow_large)


#: the function of each stage, ``(spec, out_dir, options) -> StageRun``, in run order
STAGE_FUNCS: dict[str, Callable[[Spec, Path, CaseOptions], StageRun]] = {
    "design": _design,
    "certify": _certify,
    "simulate": _simulate,
    "tune": _tune,
    "export": _export,
}


def _expected_errors() -> tuple[type[BaseException], ...]:
    from pydantic import ValidationError

    return (HomdiscError, ValidationError, yaml.YAMLError, OSError)


def _collect_files(root: Path) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("."):
            files[p.relative_to(root).as_posix()] = p.read_bytes()
    return files


def run_case(case: dict[str, Any], stages: Sequence[str],
             options: CaseOptions | None = None) -> tuple[dict[str, Any], dict[str, bytes]]:
    """Run ``stages`` for one case description (from :func:`make_cases`).

    Parameters
    ----------
    case : dict
        A case description (``name``, ``dir``, ``source``, ``data``, ``params``, ``error``).
    stages : sequence of str
        Stage names (keys of :data:`STAGE_FUNCS`), in run order.
    options : CaseOptions, optional
        The batch's options.

    Returns
    -------
    row : dict
        The summary row (``status`` ok / failed / error, ``exit_code``, per-stage status
        and times, the stages' report fields).
    files : dict
        The output files ``{relative name: bytes}``.

    Notes
    -----
    Never raises for a problem of the case: it becomes the row's ``error``.
    """
    options = options or CaseOptions()
    t0 = time.perf_counter()
    row: dict[str, Any] = {
        "name": case["name"],
        "dir": case.get("dir", dir_name(case["name"])),
        "source": case.get("source"),
        "params": case.get("params", {}),
        "status": "ok",
        "exit_code": EXIT_OK,
        "stages": {},
        "error": None,
    }
    files: dict[str, bytes] = {}

    def set_error(msg: str, tb: str | None = None) -> None:
        if row["status"] == "error":  # the first error names the case's problem
            return
        row["status"], row["exit_code"], row["error"] = "error", EXIT_ERROR, one_line(msg)
        if tb:
            row["traceback"] = tb

    if case.get("error") is not None:
        set_error(case["error"])
        for st in stages:
            row["stages"][st] = {"status": "skipped"}
        row["wall_time_s"] = time.perf_counter() - t0
        return row, files

    expected = _expected_errors()
    try:
        from ..output.outdir import yaml_text
        from ..spec.config import parse_spec

        files["spec.yaml"] = yaml_text(case["data"]).encode("utf-8")
        spec = parse_spec(case["data"], source=case.get("source") or case["name"],
                          default_name=case.get("stem"))
    except expected as e:
        set_error(str(e))
        spec = None
    except Exception as e:  # a bug: keep the traceback in the report
        set_error(f"internal error: {type(e).__name__}: {e}", traceback.format_exc())
        spec = None

    root = options.tmp_root if options.tmp_root and os.path.isdir(options.tmp_root) else None
    with tempfile.TemporaryDirectory(prefix="case-" if root else "homdisc-batch-",
                                     dir=root) as tmp:
        out = Path(tmp) / "out"
        for st in stages:
            # every stage designs from the spec itself: one stage's error (certify refusing
            # a plant, say) does not stop the others; only an unreadable spec does
            if spec is None:
                row["stages"][st] = {"status": "skipped"}
                continue
            ts = time.perf_counter()
            info: dict[str, Any] = {}
            try:
                run = STAGE_FUNCS[st](spec, out, options)
                info["exit_code"] = run.exit_code
                info["status"] = "failed" if run.exit_code == EXIT_FAILED else "ok"
                row.update(run.report_fields())
                if run.exit_code == EXIT_FAILED and row["status"] == "ok":  # not over an error
                    row["status"], row["exit_code"] = "failed", EXIT_FAILED
                    row["failure"] = run.failure
            except expected as e:
                info["status"], info["error"] = "error", one_line(e)
                msg = str(e)
                set_error(msg if msg.startswith(f"{st}: ") else f"{st}: {msg}")
            except Exception as e:
                info["status"], info["error"] = "error", one_line(e)
                set_error(f"{st}: internal error: {type(e).__name__}: {e}",
                          traceback.format_exc())
            info["time_s"] = time.perf_counter() - ts
            row["stages"][st] = info
        if out.is_dir():
            files.update(_collect_files(out))
    row["wall_time_s"] = time.perf_counter() - t0
    return row, files


def _worker_init() -> None:
    # tiny matrices: one BLAS thread per worker process avoids oversubscription
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ.setdefault("MPLBACKEND", "Agg")


def _run_task(args: tuple[dict[str, Any], list[str], CaseOptions]):
    case, stages, options = args
    return run_case_timed(case, stages, options)


class CaseTimeout(BaseException):
    """Raised (by an interval timer) in a case that runs longer than ``--timeout``; a
    BaseException so that no ``except Exception`` of a stage swallows it."""


def timeout_message(seconds: float) -> str:
    """The one-line reason of a case stopped by its time limit.

    Parameters
    ----------
    seconds : float
        The per-case time limit.
    """
    return f"timeout: the case ran longer than --timeout {seconds:g} s and was stopped"


def timeout_row(case: dict[str, Any], stages: Sequence[str], limit: float,
                wall: float | None) -> dict[str, Any]:
    """The report row of a case stopped by its time limit.

    Parameters
    ----------
    case : dict
        The case (its name, spec data and swept values).
    stages : sequence of str
        The stages to run, in order.
    limit : float
        The per-case time limit in seconds.
    wall : float or None
        Seconds the case ran before it was stopped.
    """
    return {
        "name": case["name"], "dir": case.get("dir", dir_name(case["name"])),
        "source": case.get("source"), "params": case.get("params", {}),
        "status": "error", "exit_code": EXIT_ERROR,
        "stages": {st: {"status": "skipped"} for st in stages},
        "error": timeout_message(limit), "timed_out": True, "wall_time_s": wall,
    }


def run_case_timed(case: dict[str, Any], stages: Sequence[str],
                   options: CaseOptions | None = None):
    """:func:`run_case` stopped after ``options.timeout`` seconds (an interval timer in
    the main thread; elsewhere, e.g. on a Dask worker thread, no limit is applied here):
    the case becomes an error row whose message mentions the timeout.

    Parameters
    ----------
    case : dict
        The case (its name, spec data and swept values).
    stages : sequence of str
        The stages to run, in order.
    options : CaseOptions, optional
        The batch's options (``timeout`` among them).
    """
    import contextlib
    import importlib
    import signal
    import threading

    options = options or CaseOptions()
    limit = options.timeout
    if not limit or threading.current_thread() is not threading.main_thread():
        return run_case(case, stages, options)

    def _alarm(signum: int, frame: Any) -> None:
        raise CaseTimeout()

    # the modules a case uses, imported before the timer (an import cut short would
    # leave a module half-initialised for the next case)
    for mod in ("homdisc_cli.app.design", "homdisc_cli.app.certify", "homdisc_cli.app.simulate",
                "homdisc_cli.output.plotting", "homdisc_cli.output.certify_plots",
                "matplotlib.pyplot"):
        with contextlib.suppress(ImportError):
            importlib.import_module(mod)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, float(limit))
    t0 = time.perf_counter()
    try:
        return run_case(case, stages, options)
    except CaseTimeout:
        return timeout_row(case, stages, float(limit), time.perf_counter() - t0), {}
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
