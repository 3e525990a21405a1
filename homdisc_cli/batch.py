"""``homdisc batch``: design + certify + simulate many specs, in parallel, for CI.

Cases
-----
Each argument is a YAML file, a directory (its ``*.yaml`` / ``*.yml`` files, not
recursive, sorted) or a glob (``configs/**/*.yaml``; ``**`` recurses). A path that
does not exist, a glob that matches nothing, unreadable YAML or an invalid spec is a
case with status ``error``: the batch goes on.

Sweeps
------
Any value of a spec may be replaced by a *sweep marker*; the spec is then expanded
into one case per combination before validation (the expanded spec is validated as
usual)::

    mu: {sweep: [-1, -0.5, -0.25]}                       # explicit values
    h:  {sweep: {start: 0.01, stop: 0.2, num: 4, scale: log}}   # a range (scale: lin|log)
    simulation:
      x0: [{sweep: [1, 10, 100]}, 0, 0]                  # inside lists too
      t_final: {sweep: [5, 10], group: T}                # same group = zipped ...
    certify:
      k_max: {sweep: [10, 20], group: T}                 # ... (equal lengths)

Different markers (or groups) combine as a Cartesian product, in document order,
the first marker varying slowest. A ``range`` gives ``num`` values from ``start`` to
``stop`` inclusive, linearly or geometrically spaced. The marker mapping may contain
only ``sweep`` and ``group``; markers cannot be nested; at most :data:`MAX_CASES`
cases per file.

Case names: ``<name>[<key>=<value>,...]`` where ``<name>`` is the spec's ``name``
(default: the file stem), ``<key>`` the last component of the swept field's path
(``mu``, ``t_final``, ``x0[0]``; the full dotted path when two would collide) and
``<value>`` the value (``repr`` for floats: shortest round-trip). The name is written
into the expanded spec's ``name``. The output subdirectory is the name with
``[`` / ``,`` turned into ``_``, ``]`` dropped and anything outside ``[A-Za-z0-9._=+-]``
replaced by ``_`` (e.g. ``paper-si-ft_mu=-0.5_h=0.05``). Duplicate names get
``-2``, ``-3``, ...

Outputs (``-o OUT``)
--------------------
``OUT/<case>/``: ``spec.yaml`` (the expanded spec that was run), ``case.json`` (this
case's summary row), and the files of each stage (``gains.*``, ``certificate.json``,
``lambda_min.*``, ``trajectory_*.csv``, ``summary.json``, plots). ``OUT/summary.csv``,
``OUT/summary.json``, ``OUT/summary.md`` (one row per case) and ``OUT/junit.xml``
(one ``<testcase>`` per case: ``<failure>`` when a checked property fails, ``<error>``
when the case errors). Stages run in a temporary directory on the worker; their files
come back to the batch process, which writes them, so a Dask cluster needs no shared
filesystem (its workers need ``homdisc`` installed).

Case status and exit code
-------------------------
A case is ``error`` (case code 2) when its spec is bad or a stage raises; its later
stages are skipped. It is ``failed`` (1) when a stage ran but its checked property
does not hold: the certificate (``certify`` exit 1), or a divergence when
``fail_on_divergence`` is set (``simulate`` exit 1). Otherwise ``ok`` (0).
The batch exits 2 if any case is ``error`` (or there is no case), else 1 if any case
is ``failed``, else 0.

Execution
---------
``jobs`` local worker processes (``concurrent.futures.ProcessPoolExecutor``, spawn
context; default ``os.cpu_count()``; 1 = in this process), or a Dask cluster with
``scheduler=ADDRESS`` (``pip install 'homdisc[dask]'``; imported only then).
"""

from __future__ import annotations

import contextlib
import copy
import glob
import importlib
import io
import itertools
import json
import math
import os
import re
import shutil
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from .config import SpecLoader
from .errors import HomdiscError, SpecError

