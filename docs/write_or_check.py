"""The one ``main()`` of the docs generators: write the pages, or (``--check``) exit 1 naming
each page that differs from what its generator would write.

    python docs/gen_api.py [--check]   # and likewise every gen_*.py beside it
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from pathlib import Path


def stale(pages: Mapping[Path, str | bytes]) -> list[Path]:
    """The pages whose file differs from ``pages``. A binary asset (a figure) only has to
    exist: its bytes depend on the plotting library's version, its content on the tables
    beside it, which are compared."""
    return [p for p, content in pages.items()
            if not p.is_file() or (isinstance(content, str) and p.read_text() != content)]


def main(build: Callable[[], Mapping[Path, str | bytes]], argv: list[str], script: str) -> int:
    """``build()`` returns {path: text or bytes} for the pages a generator owns."""
    pages = build()
    if "--check" in argv:
        stale_pages = stale(pages)
        for p in stale_pages:
            print(f"{p} is stale: run python docs/{script}", file=sys.stderr)
        return 1 if stale_pages else 0
    for p, content in pages.items():
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
        print(f"wrote {p}")
    return 0
