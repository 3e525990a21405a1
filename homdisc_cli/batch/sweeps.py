"""Sweep markers (``{sweep: [...]}``) and their expansion into named cases."""

from __future__ import annotations

import copy
import itertools
import json
import math
import re
from collections.abc import Sequence
from typing import Any

from ..core.text import field_path
from ..errors import SpecError

#: largest number of cases one file may expand to
MAX_CASES = 10_000

_MARKER_KEYS = {"sweep", "group"}


def _is_marker(v: Any) -> bool:
    return isinstance(v, dict) and "sweep" in v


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
    if num > MAX_CASES:  # before building the values
        raise SpecError(f"{where}: sweep range: num = {num} values (more than {MAX_CASES}, "
                        "the most cases one file may expand to)")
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
    """Sweep markers in raw spec data, in document order.

    Parameters
    ----------
    data : Any
        Raw spec data.

    Returns
    -------
    list of (tuple, list, str or None)
        ``[(path, values, group)]``.

    Raises
    ------
    SpecError
        Naming the field, for a malformed marker.
    """
    found: list[tuple[tuple[str | int, ...], list[Any], str | None]] = []

    def walk(v: Any, path: tuple[str | int, ...]) -> None:
        if _is_marker(v):
            where = field_path(path) or "spec"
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
        return field_path(p[i:]) if not isinstance(p[i], int) else field_path(p)

    shorts = [short(p) for p in paths]
    return [s if shorts.count(s) == 1 else field_path(p)
            for s, p in zip(shorts, paths, strict=True)]


def expand_sweeps(data: Any, base_name: str) -> list[tuple[str, Any, dict[str, Any]]]:
    """Expand sweep markers into one case per combination.

    Parameters
    ----------
    data : Any
        Raw spec data (as read from YAML).
    base_name : str
        The case name before the ``[key=value,...]`` suffix.

    Returns
    -------
    list of (str, Any, dict)
        ``[(case_name, data, params)]`` (one item, unchanged data and ``{}`` params when
        there is no marker); ``params`` maps the dotted field path to the value used.

    Raises
    ------
    SpecError
        Malformed markers, unequal grouped sweeps, or more than :data:`MAX_CASES` cases.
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
                    f"{field_path(path)}: sweep group {group!r}: {len(vals)} values, but "
                    f"{field_path(sweeps[first][0])} has {len(sweeps[first][1])} "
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
                params[field_path(path)] = vals[j]
                parts.append(f"{labels[i]}={_fmt_value(vals[j])}")
        name = f"{base_name}[{','.join(parts)}]"
        if isinstance(d, dict):
            d["name"] = name
        out.append((name, d, params))
    return out


def dir_name(case_name: str) -> str:
    """Filesystem-safe output subdirectory name of a case.

    Parameters
    ----------
    case_name : str

    Returns
    -------
    str
    """
    s = case_name.replace("[", "_").replace(",", "_").replace("]", "")
    s = re.sub(r"[^A-Za-z0-9._=+\-]", "_", s).strip(".")
    if len(s) > 120:  # folder names stay short: a prefix and a digest of the whole name
        import hashlib

        s = s[:100] + "-" + hashlib.sha256(case_name.encode("utf-8", "replace")).hexdigest()[:12]
    return s or "case"
