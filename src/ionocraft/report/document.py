"""A tiny document model rendered to Markdown and to one self-contained HTML page.

Blocks: headings, paragraphs, tables and figures. Text in every block is CommonMark
(``*emphasis*``, ``**bold**``, ```code```, links), rendered by ``markdown-it-py`` (the Markdown
parser ``rich`` already depends on) with tables enabled and raw HTML disabled, so the HTML page
and a Markdown viewer show the same thing. One deviation, applied to both outputs: a ``**``
right after a word character, ``)`` or ``]`` and right before a digit (or a sign and a digit)
is a power, not bold (``cos(theta)**2``, ``x**-1`` stay literal; ``**bold**.`` and
``**10** robots`` are still bold).

Both outputs start with a table of contents of the level-2 and level-3 headings (GitHub-style
anchors, so the Markdown's links work on GitHub too). The HTML page embeds every figure as a
base64 PNG data URI, so it can be mailed or archived as one file, and puts every table in a
box of the page's width that scrolls sideways (a wide table never widens the page).
"""

from __future__ import annotations

import base64
import html
import re
import unicodedata
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any


@dataclass
class Heading:
    text: str
    level: int = 2


@dataclass
class Paragraph:
    text: str


@dataclass
class Table:
    header: list[str]
    rows: list[list[str]]
    caption: str = ""


@dataclass
class Figure:
    path: Path
    caption: str = ""


Block = Heading | Paragraph | Table | Figure

_CODE_SPAN = re.compile(r"(`+)(?:.+?)\1", re.DOTALL)
_POWER = re.compile(r"(?<=[\w)\]])\*\*(?=[-+]?\d)")
_STYLE = (
    "body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;"
    "line-height:1.45;color:#222}div.table-wrap{overflow-x:auto;max-width:100%;margin:1rem 0}"
    "table{border-collapse:collapse}"
    "td,th{border:1px solid #ccc;padding:.3rem .6rem;text-align:right}th{background:#f3f3f3}"
    "td:first-child,th:first-child{text-align:left}figure{margin:1.5rem 0}"
    "img{max-width:100%}figcaption{color:#555;font-size:.9rem}"
    "caption{caption-side:top;text-align:left;color:#555;padding-bottom:.3rem}"
    "code{background:#f5f5f5;padding:0 .2rem}nav.toc{background:#fafafa;border:1px solid #eee;"
    "padding:.5rem 1rem;margin:1rem 0}nav.toc ul{margin:.2rem 0;padding-left:1.2rem}"
)


def escape_powers(text: str) -> str:
    """Escape ``**`` used as a power (``x**2``) outside code spans (see the module doc)."""
    out, last = [], 0
    for m in _CODE_SPAN.finditer(text):
        out.append(_POWER.sub(r"\*\*", text[last:m.start()]))
        out.append(m.group(0))
        last = m.end()
    out.append(_POWER.sub(r"\*\*", text[last:]))
    return "".join(out)


@cache
def _markdown() -> Any:
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False, "typographer": False}).enable("table")


def render_block(text: str) -> str:
    """Markdown (one or more paragraphs, lists, ...) -> HTML."""
    return str(_markdown().render(escape_powers(text))).strip()


def render_inline(text: str) -> str:
    """Markdown inline text (no paragraph wrapper) -> HTML."""
    return str(_markdown().renderInline(escape_powers(text.replace("\n", " "))))


def _plain(text: str) -> str:
    """The visible text of inline Markdown (tags stripped, entities decoded)."""
    return html.unescape(re.sub(r"<[^>]+>", "", render_inline(text)))


