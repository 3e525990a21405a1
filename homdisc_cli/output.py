"""Atomic file writers and the stage-then-commit output directory.

Every file is written to a temporary file in the destination directory and
moved into place with ``os.replace``, so a reader never sees half a file.

Commands follow one pattern (docs/outputs.md: a failing command leaves no
half-written output)::

    out = OutputDir(path)            # nothing touches the disk yet
    ...compute everything...         # errors here leave no directory behind
    out.json("gains.json", d)        # serialised in memory now (bad data fails here)
    out.figure("plot.png", fig)
    out.commit()                     # create the directory, write all files atomically
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import OutputError

__all__ = [
    "OutputDir",
    "OutputError",
    "atomic_path",
    "atomic_write",
    "csv_text",
    "json_text",
    "to_jsonable",
    "write_csv",
    "write_json",
    "write_yaml",
    "yaml_text",
]


# ----------------------------------------------------------------------------
# conversion


def to_jsonable(obj: Any) -> Any:
    """Plain-Python copy of ``obj`` for JSON/YAML.

    numpy arrays → (nested) lists, numpy scalars → Python scalars, NaN/±inf →
    None, tuples/sets → lists, Paths → str, mappings → dicts with str keys.
    Objects with ``to_dict()`` are converted through it.

    Parameters
    ----------
    obj : Any

    Returns
    -------
    Any

    Raises
    ------
    TypeError
        For an object it cannot convert.
    """
    if obj is None or isinstance(obj, (bool, str)):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        return x if math.isfinite(x) else None
    if isinstance(obj, (complex, np.complexfloating)):
        raise TypeError(f"cannot serialise complex value {obj!r}")
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, set, frozenset)):
        return [to_jsonable(v) for v in obj]
    if hasattr(obj, "to_dict") and callable(obj.to_dict):
        return to_jsonable(obj.to_dict())
    raise TypeError(f"cannot serialise object of type {type(obj).__name__}")


def _json_lines(obj: Any, indent: int) -> str:
    """Indented JSON in which a list of scalars (a vector, a matrix row) is on one line."""
    pad, inner = " " * indent, " " * (indent + 2)
    if isinstance(obj, dict):
        if not obj:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_json_lines(v, indent + 2)}" for k, v in obj.items()]
        return "{\n" + ",\n".join(items) + f"\n{pad}}}"
    if isinstance(obj, list):
        if all(not isinstance(v, (dict, list)) for v in obj):
            return json.dumps(obj, allow_nan=False)
        items = [f"{inner}{_json_lines(v, indent + 2)}" for v in obj]
        return "[\n" + ",\n".join(items) + f"\n{pad}]"
    return json.dumps(obj, allow_nan=False)


def json_text(obj: Any) -> str:
    """JSON text of ``obj`` (via :func:`to_jsonable`; NaN/inf become null).

    Parameters
    ----------
    obj : Any

    Returns
    -------
    str
    """
    return _json_lines(to_jsonable(obj), 0) + "\n"


def yaml_text(obj: Any) -> str:
    """YAML text of ``obj`` (via :func:`to_jsonable`; keys in insertion order).

    Parameters
    ----------
    obj : Any

    Returns
    -------
    str
    """
    return yaml.safe_dump(
        to_jsonable(obj), sort_keys=False, default_flow_style=None, allow_unicode=True, width=100
    )


def csv_text(header: str | Sequence[str], rows: Any, fmt: str = "%.17g") -> str:
    """CSV with one header line.

    Parameters
    ----------
    header : str or sequence of str
    rows : array_like, 2-D
        One row per line.
    fmt : str or sequence of str, optional
        printf format(s) of the numbers.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        When the rows do not have one value per header column.
    """
    cols = header.split(",") if isinstance(header, str) else [str(h) for h in header]
    arr = np.asarray(rows, dtype=float)
    if arr.ndim == 1:
        arr = arr.reshape(-1, len(cols)) if arr.size else arr.reshape(0, len(cols))
    if arr.ndim != 2 or arr.shape[1] != len(cols):
        raise ValueError(f"csv: {len(cols)} header columns but rows have shape {arr.shape}")
    buf = io.StringIO()
    buf.write(",".join(cols) + "\n")
    if arr.size:
        np.savetxt(buf, arr, fmt=fmt, delimiter=",")
    return buf.getvalue()


# ----------------------------------------------------------------------------
# atomic writes


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _umask_mode()


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same suffix); on success move it onto
    ``path`` with ``os.replace``; on error remove it.

    Parameters
    ----------
    path : str or Path
        The final path.

    Yields
    ------
    Path
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent or "."
    )
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, _FILE_MODE)  # mkstemp creates 0600; outputs are ordinary files
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def atomic_write(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, then ``os.replace``).

    Parameters
    ----------
    path : str or Path
    data : str or bytes

    Returns
    -------
    Path
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return path


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as JSON atomically (:func:`json_text`).

    Parameters
    ----------
    path : str or Path
    obj : Any

    Returns
    -------
    Path
    """
    return atomic_write(path, json_text(obj))


