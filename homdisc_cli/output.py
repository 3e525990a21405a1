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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_UMASK = _umask()
_FILE_MODE = 0o666 & ~_UMASK
_DIR_MODE = 0o777 & ~_UMASK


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
# staged output directory: lock, build aside, swap in, manifest

#: hidden file in every output directory: which files each command wrote there last
MANIFEST = ".homdisc-manifest.json"
_LOCK_SUFFIX = ".homdisc-lock"
_NEW_TAG = ".homdisc-new-"
_OLD_TAG = ".homdisc-old-"

# locks held by this process: lock path -> [fd, count] (re-entrant within a process, so
# that the stages of one batch case can write the same directory one after the other)
_HELD: dict[str, list[int]] = {}


def _nearest_existing(path: Path) -> Path:
    p = path.parent
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _lock_path(target: Path) -> Path:
    """Lock file of ``target``: a hidden file in the nearest existing ancestor directory
    (outside ``target``, which is swapped; nothing is created on the way)."""
    base = _nearest_existing(target)
    rel = target.relative_to(base).as_posix().replace("/", "%")
    return base / f".{rel}{_LOCK_SUFFIX}"


def _acquire(lock: Path, target: Path) -> None:
    import fcntl

    key = str(lock)
    if key in _HELD:
        _HELD[key][1] += 1
        return
    for _ in range(20):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise OutputError(
                f"{target}: cannot use as output directory: {e.strerror or e} ({lock.parent})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(
                f"{target}: another homdisc run is writing this output directory (lock "
                f"{lock}); wait for it to finish or choose another --out"
            ) from None
        try:  # the holder before us may have unlinked the file after we opened it
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            _HELD[key] = [fd, 1]
            return
        os.close(fd)
    raise OutputError(f"{target}: cannot lock the output directory ({lock})")


def _release(lock: Path) -> None:
    key = str(lock)
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] > 0:
        return
    del _HELD[key]
    with contextlib.suppress(OSError):
        os.unlink(lock)
    with contextlib.suppress(OSError):
        os.close(held[0])


def read_manifest(directory: str | Path) -> dict[str, list[str]]:
    """``{command: [relative file names]}`` of the manifest in ``directory`` ({} if none
    or unreadable)."""
    try:
        data = json.loads((Path(directory) / MANIFEST).read_text(encoding="utf-8"))
        files = data.get("files", {})
        return {str(k): [str(f) for f in v] for k, v in files.items() if isinstance(v, list)}
    except (OSError, ValueError, AttributeError):
        return {}


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM/SIGHUP back while the directories are swapped (main thread)."""
    import signal
    import threading

    sigs = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _exchange(a: Path, b: Path) -> bool:
    """Atomically exchange two directory entries (Linux ``renameat2(RENAME_EXCHANGE)``);
    False when the system cannot."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    r = fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return r == 0


def _carry_over(old: Path, new: Path, mine_before: set[str]) -> None:
    """After the swap: move every entry of the previous directory ``old`` into ``new``
    unless it is superseded (``new`` has a file of that name now) or stale (this command
    wrote it last time, ``mine_before``, and not this time); delete those. ``old`` is
    removed when nothing is left in it (what cannot be moved stays there, never lost)."""

    def walk(rel: str) -> bool:  # True if old/rel is now empty
        d = old / rel if rel else old
        empty = True
        for entry in sorted(os.listdir(d)):
            r = f"{rel}/{entry}" if rel else entry
            src, dst = d / entry, new / r
            if src.is_dir() and not src.is_symlink():
                if not any(f == r or f.startswith(r + "/") for f in mine_before):
                    if not os.path.lexists(dst):  # nothing of ours inside: move it whole
                        os.rename(src, dst)
                        continue
                made = False
                if not os.path.lexists(dst):
                    os.mkdir(dst, src.stat().st_mode & 0o7777)
                    made = True
                if dst.is_dir() and not dst.is_symlink() and walk(r):
                    src.rmdir()
                    if made and not os.listdir(dst):
                        dst.rmdir()
                else:
                    empty = False
            elif r == MANIFEST or os.path.lexists(dst) or r in mine_before:
                src.unlink()
            else:
                os.rename(src, dst)
        return empty

    if walk(""):
        os.rmdir(old)


def _is_cwd_or_ancestor(p: Path) -> bool:
    try:
        cwd = Path.cwd().resolve()
    except OSError:
        return False
    return cwd == p or p in cwd.parents


