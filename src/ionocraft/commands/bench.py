"""``ionocraft bench``: benchmarks that print figures beside same-process references."""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run benchmarks (simulator, ...)", description=__doc__)
    bsub = p.add_subparsers(dest="bench", metavar="WHAT")
    bsub.required = True
    s = bsub.add_parser("sim", help="simulator throughput vs a plain-NumPy reference")
    s.add_argument("--json", action="store_true", help="print JSON only")
    s.add_argument("--preset", action="append", help="preset(s) to run (default: both)")
    s.add_argument("--min-time", type=float, default=0.3, help="seconds per measurement")
    s.set_defaults(func=run_sim)


def run_sim(args: argparse.Namespace) -> int:
    from ionocraft.bench.sim import TARGETS, bench_sim

    presets = tuple(args.preset) if args.preset else ("physical", "paper")
    res = bench_sim(presets, min_time_s=args.min_time)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"simulator throughput (numba threads: {res['numba_threads']})")
    for col in ("preset", "what", "ours", "NumPy reference", "ratio"):
        table.add_column(col, justify="right")
    for name, r in res["presets"].items():
        table.add_row(name, "env.step, 1 robot (steps/s)", f"{r['env_steps_per_s']:,.0f}",
                      "", "")
        table.add_row(name, "  = substeps/s", f"{r['env_substeps_per_s']:,.0f}", "", "")
        for row in r["batches"]:
            table.add_row(name, f"kernel, batch {row['batch']} (robot-substeps/s)",
                          f"{row['robot_substeps_per_s']:,.0f}",
                          f"{row['reference_robot_substeps_per_s']:,.0f}",
                          f"{row['ratio']:.1f}x")
    Console().print(table)
    Console().print(f"targets: one robot >= {TARGETS['one_robot_substeps_per_s']:,} substeps/s; "
                    f"batch 4096 >= {TARGETS['batch4096_robot_substeps_per_s']:,} "
                    "robot-substeps/s")
    return 0
