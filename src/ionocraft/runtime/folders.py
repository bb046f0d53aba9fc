"""Output folders and their locks.

:func:`check_output_dir` refuses an empty path, a path that is a file or lies under one, and a
folder that cannot be written, with :class:`~ionocraft.runtime.files.OutputPathError` (a
``ValueError``). :class:`FolderLock` is an advisory lock (``fcntl.flock`` on
``<folder>/.ionocraft.lock``): a second process that asks for a folder in use is refused with
:class:`FolderLocked`, which names the holder's pid, host, start time and command. The lock
is re-entrant within a process and released when the process ends, however it ends. Once it
holds a folder, it deletes the temporary files that killed writers left there
(:func:`remove_stale_temp_files`).

Who locks what: a unit of work's folder is locked by the executor that runs it
(:func:`~ionocraft.runtime.executor.run_unit`), an MBRL run folder by
:func:`~ionocraft.experiments.mbrl.run_experiment` (the one place that validates, locks and
restarts it; inside a unit it is the unit's folder, and the re-entrant lock is the same one).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from ionocraft.runtime.files import OutputPathError, make_dirs

try:  # pragma: no cover - always there on Linux / macOS
    import fcntl
except ImportError:  # pragma: no cover - Windows: no advisory locks
    fcntl = None  # type: ignore[assignment]

LOCK_NAME = ".ionocraft.lock"
"""The lock file :class:`FolderLock` keeps inside a locked folder (never deleted)."""


class FolderLocked(ValueError):
    """Another process holds the folder's advisory lock."""


_ATOMIC_TMP = re.compile(r"\..+\.[A-Za-z0-9_]{8}\.tmp")
"""The temporary files :func:`~ionocraft.runtime.files.atomic_open` makes
(``.NAME.XXXXXXXX.tmp``)."""


def remove_stale_temp_files(folder: str | Path) -> list[Path]:
    """Delete the temporary files that writes in ``folder`` left when a process was killed
    mid-write (:func:`~ionocraft.runtime.files.atomic_open`'s ``.NAME.XXXXXXXX.tmp``), in it
    and its sub-folders, and return them. Called by :class:`FolderLock` once it holds the
    folder's lock, so no writer of ours is at work there; links are not followed, and a
    sub-folder with a lock file of its own (another process may hold it) is left alone."""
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


__all__ = ["LOCK_NAME", "FolderLock", "FolderLocked", "check_output_dir", "is_locked_here",
           "remove_stale_temp_files"]