class OutputDir:
    """Collect a command's output files, then put them in place with :meth:`commit`.

    - Constructing it takes a lock on the directory (a hidden ``.<name>.homdisc-lock``
      file beside it): a second run into the same directory fails with
      :class:`OutputError` instead of mixing its files with ours.
    - Files are staged in memory (:meth:`json`, :meth:`csv`, ...) or, for large
      outputs, written at once into the staging folder (:meth:`write_now`).
    - :meth:`commit` builds the complete new directory in a hidden sibling folder and
      swaps it in with one rename; until then the previous results stay untouched, and
      when anything fails the previous results are exactly as they were.
    - The manifest ``.homdisc-manifest.json`` lists, per command, the files it wrote.
      On a re-run, the files this command wrote last time and did not write now are
      removed (no stale trajectories of other schemes); every other file in the
      directory (the user's, other commands' outputs) is kept. A file not listed in
      the manifest is never deleted; if it sits where this run wants to write, the
      commit is refused (unless the directory has no manifest at all: a directory
      from an earlier homdisc version, whose files are overwritten as before).
    """

    def __init__(self, path: str | Path, command: str = "homdisc", lock: bool = True):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{self.path}: exists and is not a directory")
        self.command = command
        self._files: dict[str, bytes] = {}
        self._target = Path(os.path.realpath(self.path))
        self._stage: Path | None = None
        self._on_disk: set[str] = set()
        self._lock: Path | None = None
        if lock:
            self._lock = _lock_path(self._target)
            _acquire(self._lock, self.path)

    # -- staging ---------------------------------------------------------------

    def __contains__(self, name: str) -> bool:
        return name in self._files or name in self._on_disk

    def __enter__(self) -> OutputDir:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # a command that failed before commit: drop stage, unlock
        with contextlib.suppress(Exception):
            self.close()

    @property
    def names(self) -> list[str]:
        return list(self._files) + sorted(self._on_disk - set(self._files))

    def _check_name(self, name: str) -> str:
        p = Path(name)
        if p.is_absolute() or ".." in p.parts or not p.parts:
            raise OutputError(f"{name}: output names must be relative paths inside the directory")
        s = p.as_posix()
        if s == MANIFEST or p.parts[0].endswith(_LOCK_SUFFIX):
            raise OutputError(f"{name}: reserved name")
        return s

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

    def _stage_dir(self) -> Path:
        if self._stage is None:
            parent = self._target.parent
            parent.mkdir(parents=True, exist_ok=True)
            self._stage = Path(tempfile.mkdtemp(prefix=f".{self._target.name}{_NEW_TAG}",
                                                dir=parent))
        return self._stage

    def write_now(self, name: str, data: str | bytes) -> None:
        """Write one file into the (hidden) staging folder now, e.g. a batch case as soon
        as it finishes; it becomes visible with the others at :meth:`commit`.

        Parameters
        ----------
        name : str
            Relative path inside the output directory.
        data : str or bytes
            The content (str is written as UTF-8).
        """
        name = self._check_name(name)
        self._files.pop(name, None)
        try:
            dest = self._stage_dir() / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            with open(dest, "wb") as f:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
        except OSError as e:
            raise OutputError(f"{self.path}: cannot write: {e.strerror or e}") from None
        self._on_disk.add(name)

    def close(self) -> None:
        """Give up without committing: remove the staging folder, release the lock."""
        if self._stage is not None:
            import shutil

            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        self._files.clear()
        self._on_disk.clear()
        if self._lock is not None:
            _release(self._lock)
            self._lock = None

    # -- commit ----------------------------------------------------------------

    def commit(self) -> list[Path]:
        """Put the staged files in place (see the class docstring); returns their paths.

        Raises :class:`OutputError` when the files cannot be written; the previous
        contents of the directory are then unchanged."""
        try:
            try:
                written = self._commit()
            except OSError as e:
                where = e.filename or self.path
                raise OutputError(f"{where}: cannot write: {e.strerror or e}") from None
        finally:
            self.close()
        return written

    def _commit(self) -> list[Path]:
        target = self._target
        stage = self._stage_dir()
        order = self.names
        for name, data in self._files.items():
            dest = stage / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            dest.write_bytes(data)
            self._on_disk.add(name)
        ours = sorted(self._on_disk)
        old = read_manifest(target) if target.is_dir() else {}
        has_manifest = (target / MANIFEST).is_file()
        mine_before = set(old.get(self.command, []))
        known = {f for files in old.values() for f in files}
        if has_manifest:
            foreign = [n for n in ours if n not in known and (target / n).exists()]
            if foreign:
                raise OutputError(
                    f"{target / foreign[0]}: exists and was not written by homdisc (not in "
                    f"{MANIFEST}); move it away or choose another --out"
                )
        for name in ours:
            p = stage / name
            os.chmod(p, _FILE_MODE)
        manifest = {"files": {k: v for k, v in old.items() if k != self.command}}
        # files of other commands that this run overwrites now belong to this command
        for k, v in manifest["files"].items():
            manifest["files"][k] = [f for f in v if f not in self._on_disk]
        manifest["files"][self.command] = ours
        (stage / MANIFEST).write_text(json_text(manifest), encoding="utf-8")
        os.chmod(stage / MANIFEST, _FILE_MODE)
        with _signals_deferred():
            if not target.exists():
                os.chmod(stage, _DIR_MODE)
                os.rename(stage, target)
                self._stage = None
            elif _is_cwd_or_ancestor(target):
                self._update_in_place(stage, target, mine_before)
            else:
                os.chmod(stage, target.stat().st_mode & 0o7777)
                previous = Path(tempfile.mkdtemp(prefix=f".{target.name}{_OLD_TAG}",
                                                 dir=target.parent))
                if _exchange(stage, target):  # one atomic rename of both
                    os.rmdir(previous)
                    os.rename(stage, previous)  # the stage path now holds the old directory
                else:
                    os.rmdir(previous)
                    os.rename(target, previous)
                    os.rename(stage, target)
                self._stage = None
                _carry_over(previous, target, mine_before)
        return [self.path / n for n in order]

    def _update_in_place(self, stage: Path, target: Path, mine_before: set[str]) -> None:
        """The output directory is the working directory (or contains it): it cannot be
        swapped, so move the new files in one by one (each atomically) and remove this
        command's stale files."""
        import shutil

        for p in sorted(stage.rglob("*")):
            if p.is_file():
                rel = p.relative_to(stage)
                (target / rel).parent.mkdir(parents=True, exist_ok=True)
                os.replace(p, target / rel)
        for r in sorted(mine_before - self._on_disk):
            with contextlib.suppress(OSError):
                (target / r).unlink()
        shutil.rmtree(stage, ignore_errors=True)
        self._stage = None
