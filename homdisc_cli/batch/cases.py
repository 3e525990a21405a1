"""Case descriptions: discover spec files, read their raw YAML, expand sweeps."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from ..errors import SpecError
from ..spec.yamlfile import read_yaml
from .discovery import discover
from .sweeps import MAX_CASES, _is_marker, dir_name, expand_sweeps

#: most cases in one batch (all files and sweeps together), refused before any work
MAX_BATCH_CASES = MAX_CASES

#: stages in the order they run (tune and export only when asked for: they are slower,
#: and write into the case's tune/ and export/ subfolders)
STAGES: tuple[str, ...] = ("design", "certify", "simulate", "tune", "export")
#: the stages of a batch without --stages
DEFAULT_STAGES: tuple[str, ...] = ("design", "certify", "simulate")


def _usable_name(name: Any) -> bool:
    """A spec's ``name`` can label its case (else the file stem does; the spec's own
    validation then reports the bad name): a plain, not too long string."""
    from ..spec.models import MAX_NAME_CHARS

    return (isinstance(name, str) and bool(name) and not _is_marker(name)
            and len(name) <= MAX_NAME_CHARS
            and not any(ord(ch) < 32 or 127 <= ord(ch) < 160 for ch in name))


def _is_report_like(d: str) -> bool:
    """Names the batch may write as reports besides the fixed ones (``sweep_<p>.png``)."""
    return d.startswith("sweep_") and d.endswith(".png")


def _read_raw(path: Path) -> Any:
    """Raw YAML data of ``path``, read by the same reader as ``load_spec`` (same checks,
    same one-line SpecError)."""
    return read_yaml(path, str(path))


def make_cases(paths: Iterable[str | Path], exclude: str | Path | None = None,
               reserved: Iterable[str] = ()) -> list[dict[str, Any]]:
    """Discover spec files and expand their sweeps into case descriptions.

    Parameters
    ----------
    paths : iterable of str or Path
        As for :func:`~homdisc_cli.batch.discovery.discover`.
    exclude : str or Path, optional
        The batch's own output folder: spec files inside it are not cases.
    reserved : iterable of str
        Names a case directory must not take (the batch reports).

    Returns
    -------
    list of dict
        Plain, picklable dicts: ``name``, ``dir``, ``source``, ``data``, ``params``,
        ``error`` (names and directories made unique).
    """
    cases: list[dict[str, Any]] = []
    for label, path, err in discover(paths, exclude=exclude):
        if len(cases) > MAX_BATCH_CASES:
            raise SpecError(f"the batch has more than {MAX_BATCH_CASES} cases; split it into "
                            "several batches")
        stem = Path(label).stem if path is not None else label
        base = {"source": label, "params": {}, "data": None, "error": err, "stem": stem,
                "found": path is not None}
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
        base_name = name if _usable_name(name) else stem
        try:
            expanded = expand_sweeps(data, base_name)
        except SpecError as e:
            cases.append({**base, "name": base_name, "error": f"{label}: {e}"})
            continue
        for case_name, d, params in expanded:
            cases.append({**base, "name": case_name, "data": d, "params": params})
        if len(cases) > MAX_BATCH_CASES:
            raise SpecError(
                f"{label}: the batch has more than {MAX_BATCH_CASES} cases (all files and "
                "sweeps together); split it into several batches"
            )
    # unique names and directories
    used: set[str] = set(reserved)  # report names are never case directories
    for c in cases:
        name, k = c["name"], 1
        while dir_name(name) in used or _is_report_like(dir_name(name)):
            k += 1
            name = f"{c['name']}-{k}"
        c["name"] = name
        c["dir"] = dir_name(name)
        used.add(c["dir"])
        if isinstance(c["data"], dict) and k > 1:
            c["data"]["name"] = name
    return cases


def parse_stages(stages: str | Sequence[str] | None) -> list[str]:
    """``"design,certify"`` -> ``["design", "certify"]`` in run order.

    Parameters
    ----------
    stages : str or sequence of str or None
        Comma-separated names or a list; None = :data:`DEFAULT_STAGES`.

    Returns
    -------
    list of str

    Raises
    ------
    SpecError
        An unknown stage, or none given.
    """
    if stages is None:
        return list(DEFAULT_STAGES)
    items = stages.split(",") if isinstance(stages, str) else list(stages)
    names = [s.strip().lower() for s in items if s.strip()]
    bad = [s for s in names if s not in STAGES]
    if bad:
        raise SpecError(f"stages: unknown stage(s) {', '.join(bad)}; use {','.join(STAGES)}")
    if not names:
        raise SpecError(f"stages: give at least one of {','.join(STAGES)}")
    return [s for s in STAGES if s in names]
