"""Tidy tables as CSV: one writer and one reader for every table the project writes, and the
digest of table rows that lets a reader find a table edited or damaged after it was written.

:func:`write_csv` writes dict rows (columns: the union of keys in first-seen order, floats by
``repr`` so they read back exactly), atomically; :func:`read_csv` parses numbers and booleans
back. :func:`rows_digest` is the sha256 of rows as :func:`write_csv` writes them (cells as
text, empty cells and column order left out), :func:`cells_digest` the same of rows read as
text.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ionocraft.runtime.files import atomic_write_text
from ionocraft.runtime.readers import read_csv_rows


def csv_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """Dict rows as CSV text (columns: union of keys, first-seen order; floats by repr)."""
    cols: list[str] = []
    for r in rows:
        for k in r:
            if k not in cols:
                cols.append(k)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: _fmt(r.get(k, "")) for k in cols})
    return buf.getvalue()


def write_csv(path: str | Path, rows: Sequence[Mapping[str, Any]]) -> Path:
    """Write dict rows as CSV (:func:`csv_text`), atomically."""
    path = Path(path)
    atomic_write_text(path, csv_text(rows))
    return path


def cells_digest(rows: Any) -> str:
    """sha256 of table rows as their cells' text, empty cells and column order left out."""
    import hashlib

    from ionocraft.runtime.files import canonical_json

    cells = [{k: v for k, v in r.items() if v not in ("", None)} for r in rows]
    return "sha256:" + hashlib.sha256(canonical_json(cells).encode()).hexdigest()


def rows_digest(rows: Sequence[Mapping[str, Any]]) -> str:
    """The digest of ``rows`` as :func:`write_csv` writes them; a run stores it in the flights
    file it writes before the table, and :func:`ionocraft.runs.check_rows_digest` compares
    the table's rows with it (an edited or damaged table is found)."""
    return cells_digest(csv.DictReader(io.StringIO(csv_text(rows))))


def _fmt(v: Any) -> Any:
    if isinstance(v, float):
        return repr(v)
    return v


def read_csv(path: str | Path, required: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Rows of a CSV written by :func:`write_csv`, numbers and booleans parsed. A file cut
    mid-row, garbled, non-UTF-8 or lacking the ``required`` columns raises
    :class:`~ionocraft.runtime.files.CorruptFile` naming it."""
    return [{k: _parse(v) for k, v in row.items()}
            for row in read_csv_rows(path, tuple(required))]


def _parse(v: str) -> Any:
    if v in ("True", "False"):
        return v == "True"
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


ROWS_DIGEST = "rows_sha256"
"""The flights-file entry holding :func:`rows_digest` of the table rows of those flights."""


__all__ = ["ROWS_DIGEST", "cells_digest", "csv_text", "read_csv", "rows_digest", "write_csv"]
