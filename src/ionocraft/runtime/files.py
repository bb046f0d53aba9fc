"""Safe files: one atomic-write implementation, checked readers, output folders and locks.

Writing. :func:`atomic_open` (and :func:`atomic_write_bytes` / ``_text`` / ``_json`` on top of
it) writes to a unique temporary file in the target's folder (``tempfile.mkstemp``), flushes
and fsyncs it, moves it into place with ``os.replace`` and fsyncs the folder: a reader, a
second writer or a rerun after SIGKILL sees the old file or the complete new one, never half
of one, and two writers of one file never share a temporary name. New files get the usual
``0666 & ~umask`` permissions (0644 under the common umask 022), not ``mkstemp``'s 0600; a
file that is replaced keeps its permissions.

Reading. :func:`read_text`, :func:`read_json`, :func:`read_csv_rows` and :func:`read_npz`
turn every way a file can be bad -- truncated, garbled, non-UTF-8, the wrong shape -- into
one error, :class:`CorruptFile` (a ``ValueError``), whose message names the file and what is
wrong with it. A missing file stays ``FileNotFoundError``.

Folders. :func:`check_output_dir` refuses an empty path, a path that is a file or lies under
one, and a folder that cannot be written, with :class:`OutputPathError` (a ``ValueError``).
:class:`FolderLock` is an advisory lock (``fcntl.flock`` on ``<folder>/.ionocraft.lock``):
a second process that asks for a folder in use is refused with :class:`FolderLocked`, which
names the holder's pid, host, start time and command. The lock is re-entrant within a
process and released when the process ends, however it ends.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import hashlib
import io
import json
import os
import re
import socket
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

try:  # pragma: no cover - always there on Linux / macOS
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".ionocraft.lock"
"""The lock file :class:`FolderLock` keeps inside a locked folder (never deleted)."""


class CorruptFile(ValueError):
    """A file is unreadable, truncated, garbled, of the wrong shape or fails its checksum.

    The message always names the file."""

    def __init__(self, path: str | Path, problem: str | None = None) -> None:
        if problem is None:  # CorruptFile("<file>: <what is wrong>")
            self.path, self.problem = None, str(path)
            super().__init__(str(path))
            return
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")


class OutputPathError(ValueError):
    """An output path is empty, is a file, lies under a file, or cannot be written."""


class FolderLocked(ValueError):
    """Another process holds the folder's advisory lock."""


# --------------------------------------------------------------------------- writing
_umask_guard = threading.Lock()


def current_umask() -> int:
    """The process's umask (read from /proc where possible, so no thread sees it change)."""
    try:
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _umask_guard:
        old = os.umask(0o022)
        os.umask(old)
    return old


def _new_mode(path: Path) -> int:
    try:
        return stat.S_IMODE(path.stat().st_mode)  # a replaced file keeps its permissions
    except OSError:
        return 0o666 & ~current_umask()


def fsync_dir(folder: str | Path) -> None:
    """fsync a folder (so a rename inside it is durable); a no-op where unsupported."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def make_dirs(folder: str | Path, what: str = "folder") -> Path:
    """``mkdir -p`` whose failures are :class:`OutputPathError` naming the path."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in [folder, *folder.parents] if p.exists() and not p.is_dir()),
                       folder)
        raise OutputPathError(f"{what} {folder}: cannot create it, {blocker} is a file"
                              ) from None
    except OSError as exc:
        raise OutputPathError(f"{what} {folder}: cannot create it: "
                              f"{exc.strerror or exc}") from None
    return folder


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", *,
                encoding: str | None = None) -> Iterator[IO[Any]]:
    """Open a unique temporary file beside ``path`` for writing; on a clean exit it is
    flushed, fsynced and moved to ``path`` (then the folder is fsynced). On an exception the
    temporary file is removed and ``path`` is untouched. OS errors (disk full, permission)
    become :class:`OutputPathError` naming ``path``."""
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open writes whole files: mode 'wb' or 'w', not {mode!r}")
    path = Path(path)
    parent = make_dirs(path.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=parent)
    except OSError as exc:
        raise OutputPathError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        os.fchmod(fd, _new_mode(path))
        fh = os.fdopen(fd, mode, encoding=encoding if "b" not in mode else None)
    except BaseException:
        os.close(fd)
        _unlink(tmp)
        raise
    try:
        with fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        _unlink(tmp)
        raise OutputPathError(f"cannot write {path}: {exc.strerror or exc}") from exc
    except BaseException:
        _unlink(tmp)
        raise
    fsync_dir(parent)


