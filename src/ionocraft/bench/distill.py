"""The onboard student's cost per control step, beside random shooting in the same process.

For each student size (k = 2 remembered actions, seeded weights: the cost does not depend on
their values) and its int8 variant:

* the C99 function (:mod:`ionocraft.distill.c_code`, the system compiler at ``-O2``, one
  core): ns per call and calls per second;
* the same forward pass in NumPy float32 (:meth:`~ionocraft.distill.StudentPolicy.forces`,
  one observation per call, as the rollout engine calls it): microseconds per call;
* MACs and weight bytes per step, and the FLOP ratio to one random-shooting MPC step
  (:data:`~ionocraft.distill.export.RANDOM_SHOOTING_FLOPS`);

and, as the reference measured in this process, one random-shooting MPC step for one robot
(N = 500, H = 5, the ``published`` model; :func:`ionocraft.bench.planning.bench_planning`'s
setting): its time over the C function's.
"""

from __future__ import annotations

import tempfile
import time
from typing import Any

import numpy as np
import torch

TARGETS = {"macs": 10_000, "weight_bytes": 40_000, "calls_per_s": 100_000,
           "flops_ratio": 10_000}
SIZES = ((32, 32), (64, 64))


def _numpy_us(policy: Any, calls: int = 2000) -> float:
    obs = np.zeros((1, policy.n_obs))
    policy.forces(obs)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(calls):
            policy.forces(obs)
        best = min(best, (time.perf_counter() - t0) / calls)
    return 1e6 * best


def bench_distill(repeat: int = 10) -> dict[str, Any]:
    from ionocraft.bench.planning import _model, _time_ms
    from ionocraft.distill import ActionScale, StudentNet, StudentPolicy
    from ionocraft.distill.c_code import CompilerNotFound, compile_and_time
    from ionocraft.distill.export import RANDOM_SHOOTING_FLOPS
    from ionocraft.params import PAPER
    from ionocraft.planners import RandomShooting

    lo, hi = PAPER.planner_force_range_N
    dyn = _model(1)
    planner = RandomShooting(dyn, "sliding", horizon=5, n_candidates=500, low=lo, high=hi, rng=0)
    state = np.zeros((1, 12))
    rs_ms = _time_ms(lambda: planner.plan(state), repeat)
    rows = []
    for hidden in SIZES:
        net = StudentNet(13, hidden, torch.Generator().manual_seed(0))
        base = StudentPolicy.from_net(net, last_actions=2, scale=ActionScale(lo, hi),
                                      control_dt_s=PAPER.control_dt_s)
        for pol in (base, base.quantized()):
            row: dict[str, Any] = {
                "hidden": list(hidden), "quantization": pol.quantization,
                "macs_per_step": pol.macs_per_step(), "weight_bytes": pol.weight_bytes(),
                "flops_ratio_random_shooting": RANDOM_SHOOTING_FLOPS / (2 * pol.macs_per_step()),
                "numpy_us_per_call": _numpy_us(pol)}
            try:
                with tempfile.TemporaryDirectory() as d:
                    c = compile_and_time(pol, d)
                row.update({"c_ns_per_call": c["ns_per_call"], "c_calls_per_s": c["calls_per_s"],
                            "compiler": c["compiler"], "cflags": c["cflags"],
                            "random_shooting_over_c": rs_ms * 1e6 / c["ns_per_call"]})
            except (CompilerNotFound, RuntimeError) as exc:
                row["c_skipped"] = str(exc)
            rows.append(row)
    return {"random_shooting_ms": rs_ms, "threads": torch.get_num_threads(), "rows": rows,
            "targets": TARGETS}
