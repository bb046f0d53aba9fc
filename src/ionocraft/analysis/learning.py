"""Learning curves over seeds: medians with hierarchical-bootstrap confidence bands.

An MBRL run (one seed) gives, per trial k, one record per robot (``trials.csv``). Over S seeds
of the same configuration, the learning curve of a metric m is, per trial,

    median_k = median over all S x R flights of trial k of m,

with a 95 % confidence band from a two-level (hierarchical) bootstrap: draw S seeds with
replacement, then, within each drawn seed, its R robots with replacement, and take the median
of the pooled draw; the band is the 2.5-97.5th percentile of B such medians. Seeds are the
outer level because robots of one seed share nothing but the code, while two seeds may differ
in ways robots do not (a model that happens to train well). Crash rates (fractions of flights
that reached |theta| or |phi| > 45 deg before the step limit) get the same band.

Metrics: ``published_metric_deg_s`` = max|psi| over the flight / 10 s (the published code's,
the paper's figure) and ``yaw_rate_deg_s`` = |psi_end - psi_0| / T (ours; T = flight time).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.records import PUBLISHED, YAW_RATE

METRICS = (PUBLISHED, YAW_RATE)


def hierarchical_bootstrap(groups: Sequence[NDArray[np.float64]],
                           stat: Callable[[NDArray[np.float64]], float] = np.median,
                           n_boot: int = 2000, seed: int = 0,
                           level: float = 0.95) -> tuple[float, float]:
    """(low, high) percentile band of ``stat`` over a two-level bootstrap (groups, then
    values within each drawn group). Empty groups are dropped; (nan, nan) if nothing is
    left."""
    gs = [np.asarray(g, dtype=float) for g in groups if len(g)]
    if not gs:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    out = np.empty(n_boot)
    for b in range(n_boot):
        pick = rng.integers(len(gs), size=len(gs))
        pooled = np.concatenate([gs[i][rng.integers(len(gs[i]), size=len(gs[i]))]
                                 for i in pick])
        out[b] = stat(pooled)
    a = 100 * (1 - level) / 2
    return float(np.nanpercentile(out, a)), float(np.nanpercentile(out, 100 - a))


def _by_seed_and_trial(runs: Mapping[int, Sequence[Mapping[str, Any]]]) -> (
    dict[int, dict[int, list[Mapping[str, Any]]]]
):
    out: dict[int, dict[int, list[Mapping[str, Any]]]] = {}
    for seed, records in runs.items():
        for r in records:
            out.setdefault(int(r["trial"]), {}).setdefault(int(seed), []).append(r)
    return out


def seed_curve(runs: Mapping[int, Sequence[Mapping[str, Any]]],
               metrics: Sequence[str] = METRICS, n_boot: int = 2000) -> list[dict[str, Any]]:
    """Per trial, over the seeds in ``runs`` (seed -> that run's trial records): flights, the
    median of each metric with its 95 % band, the per-seed medians, and the crash rate with
    its band. Only trials that every seed has finished are included."""
    table = _by_seed_and_trial(runs)
    n_seeds = len(runs)
    rows = []
    for trial in sorted(table):
        per_seed = table[trial]
        if len(per_seed) < n_seeds:
            continue
        seeds = sorted(per_seed)
        row: dict[str, Any] = {"trial": trial, "seeds": n_seeds,
                               "flights": sum(len(v) for v in per_seed.values())}
        for m in metrics:
            groups = [np.array([float(r[m]) for r in per_seed[s]]) for s in seeds]
            row[f"{m}_median"] = float(np.median(np.concatenate(groups)))
            row[f"{m}_lo"], row[f"{m}_hi"] = hierarchical_bootstrap(groups, n_boot=n_boot)
            row[f"{m}_seed_medians"] = [float(np.median(g)) for g in groups]
        crash = [np.array([float(bool(r["crashed"])) for r in per_seed[s]]) for s in seeds]
        row["crash_rate"] = float(np.mean(np.concatenate(crash)))
        row["crash_lo"], row["crash_hi"] = hierarchical_bootstrap(crash, np.mean, n_boot)
        row["model_data_s_median"] = float(np.median([float(r.get("model_data_s", 0) or 0)
                                                      for s in seeds for r in per_seed[s]]))
        row["reflown"] = int(sum(int(r.get("reflown", 0) or 0) for s in seeds
                                 for r in per_seed[s]))
        rows.append(row)
    return rows


def trained_crash_rate(runs: Mapping[int, Sequence[Mapping[str, Any]]],
                       min_data_s: float = 20.0, n_boot: int = 2000) -> dict[str, Any]:
    """Crash rate of the MPC flights (trial >= 1) whose model had >= ``min_data_s`` seconds of
    data (the paper: none of them crash), pooled over seeds, with its 95 % band."""
    groups = [np.array([float(bool(r["crashed"])) for r in recs
                        if int(r["trial"]) >= 1
                        and float(r.get("model_data_s", 0) or 0) >= min_data_s])
              for recs in runs.values()]
    flat = np.concatenate(groups) if groups else np.zeros(0)
    if not flat.size:
        return {"flights": 0, "crash_rate": float("nan"), "lo": float("nan"),
                "hi": float("nan")}
    lo, hi = hierarchical_bootstrap(groups, np.mean, n_boot)
    return {"flights": int(flat.size), "crash_rate": float(flat.mean()), "lo": lo, "hi": hi}


def pooled_reference(runs: Mapping[int, Sequence[Mapping[str, Any]]], controller: str,
                     metric: str) -> dict[str, Any]:
    """Median ``metric`` and crash rate of one reference controller's flights over all seeds
    (``runs``: seed -> that run's reference records), with the median's 95 % band."""
    groups = [np.array([float(r[metric]) for r in recs if r["controller"] == controller])
              for recs in runs.values()]
    flat = np.concatenate(groups) if groups else np.zeros(0)
    if not flat.size:
        return {"flights": 0}
    crashes = [float(bool(r["crashed"])) for recs in runs.values() for r in recs
               if r["controller"] == controller]
    lo, hi = hierarchical_bootstrap(groups)
    return {"flights": int(flat.size), "median": float(np.median(flat)), "lo": lo, "hi": hi,
            "crash_rate": float(np.mean(crashes))}
