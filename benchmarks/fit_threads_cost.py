"""What training on one thread (``ionocraft.models.train.FIT_THREADS = 1``) costs a process
that has two: 25 published-profile models trained with FIT_THREADS 1 and 2, interleaved.

    python benchmarks/fit_threads_cost.py [--rounds 3] [--out docs/results/kernel_paths]

Writes ``fit_threads_cost.json`` (samples/s per round, and the machine).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--models", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path("docs/results/kernel_paths"))
    args = ap.parse_args(argv)
    import torch

    import ionocraft.models.train as train
    from ionocraft.bench.planning import bench_training
    from ionocraft.runtime.machine import describe

    torch.set_num_threads(2)
    rates: dict[str, list[float]] = {"1": [], "2": []}
    saved = train.FIT_THREADS
    try:
        for _ in range(args.rounds):
            for n in (1, 2):
                train.FIT_THREADS = n
                r = bench_training(robots=(args.models,), profiles=("published",), repeat=1,
                                   compare=False)
                rates[str(n)].append(r["rows"][0]["samples_per_s"])
    finally:
        train.FIT_THREADS = saved
    res = {"models": args.models, "profile": "published", "process_threads": 2,
           "samples_per_s": rates, "machine": describe()}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "fit_threads_cost.json").write_text(json.dumps(res, indent=2))
    for n, v in rates.items():
        print(f"FIT_THREADS = {n}: {', '.join(f'{x:,.0f}' for x in v)} samples/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
