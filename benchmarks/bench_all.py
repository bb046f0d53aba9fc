"""Run the benchmark suite from the repository: ``python benchmarks/bench_all.py [WHAT] [--json]``.

The same as ``ionocraft bench``; see ``ionocraft bench --help`` for WHAT and the options.
"""

import sys

from ionocraft.cli import main

if __name__ == "__main__":
    raise SystemExit(main(["bench", *sys.argv[1:]]))
