"""Atomic, resumable result storage.

Every file is written to a temporary name in the same folder, flushed and fsynced, then
moved into place with ``os.replace`` -- a reader (or a rerun after SIGKILL) sees either the
old file or the complete new one, never half of one.

A :class:`UnitStore` keeps one JSON file per completed unit of work under ``<out>/units/``.
Each record carries the fingerprint of the configuration that produced it; a rerun with the
same configuration skips completed units, and a rerun with a different one refuses to mix
results (``StoreMismatch``).
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any


class StoreMismatch(ValueError):
    """The output folder holds results of a different configuration."""


class CorruptFile(ValueError):
    """A result or checkpoint file is unreadable, truncated or fails its checksum."""


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, obj: Any) -> Path:
    return atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_jsonable))


def _jsonable(obj: Any) -> Any:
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


def read_json(path: str | Path) -> Any:
    path = Path(path)
    try:
        return json.loads(path.read_text("utf-8"))
    except json.JSONDecodeError as exc:
        raise CorruptFile(f"{path} is not valid JSON (truncated or corrupt): {exc}") from None


def fingerprint(obj: Any) -> str:
    """Stable short hash of a JSON-serialisable object (the configuration of a unit)."""
    blob = json.dumps(obj, sort_keys=True, default=_jsonable).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def fingerprint_unit(obj: Any, workdir: Path | None = None) -> dict[str, Any]:
    """A trivial unit of work (hash of its input), used to check executors end to end."""
    return {"hash": fingerprint(obj)}


class UnitStore:
    """Completed units of work as ``<root>/units/<key>.json`` records."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.units_dir = self.root / "units"

    def path(self, key: str) -> Path:
        safe = key.replace("/", "__")
        return self.units_dir / f"{safe}.json"

    def workdir(self, key: str) -> Path:
        """Scratch folder for a unit's own checkpoints (resume inside a unit)."""
        d = self.root / "work" / key.replace("/", "__")
        d.mkdir(parents=True, exist_ok=True)
        return d

    def get(self, key: str, config_fp: str) -> dict[str, Any] | None:
        """The unit's stored result, or None if it has not completed."""
        p = self.path(key)
        if not p.exists():
            return None
        rec = read_json(p)
        if rec.get("config_fingerprint") != config_fp:
            raise StoreMismatch(
                f"{p} was produced by a different configuration "
                f"({rec.get('config_fingerprint')} != {config_fp}); use a new --out folder "
                "or delete it"
            )
        return dict(rec["result"])

    def put(self, key: str, config_fp: str, result: dict[str, Any]) -> None:
        atomic_write_json(self.path(key), {"key": key, "config_fingerprint": config_fp,
                                           "result": result})
