"""Simulator throughput: compiled kernel vs a plain-NumPy reference of the same equations.

Figures (all measured in this process, best of 3):

* ``env_steps_per_s``: ``IonocraftEnv.step`` calls per second for one robot (10 substeps
  each, noise on, reward and termination included);
* ``robot_substeps_per_s`` for batches of 1, 25 and 4096 robots through
  :func:`ionocraft.sim.advance` (Numba), beside :mod:`ionocraft.reference_dynamics` (matrix-form
  NumPy, batched) -- ``ratio`` = ours / reference.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from ionocraft import reference_dynamics as reference
from ionocraft.bench.timing import best_rate
from ionocraft.params import get_preset
from ionocraft.robots import RobotBatch
from ionocraft.sim import advance, numba_threads, warmup

TARGETS = {"one_robot_substeps_per_s": 1_000_000, "batch4096_robot_substeps_per_s": 20_000_000}


def _states(n: int, rng: np.random.Generator) -> np.ndarray:
    x = np.zeros((n, 12))
    x[:, 3:6] = rng.uniform(-0.2, 0.2, size=(n, 3))
    x[:, 9:12] = rng.uniform(-0.5, 0.5, size=(n, 3))
    return x


def bench_sim(presets: tuple[str, ...] = ("physical", "paper"),
              batches: tuple[int, ...] = (1, 25, 4096), min_time_s: float = 0.3) -> (
    dict[str, Any]
):
    """Run the simulator benchmark; returns a JSON-ready dict."""
    from ionocraft.env import IonocraftEnv

    warmup()
    rng = np.random.default_rng(0)
    results: dict[str, Any] = {"numba_threads": numba_threads(), "presets": {}}
    for name in presets:
        params = get_preset(name)
        sub = params.substeps
        env = IonocraftEnv(name)
        env.reset(seed=0)
        hover = np.full(4, params.hover_force_N)

        def env_step(env: IonocraftEnv = env, hover: np.ndarray = hover) -> None:
            _, _, terminated, truncated, _ = env.step(hover)
            if terminated or truncated or (env.sim is not None and env.sim.steps >= 900):
                env.reset()  # a new episode where this one ended (noise can tip it over)

        env_rate = best_rate(env_step, 1.0, min_time_s)
        rows = []
        for b in batches:
            robots = RobotBatch.sample(params, b, rng)
            x = _states(b, rng)
            u = np.full((b, 4), params.hover_force_N)
            ours = best_rate(partial(advance, x, u, robots.packed, params.dynamics_dt_s, sub,
                                     params.integrator), b * sub, min_time_s)
            step = (reference.rk4_control_step if params.integrator == "rk4"
                    else reference.euler_control_step)
            ref = best_rate(partial(step, x.copy(), u, params, sub, robots.inertia), b * sub,
                            min_time_s)
            rows.append({"batch": b, "robot_substeps_per_s": ours,
                         "reference_robot_substeps_per_s": ref, "ratio": ours / ref})
        results["presets"][name] = {
            "integrator": params.integrator,
            "substeps_per_control_step": sub,
            "env_steps_per_s": env_rate,
            "env_substeps_per_s": env_rate * sub,
            "batches": rows,
        }
    results["targets"] = TARGETS
    return results
