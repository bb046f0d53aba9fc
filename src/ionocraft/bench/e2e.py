"""End to end: wall time and peak memory of ``ionocraft reproduce --quick``, and an estimate
for the full run from the measured seconds per unit of cost."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGETS = {"quick_s": 180.0, "full_s": 45 * 60.0, "peak_memory_gib": 4.0}


def bench_e2e(out: str | Path | None = None) -> dict[str, Any]:
    from ionocraft.experiments.reproduce import build_units, load_config

    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="ionocraft-e2e-"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ionocraft", "reproduce", "--quick", "--out",
                    str(folder), "--no-progress"], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    quick_units = {u.key: u for u in build_units(load_config(quick=True))}
    full_units = build_units(load_config())
    # seconds per cost unit, per experiment kind, from the log's completion times
    times = _unit_seconds(folder / "run.log")
    per_kind: dict[str, float] = {}
    for key, sec in times.items():
        kind = key.split("/")[0]
        if key in quick_units:
            per_kind.setdefault(kind, 0.0)
            per_kind[kind] = max(per_kind[kind], sec / quick_units[key].cost)
    estimate = sum(u.cost * per_kind.get(u.key.split("/")[0], 0.0) for u in full_units)
    return {"quick_wall_s": wall, "quick_peak_rss_gib": peak_kib / 2**20,
            "full_estimate_s": estimate, "seconds_per_cost_unit": per_kind,
            "out": str(folder), "targets": TARGETS,
            "note": "full estimate = sum of the full run's unit costs x the quick run's "
                    "seconds per cost unit, per experiment kind (a model, not a measurement)"}


def _unit_seconds(log: Path) -> dict[str, float]:
    """Seconds between consecutive 'completed' lines of a run log, per unit key."""
    import datetime as dt

    out: dict[str, float] = {}
    prev = None
    for line in log.read_text().splitlines():
        stamp = line[:23]
        try:
            t = dt.datetime.strptime(stamp, "%Y-%m-%d %H:%M:%S,%f")
        except ValueError:
            continue
        if " units, " in line and "to run on" in line:
            prev = t
        elif "INFO ionocraft: completed " in line and prev is not None:
            key = line.split("completed ", 1)[1].split(" at ")[0]
            out[key] = (t - prev).total_seconds()
            prev = t
    return out


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(bench_e2e(), indent=2))
