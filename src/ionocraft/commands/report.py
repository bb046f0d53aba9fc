"""``ionocraft report DIR``: redraw the tables, figures and report from a results folder.

Reads only the files a ``reproduce`` run wrote; never re-runs an experiment.
"""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "report"
HELP = "redraw the report from a results folder"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("out", nargs="?", default="results", help="results folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ionocraft.report.reproduction import write_report

    out = Path(args.out)
    if not (out / "units").is_dir():
        raise FileNotFoundError(f"{out} holds no results (no units/ folder); run "
                                "`ionocraft reproduce --out` first")
    if not any((out / "units").glob("*.json")):
        raise FileNotFoundError(f"{out / 'units'} holds no unit results: nothing to report; "
                                "run `ionocraft reproduce --out` first")
    md = write_report(out)
    print(f"wrote {md} and {out / 'report.html'}")
    return 0
