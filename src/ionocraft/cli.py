"""Command-line interface: ``ionocraft <command> ...``.

Each command lives in its own module under :mod:`ionocraft.commands` and exposes
``register(subparsers)``, which adds a sub-parser whose ``func(args) -> int`` runs it.
Commands are discovered automatically, so adding one means adding one file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from collections.abc import Sequence

import ionocraft.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ionocraft",
        description="Simulator, nonholonomic analysis and model-based RL for the ionocraft.",
    )
    parser.add_argument("--version", action="version", version=f"ionocraft {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for info in sorted(pkgutil.iter_modules(ionocraft.commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"ionocraft.commands.{info.name}")
        module.register(sub)
    return parser


def _version() -> str:
    from ionocraft import __version__

    return __version__


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"ionocraft {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
