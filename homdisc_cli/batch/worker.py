"""Running one case (in this process, a worker process or a Dask worker)."""

from __future__ import annotations

import importlib
import os
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import yaml

from ..errors import HomdiscError
from ..tables import one_line
from .sweeps import dir_name

#: the function of each stage: ``(module, function)``
_STAGE_FUNCS: dict[str, tuple[str, str]] = {
    "design": ("homdisc_cli.app_design", "run_design"),
    "certify": ("homdisc_cli.app_certify", "run_certify"),
    "simulate": ("homdisc_cli.app_simulate", "run_simulate"),
}

EXIT_OK, EXIT_FAILED, EXIT_ERROR = 0, 1, 2


def _stage_func(stage: str) -> Callable[..., tuple[dict[str, Any], int]]:
    mod_name, fn_name = _STAGE_FUNCS[stage]
    try:
        mod = importlib.import_module(mod_name)
    except ModuleNotFoundError as e:
        if e.name == mod_name:
            raise HomdiscError(f"stage {stage}: not available ({mod_name} is missing)") from None
        raise
    return getattr(mod, fn_name)


def _call_stage(stage: str, spec: Any, out_dir: Path, options: dict[str, Any]):
    fn = _stage_func(stage)
    if stage == "design":
        return fn(spec, out_dir)
    if stage == "certify":
        return fn(spec, out_dir, progress=False)
    return fn(spec, out_dir, fail_on_divergence=bool(options.get("fail_on_divergence")))


def _expected_errors() -> tuple[type[BaseException], ...]:
    from pydantic import ValidationError

    return (HomdiscError, ValidationError, yaml.YAMLError, OSError)


def _extract(stage: str, res: Any, row: dict[str, Any]) -> None:
    """Copy the report fields of a stage result into the case row."""
    if not isinstance(res, dict):
        return
    if stage == "certify":
        cert = res.get("certificate", res)
        row["verdict"] = cert.get("verdict")
        if "holds" in cert:
            row["holds"] = bool(cert["holds"])
        blocks = cert.get("blocks") if cert.get("multi_input") else None
        parts = blocks if isinstance(blocks, list) and blocks else [cert]
        ks, margins, k1s, rs = [], [], [], []
        for p in parts:
            kd = p.get("kstar") if isinstance(p, dict) else None
            kd = kd if isinstance(kd, dict) else {}
            k = kd.get("found")
            ks.append(k if isinstance(k, int) and not isinstance(k, bool) else None)
            margins.append(kd.get("margin"))
            k1 = p.get("k1") if isinstance(p, dict) else None
            k1s.append(k1.get("holds") if isinstance(k1, dict) else None)
            rs.append(p.get("r_star") if isinstance(p, dict) else None)
        one = len(parts) == 1  # multi-input: one value per block
        row["k_star"] = ks[0] if one else ks
        row["kstar_margin"] = margins[0] if one else margins
        row["k1_holds"] = k1s[0] if one else k1s
        row["r_star"] = rs[0] if one else rs
    elif stage == "simulate":
        schemes = res.get("schemes", {})
        if isinstance(schemes, dict):
            row["settling_time"] = {
                s: (v.get("settling_time") if isinstance(v, dict) else None)
                for s, v in schemes.items()
            }
            row["diverged"] = {
                s: bool(v.get("diverged")) if isinstance(v, dict) else None
                for s, v in schemes.items()
            }
    elif stage == "design":
        row["lmi_residual"] = res.get("lmi_residual")


def _failure_text(stage: str, row: dict[str, Any]) -> str:
    if stage == "certify":
        return f"certificate does not hold (verdict: {row.get('verdict')})"
    if stage == "simulate":
        div = [s for s, d in (row.get("diverged") or {}).items() if d]
        return "divergence: " + (", ".join(div) if div else "(see summary.json)")
    return f"{stage}: checked property failed"


def _collect_files(root: Path) -> dict[str, bytes]:
    files: dict[str, bytes] = {}
    for p in sorted(root.rglob("*")):
        if p.is_file() and not p.name.startswith("."):
            files[p.relative_to(root).as_posix()] = p.read_bytes()
    return files


def run_case(case: dict[str, Any], stages: Sequence[str], options: dict[str, Any] | None = None):
    """Run ``stages`` for one case description (from :func:`make_cases`).

    Never raises for a problem of the case: returns ``(row, files)`` with the summary
    row (``status`` ok / failed / error, ``exit_code``, per-stage status and times,
    report fields) and the output files ``{relative name: bytes}``.
    """
    options = options or {}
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
        from ..config import parse_spec
        from ..output import yaml_text

        files["spec.yaml"] = yaml_text(case["data"]).encode("utf-8")
        spec = parse_spec(case["data"], source=case.get("source") or case["name"],
                          default_name=case.get("stem"))
    except expected as e:
        set_error(str(e))
        spec = None
    except Exception as e:  # a bug: keep the traceback in the report
        set_error(f"internal error: {type(e).__name__}: {e}", traceback.format_exc())
        spec = None

    with tempfile.TemporaryDirectory(prefix="homdisc-batch-") as tmp:
        out = Path(tmp) / "out"
        for st in stages:
            if spec is None or row["status"] == "error":
                row["stages"][st] = {"status": "skipped"}
                continue
            ts = time.perf_counter()
            info: dict[str, Any] = {}
            try:
                res, code = _call_stage(st, spec, out, options)
                code = int(code)
                info["exit_code"] = code
                info["status"] = {0: "ok", 1: "failed"}.get(code, "error")
                _extract(st, res, row)
                if code == EXIT_FAILED and row["status"] == "ok":
                    row["status"], row["exit_code"] = "failed", EXIT_FAILED
                    row["failure"] = _failure_text(st, row)
                elif code not in (EXIT_OK, EXIT_FAILED):
                    set_error(f"{st}: exit code {code}")
            except expected as e:
                info["status"], info["error"] = "error", one_line(e)
                set_error(f"{st}: {e}")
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


def _run_task(args: tuple[dict[str, Any], list[str], dict[str, Any]]):
    case, stages, options = args
    return run_case(case, stages, options)
