"""Dotted overrides of spec fields (``--set simulation.t_final=20``), applied to the raw
spec data before it is validated, so an override is checked exactly like the file.

``KEY=VALUE``: KEY is a dotted path of mapping keys, with ``[i]`` or ``.i`` for a list
index (``design.blocks_override[1].X``, ``noise.perturbation.amplitude``); VALUE is read
as one YAML value: ``20``, ``1e-3``, ``[1, -1, 0]``, ``{kind: uniform, amplitude: 0.1}``,
``null`` (removes the key), ``consistent``. Missing intermediate mappings are created.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping, Sequence
from typing import Any

from ..errors import SpecError

__all__ = ["apply_overrides", "parse_assignment"]

_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*|\[\d+\]|\d+")


def _path(key: str, where: str) -> list[str | int]:
    key = key.strip()
    parts: list[str | int] = []
    pos = 0
    while pos < len(key):
        if key[pos] == "." and parts:
            pos += 1
        m = _KEY.match(key, pos)
        if m is None:
            raise SpecError(f"{where}: --set {key!r}: not a dotted key (e.g. simulation.t_final)")
        tok = m.group(0)
        parts.append(int(tok.strip("[]")) if tok[0] in "[0123456789" else tok)
        pos = m.end()
    if not parts or not isinstance(parts[0], str):
        raise SpecError(f"{where}: --set {key!r}: must start with a spec key")
    return parts


def parse_assignment(text: str, where: str = "--set") -> tuple[list[str | int], Any]:
    """``"a.b[1]=VALUE"`` -> (["a", "b", 1], value read as YAML).

    Parameters
    ----------
    text : str
        ``KEY=VALUE``.
    where : str, optional
        What the text came from, for messages.
    """
    if "=" not in text:
        raise SpecError(f"{where}: --set {text!r}: expected KEY=VALUE (e.g. simulation.t_final=20)")
    key, _, raw = text.partition("=")
    path = _path(key, where)
    # the value goes through the one YAML reader, with the limits and refusals of a spec
    # file (size, depth, alias expansion, YAML 1.1 number forms, duplicate keys)
    from ..core.text import one_line
    from .yamlfile import parse_yaml

    shown = raw if len(raw) <= 60 else raw[:57] + "..."
    try:
        value = parse_yaml(raw, f"--set {key.strip()}") if raw.strip() else None
    except SpecError as exc:
        raise SpecError(one_line(f"{where}: {exc} (value {shown!r})")) from None
    return path, value


def apply_overrides(data: Any, overrides: Sequence[str] | Mapping[str, Any], source: str):
    """A deep copy of the spec data ``data`` with the overrides applied (not validated).

    Parameters
    ----------
    data : dict
        The spec data as read from YAML.
    overrides : sequence of str or mapping
        ``KEY=VALUE`` strings (dotted keys, ``[i]`` indices) or a mapping of them.
    source : str
        The file name, for messages.
    """
    if not isinstance(data, dict):
        return data  # the validator reports the bad top level
    out = copy.deepcopy(data)
    if isinstance(overrides, Mapping):
        items = [(_path(str(k), source), v) for k, v in overrides.items()]
    else:
        items = [parse_assignment(str(o), source) for o in overrides]
    for path, value in items:
        node: Any = out
        for i, part in enumerate(path[:-1]):
            nxt = path[i + 1]
            if isinstance(part, int):
                if not isinstance(node, list) or part >= len(node):
                    raise SpecError(f"{source}: --set {_text(path)}: no list entry [{part}]")
                if node[part] is None:
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]
            else:
                if not isinstance(node, dict):
                    raise SpecError(f"{source}: --set {_text(path)}: {part!r} is not a mapping")
                if node.get(part) is None:
                    node[part] = [] if isinstance(nxt, int) else {}
                node = node[part]
        last = path[-1]
        if isinstance(last, int):
            if not isinstance(node, list) or last >= len(node):
                raise SpecError(f"{source}: --set {_text(path)}: no list entry [{last}]")
            node[last] = value
        elif not isinstance(node, dict):
            raise SpecError(f"{source}: --set {_text(path)}: parent is not a mapping")
        elif value is None:
            node.pop(last, None)
        else:
            node[last] = value
    return out


def _text(path: list[str | int]) -> str:
    s = ""
    for p in path:
        s += f"[{p}]" if isinstance(p, int) else ("." if s else "") + p
    return s