__all__ = [
    "STAGES",
    "MAX_CASES",
    "BatchResult",
    "discover",
    "expand_sweeps",
    "find_sweeps",
    "make_cases",
    "parse_stages",
    "run_batch",
    "run_case",
    "junit_xml",
    "summary_csv",
    "summary_md",
]

#: stages in the order they run; each maps to ``(module, function)``
STAGES: tuple[str, ...] = ("design", "certify", "simulate")
_STAGE_FUNCS: dict[str, tuple[str, str]] = {
    "design": ("homdisc_cli.app_design", "run_design"),
    "certify": ("homdisc_cli.app_certify", "run_certify"),
    "simulate": ("homdisc_cli.app_simulate", "run_simulate"),
}
#: scheme order used for report columns
_SCHEME_ORDER = ("explicit", "full", "consistent", "semi_implicit", "continuous")
#: largest number of cases one file may expand to
MAX_CASES = 10_000

EXIT_OK, EXIT_FAILED, EXIT_ERROR = 0, 1, 2
_STATUS_CODE = {"ok": EXIT_OK, "failed": EXIT_FAILED, "error": EXIT_ERROR}


# ----------------------------------------------------------------------------
# discovery

_GLOB_CHARS = re.compile(r"[*?\[]")
_YAML_SUFFIXES = (".yaml", ".yml")


def discover(paths: Iterable[str | Path]) -> list[tuple[str, Path | None, str | None]]:
    """Spec files named by ``paths`` (files, directories, globs), in order, deduplicated.

    Returns ``(label, path, error)`` triples: ``path`` is None and ``error`` a message
    when the argument names nothing usable (it becomes an error case).
    """
    out: list[tuple[str, Path | None, str | None]] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            out.append((str(p), p, None))

    for arg in paths:
        s = str(arg)
        p = Path(s)
        if p.is_dir():
            files = sorted(
                f for f in p.iterdir() if f.is_file() and f.suffix.lower() in _YAML_SUFFIXES
            )
            if not files:
                out.append((s, None, f"{s}: directory contains no *.yaml / *.yml spec files"))
            for f in files:
                add(f)
        elif p.exists():
            add(p)
        elif _GLOB_CHARS.search(s):
            matches = sorted(Path(m) for m in glob.glob(s, recursive=True))
            files = [m for m in matches if m.is_file()]
            if not files:
                out.append((s, None, f"{s}: pattern matches no file"))
            for f in files:
                add(f)
        else:
            out.append((s, None, f"{s}: no such file or directory"))
    return out


# ----------------------------------------------------------------------------
# sweeps