def _unlink(path: str | Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_open`)."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def jsonable(obj: Any) -> Any:
    """``json.dumps(default=...)`` hook for NumPy scalars and arrays."""
    import numpy as np

    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def atomic_write_json(path: str | Path, obj: Any, *, indent: int | None = 2,
                      sort_keys: bool = True) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=indent, sort_keys=sort_keys,
                                              default=jsonable))


def temp_names(path: str | Path) -> list[Path]:
    """Temporary files that writers of ``path`` may have left (SIGKILL mid-write): this
    module's ``.NAME.XXXXXXXX.tmp`` and the fixed names older versions used."""
    path = Path(path)
    if not path.parent.is_dir():
        return []
    legacy = {f".{path.name}.tmp", f".{path.stem}.tmp{path.suffix}", f"{path.name}.tmp"}
    return sorted(p for p in path.parent.iterdir()
                  if p.name in legacy or (p.name.startswith(f".{path.name}.")
                                          and p.name.endswith(".tmp")
                                          and len(p.name) > len(path.name) + 5))


_ATOMIC_TMP = re.compile(r"\..+\.[A-Za-z0-9_]{8}\.tmp")
"""The temporary files :func:`atomic_open` makes (``.NAME.XXXXXXXX.tmp``)."""


def remove_stale_temp_files(folder: str | Path) -> list[Path]:
    """Delete the temporary files that writes in ``folder`` left when a process was killed
    mid-write (:func:`atomic_open`'s ``.NAME.XXXXXXXX.tmp``), in it and its sub-folders, and
    return them. Called by :class:`FolderLock` once it holds the folder's lock, so no writer
    of ours is at work there; links are not followed, and a sub-folder with a lock file of
    its own (another process may hold it) is left alone."""
    gone: list[Path] = []
    for root, dirs, names in os.walk(folder, followlinks=False):
        if root != os.fspath(folder) and LOCK_NAME in names:
            dirs.clear()
            continue
        for name in names:
            p = Path(root, name)
            if _ATOMIC_TMP.fullmatch(name) and not p.is_symlink():
                with contextlib.suppress(OSError):
                    p.unlink()
                    gone.append(p)
    return gone


# --------------------------------------------------------------------------- checksums
def canonical_json(obj: Any) -> str:
    """The canonical JSON text of a JSON value (sorted keys, no spaces): equal values, equal
    text, also after a write/read round trip (NaN included)."""
    return json.dumps(json.loads(json.dumps(obj, default=jsonable)), sort_keys=True,
                      separators=(",", ":"))


def checksum(obj: Any) -> str:
    """``sha256:<hex>`` of :func:`canonical_json`."""
    return "sha256:" + hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- reading
def read_bytes(path: str | Path, what: str = "file") -> bytes:
    path = Path(path)
    if path.is_dir():
        raise CorruptFile(path, f"is a folder, not a {what}")
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise
    except OSError as exc:
        raise CorruptFile(path, f"cannot read it: {exc.strerror or exc}") from None


def read_text(path: str | Path, what: str = "text file") -> str:
    """The UTF-8 text of ``path``; :class:`CorruptFile` for non-UTF-8 bytes."""
    data = read_bytes(path, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CorruptFile(path, f"is not UTF-8 text (byte {exc.start} is "
                                f"{data[exc.start:exc.start + 1]!r}): corrupt, or not a "
                                f"{what}") from None


def read_json(path: str | Path, what: str = "JSON file") -> Any:
    """Parsed JSON of ``path``; :class:`CorruptFile` if it is not UTF-8 or not JSON."""
    text = read_text(path, what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CorruptFile(path, f"is not valid JSON (truncated or corrupt): {exc}") from None


def read_json_object(path: str | Path, keys: dict[str, type | tuple[type, ...]],
                     what: str = "JSON file") -> dict[str, Any]:
    """:func:`read_json` that must give an object holding ``keys`` with values of the given
    types; anything else is :class:`CorruptFile` naming the key."""
    obj = read_json(path, what)
    if not isinstance(obj, dict):
        raise CorruptFile(path, f"is not a {what}: expected a JSON object, got "
                                f"{type(obj).__name__}")
    for key, tp in keys.items():
        if key not in obj:
            raise CorruptFile(path, f"is not a {what}: no {key!r} entry")
        if not isinstance(obj[key], tp) or (isinstance(obj[key], bool) and bool not in (
                tp if isinstance(tp, tuple) else (tp,))):
            raise CorruptFile(path, f"{key!r} has the wrong type ({type(obj[key]).__name__})")
    return obj


def read_csv_rows(path: str | Path, required: tuple[str, ...] = ()) -> list[dict[str, str]]:
    """Rows of a CSV table (header + rows of the same width, ending in a line break) as
    dicts of strings. A table cut mid-row, garbled or without the ``required`` columns is
    :class:`CorruptFile` naming the file, the row and the problem. An empty file (or one
    holding only a line break) is a table without rows."""
    path = Path(path)
    text = read_text(path, "CSV table")
    if text.strip() == "":
        if required:
            raise CorruptFile(path, f"is empty: expected the columns {list(required)}")
        return []
    if not text.endswith("\n"):
        raise CorruptFile(path, "does not end with a line break: truncated (cut mid-row)")
    if "\x00" in text:
        raise CorruptFile(path, "holds NUL bytes: garbled")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise CorruptFile(path, f"is not a valid CSV table: {exc}") from None
    header = rows[0]
    if len(set(header)) != len(header) or any(not h for h in header):
        raise CorruptFile(path, f"has a bad header {header!r} (empty or repeated column "
                                "names): garbled")
    missing = [c for c in required if c not in header]
    if missing:
        raise CorruptFile(path, f"lacks the column(s) {missing} (header {header!r})")
    out = []
    for i, row in enumerate(rows[1:], start=1):
        if not row:
            continue
        if len(row) != len(header):
            raise CorruptFile(path, f"row {i} has {len(row)} fields, the header "
                                    f"{len(header)}: cut mid-row or garbled")
        out.append(dict(zip(header, row, strict=True)))
    return out


def read_npz(path: str | Path, what: str = ".npz file") -> dict[str, Any]:
    """Every array of an ``.npz`` archive (no pickle); a truncated or garbled archive (bad
    zip, bad CRC, short member) is :class:`CorruptFile`."""
    import zipfile
    import zlib

    import numpy as np

    path = Path(path)
    if path.is_dir():
        raise CorruptFile(path, f"is a folder, not a {what}")
    try:
        with np.load(path, allow_pickle=False) as d:
            if not isinstance(d, np.lib.npyio.NpzFile):
                raise CorruptFile(path, f"is a single .npy array, not a {what}")
            return {k: np.asarray(d[k]) for k in d.files}
    except (FileNotFoundError, CorruptFile):
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError, OSError, KeyError,
            RuntimeError) as exc:
        raise CorruptFile(path, f"is not a readable {what} (truncated or corrupt): "
                                f"{type(exc).__name__}: {exc}") from None


# --------------------------------------------------------------------------- folders
def check_output_dir(path: str | Path | None, what: str = "output folder", *,
                     create: bool = True) -> Path:
    """``path`` as an output folder: refuses an empty path (it would mean the current
    folder: say ``.``), a path that is a file or lies under one, and a folder that cannot
    be written, with :class:`OutputPathError`. ``create``: make it (and its parents)."""
    if path is None or str(path).strip() == "":
        raise OutputPathError(f"{what}: empty path (to write into the current folder, "
                              "give '.')")
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{what} {p} exists and is not a folder")
    blocker = next((q for q in p.parents if q.exists() and not q.is_dir()), None)
    if blocker is not None:
        raise OutputPathError(f"{what} {p}: {blocker} is a file, not a folder")
    if not create:
        return p
    make_dirs(p, what)
    if not os.access(p, os.W_OK | os.X_OK):
        raise OutputPathError(f"{what} {p} is not writable")
    try:  # access() trusts root and ignores some mounts: try a real file
        fd, probe = tempfile.mkstemp(prefix=".write-check.", dir=p)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputPathError(f"{what} {p} is not writable: {exc.strerror or exc}") from None
    return p


def import_kernels() -> None:
    """Import the compiled kernels, whose import writes generated source into the kernel
    cache folder (``IONOCRAFT_CACHE_DIR``, else ``$XDG_CACHE_HOME/ionocraft``): a cache path
    that is a file or cannot be written becomes an :class:`OutputPathError` saying so
    instead of a traceback."""
    try:
        import ionocraft.kernels  # noqa: F401
    except OSError as exc:
        where = exc.filename or os.environ.get("IONOCRAFT_CACHE_DIR") or "the kernel cache"
        raise OutputPathError(f"kernel cache folder {where}: {exc.strerror or exc}; point "
                              "IONOCRAFT_CACHE_DIR at a writable folder") from None


_held: dict[str, list[Any]] = {}
_held_guard = threading.Lock()


def _holder_text(raw: bytes) -> str:
    try:
        info = json.loads(raw.decode("utf-8"))
        return (f"pid {info.get('pid')} on {info.get('host')}, started "
                f"{info.get('started')}: {info.get('command')}")
    except (ValueError, AttributeError):
        return "holder unknown (lock file being written)"


class FolderLock:
    """Advisory lock on one output folder (``with FolderLock(out): ...``).

    Re-entrant in a process (nested locks of one folder share one ``flock``); a second
    process is refused at once with :class:`FolderLocked` naming the holder. The lock file
    ``.ionocraft.lock`` stays in the folder and holds the last holder's pid, host, start
    time and command."""

    def __init__(self, folder: str | Path, what: str = "output folder") -> None:
        self.folder = Path(folder)
        self.what = what
        self._key: str | None = None

    def __enter__(self) -> FolderLock:
        self.acquire()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()

    @property
    def path(self) -> Path:
        return self.folder / LOCK_NAME

    def acquire(self) -> None:
        if self._key is not None:
            return
        check_output_dir(self.folder, self.what)
        key = os.path.realpath(self.folder)
        with _held_guard:
            if key in _held:
                _held[key][1] += 1
                self._key = key
                return
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0),
                             0o666)
            except OSError as exc:
                raise OutputPathError(f"{self.what} {self.folder}: cannot create its lock "
                                      f"file: {exc.strerror or exc}") from None
            if fcntl is not None:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError as exc:
                    if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                        os.close(fd)  # no flock on this file system: go on unlocked
                        fd = -1
                    else:
                        try:
                            raw = os.pread(fd, 4096, 0)
                        finally:
                            os.close(fd)
                        raise FolderLocked(
                            f"{self.what} {self.folder} is in use by another ionocraft "
                            f"process ({_holder_text(raw)}); wait for it to finish or use "
                            "another folder") from None
            if fd >= 0:
                info = {"pid": os.getpid(), "host": socket.gethostname(),
                        "started": time.strftime("%Y-%m-%d %H:%M:%S %z"),
                        "command": " ".join(sys.argv)}
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, 0)
                    os.pwrite(fd, (json.dumps(info) + "\n").encode("utf-8"), 0)
                remove_stale_temp_files(self.folder)
            _held[key] = [fd, 1]
            self._key = key

    def release(self) -> None:
        if self._key is None:
            return
        with _held_guard:
            entry = _held.get(self._key)
            self._key_release(entry)
        self._key = None

    def _key_release(self, entry: list[Any] | None) -> None:
        if entry is None:
            return
        entry[1] -= 1
        if entry[1] == 0:
            del _held[self._key]  # type: ignore[arg-type]
            if entry[0] >= 0:
                os.close(entry[0])  # closing the descriptor releases the flock


def is_locked_here(folder: str | Path) -> bool:
    """Whether this process holds ``folder``'s lock."""
    return os.path.realpath(folder) in _held


__all__ = ["LOCK_NAME", "CorruptFile", "FolderLock", "FolderLocked", "OutputPathError",
           "atomic_open", "atomic_write_bytes", "atomic_write_json", "atomic_write_text",
           "canonical_json", "check_output_dir", "checksum", "current_umask", "fsync_dir",
           "import_kernels", "is_locked_here", "jsonable", "make_dirs", "read_bytes",
           "read_csv_rows", "read_json", "read_json_object", "read_npz", "read_text",
           "remove_stale_temp_files", "temp_names"]
