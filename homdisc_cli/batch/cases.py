"""Case descriptions: discover spec files, read their raw YAML, expand sweeps."""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import yaml

from ..config import SpecLoader
from ..errors import HomdiscError, SpecError
from .discovery import discover
from .sweeps import _is_marker, dir_name, expand_sweeps

#: stages in the order they run
STAGES: tuple[str, ...] = ("design", "certify", "simulate")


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


def _read_raw(path: Path) -> Any:
    """Raw YAML data of ``path``; errors as the same one-line SpecError as ``load_spec``."""
    try:
        text = path.read_text(encoding="utf-8")
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        from ..config import load_spec

        try:
            load_spec(path)
        except HomdiscError as e:
            raise SpecError(str(e)) from None
        raise SpecError(f"{path}: {exc}") from None


def make_cases(paths: Iterable[str | Path]) -> list[dict[str, Any]]:
    """Discover spec files and expand their sweeps into case descriptions.

    Parameters
    ----------
    paths : iterable of str or Path
        As for :func:`~homdisc_cli.batch.discovery.discover`.

    Returns
    -------
    list of dict
        Plain, picklable dicts: ``name``, ``dir``, ``source``, ``data``, ``params``,
        ``error`` (names and directories made unique).
    """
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
    """``"design,certify"`` -> ``["design", "certify"]`` in run order.

    Parameters
    ----------
    stages : str or sequence of str or None
        Comma-separated names or a list; None = all of :data:`STAGES`.

    Returns
    -------
    list of str

    Raises
    ------
    SpecError
        An unknown stage, or none given.
    """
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