def write_yaml(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as YAML atomically (:func:`yaml_text`).

    Parameters
    ----------
    path : str or Path
    obj : Any

    Returns
    -------
    Path
    """
    return atomic_write(path, yaml_text(obj))


def write_csv(path: str | Path, header: str | Sequence[str], rows: Any, fmt: str = "%.17g") -> Path:
    """Write a CSV file atomically (:func:`csv_text`).

    Parameters
    ----------
    path : str or Path
    header : str or sequence of str
    rows : array_like, 2-D
    fmt : str or sequence of str, optional

    Returns
    -------
    Path
    """
    return atomic_write(path, csv_text(header, rows, fmt=fmt))


# ----------------------------------------------------------------------------
# staged output directory


class OutputDir:
    """Collect output files in memory, then write them all with :meth:`commit`.

    The directory is created only by :meth:`commit`, i.e. after the command's
    computation succeeded. Files are written atomically one by one; if a write
    fails, the files of this commit already moved into place stay (each is
    complete), the rest are not written, and :class:`OutputError` is raised.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{self.path}: exists and is not a directory")
        self._files: dict[str, bytes] = {}

    def __contains__(self, name: str) -> bool:
        return name in self._files

    @property
    def names(self) -> list[str]:
        return list(self._files)

    def _check_name(self, name: str) -> str:
        p = Path(name)
        if p.is_absolute() or ".." in p.parts or not p.parts:
            raise OutputError(f"{name}: output names must be relative paths inside the directory")
        return p.as_posix()

    def add_bytes(self, name: str, data: bytes) -> None:
        """Stage raw bytes as file ``name``.

        Parameters
        ----------
        name : str
            Relative path inside the directory.
        data : bytes
        """
        self._files[self._check_name(name)] = bytes(data)

    def text(self, name: str, text: str) -> None:
        """Stage a text file.

        Parameters
        ----------
        name : str
            Relative path inside the directory.
        text : str
        """
        self.add_bytes(name, text.encode("utf-8"))

    def json(self, name: str, obj: Any) -> None:
        """Stage ``obj`` as JSON (:func:`json_text`).

        Parameters
        ----------
        name : str
            Relative path inside the directory.
        obj : Any
            Anything :func:`to_jsonable` converts.
        """
        self.text(name, json_text(obj))

    def yaml(self, name: str, obj: Any) -> None:
        """Stage ``obj`` as YAML (:func:`yaml_text`).

        Parameters
        ----------
        name : str
            Relative path inside the directory.
        obj : Any
            Anything :func:`to_jsonable` converts.
        """
        self.text(name, yaml_text(obj))

    def csv(self, name: str, header: str | Sequence[str], rows: Any, fmt: str = "%.17g") -> None:
        """Stage a CSV file (:func:`csv_text`).

        Parameters
        ----------
        name : str
            Relative path inside the directory.
        header : str or sequence of str
            The header line (or its columns).
        rows : array_like, 2-D
            One row per line.
        fmt : str or sequence of str, optional
            printf format(s) of the numbers.
        """
        self.text(name, csv_text(header, rows, fmt=fmt))

    def figure(self, name: str, fig: Any, **savefig_kwargs: Any) -> None:
        """Render a matplotlib figure now (format from the name's suffix) and stage it.

        Parameters
        ----------
        name : str
            Relative path inside the directory (``.png`` / ``.pdf``).
        fig : matplotlib.figure.Figure
            Closed after rendering.
        **savefig_kwargs
            Passed to ``Figure.savefig``.
        """
        buf = io.BytesIO()
        fmt = Path(name).suffix.lstrip(".") or "png"
        fig.savefig(buf, format=fmt, **savefig_kwargs)
        self.add_bytes(name, buf.getvalue())

    def commit(self) -> list[Path]:
        """Create the directory and write every staged file atomically."""
        written: list[Path] = []
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            for name, data in self._files.items():
                dest = self.path / name
                dest.parent.mkdir(parents=True, exist_ok=True)
                written.append(atomic_write(dest, data))
        except OSError as e:
            where = e.filename or self.path
            raise OutputError(f"{where}: cannot write: {e.strerror or e}") from None
        self._files.clear()
        return written
