r"""Safe files: the one atomic-write implementation, the file errors and checksums.

Writing. :func:`atomic_open` (and :func:`atomic_write_bytes` / ``_text`` / ``_json`` on top of
it) writes to a unique temporary file in the target's folder (``tempfile.mkstemp``), flushes
and fsyncs it, moves it into place with ``os.replace`` and fsyncs the folder: a reader, a
second writer or a rerun after SIGKILL sees the old file or the complete new one, never half
of one, and two writers of one file never share a temporary name. New files get the usual
``0666 & ~umask`` permissions (0644 under the common umask 022), not ``mkstemp``'s 0600; a
file that is replaced keeps its permissions.

Errors. :class:`CorruptFile` (a file that is unreadable, truncated, garbled or fails its
checksum; raised by the checked readers, :mod:`ionocraft.runtime.readers`) and
:class:`OutputPathError` (an output path that cannot be written), both ``ValueError``\ s whose
messages name the file. Output folders and their locks are :mod:`ionocraft.runtime.folders`.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any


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


# --------------------------------------------------------------------------- checksums
def canonical_json(obj: Any) -> str:
    """The canonical JSON text of a JSON value (sorted keys, no spaces): equal values, equal
    text, also after a write/read round trip (NaN included)."""
    return json.dumps(json.loads(json.dumps(obj, default=jsonable)), sort_keys=True,
                      separators=(",", ":"))


def checksum(obj: Any) -> str:
    """``sha256:<hex>`` of :func:`canonical_json`."""
    return "sha256:" + hashlib.sha256(canonical_json(obj).encode("utf-8")).hexdigest()


__all__ = ["CorruptFile", "OutputPathError", "atomic_open", "atomic_write_bytes",
           "atomic_write_json", "atomic_write_text", "canonical_json", "checksum",
           "current_umask", "fsync_dir", "jsonable", "make_dirs", "temp_names"]
