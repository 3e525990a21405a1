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

from ..errors import OutputError

__all__ = [
    "safe_name",
    "spec_inputs",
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
# staged output directory: lock, stage inside OUT, journal, move in place, manifest
#
# Layout while a command writes OUT (all hidden names are reserved):
#   OUT/.homdisc-stage/...        the new files, written before anything in OUT changes
#   OUT/.homdisc-journal.json     written atomically once the stage is complete: the commit
#                                 point. It lists the files to move in, the stale files to
#                                 remove and the new manifest. Moving in is idempotent, so
#                                 after a crash (kill -9) the next run on OUT finishes it.
# A stage without a journal is an unfinished run: the next run removes it (the previous
# results were never touched). Files homdisc did not write are never moved or deleted.

#: hidden file in every output directory: which files each command wrote there last
MANIFEST = ".homdisc-manifest.json"
STAGE = ".homdisc-stage"
JOURNAL = ".homdisc-journal.json"
_RESERVED = (MANIFEST, STAGE, JOURNAL)
_LOCK_SUFFIX = ".homdisc-lock"
_MANIFEST_MAX_BYTES = 64 * 1024 * 1024

# locks held by this process: lock path -> [fd, count] (re-entrant within a process, so
# that the stages of one batch case can write the same directory one after the other)
_HELD: dict[str, list[int]] = {}


def _lock_dir() -> Path:
    """A private folder for the lock files (``$TMPDIR/homdisc-locks-<uid>``): a fixed place,
    so the lock of an output directory does not move when the directory is created."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    d = Path(tempfile.gettempdir()) / f"homdisc-locks-{uid}"
    with contextlib.suppress(FileExistsError):
        os.mkdir(d, 0o700)
    st = os.lstat(d)
    import stat as _stat

    if not _stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != uid):
        raise OutputError(f"{d}: lock folder is not a private directory of this user")
    return d


def _lock_path(target: Path) -> Path:
    """Lock file of ``target`` (an absolute, symlink-resolved path), keyed on that path."""
    import hashlib

    key = hashlib.sha256(os.fsencode(str(target))).hexdigest()[:32]
    return _lock_dir() / f"{key}{_LOCK_SUFFIX}"


def _acquire(lock: Path, target: Path) -> None:
    import fcntl

    key = str(lock)
    if key in _HELD:
        _HELD[key][1] += 1
        return
    for _ in range(20):
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o600)
        except OSError as e:
            raise OutputError(
                f"{target}: cannot lock the output directory: {e.strerror or e}"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise OutputError(
                f"{target}: another homdisc run is writing this output directory; wait for "
                "it to finish or choose another --out"
            ) from None
        try:  # the holder before us may have unlinked the file after we opened it
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            _HELD[key] = [fd, 1]
            return
        os.close(fd)
    raise OutputError(f"{target}: cannot lock the output directory")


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


def safe_name(name: Any) -> str | None:
    """``name`` as a relative POSIX path of plain components inside a directory, or None
    when it is not one (absolute, ``..``, ``.``, empty parts, backslashes, NUL, control
    characters). Manifest and journal entries are untrusted and go through this.

    Parameters
    ----------
    name : Any
        A candidate name (anything: it may come from a file).

    Returns
    -------
    str or None
    """
    if not isinstance(name, str) or not name or len(name) > 4096:
        return None
    if name.startswith("/") or "\\" in name or any(ord(c) < 32 or ord(c) == 127 for c in name):
        return None
    parts = name.split("/")
    if any(p in ("", ".", "..") for p in parts):
        return None
    return name


def _read_json_file(path: Path) -> Any:
    """JSON content of a regular file (never through a symlink; size-capped), else None."""
    import stat as _stat

    try:
        flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | getattr(os, "O_NONBLOCK", 0)
        fd = os.open(path, flags)
    except OSError:
        return None
    try:
        st = os.fstat(fd)
        if not _stat.S_ISREG(st.st_mode) or st.st_size > _MANIFEST_MAX_BYTES:
            return None
        with os.fdopen(fd, "rb", closefd=False) as f:
            raw = f.read(_MANIFEST_MAX_BYTES + 1)
        return json.loads(raw.decode("utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    finally:
        os.close(fd)


def read_manifest(directory: str | Path) -> dict[str, list[str]]:
    """``{command: [relative file names]}`` of the manifest in ``directory`` ({} if none
    or unreadable). Entries that are not plain relative names inside the directory are
    dropped: a manifest is untrusted input."""
    data = _read_json_file(Path(directory) / MANIFEST)
    files = data.get("files", {}) if isinstance(data, dict) else {}
    if not isinstance(files, dict):
        return {}
    out: dict[str, list[str]] = {}
    for k, v in files.items():
        if isinstance(v, list):
            out[str(k)] = [s for s in (safe_name(f) for f in v) if s is not None]
    return out


def _lstat(p: Path) -> os.stat_result | None:
    try:
        return os.lstat(p)
    except FileNotFoundError:
        return None
    except NotADirectoryError:
        return None


def _walk_inside(root: Path, name: str) -> tuple[str, Path] | None:
    """Check ``root/name`` without following symlinks: returns None when every parent
    folder is a real directory (or missing) and the entry itself is missing or a regular
    file; else ``(what, path)`` of the first obstacle."""
    import stat as _stat

    parts = name.split("/")
    p = root
    for i, part in enumerate(parts):
        p = p / part
        st = _lstat(p)
        if st is None:
            return None
        last = i == len(parts) - 1
        if _stat.S_ISLNK(st.st_mode):
            return ("is a symbolic link", p)
        if last:
            if _stat.S_ISDIR(st.st_mode):
                return ("is a directory", p)
            if not _stat.S_ISREG(st.st_mode):
                return ("is not a regular file", p)
        elif not _stat.S_ISDIR(st.st_mode):
            return ("is a file where a folder is needed", p)
    return None


def _regular_file_inside(root: Path, name: str) -> bool:
    """True if ``root/name`` exists and is a regular file reached without symlinks."""
    import stat as _stat

    if _walk_inside(root, name) is not None:
        return False
    st = _lstat(root / name)
    return st is not None and _stat.S_ISREG(st.st_mode)


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY | os.O_DIRECTORY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.chmod(path, _FILE_MODE)


def _roll_forward(target: Path) -> bool:
    """Finish a commit of OUT that a crash interrupted (journal present), or remove the
    stage of a run that never reached its commit point. True if anything was done."""
    import shutil

    journal, stage = target / JOURNAL, target / STAGE
    j_st, s_st = _lstat(journal), _lstat(stage)
    if j_st is None and s_st is None:
        return False
    data = _read_json_file(journal) if j_st is not None else None
    if isinstance(data, dict):
        _apply(target, stage,
               [s for s in (safe_name(f) for f in data.get("move", []) or []) if s],
               [s for s in (safe_name(f) for f in data.get("stale", []) or []) if s],
               data.get("manifest"))
    if j_st is not None:
        with contextlib.suppress(OSError):
            os.unlink(journal)
    import stat as _stat

    st = _lstat(stage)
    if st is not None:
        if _stat.S_ISDIR(st.st_mode):
            shutil.rmtree(stage, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                os.unlink(stage)
    return True


def _apply(target: Path, stage: Path, move: list[str], stale: list[str],
           manifest: Any) -> None:
    """The idempotent second half of a commit (also the crash recovery)."""
    for name in move:
        src = stage / name
        if not _regular_file_inside(stage, name):
            continue  # moved already
        if _walk_inside(target, name) is not None:
            continue  # something appeared in the way since: leave it, keep ours staged
        dst = target / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)
    for name in stale:
        if _regular_file_inside(target, name):
            with contextlib.suppress(OSError):
                os.unlink(target / name)
            # remove folders left empty (never following symlinks; never OUT itself)
            parent = (target / name).parent
            while parent != target:
                try:
                    os.rmdir(parent)
                except OSError:
                    break
                parent = parent.parent
    if isinstance(manifest, dict):
        files = manifest.get("files")
        if isinstance(files, dict):  # list only what is really in place
            manifest = {**manifest, "files": {
                k: [f for f in (safe_name(x) for x in v) if f and _regular_file_inside(target, f)]
                for k, v in files.items() if isinstance(v, list)}}
        stage.mkdir(exist_ok=True)
        tmp = stage / ".homdisc-manifest.tmp"
        _write_file(tmp, json_text(manifest).encode("utf-8"))
        os.replace(tmp, target / MANIFEST)
    _fsync_dir(target)


def spec_inputs(spec: Any) -> list[str]:
    """The input files of a loaded spec (its source file, when it is one): an output
    directory never is the folder that holds them.

    Parameters
    ----------
    spec : Any
        A loaded spec (anything with a ``source`` attribute).

    Returns
    -------
    list of str
    """
    src = getattr(spec, "source", None)
    return [src] if isinstance(src, str) and src and os.path.isfile(src) else []


_LEGACY_TAGS = (".homdisc-new-", ".homdisc-old-")


def _legacy_leftovers(target: Path) -> bool:
    """Finish what a homdisc before the staged commit left beside ``target`` when it was
    killed while swapping directories (hidden ``.<OUT>.homdisc-new-…`` / ``-old-…``
    siblings): the previous directory is put back when ``target`` is missing, files that
    homdisc did not write (not in that folder's manifest) are moved into ``target`` when
    nothing is there, and the leftover is removed. True if anything was found."""
    import shutil
    import stat as _stat

    parent = target.parent
    try:
        names = sorted(os.listdir(parent))
    except OSError:
        return False
    found = [parent / n for n in names
             if n.startswith(f".{target.name}.") and any(t in n for t in _LEGACY_TAGS)]
    found = [p for p in found if (st := _lstat(p)) is not None and _stat.S_ISDIR(st.st_mode)]
    if not found:
        return False
    if not os.path.lexists(target):
        olds = [p for p in found if _LEGACY_TAGS[1] in p.name]
        if olds:  # killed between the two renames: the previous directory is here
            os.rename(olds[0], target)
            found.remove(olds[0])
    for left in found:
        if not (left / MANIFEST).is_file():  # a stage that never got to its swap: ours
            shutil.rmtree(left, ignore_errors=True)
            continue
        ours = {f for files in read_manifest(left).values() for f in files}
        for p in sorted(left.rglob("*")):
            st = _lstat(p)
            if st is None or not (_stat.S_ISREG(st.st_mode) or _stat.S_ISLNK(st.st_mode)):
                continue
            rel = p.relative_to(left).as_posix()
            if rel == MANIFEST or rel in ours or safe_name(rel) is None:
                continue
            if not os.path.lexists(target / rel) and _walk_inside(target, rel) is None:
                (target / rel).parent.mkdir(parents=True, exist_ok=True)
                os.rename(p, target / rel)
        shutil.rmtree(left, ignore_errors=True)
    return True


def _is_home(p: Path) -> bool:
    try:
        return p == Path.home().resolve()
    except (OSError, RuntimeError, KeyError):
        return False


def _refuse_target(target: Path, shown: Path, inputs: Sequence[str | Path],
                   inputs_anywhere: bool) -> None:
    if target == target.parent:
        raise OutputError(f"{shown}: refusing to write into a filesystem root; choose a "
                          "folder for the outputs with --out")
    if _is_home(target):
        raise OutputError(f"{shown}: refusing to write into the home directory; choose a "
                          "folder for the outputs with --out")
    if inputs_anywhere:
        for f in inputs:
            with contextlib.suppress(OSError, ValueError):
                if target in Path(os.path.realpath(f)).parents:
                    raise OutputError(f"{shown}: refusing to write into a folder that holds "
                                      f"the input {f}; choose another --out")


class OutputDir:
    """Collect a command's output files, then put them in place with :meth:`commit`.

    - Constructing it checks the destination (never a filesystem root or the home
      directory; writable; with ``inputs_anywhere`` never a folder holding one of
      ``inputs``) and takes a lock keyed
      on its absolute path: a second run into the same directory fails with
      :class:`OutputError` instead of mixing its files with ours. It also finishes or
      cleans up what a crashed earlier run left in the directory.
    - Files are staged in memory (:meth:`json`, :meth:`csv`, ...) or, for large
      outputs, written at once into the hidden staging folder (:meth:`write_now`).
    - :meth:`commit` checks every destination before anything changes (a directory,
      symlink or file homdisc did not write in the way is refused, naming it, and so is
      replacing or deleting one of ``inputs``, the files the command read), writes the
      files into ``OUT/.homdisc-stage``, records the commit in a journal and then moves
      each file into place atomically. After a crash at any point the next run on the
      directory finishes the commit (journal) or drops the unfinished stage.
    - The manifest ``.homdisc-manifest.json`` lists, per command, the files it wrote.
      On a re-run, the files this command wrote last time and did not write now are
      removed (no stale trajectories of other schemes); every other file in the
      directory (the user's, other commands' outputs) is kept. A file not listed in
      the manifest is never replaced or deleted.
    """

    def __init__(self, path: str | Path, command: str = "homdisc", lock: bool = True,
                 inputs: Sequence[str | Path] = (), inputs_anywhere: bool = False):
        self.path = Path(path)
        try:
            self._target = Path(os.path.realpath(self.path))
            exists = self._target.exists()
        except (OSError, RuntimeError, ValueError) as e:
            raise OutputError(f"{self.path}: cannot use as output directory: {e}") from None
        if self.path.is_symlink() and not exists:
            raise OutputError(f"{self.path}: is a symbolic link that leads nowhere (or in a "
                              "loop); choose another --out")
        if exists and not self._target.is_dir():
            raise OutputError(f"{self.path}: exists and is not a directory")
        _refuse_target(self._target, self.path, inputs, inputs_anywhere)
        self._inputs: dict[Path, str] = {}
        for f in inputs:
            with contextlib.suppress(OSError, ValueError):
                self._inputs[Path(os.path.realpath(f))] = str(f)
        if exists and not os.access(self._target, os.W_OK | os.X_OK):
            raise OutputError(f"{self.path}: the output directory is not writable")
        self.command = command
        self._files: dict[str, bytes] = {}
        self._stage: Path | None = None
        self._committed = False
        self._created: list[Path] = []
        self._on_disk: set[str] = set()
        self._lock: Path | None = None
        if lock:
            self._lock = _lock_path(self._target)
            _acquire(self._lock, self.path)
            with contextlib.suppress(OSError):
                _legacy_leftovers(self._target)
                exists = self._target.is_dir()
            if exists:
                try:
                    _roll_forward(self._target)
                except OSError as e:
                    self.close()
                    raise OutputError(
                        f"{self.path}: cannot finish an interrupted earlier run: "
                        f"{e.strerror or e}") from None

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
        if safe_name(s) is None:
            raise OutputError(f"{name!r}: output names must be plain relative names")
        if s in _RESERVED or p.parts[0] in _RESERVED or p.parts[0].startswith(".homdisc-"):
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
            target = self._target
            missing = []
            p = target
            while not p.exists() and p != p.parent:
                missing.append(p)
                p = p.parent
            for d in reversed(missing):
                os.mkdir(d, _DIR_MODE)
                self._created.append(d)
            os.mkdir(target / STAGE, 0o700)
            self._stage = target / STAGE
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
            raise OutputError(f"{self.path / name}: cannot write: {e.strerror or e}") from None
        self._on_disk.add(name)

    def close(self) -> None:
        """Give up without committing: remove the staging folder (and the folders this
        run created for it), release the lock."""
        if self._stage is not None and not getattr(self, "_committed", False):
            import shutil

            shutil.rmtree(self._stage, ignore_errors=True)
        self._stage = None
        if getattr(self, "_committed", False):
            self._created = []  # the journal and the stage stay for the next run
        for d in reversed(self._created):
            with contextlib.suppress(OSError):
                os.rmdir(d)
        self._created = []
        self._files.clear()
        self._on_disk.clear()
        if self._lock is not None:
            _release(self._lock)
            self._lock = None

    # -- commit ----------------------------------------------------------------

    def check(self) -> None:
        """Refuse (OutputError naming the path) when a destination is in the way: a
        directory, a symlink, a special file, a file where a folder is needed, or a file
        homdisc did not write (not in the manifest). Nothing is written."""
        self.check_names(self.names)

    def check_names(self, names: Sequence[str]) -> None:
        """:meth:`check` for the given output names (e.g. before a batch starts).

        Parameters
        ----------
        names : sequence of str
            Relative output names inside the directory.
        """
        target = self._target
        if not target.exists():
            return
        old = read_manifest(target)
        known = {f for files in old.values() for f in files}
        for name in names:
            name = self._check_name(name)
            self._not_an_input(name, "replace")
            bad = _walk_inside(target, name)
            if bad is not None:
                what, p = bad
                raise OutputError(f"{self.path / p.relative_to(target)}: {what} in the way of "
                                  "an output; move it away or choose another --out")
            if name not in known and os.path.lexists(target / name):
                raise OutputError(
                    f"{self.path / name}: exists and was not written by homdisc (not in "
                    f"{MANIFEST}); move it away or choose another --out"
                )

    def _not_an_input(self, name: str, what: str) -> None:
        f = self._inputs.get(self._target / name)
        if f is not None:
            raise OutputError(f"{self.path / name}: this run would {what} its own input {f}; "
                              "choose another --out")

    def commit(self) -> list[Path]:
        """Put the staged files in place (see the class docstring); returns their paths.

        Raises :class:`OutputError` when the files cannot be written; the previous
        contents of the directory are then unchanged."""
        try:
            try:
                written = self._commit()
            except OSError as e:
                where = self._shown(e.filename)
                raise OutputError(f"{where}: cannot write: {e.strerror or e}") from None
        except BaseException:
            self.close()
            raise
        self._stage = None
        self._created = []
        self.close()
        return written

    def _shown(self, filename: Any) -> Path:
        """A path for messages: inside the stage -> the final name in OUT."""
        if not filename:
            return self.path
        p = Path(os.fsdecode(filename))
        for base in (self._target / STAGE, self._target):
            with contextlib.suppress(ValueError):
                rel = p.relative_to(base)
                return self.path / rel if rel.parts else self.path
        return self.path

    def _commit(self) -> list[Path]:
        target = self._target
        self.check()  # before anything is written
        order = self.names
        stage = self._stage_dir()
        for name, data in self._files.items():
            dest = stage / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            _write_file(dest, data)
            self._on_disk.add(name)
        ours = sorted(self._on_disk)
        for name in ours:
            os.chmod(stage / name, _FILE_MODE)
        old = read_manifest(target)
        mine_before = set(old.get(self.command, []))
        manifest = {"files": {k: [f for f in v if f not in self._on_disk]
                              for k, v in old.items() if k != self.command}}
        manifest["files"][self.command] = ours
        stale = sorted(mine_before - self._on_disk)
        for name in stale:
            self._not_an_input(name, "delete")
        # the commit point: the journal, written atomically
        tmp = stage / ".homdisc-journal.tmp"
        _write_file(tmp, json_text({"move": ours, "stale": stale,
                                    "manifest": manifest}).encode("utf-8"))
        _fsync_dir(stage)
        with _signals_deferred():
            os.replace(tmp, target / JOURNAL)
            self._committed = True  # from here on a failure is finished by the next run
            _fsync_dir(target)
            _apply(target, stage, ours, stale, manifest)
            os.unlink(target / JOURNAL)
            import shutil

            shutil.rmtree(stage, ignore_errors=True)
        return [self.path / n for n in order]


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT/SIGTERM/SIGHUP back while the files are moved in (main thread)."""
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