class _UniqueKeyLoader(SpecLoader):
    """The spec loader (safe, YAML 1.2 floats) rejecting duplicate mapping keys, like
    ``load_spec``."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    keys: set[Any] = set()
    for k, _ in node.value:
        key = loader.construct_object(k, deep=True)
        try:
            dup = key in keys
        except TypeError:
            dup = False
        if dup:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key '{key}'", k.start_mark
            )
        with contextlib.suppress(TypeError):
            keys.add(key)
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping
)

_MARKER_KEYS = {"sweep", "group"}


def _is_marker(v: Any) -> bool:
    return isinstance(v, dict) and "sweep" in v


def _path_str(path: Sequence[str | int]) -> str:
    out = ""
    for part in path:
        out += f"[{part}]" if isinstance(part, int) else ("." if out else "") + str(part)
    return out


def _range_values(spec: dict[str, Any], where: str) -> list[float]:
    allowed = {"start", "stop", "num", "scale"}
    extra = sorted(set(spec) - allowed)
    if extra:
        raise SpecError(f"{where}: sweep range: unknown key(s) {', '.join(extra)} "
                        "(use start, stop, num, scale)")
    missing = sorted({"start", "stop", "num"} - set(spec))
    if missing:
        raise SpecError(f"{where}: sweep range: missing {', '.join(missing)}")
    a, b, num = spec["start"], spec["stop"], spec["num"]
    scale = spec.get("scale", "lin")
    for k, v in (("start", a), ("stop", b)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise SpecError(f"{where}: sweep range: {k} must be a finite number")
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise SpecError(f"{where}: sweep range: num must be an integer >= 1")
    if scale not in ("lin", "log"):
        raise SpecError(f"{where}: sweep range: scale must be lin or log, got {scale!r}")
    if num == 1:
        return [float(a)]
    if scale == "log":
        if not (a > 0 and b > 0):
            raise SpecError(f"{where}: sweep range: scale log needs start, stop > 0")
        la, lb = math.log(a), math.log(b)
        vals = [math.exp(la + (lb - la) * i / (num - 1)) for i in range(num)]
    else:
        vals = [a + (b - a) * i / (num - 1) for i in range(num)]
    vals[0], vals[-1] = float(a), float(b)
    # round away float noise so that names stay readable (12 significant digits)
    return [float(f"{v:.12g}") for v in vals]


def find_sweeps(data: Any) -> list[tuple[tuple[str | int, ...], list[Any], str | None]]:
    """Sweep markers in raw spec data: ``[(path, values, group)]`` in document order.

    Raises :class:`SpecError` (naming the field) for a malformed marker.
    """
    found: list[tuple[tuple[str | int, ...], list[Any], str | None]] = []

    def walk(v: Any, path: tuple[str | int, ...]) -> None:
        if _is_marker(v):
            where = _path_str(path) or "spec"
            if not path:
                raise SpecError("the whole spec cannot be a sweep marker")
            extra = sorted(set(v) - _MARKER_KEYS)
            if extra:
                raise SpecError(
                    f"{where}: sweep marker: unknown key(s) {', '.join(map(str, extra))} "
                    "(a marker is {sweep: [...]} with an optional group)"
                )
            vals = v["sweep"]
            if isinstance(vals, dict):
                vals = _range_values(vals, where)
            if not isinstance(vals, list) or not vals:
                raise SpecError(f"{where}: sweep: must be a non-empty list of values "
                                "or a range {start, stop, num, scale}")
            for x in vals:
                if _contains_marker(x):
                    raise SpecError(f"{where}: sweep: markers cannot be nested")
            group = v.get("group")
            if group is not None and not isinstance(group, (str, int)):
                raise SpecError(f"{where}: sweep group: must be a name")
            found.append((path, list(vals), None if group is None else str(group)))
        elif isinstance(v, dict):
            for k, x in v.items():
                walk(x, (*path, str(k)))
        elif isinstance(v, list):
            for i, x in enumerate(v):
                walk(x, (*path, i))

    walk(data, ())
    return found


def _contains_marker(v: Any) -> bool:
    if _is_marker(v):
        return True
    if isinstance(v, dict):
        return any(_contains_marker(x) for x in v.values())
    if isinstance(v, list):
        return any(_contains_marker(x) for x in v)
    return False


def _fmt_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v, separators=(",", ":"))


def _set_path(data: Any, path: Sequence[str | int], value: Any) -> None:
    cur = data
    for part in path[:-1]:
        cur = cur[part]
    cur[path[-1]] = copy.deepcopy(value)


def _labels(paths: list[tuple[str | int, ...]]) -> list[str]:
    def short(p: tuple[str | int, ...]) -> str:
        # last named component plus any trailing indices: x0[0], mu, t_final
        i = len(p) - 1
        while i > 0 and isinstance(p[i], int):
            i -= 1
        return _path_str(p[i:]) if not isinstance(p[i], int) else _path_str(p)

    shorts = [short(p) for p in paths]
    return [s if shorts.count(s) == 1 else _path_str(p) for s, p in zip(shorts, paths, strict=True)]


def expand_sweeps(data: Any, base_name: str) -> list[tuple[str, Any, dict[str, Any]]]:
    """Expand sweep markers: ``[(case_name, data, params)]`` (one item, unchanged data
    and ``{}`` params when there is no marker). ``params`` maps the dotted field path to
    the value used. Raises :class:`SpecError` for malformed markers or too many cases.
    """
    sweeps = find_sweeps(data)
    if not sweeps:
        return [(base_name, data, {})]
    # axes: one per ungrouped marker, one per group (zipped), in document order
    axes: list[list[int]] = []
    group_axis: dict[str, int] = {}
    for i, (path, vals, group) in enumerate(sweeps):
        if group is None:
            axes.append([i])
        elif group in group_axis:
            first = axes[group_axis[group]][0]
            if len(sweeps[first][1]) != len(vals):
                raise SpecError(
                    f"{_path_str(path)}: sweep group {group!r}: {len(vals)} values, but "
                    f"{_path_str(sweeps[first][0])} has {len(sweeps[first][1])} "
                    "(grouped sweeps are zipped and need equal lengths)"
                )
            axes[group_axis[group]].append(i)
        else:
            group_axis[group] = len(axes)
            axes.append([i])
    total = math.prod(len(sweeps[ax[0]][1]) for ax in axes)
    if total > MAX_CASES:
        raise SpecError(f"sweep expands to {total} cases (more than {MAX_CASES})")
    labels = _labels([p for p, _, _ in sweeps])
    out = []
    for combo in itertools.product(*[range(len(sweeps[ax[0]][1])) for ax in axes]):
        d = copy.deepcopy(data)
        params: dict[str, Any] = {}
        parts: list[str] = []
        for ax, j in zip(axes, combo, strict=True):
            for i in ax:
                path, vals, _ = sweeps[i]
                _set_path(d, path, vals[j])
                params[_path_str(path)] = vals[j]
                parts.append(f"{labels[i]}={_fmt_value(vals[j])}")
        name = f"{base_name}[{','.join(parts)}]"
        if isinstance(d, dict):
            d["name"] = name
        out.append((name, d, params))
    return out


def dir_name(case_name: str) -> str:
    """Filesystem-safe output subdirectory name of a case."""
    s = case_name.replace("[", "_").replace(",", "_").replace("]", "")
    s = re.sub(r"[^A-Za-z0-9._=+\-]", "_", s).strip(".")
    return s or "case"


# ----------------------------------------------------------------------------
# cases


def _read_raw(path: Path) -> Any:
    """Raw YAML data of ``path``; errors as the same one-line SpecError as ``load_spec``."""
    try:
        text = path.read_text(encoding="utf-8")
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        from .config import load_spec

        try:
            load_spec(path)
        except HomdiscError as e:
            raise SpecError(str(e)) from None
        raise SpecError(f"{path}: {exc}") from None


def make_cases(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Discover spec files and expand their sweeps into case descriptions (plain,
    picklable dicts: ``name``, ``dir``, ``source``, ``data``, ``params``, ``error``)."""
    cases: list[dict[str, Any]] = []
    for label, path, err in discover(paths):
        stem = Path(label).stem if path is not None else label
        base = {"source": label, "params": {}, "data": None, "error": err, "stem": stem}
        if err is not None:
            cases.append({**base, "name": label})
            continue
        assert path is not None
        try:
            data = _read_raw(path)
        except SpecError as e:
            cases.append({**base, "name": stem, "error": str(e)})
            continue
        name = data.get("name") if isinstance(data, dict) else None
        base_name = name if isinstance(name, str) and name and not _is_marker(name) else stem
        try:
            expanded = expand_sweeps(data, base_name)
        except SpecError as e:
            cases.append({**base, "name": base_name, "error": f"{label}: {e}"})
            continue
        for case_name, d, params in expanded:
            cases.append({**base, "name": case_name, "data": d, "params": params})
    # unique names and directories
    used: set[str] = set()
    for c in cases:
        name, k = c["name"], 1
        while dir_name(name) in used:
            k += 1
            name = f"{c['name']}-{k}"
        c["name"] = name
        c["dir"] = dir_name(name)
        used.add(c["dir"])
        if isinstance(c["data"], dict) and k > 1:
            c["data"]["name"] = name
    return cases