def slugify(text: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to hyphens."""
    s = unicodedata.normalize("NFKC", _plain(text)).lower().strip()
    s = "".join(ch for ch in s if ch.isalnum() or ch in " -_")
    return s.replace(" ", "-")


def _cell(text: str) -> str:
    return escape_powers(str(text).replace("\n", " ").replace("|", r"\|"))


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)
    toc: bool = True
    """Start both outputs with a table of contents (level-2 and level-3 headings)."""

    def add(self, block: Block) -> Document:
        self.blocks.append(block)
        return self

    def anchors(self) -> list[tuple[Heading, str]]:
        """Every heading with its unique anchor (GitHub's rule: repeats get -1, -2, ...)."""
        seen: dict[str, int] = {slugify(self.title): 1}
        out = []
        for b in self.blocks:
            if isinstance(b, Heading):
                base = slugify(b.text) or "section"
                n = seen.get(base, 0)
                seen[base] = n + 1
                out.append((b, base if n == 0 else f"{base}-{n}"))
        return out

    def _toc_entries(self) -> list[tuple[int, str, str]]:
        return [(h.level, h.text, a) for h, a in self.anchors() if h.level in (2, 3)]

    def to_markdown(self, relative_to: Path | None = None) -> str:
        out = [f"# {escape_powers(self.title)}", ""]
        entries = self._toc_entries() if self.toc else []
        if entries:
            top = min(level for level, _, _ in entries)
            out += ["**Contents**", ""]
            out += [f"{'  ' * (level - top)}- [{escape_powers(text)}](#{anchor})"
                    for level, text, anchor in entries]
            out.append("")
        for b in self.blocks:
            if isinstance(b, Heading):
                out += ["#" * b.level + " " + escape_powers(b.text), ""]
            elif isinstance(b, Paragraph):
                out += [escape_powers(b.text), ""]
            elif isinstance(b, Table):
                if b.caption:
                    out += [f"*{escape_powers(b.caption)}*", ""]
                out.append("| " + " | ".join(_cell(h) for h in b.header) + " |")
                out.append("|" + "---|" * len(b.header))
                out += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in b.rows]
                out.append("")
            elif isinstance(b, Figure):
                p = b.path
                if relative_to is not None:
                    try:
                        p = p.relative_to(relative_to)
                    except ValueError:
                        pass
                alt = _plain(b.caption).replace("[", "(").replace("]", ")")
                out += [f"![{alt}]({p.as_posix()})", "", f"*{escape_powers(b.caption)}*", ""]
        return "\n".join(out)

    def to_html(self) -> str:
        e = html.escape
        parts = ["<!doctype html><html><head><meta charset='utf-8'>",
                 f"<title>{e(_plain(self.title))}</title>",
                 f"<style>{_STYLE}</style></head><body>",
                 f"<h1 id='{slugify(self.title)}'>{render_inline(self.title)}</h1>"]
        anchors = {id(h): a for h, a in self.anchors()}
        entries = self._toc_entries() if self.toc else []
        if entries:
            parts.append("<nav class='toc'><strong>Contents</strong>" + _toc_html(entries)
                         + "</nav>")
        for b in self.blocks:
            if isinstance(b, Heading):
                parts.append(f"<h{b.level} id='{anchors[id(b)]}'>{render_inline(b.text)}"
                             f"</h{b.level}>")
            elif isinstance(b, Paragraph):
                parts.append(render_block(b.text))
            elif isinstance(b, Table):
                parts.append(_table_html(b))
            elif isinstance(b, Figure):
                if b.path.exists():
                    data = base64.b64encode(b.path.read_bytes()).decode()
                    img = (f"<img alt='{e(_plain(b.caption))}' "
                           f"src='data:image/png;base64,{data}'>")
                else:
                    img = f"<p><em>missing figure {e(str(b.path))}</em></p>"
                parts.append(f"<figure>{img}<figcaption>{render_inline(b.caption)}"
                             "</figcaption></figure>")
        parts.append("</body></html>")
        return "\n".join(parts)


def _toc_html(entries: list[tuple[int, str, str]]) -> str:
    top = min(level for level, _, _ in entries)
    out, depth = [], 0
    for level, text, anchor in entries:
        want = level - top + 1
        while depth < want:
            out.append("<ul>")
            depth += 1
        while depth > want:
            out.append("</ul>")
            depth -= 1
        out.append(f"<li><a href='#{anchor}'>{render_inline(text)}</a></li>")
    out.append("</ul>" * depth)
    return "".join(out)


def _table_html(b: Table) -> str:
    """The table through the Markdown parser (so cells get inline Markdown), plus caption,
    in a ``div.table-wrap`` box: a table wider than the page scrolls inside it, the page
    does not."""
    md = ["| " + " | ".join(_cell(h) for h in b.header) + " |",
          "|" + "---|" * len(b.header)]
    md += ["| " + " | ".join(_cell(c) for c in r) + " |" for r in b.rows]
    body = str(_markdown().render("\n".join(md))).strip()
    if b.caption and body.startswith("<table>"):
        body = f"<table><caption>{render_inline(b.caption)}</caption>" + body[len("<table>"):]
    return f"<div class='table-wrap'>{body}</div>"
