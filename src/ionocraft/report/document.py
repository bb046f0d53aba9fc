"""A tiny document model rendered to Markdown and to one self-contained HTML page.

Blocks: headings, paragraphs, tables and figures. The HTML page embeds every figure as a
base64 PNG, so it can be mailed or archived as one file.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path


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


@dataclass
class Document:
    title: str
    blocks: list[Block] = field(default_factory=list)

    def add(self, block: Block) -> Document:
        self.blocks.append(block)
        return self

    def to_markdown(self, relative_to: Path | None = None) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if isinstance(b, Heading):
                out += ["#" * b.level + " " + b.text, ""]
            elif isinstance(b, Paragraph):
                out += [b.text, ""]
            elif isinstance(b, Table):
                if b.caption:
                    out += [f"*{b.caption}*", ""]
                out.append("| " + " | ".join(b.header) + " |")
                out.append("|" + "---|" * len(b.header))
                out += ["| " + " | ".join(r) + " |" for r in b.rows]
                out.append("")
            elif isinstance(b, Figure):
                p = b.path
                if relative_to is not None:
                    try:
                        p = p.relative_to(relative_to)
                    except ValueError:
                        pass
                out += [f"![{b.caption}]({p.as_posix()})", "", f"*{b.caption}*", ""]
        return "\n".join(out)

    def to_html(self) -> str:
        e = html.escape
        parts = [
            "<!doctype html><html><head><meta charset='utf-8'>",
            f"<title>{e(self.title)}</title>",
            "<style>body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;"
            "padding:0 1rem;line-height:1.45;color:#222}table{border-collapse:collapse;"
            "margin:1rem 0}td,th{border:1px solid #ccc;padding:.3rem .6rem;text-align:right}"
            "th{background:#f3f3f3}td:first-child,th:first-child{text-align:left}"
            "figure{margin:1.5rem 0}img{max-width:100%}figcaption{color:#555;font-size:.9rem}"
            "caption{caption-side:top;text-align:left;color:#555;padding-bottom:.3rem}"
            "code{background:#f5f5f5;padding:0 .2rem}</style></head><body>",
            f"<h1>{e(self.title)}</h1>",
        ]
        for b in self.blocks:
            if isinstance(b, Heading):
                parts.append(f"<h{b.level}>{e(b.text)}</h{b.level}>")
            elif isinstance(b, Paragraph):
                parts.append(f"<p>{_inline(b.text)}</p>")
            elif isinstance(b, Table):
                cap = f"<caption>{_inline(b.caption)}</caption>" if b.caption else ""
                head = "".join(f"<th>{_inline(h)}</th>" for h in b.header)
                body = "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>"
                               for r in b.rows)
                parts.append(f"<table>{cap}<thead><tr>{head}</tr></thead>"
                             f"<tbody>{body}</tbody></table>")
            elif isinstance(b, Figure):
                if b.path.exists():
                    data = base64.b64encode(b.path.read_bytes()).decode()
                    img = f"<img alt='{e(b.caption)}' src='data:image/png;base64,{data}'>"
                else:
                    img = f"<p><em>missing figure {e(str(b.path))}</em></p>"
                parts.append(f"<figure>{img}<figcaption>{_inline(b.caption)}</figcaption>"
                             "</figure>")
        parts.append("</body></html>")
        return "\n".join(parts)


def _inline(text: str) -> str:
    """Escape, then render `code` spans and **bold** (the only inline Markdown we use)."""
    out = html.escape(text)
    pieces = out.split("`")
    out = "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(pieces))
    pieces = out.split("**")
    return "".join(f"<strong>{p}</strong>" if i % 2 else p for i, p in enumerate(pieces))
