"""End to end: wall time and peak memory of ``ionocraft reproduce --quick``, and an upper
bound for the full run from the measured planning-step time and training rate."""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

TARGETS = {"quick_s": 60.0, "full_s": 30 * 60.0, "peak_memory_gib": 4.0}


def bench_e2e(out: str | Path | None = None) -> dict[str, Any]:
    from ionocraft.experiments.reproduce_config import load_config

    folder = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="ionocraft-e2e-"))
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "ionocraft", "reproduce", "--quick", "--out",
                    str(folder), "--no-progress"], check=True, capture_output=True)
    wall = time.perf_counter() - t0
    peak_kib = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    full = load_config()
    bound = _full_run_upper_bound(full)
    return {"quick_wall_s": wall, "quick_peak_rss_gib": peak_kib / 2**20,
            "quick_unit_seconds": _unit_seconds(folder / "run.log"), "out": str(folder),
            "full_upper_bound_s": bound["total_s"], "full_upper_bound": bound,
            "targets": TARGETS}


def _full_run_upper_bound(cfg: Any) -> dict[str, Any]:
    """Upper bound of the full run's MBRL time: every flight lasting all its steps.

    Per MBRL unit: n_trials x max_steps planning steps for R robots at the measured ms per
    step, plus one training per trial on at most (trial + 1) x max_steps samples per robot at
    the measured samples/s. (Real flights that crash early are shorter; the Lie-bracket and
    analysis units take seconds.)
    """
    from ionocraft.bench.planning import bench_planning, bench_training

    units = [u for u in build_units_of(cfg) if u.key.startswith("mbrl/")]
    ms_cache: dict[int, float] = {}
    fit = bench_training((25,), n=1000, profiles=("published",), compare=False)
    train = fit["rows"][0]["samples_per_s"]
    total = 0.0
    rows = []
    for u in units:
        c = u.kwargs["config"]
        r = int(c["n_robots"])
        if r not in ms_cache:
            ms_cache[r] = bench_planning(5, robots=(r,))["random_shooting"][0]["ms_per_step"]
        plan_s = c["n_trials"] * c["max_steps"] * ms_cache[r] / 1e3
        epochs = c["train"]["epochs"]
        samples = sum(r * (t + 1) * c["max_steps"] * epochs for t in range(c["n_trials"]))
        train_s = samples / train
        total += plan_s + train_s
        rows.append({"unit": u.key, "planning_s": plan_s, "training_s": train_s})
    return {"total_s": total, "units": rows, "ms_per_planning_step": ms_cache,
            "training_samples_per_s": train}


def build_units_of(cfg: Any) -> list[Any]:
    from ionocraft.experiments.reproduce import build_units

    return build_units(cfg)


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
