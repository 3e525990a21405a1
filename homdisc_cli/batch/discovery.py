"""Which spec files a batch runs: files, directories (not recursive) and globs."""

from __future__ import annotations

import glob
import re
from collections.abc import Iterable
from pathlib import Path

from ..spec.config import FROZEN_SPEC

_GLOB_CHARS = re.compile(r"[*?\[]")
_YAML_SUFFIXES = (".yaml", ".yml")


def discover(paths: Iterable[str | Path], exclude: str | Path | None = None
             ) -> list[tuple[str, Path | None, str | None]]:
    """Spec files named by ``paths`` (files, directories, globs), in order, deduplicated.

    Parameters
    ----------
    paths : iterable of str or Path
        Files, directories (their ``*.yaml`` / ``*.yml``, not recursive) or globs.
    exclude : str or Path, optional
        Files inside this folder (the batch's own output) are skipped.

    Returns
    -------
    list of (str, Path or None, str or None)
        ``(label, path, error)`` triples: ``path`` is None and ``error`` a message when the
        argument names nothing usable (it becomes an error case).
    """
    out: list[tuple[str, Path | None, str | None]] = []
    seen: set[Path] = set()
    ex = Path(exclude).resolve() if exclude is not None else None

    def add(p: Path) -> None:
        key = p.resolve()
        if ex is not None and (key == ex or ex in key.parents):
            return
        if key not in seen:
            seen.add(key)
            out.append((str(p), p, None))

    for arg in paths:
        s = str(arg)
        p = Path(s)
        if p.is_dir() and (p / FROZEN_SPEC).is_file() and (p / "gains.json").is_file():
            add(p / FROZEN_SPEC)  # a directory written by `homdisc design`: its frozen spec
        elif p.is_dir():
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