def parse_stages(stages: str | Sequence[str] | None) -> list[str]:
    """``"design,certify"`` -> ``["design", "certify"]`` in run order; SpecError if unknown."""
    if stages is None:
        return list(STAGES)
    items = stages.split(",") if isinstance(stages, str) else list(stages)
    names = [s.strip().lower() for s in items if s.strip()]
    bad = [s for s in names if s not in STAGES]
    if bad:
        raise SpecError(f"--stages: unknown stage(s) {', '.join(bad)}; use {','.join(STAGES)}")
    if not names:
        raise SpecError(f"--stages: give at least one of {','.join(STAGES)}")
    return [s for s in STAGES if s in names]


# ----------------------------------------------------------------------------
# running one case (executes in a worker process / Dask worker)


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


def _one_line(msg: Any) -> str:
    return " ".join(str(msg).split()) or "unknown error"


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
        row["status"], row["exit_code"], row["error"] = "error", EXIT_ERROR, _one_line(msg)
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
        from .config import parse_spec
        from .output import yaml_text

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
                info["status"], info["error"] = "error", _one_line(e)
                set_error(f"{st}: {e}")
            except Exception as e:
                info["status"], info["error"] = "error", _one_line(e)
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


# ----------------------------------------------------------------------------
# executors


def _crash_row(case: dict[str, Any], stages: Sequence[str], exc: BaseException):
    row = {
        "name": case["name"], "dir": case["dir"], "source": case.get("source"),
        "params": case.get("params", {}), "status": "error", "exit_code": EXIT_ERROR,
        "stages": {st: {"status": "skipped"} for st in stages},
        "error": _one_line(f"worker failed: {type(exc).__name__}: {exc}"),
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
        raise HomdiscError(f"--scheduler {scheduler}: cannot connect: {_one_line(e)}") from None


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


# ----------------------------------------------------------------------------
# reports


def _schemes_in(rows: list[dict[str, Any]]) -> list[str]:
    found = {s for r in rows for s in (r.get("settling_time") or {})}
    return [s for s in _SCHEME_ORDER if s in found] + sorted(found - set(_SCHEME_ORDER))


def _csv_cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (dict, list)):
        return json.dumps(v, separators=(",", ":"), sort_keys=True)
    return str(v)


