"""Time one MPC planning step: random shooting, N = 500 candidates, horizon 5, learned model
3 x 250 (the paper's settings), float32 on CPU, for 1 robot and for 25 robots at once.

Usage: ``python benchmarks/bench_planning.py [--repeat 30] [--threads T] [--dtype float32]``.
Prints milliseconds per planning step (median of ``--repeat`` steps after warm-up), and the
split between the model's forward passes and the rest.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from ionocraft.models import ModelConfig, TrainConfig, Transitions, train_dynamics
from ionocraft.params import PAPER
from ionocraft.planners import RandomShooting


def build(n_robots: int, dtype: torch.dtype, hidden: int, layers: int):
    rng = np.random.default_rng(0)
    data = []
    for _ in range(n_robots):
        x = rng.normal(scale=0.1, size=(64, 12))
        u = rng.uniform(0, 0.75e-3, size=(64, 4))
        data.append(Transitions(x, u, x + 0.01 * rng.normal(size=x.shape)))
    dyn, _ = train_dynamics(data, ModelConfig(hidden=hidden, layers=layers),
                            TrainConfig(epochs=1), list(range(n_robots)))
    dyn.dtype = dtype
    lo, hi = PAPER.planner_force_range_N
    return RandomShooting(dyn, "sliding", horizon=5, n_candidates=500, low=lo, high=hi, rng=0)


def time_steps(planner: RandomShooting, n_robots: int, repeat: int) -> list[float]:
    states = np.zeros((n_robots, 12))
    for _ in range(3):
        planner.plan(states)
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        planner.plan(states)
        out.append(1e3 * (time.perf_counter() - t0))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=30)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--dtype", default="float32", choices=["float32", "bfloat16"])
    ap.add_argument("--hidden", type=int, default=250)
    ap.add_argument("--layers", type=int, default=3)
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    dtype = getattr(torch, args.dtype)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {args.dtype}, "
          f"model {args.layers} x {args.hidden}, N = 500, H = 5")
    for r in (1, 25):
        planner = build(r, dtype, args.hidden, args.layers)
        ms = time_steps(planner, r, args.repeat if r == 1 else max(5, args.repeat // 3))
        med = statistics.median(ms)
        print(f"{r:3d} robot(s): {med:8.2f} ms per planning step (median; min "
              f"{min(ms):.2f}), {med / r:7.2f} ms per robot")


if __name__ == "__main__":
    main()
