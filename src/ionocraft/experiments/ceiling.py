"""Planner ceilings: each sampling planner flown with the true simulator as its model.

An MBRL agent is a model plus a planner. Flying the planner on the simulator itself (the
oracle MPC, no learning, model error zero) measures what that planner can get out of the
reward at all, so a learned agent's result splits into "planner ceiling" and "model gap".

For every (planner, horizon H) the R robots of ``base`` fly one MPC trial of ``max_steps``
control steps with the start states and noise streams of MPC trial 1 (the same numbers every
planner sees). Per robot: yaw rate |psi_end - psi_0| / T (deg/s, the honest metric of
``docs/definitions.md``), the published metric max|psi| / 10 s, crash (|theta| or |phi| > 45 deg).

Planners (``ionocraft.planners``; the per-step optimisation budget is about the same, 500
model rollouts of H steps per robot):

* ``random``: random shooting, N = 500 uniform candidates (the paper's planner);
* ``cem``: cross-entropy method, 5 iterations x 100 candidates, 10 elites, warm-started;
* ``mppi``: MPPI, 1 iteration x 500 candidates, warm-started.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

CEILING_PLANNERS: dict[str, tuple[int, dict[str, Any]]] = {
    "random": (500, {}),
    "cem": (100, {"iterations": 5}),
    "mppi": (500, {"iterations": 1}),
}
"""name -> (candidates per iteration, planner options) used by :func:`planner_ceiling`."""


def planner_ceiling(base: Any, planners: Sequence[str] = ("random", "cem", "mppi"),
                    horizons: Sequence[int] = (5, 10, 20)) -> list[dict[str, Any]]:
    """Oracle-MPC yaw rate and crash rate for every planner x horizon.

    Args:
        base: an :class:`ionocraft.mbrl.MBRLConfig` (preset, condition, robots, reward,
            max_steps, seed are used; its planner is replaced).
        planners: names in :data:`CEILING_PLANNERS`.
        horizons: planning horizons H (control steps of 10 ms).

    Returns:
        one row per (planner, horizon): median / 35th / 65th / 95th percentile / max yaw rate
        (deg/s), published-metric median, crash rate, mean flight time (s), controller
        time per step and robot (ms).
    """
    from ionocraft.mbrl import PlannerConfig, run_reference, summarize

    unknown = sorted(set(planners) - set(CEILING_PLANNERS))
    if unknown:
        raise ValueError(f"unknown planner(s) {unknown}; choose from {sorted(CEILING_PLANNERS)}")
    if not horizons or any(int(h) < 1 for h in horizons):
        raise ValueError(f"horizons must be a non-empty list of integers >= 1, got {horizons}")
    keys = ("n", "median", "p35", "p65", "p95", "max", "published_median", "crash_rate",
            "mean_flight_time_s")
    rows = []
    for name in planners:
        n, opts = CEILING_PLANNERS[name]
        for h in horizons:
            cfg = base.with_(planner=PlannerConfig(name, int(h), n, dict(opts)))
            recs, _ = run_reference("oracle", cfg, [1])
            (summary,) = summarize(recs)  # one controller, one trial
            stats = dict(summary)
            rows.append({"condition": base.condition, "planner": name, "horizon": int(h),
                         "n_candidates": n, "iterations": int(opts.get("iterations", 1)),
                         **{k: stats[k] for k in keys}, "plan_ms": float(recs[0]["plan_ms"])})
    return rows
