"""The report's section registry: each section names its title, which stored units it reports,
and how it draws them; :func:`draw_sections` writes the heading and, where none of its units
were run, the one "*Not run.*" line, so a section only draws what it has.

A section's ``draw(doc, res, out)`` adds its paragraphs, tables and figures to ``doc`` from the
unit results ``res`` (and the run folders under ``out``); ``runs(res, out)`` says whether any
unit it reports is there (:func:`with_prefix` for the usual case: a unit key prefix).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ionocraft.report.document import Document, Heading, Paragraph

Results = dict[str, dict[str, Any]]
"""Stored unit results by unit key (``controllability/paper``, ``mbrl/grey_box/...``)."""


@dataclass(frozen=True)
class Section:
    """One section of the report (a level-2 heading and what follows it)."""

    title: str
    draw: Callable[[Document, Results, Path], None]
    runs: Callable[[Results, Path], bool]
    not_run: str = "*Not run.*"


def with_prefix(*prefixes: str) -> Callable[[Results, Path], bool]:
    """``runs`` for a section that reports the units whose keys start with ``prefixes``."""
    def runs(res: Results, out: Path) -> bool:
        return any(k.startswith(prefixes) for k in res)
    return runs


def draw_sections(doc: Document, sections: Sequence[Section], res: Results, out: Path) -> None:
    """Each section in order: its heading, then its content or its "not run" line."""
    for s in sections:
        doc.add(Heading(s.title))
        if s.runs(res, out):
            s.draw(doc, res, out)
        else:
            doc.add(Paragraph(s.not_run))


def number(v: Any) -> float:
    """A record's number (a float, an int or a CSV cell's text); NaN where it is none."""
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def flag(v: Any) -> bool:
    """A record's flag (bool, 0/1, or the text of a CSV cell)."""
    if isinstance(v, str):
        return v.strip().lower() in ("true", "1", "1.0")
    return bool(v) and v == v


__all__ = ["Results", "Section", "draw_sections", "flag", "number", "with_prefix"]
