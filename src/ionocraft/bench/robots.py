"""One MBRL trial in one process against the same trial with its robots shared by worker
processes (:class:`ionocraft.mbrl.trial.RobotPool`, ``--robot-workers``), same machine, same
run.

The trial: paper preset, 25 robots (``robots``), nominal, the published model with grey-box
angles (it flies long enough to plan every step), random shooting N = 500, H = 5, ``steps``
control steps, trained on each robot's random-action flight of trial 0. The pool's start
(spawn, imports, kernel cache, a trial 0 of random actions), which a run pays once, is timed
apart. Reports both wall times, their
ratio, and whether the two trials' flights are identical (they should be: a robot's trial
does not depend on which others share its process). The one-process reference uses the whole
thread budget (``--threads``), each worker its share: the choice a user makes between the
two.
"""

from __future__ import annotations

import time
from typing import Any


def bench_robot_workers(workers: int = 2, steps: int = 150, seed: int = 7, robots: int = 25
                        ) -> dict[str, Any]:
    """Wall time of the trial in one process and in ``workers`` processes (JSON-ready)."""
    import numpy as np

    from ionocraft.mbrl import MBRLConfig
    from ionocraft.mbrl.trial import RobotPool, run_trial
    from ionocraft.models import Transitions
    from ionocraft.runtime.threads import requested_threads

    d = MBRLConfig(preset="paper", n_robots=int(robots), n_trials=1, max_steps=int(steps),
                   seed=int(seed), condition="nominal").to_dict()
    d["model"]["angles"] = "kinematic"
    cfg = MBRLConfig.from_dict(d)
    first = run_trial(cfg, 0, [])
    data = [Transitions.from_rollout(first.flights, j) for j in range(cfg.n_robots)]
    t0 = time.perf_counter()
    with RobotPool(min(int(workers), cfg.n_robots)) as pool:
        pool.run_trial(cfg, 0, data)  # start: spawn, imports, kernel cache (once per run)
        start_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        shared = pool.run_trial(cfg, 1, data)
        pool_s = time.perf_counter() - t0
        threads_each = pool.threads
    t0 = time.perf_counter()
    one = run_trial(cfg, 1, data)
    one_s = time.perf_counter() - t0
    return {"robots": cfg.n_robots, "steps": int(steps), "workers": int(workers),
            "threads": requested_threads(), "threads_per_worker": threads_each,
            "median_steps_flown": float(np.median(one.flights.steps)),
            "one_process_s": one_s, "workers_s": pool_s, "speedup": one_s / pool_s,
            "pool_start_s": start_s,
            "identical": bool(np.array_equal(one.flights.states, shared.flights.states,
                                             equal_nan=True))}
