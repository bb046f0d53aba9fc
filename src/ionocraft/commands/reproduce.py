"""``ionocraft reproduce``: regenerate every table and figure of the paper, with a report.

Resumable: run the same command again after an interruption (even SIGKILL) and it continues
from the last completed unit of work. ``--executor ray`` runs the units on a Ray cluster.
Nothing is written before the configuration and the folder's stored results have been
checked (a rejected --config leaves the folder as it was). ``--only PREFIX`` runs some units
and writes the report from every stored one. A --quick and a full-size run do not share a
folder.
"""

from __future__ import annotations

import argparse

NAME = "reproduce"
HELP = "reproduce the paper's tables and figures, with report"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("--quick", action="store_true",
                   help="reduced sizes (few robots, short trials): a few minutes")
    p.add_argument("--beyond", action="store_true",
                   help="also the beyond-the-paper units: grey-box model with random "
                        "shooting / CEM / MPPI / ensemble, planner ceilings (hours at full "
                        "size)")
    p.add_argument("--out", default="results", help="output folder (default: results)")
    p.add_argument("--config", help="TOML file overriding the packaged settings")
    p.add_argument("--executor", choices=("local", "processes", "ray"), default="local",
                   help="where units of work run: local (default: one after another in "
                        "this process), processes (--workers units at once, each its share "
                        "of --threads), ray")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="units at once with --executor processes (default: the thread "
                        "budget, one thread each)")
    p.add_argument("--robot-workers", type=int, default=None, metavar="N",
                   help="processes that share each MBRL trial's robots inside a unit, so one "
                        "long unit uses N cores (each its share of --threads; same results; "
                        "default: IONOCRAFT_ROBOT_WORKERS, else 1)")
    p.add_argument("--address", help="Ray cluster address (with --executor ray)")
    p.add_argument("--only", action="append", metavar="PREFIX",
                   help="run only units whose key starts with PREFIX (repeatable), "
                        "e.g. lie_table, mbrl/mimic")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective configuration and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--memory-limit-gb", type=float, default=None,
                   help="refuse MBRL units whose memory estimate exceeds this (GiB; 0 = no "
                        "check; default: IONOCRAFT_MEMORY_LIMIT_GB, else this machine's "
                        "memory)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from ionocraft import sim
    from ionocraft.experiments.reproduce import reproduce
    from ionocraft.experiments.reproduce_config import load_config
    from ionocraft.runtime.config import dumps_toml, to_dict
    from ionocraft.runtime.resources import Resources

    if args.print_config:
        cfg = load_config(args.quick, args.config, beyond=args.beyond)
        print(dumps_toml(to_dict(cfg)))
        return 0
    resources = Resources.resolve(getattr(args, "threads", None), args.robot_workers,
                                  args.memory_limit_gb)
    sim.kernels()  # compiled (or loaded) before the units run, announced once
    out = reproduce(args.out, quick=args.quick, beyond=args.beyond, config=args.config,
                    executor=args.executor, address=args.address, workers=args.workers,
                    resources=resources, show_progress=not args.no_progress,
                    only=args.only)
    Console().print(f"report: [bold]{out / 'report.md'}[/] and {out / 'report.html'}; "
                    f"log: {out / 'run.log'}")
    return 0
