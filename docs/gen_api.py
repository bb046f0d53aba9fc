"""Build docs/api.md, the API reference, from the package's docstrings.

    python docs/gen_api.py            # writes docs/api.md
    python docs/gen_api.py --check    # exit 1 if docs/api.md differs from what it would write

For each module in MODULES: its docstring, then every public name (``__all__`` where the
module has one, else the public functions and classes defined in it) with its signature and
docstring, and for classes their public methods. reST markup is turned into Markdown
(double backticks and ``:func:`` roles into code spans, simple tables into preformatted text).
"""

from __future__ import annotations

import importlib
import inspect
import re
import sys
from pathlib import Path

MODULES = [
    "ionocraft", "ionocraft.env", "ionocraft.params", "ionocraft.dynamics", "ionocraft.sim",
    "ionocraft.robots", "ionocraft.effects", "ionocraft.rewards", "ionocraft.planners", "ionocraft.models",
    "ionocraft.models.logs", "ionocraft.models.gemm_path", "ionocraft.mbrl", "ionocraft.mbrl.envs",
    "ionocraft.models.function", "ionocraft.seeding", "ionocraft.runs",
    "ionocraft.control", "ionocraft.control.yaw_limit", "ionocraft.analysis.controllability",
    "ionocraft.analysis.lie",
    "ionocraft.analysis.oscillation", "ionocraft.runs.analyses", "ionocraft.report.plots",
    "ionocraft.runtime.resources",
]
OUT = Path(__file__).with_name("api.md")
_ROLE = re.compile(r":(?:py:)?[a-z]+:`~?([^`]+)`")
_RULE = re.compile(r"^\s*=+(\s+=+)+\s*$")


_SECTION = re.compile(r"^(Args|Arguments|Parameters|Returns|Yields|Raises|Attributes"
                      r"|Keyword arguments):\s*$")
_ITEM = re.compile(r"^    (\S[^:]*?):\s(.*)$")


def markdown(doc: str) -> str:
    """reST-flavoured docstring -> Markdown (Google-style sections become lists)."""
    lines, out, fence = inspect.cleandoc(doc).splitlines(), [], 0
    section = False
    for i, ln in enumerate(lines):
        if _SECTION.match(ln):
            section = True
            out += [f"**{ln.strip()}**", ""]
            continue
        if section:
            if not ln.strip() or not ln.startswith("    "):
                section = False
            else:
                m = _ITEM.match(ln)
                ln = (f"- `{m.group(1)}`: {m.group(2)}" if m and not ln.startswith("     ")
                      else "  " + ln.strip())
                ln = _ROLE.sub(r"`\1`", ln)
                out.append(re.sub(r"``(.+?)``", r"`\1`", ln).replace("``", "`"))
                continue
        if _RULE.match(ln):  # simple reST table: rule, [header, rule,] rows, rule
            if fence == 0:
                out.append("```text")
            fence += 1
            out.append(ln)
            last = i + 1 >= len(lines) or not lines[i + 1].strip()
            if fence == 3 or (fence == 2 and last):
                out.append("```")
                fence = 0
            continue
        if fence:
            ln = ln.replace("``", "")
        if not fence:
            ln = _ROLE.sub(r"`\1`", ln)
            ln = re.sub(r"``(.+?)``", r"`\1`", ln).replace("``", "`")  # (spans over lines)
            ln = re.sub(r"(\S)::\s*$", r"\1:", ln)
        out.append(ln)
    if fence:
        out.append("```")
    return "\n".join(out)


class _Raw:
    """An annotation shown as written (postponed annotations are strings)."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


def _signature(obj: object) -> str:
    try:
        sig = inspect.signature(obj)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return ""

    def raw(a: object) -> object:
        return _Raw(a) if isinstance(a, str) else a

    params = [p.replace(annotation=raw(p.annotation)) for p in sig.parameters.values()]
    return str(sig.replace(parameters=params, return_annotation=raw(sig.return_annotation)))


def _public(module: object) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is None:
        names = [n for n, v in vars(module).items() if not n.startswith("_")
                 and (inspect.isclass(v)  # functions, also under lru_cache & co.
                      or (callable(v) and inspect.isfunction(inspect.unwrap(v))))
                 and getattr(v, "__module__", None) == module.__name__]  # type: ignore
    return sorted(names, key=str.lower)


def build() -> str:
    parts = ["# API reference", "",
             "Generated from the docstrings by `python docs/gen_api.py`; do not edit by hand.",
             ""]
    parts += [f"- [`{m}`](#{m.replace('.', '')})" for m in MODULES] + [""]
    for name in MODULES:
        mod = importlib.import_module(name)
        parts += [f"## {name}", "", markdown(mod.__doc__ or ""), ""]
        for attr in _public(mod):
            obj = getattr(mod, attr, None)
            if obj is None:
                continue
            obj = inspect.unwrap(obj) if callable(obj) else obj  # lru_cache & co.
            if inspect.isclass(obj) or inspect.isfunction(obj):
                kind = "class" if inspect.isclass(obj) else "def"
                parts += [f"### `{attr}`", "", "```python",
                          f"{kind} {attr}{_signature(obj)}", "```", ""]
                doc = inspect.getdoc(obj)
                if doc:
                    parts += [markdown(doc), ""]
                if inspect.isclass(obj):
                    for mname, meth in sorted(vars(obj).items()):
                        if mname.startswith("_") or not callable(meth) or not meth.__doc__:
                            continue
                        fn = getattr(obj, mname)
                        parts += [f"- **`{attr}.{mname}{_signature(fn)}`**: "
                                  + markdown(inspect.getdoc(fn) or "").replace("\n", "\n  "),
                                  ""]
            elif not inspect.ismodule(obj):
                parts += [f"### `{attr}`", "", f"`{attr} = {_short_repr(obj)}`", ""]
    return "\n".join(parts).rstrip() + "\n"


def _short_repr(obj: object) -> str:
    text = repr(obj)
    return text if len(text) <= 90 else text[:87] + "..."


if __name__ == "__main__":
    from write_or_check import main

    raise SystemExit(main(lambda: {OUT: build()}, sys.argv[1:], "gen_api.py"))