def summary_csv(rows: list[dict[str, Any]]) -> str:
    """``summary.csv``: one line per case; per-scheme settling time / divergence columns."""
    import csv

    schemes = _schemes_in(rows)
    header = ["name", "status", "exit_code", "source", "params", "holds", "k_star",
              "kstar_margin", "k1_holds", "r_star"]
    header += [f"settling_{s}" for s in schemes] + [f"diverged_{s}" for s in schemes]
    header += ["wall_time_s", "error", "verdict"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        st, dv = r.get("settling_time") or {}, r.get("diverged") or {}
        line = [r.get("name"), r.get("status"), r.get("exit_code"), r.get("source"),
                r.get("params") or None, r.get("holds"), r.get("k_star"),
                r.get("kstar_margin"), r.get("k1_holds"), r.get("r_star")]
        line += [st.get(s) for s in schemes] + [dv.get(s) for s in schemes]
        line += [r.get("wall_time_s"), r.get("error") or r.get("failure"), r.get("verdict")]
        w.writerow([_csv_cell(v) for v in line])
    return buf.getvalue()


def _md_cell(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v).replace("|", "\\|").replace("\n", " ")


def summary_md(rows: list[dict[str, Any]], totals: dict[str, Any]) -> str:
    """``summary.md``: a Markdown table (name, status, verdict, k*, settling times,
    divergences, wall time) and the totals."""
    lines = [
        "# homdisc batch",
        "",
        f"{totals['cases']} case(s): {totals['ok']} ok, {totals['failed']} failed, "
        f"{totals['error']} error; exit code {totals['exit_code']}; "
        f"stages {','.join(totals['stages'])}; wall time {totals['wall_time_s']:.1f} s.",
        "",
        "| case | status | verdict | k* | settling time | diverged | wall (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        st = r.get("settling_time") or {}
        dv = r.get("diverged") or {}
        settle = ", ".join(f"{s} {'never' if t is None else _md_cell(t)}"
                           for s, t in st.items()) or "-"
        div = ", ".join(s for s, d in dv.items() if d) or ("none" if dv else "-")
        status = r["status"]
        if r.get("error") or r.get("failure"):
            status += f": {_md_cell(r.get('error') or r.get('failure'))}"
        holds = r.get("holds")
        verdict = "-" if holds is None else ("holds on the grid" if holds else "does not hold")
        ks = r.get("k_star")
        kstar = ", ".join(_md_cell(k) for k in ks) if isinstance(ks, list) else _md_cell(ks)
        lines.append(
            f"| {_md_cell(r['name'])} | {status} | {verdict} | {kstar} | {settle} | {div} | "
            f"{_md_cell(r.get('wall_time_s'))} |"
        )
    return "\n".join(lines) + "\n"


def junit_xml(rows: list[dict[str, Any]], totals: dict[str, Any], suite: str = "homdisc") -> str:
    """JUnit XML: one ``<testcase>`` per case; ``<failure>`` for a failed checked
    property, ``<error>`` for a bad spec / stage error."""
    import xml.etree.ElementTree as ET

    root = ET.Element("testsuites", {
        "name": suite, "tests": str(len(rows)), "failures": str(totals["failed"]),
        "errors": str(totals["error"]), "time": f"{totals['wall_time_s']:.3f}",
    })
    ts = ET.SubElement(root, "testsuite", {
        "name": suite, "tests": str(len(rows)), "failures": str(totals["failed"]),
        "errors": str(totals["error"]), "skipped": "0",
        "time": f"{totals['wall_time_s']:.3f}",
        "timestamp": time.strftime("%Y-%m-%dT%H:%M:%S"),
    })
    props = ET.SubElement(ts, "properties")
    ET.SubElement(props, "property", {"name": "stages", "value": ",".join(totals["stages"])})
    for r in rows:
        tc = ET.SubElement(ts, "testcase", {
            "classname": f"{suite}.batch", "name": str(r["name"]),
            "file": str(r.get("source") or ""),
            "time": f"{(r.get('wall_time_s') or 0.0):.3f}",
        })
        details = json.dumps({k: r.get(k) for k in (
            "params", "holds", "k_star", "kstar_margin", "k1_holds", "r_star", "verdict",
            "settling_time", "diverged", "stages")}, indent=1, default=str)
        if r["status"] == "error":
            el = ET.SubElement(tc, "error", {"message": r.get("error") or "error",
                                             "type": "error"})
            el.text = (r.get("traceback") or r.get("error") or "") + "\n" + details
        elif r["status"] == "failed":
            el = ET.SubElement(tc, "failure", {"message": r.get("failure") or "failed",
                                               "type": "failure"})
            el.text = details
        else:
            ET.SubElement(tc, "system-out").text = details
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


# ----------------------------------------------------------------------------
# the batch


class BatchResult(dict):
    """``summary.json`` content: ``{"totals": {...}, "cases": [rows]}`` (a dict)."""

    @property
    def exit_code(self) -> int:
        return int(self["totals"]["exit_code"])


def _write_case(out_root: Path, row: dict[str, Any], files: dict[str, bytes]) -> None:
    from .output import OutputDir, json_text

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
    """Run the batch; see the module docstring. Returns the summary (``.exit_code``).

    Raises :class:`HomdiscError` only for usage problems (bad ``stages``/``jobs``,
    an unreachable scheduler, an unusable output directory); a bad case is a row with
    status ``error``.
    """
    from .output import OutputDir, OutputError, json_text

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
    options = {"fail_on_divergence": bool(fail_on_divergence)}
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
                       error=_one_line(f"writing outputs: {e}"))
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
