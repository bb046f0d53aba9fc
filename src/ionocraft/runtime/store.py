"""Atomic, resumable, checksummed result storage.

Every file is written to a unique temporary name in the same folder, flushed and fsynced,
then moved into place with ``os.replace`` (and the folder fsynced) -- a reader (or a rerun
after SIGKILL) sees either the old file or the complete new one, never half of one. The one
implementation is :mod:`ionocraft.runtime.files`; its writers are re-exported here.

A :class:`UnitStore` keeps one JSON file per completed unit of work under ``<out>/units/``.
Each record carries the fingerprint of the configuration that produced it and a SHA-256
checksum of its result (``"checksum": "sha256:..."`` over the canonical JSON of
``result``), verified on every read: a unit file that is truncated, garbled, of the wrong
shape or edited raises :class:`CorruptFile` naming it (records written before checksums
existed are read without one). A rerun with the same configuration skips completed units,
and a rerun with a different one refuses to mix results (:class:`StoreMismatch`).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from ionocraft.runtime.files import (
    CorruptFile,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    checksum,
    jsonable,
)
from ionocraft.runtime.readers import read_json, read_json_object

_jsonable = jsonable  # the name older code imported


class StoreMismatch(ValueError):
    """The output folder holds results of a different configuration."""


def fingerprint(obj: Any) -> str:
    """Stable short hash of a JSON-serialisable object (the configuration of a unit)."""
    blob = json.dumps(obj, sort_keys=True, default=jsonable).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def fingerprint_unit(obj: Any, workdir: Path | None = None) -> dict[str, Any]:
    """A trivial unit of work (hash of its input), used to check executors end to end."""
    return {"hash": fingerprint(obj)}


UNIT_KEYS: dict[str, type | tuple[type, ...]] = {"key": str, "config_fingerprint": str,
                                               "result": dict}
"""The entries every unit record holds (``checksum`` too, since checksums exist)."""


def read_unit(path: str | Path) -> dict[str, Any]:
    """One unit record, checked: a JSON object with ``key`` (matching the file name),
    ``config_fingerprint`` and ``result`` (an object), whose ``checksum`` (when present)
    matches the result. Anything else raises :class:`CorruptFile` naming the file."""
    path = Path(path)
    rec = read_json_object(path, UNIT_KEYS, "unit result file")
    if UnitStore.file_name(rec["key"]) != path.name:
        raise CorruptFile(path, f"holds the result of unit {rec['key']!r}, not of the unit "
                                "its name says")
    if "checksum" in rec:
        if not isinstance(rec["checksum"], str):
            raise CorruptFile(path, "'checksum' has the wrong type")
        if checksum(rec["result"]) != rec["checksum"]:
            raise CorruptFile(path, "fails its checksum: the result was changed or damaged "
                                    "after it was written; delete the file to re-run the unit")
    return rec


class UnitStore:
    """Completed units of work as ``<root>/units/<key>.json`` records."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.units_dir = self.root / "units"

    @staticmethod
    def file_name(key: str) -> str:
        return f"{key.replace('/', '__')}.json"

    def path(self, key: str) -> Path:
        return self.units_dir / self.file_name(key)

    def work_path(self, key: str) -> Path:
        """Where :meth:`workdir` puts the unit's folder (``<root>/work/<key, / -> __>``),
        without creating it: for readers."""
        return self.root / "work" / key.replace("/", "__")

    def workdir(self, key: str) -> Path:
        """Scratch folder for a unit's own checkpoints (resume inside a unit), created."""
        from ionocraft.runtime.files import make_dirs

        return make_dirs(self.work_path(key), "unit folder")

    def record(self, key: str) -> dict[str, Any] | None:
        """The unit's checked record, or None if it has not completed."""
        p = self.path(key)
        if not p.exists():
            return None
        rec = read_unit(p)
        if rec["key"] != key:
            raise CorruptFile(p, f"holds unit {rec['key']!r}, expected {key!r}")
        return rec

    def get(self, key: str, config_fp: str) -> dict[str, Any] | None:
        """The unit's stored result, or None if it has not completed."""
        rec = self.record(key)
        if rec is None:
            return None
        if rec["config_fingerprint"] != config_fp:
            raise StoreMismatch(
                f"{self.path(key)} was produced by a different configuration or "
                f"results version ({rec['config_fingerprint']} != {config_fp}); use a new "
                "--out folder or delete it"
            )
        return dict(rec["result"])

    def check(self, fingerprints: dict[str, str]) -> dict[str, dict[str, Any]]:
        """Stored results of the units ``fingerprints`` names (key -> fingerprint), all read
        and checked first: one unit of another configuration raises :class:`StoreMismatch`
        and a damaged one :class:`CorruptFile` before anything is written."""
        out = {}
        for key, fp in fingerprints.items():
            res = self.get(key, fp)
            if res is not None:
                out[key] = res
        return out

    def keys(self) -> list[str]:
        """Keys of every stored unit (each file checked)."""
        if not self.units_dir.is_dir():
            return []
        return [read_unit(p)["key"] for p in sorted(self.units_dir.glob("*.json"))]

    def load_all(self) -> dict[str, dict[str, Any]]:
        """Every stored result by key, each file checked (shape and checksum)."""
        out = {}
        if self.units_dir.is_dir():
            for p in sorted(self.units_dir.glob("*.json")):
                rec = read_unit(p)
                out[rec["key"]] = dict(rec["result"])
        return out

    @property
    def timings_path(self) -> Path:
        return self.root / "timings.json"

    def timings(self) -> dict[str, Any]:
        """``{"units": {key: {wall_s, peak_rss_mib, executor, finished}}, "runs": [...]}``
        as recorded (empty tables if none, or if the file is damaged: it is informational,
        and the next write replaces it)."""
        empty: dict[str, Any] = {"units": {}, "runs": []}
        try:
            data = read_json(self.timings_path)
        except (OSError, CorruptFile):
            return empty
        if (not isinstance(data, dict) or not isinstance(data.get("units"), dict)
                or not isinstance(data.get("runs"), list)):
            return empty
        return data

    def put_timing(self, key: str, timing: dict[str, Any]) -> None:
        """Record unit ``key``'s timing (replacing an earlier one)."""
        data = self.timings()
        data["units"][key] = timing
        atomic_write_json(self.timings_path, data)

    def put_run_timing(self, run: dict[str, Any]) -> None:
        """Record one invocation's wall time (appended)."""
        data = self.timings()
        data["runs"].append(run)
        atomic_write_json(self.timings_path, data)

    def put(self, key: str, config_fp: str, result: dict[str, Any]) -> None:
        atomic_write_json(self.path(key), {"key": key, "config_fingerprint": config_fp,
                                           "checksum": checksum(result), "result": result})


__all__ = ["CorruptFile", "StoreMismatch", "UnitStore", "atomic_write_bytes",
           "atomic_write_json", "atomic_write_text", "checksum", "fingerprint",
           "fingerprint_unit", "read_json", "read_unit"]
