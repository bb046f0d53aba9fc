"""The package's layering (issue 12), read from the source: the report reads run folders through
the data layer (:mod:`ionocraft.runs`) and the analyses (:mod:`ionocraft.analysis`), never
through the experiments; the experiments, report, analysis and data layer do not import each
other in a circle. Every import counts, function-local ones included: an import hidden in a
function body is still an import.

``python tests/test_structure.py`` prints the module sizes and the package-level cycles.
"""

from __future__ import annotations

import ast
from collections.abc import Iterable
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "ionocraft"
LAYERS = ("experiments", "report", "analysis", "runs")
"""Packages (or top-level modules) that must not form an import cycle among themselves."""


def module_name(path: Path) -> str:
    parts = ("ionocraft", *path.relative_to(SRC).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    """Every module of the package: dotted name -> file."""
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def _resolve(name: str, known: Iterable[str]) -> str | None:
    """The longest known module that ``name`` is or lies in."""
    known = set(known)
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the nodes inside ``if TYPE_CHECKING:`` blocks."""
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            out.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    return out


def import_graph(type_checking: bool = True) -> dict[str, set[str]]:
    """module -> the package modules it imports (anywhere in the file: module level, in
    functions, and -- unless ``type_checking`` is False -- under ``TYPE_CHECKING``).
    ``from ionocraft.a import b`` counts as importing ``ionocraft.a.b`` when that is a module,
    else ``ionocraft.a``."""
    mods = modules()
    graph: dict[str, set[str]] = {}
    for name, path in mods.items():
        is_pkg = path.name == "__init__.py"
        deps: set[str] = set()
        tree = ast.parse(path.read_text(), str(path))
        skip = set() if type_checking else _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:  # relative: from .x import y
                    pkg = name if is_pkg else name.rpartition(".")[0]
                    for _ in range(node.level - 1):
                        pkg = pkg.rpartition(".")[0]
                    base = f"{pkg}.{base}" if base else pkg
                targets = [f"{base}.{a.name}" for a in node.names]
            for t in targets:
                if t == "ionocraft" or t.startswith("ionocraft."):
                    dep = _resolve(t, mods)
                    if dep and dep != name:
                        deps.add(dep)
        graph[name] = deps
    return graph


def package_of(module: str) -> str:
    """``ionocraft.report.plots`` -> ``report``; ``ionocraft.runs`` -> ``runs``; the root
    ``ionocraft`` -> ``ionocraft``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else parts[0]


def package_graph(graph: dict[str, set[str]] | None = None) -> dict[str, set[str]]:
    graph = import_graph() if graph is None else graph
    out: dict[str, set[str]] = {}
    for mod, deps in graph.items():
        a = package_of(mod)
        out.setdefault(a, set())
        for d in deps:
            b = package_of(d)
            if b != a:
                out[a].add(b)
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(out)


def edges_within(graph: dict[str, set[str]], comp: list[str]) -> list[tuple[str, str]]:
    return sorted((a, b) for a in comp for b in graph.get(a, ()) if b in comp)


# --------------------------------------------------------------------------- tests
def test_the_graph_sees_function_local_and_type_checking_imports():
    g = import_graph()
    # a function-local import (plot_primitives imports the Lie-bracket controller inside)
    assert "ionocraft.control.lie_bracket" in g["ionocraft.report.mbrl_plots"]
    assert "ionocraft.runs" in g["ionocraft.report.mbrl_plots"]
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    # imports for annotations only count too, unless asked not to
    assert "ionocraft.robots" in g["ionocraft.dynamics"]
    assert "ionocraft.robots" not in import_graph(type_checking=False)["ionocraft.dynamics"]


def test_report_never_imports_the_experiments():
    g = import_graph()
    bad = sorted((m, d) for m, deps in g.items() if package_of(m) == "report"
                 for d in deps if package_of(d) == "experiments")
    assert not bad, f"report modules import the experiments: {bad}"


def test_analysis_does_not_import_experiments_report_or_commands():
    g = import_graph()
    bad = sorted((m, d) for m, deps in g.items() if package_of(m) == "analysis"
                 for d in deps if package_of(d) in ("experiments", "report", "commands"))
    assert not bad, bad


def test_no_import_cycle_between_experiments_report_analysis_and_the_data_layer():
    pg = package_graph()
    assert "runs" in pg  # the data layer exists and is seen
    bad = [c for c in cycles(pg) if sum(p in LAYERS for p in c) >= 1]
    assert not bad, "package import cycles: " + "; ".join(
        f"{c}: {edges_within(pg, c)}" for c in bad)
    # at the level of the layers themselves, too (a cycle through another package counts)
    sub = {p: pg[p] & set(LAYERS) for p in LAYERS if p in pg}
    assert not cycles(sub)


def test_the_run_folder_file_names_are_spelled_in_one_module():
    """The file names of an MBRL run folder (``config.json``, ``trials.csv``, ...) and of a
    reproduction's ``run_meta.json`` are spelled as strings by :mod:`ionocraft.runs` only;
    everyone else asks :class:`~ionocraft.runs.RunLayout` (prose in docstrings and messages
    aside)."""
    names = {"config.json", "run_info.json", "trials.csv", "references.csv", "summary.csv",
             "run_meta.json"}
    found = []
    for mod, path in modules().items():
        if mod in ("ionocraft.runs.layout",):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and node.value in names:
                found.append((mod, node.value))
    assert not found, found


MAX_MODULE_LINES = 500
"""No module over this many lines (issue 27): a module that grows past it holds several
concerns, and is split by them."""


def test_no_module_is_over_500_lines():
    sizes = {m: len(p.read_text().splitlines()) for m, p in modules().items()}
    big = sorted((n, m) for m, n in sizes.items() if n > MAX_MODULE_LINES)
    assert not big, f"modules over {MAX_MODULE_LINES} lines: {big}"


def _imports_of(package: str) -> set[str]:
    """The packages that modules of ``package`` import (every import)."""
    return package_graph().get(package, set())


def test_each_floor_imports_only_what_is_below_it():
    """The floors, pinned (issue 27): the Lie-bracket maths (``analysis``) reads no run and
    knows no learning; ``runtime`` (threads, resources, files, the unit store) imports nothing
    of the robot; the rollout engine knows neither the learning data nor the planners; the
    planners take their rollout models from ``models`` and never the other way round; the
    typed records are the ground floor."""
    assert _imports_of("analysis") & {"runs", "mbrl", "models", "planners", "experiments",
                                      "report", "commands"} == set()
    assert _imports_of("runtime") - {"runtime", "records"} == set()
    assert _imports_of("rollout") & {"models", "planners", "mbrl"} == set()
    assert "planners" not in _imports_of("models")
    assert _imports_of("records") == set()


def test_one_flight_loop():
    """Only the rollout engine flies a ``BatchSimulator`` step after step; the environments
    step it once per call, and the benchmarks time it (issue 27: the yaw limit's flights go
    through ``rollout()`` too)."""
    allowed = {"ionocraft.rollout", "ionocraft.env.single", "ionocraft.env.vector",
               "ionocraft.bench.contention", "ionocraft.bench.sim"}
    found = []
    for mod, path in modules().items():
        for node in ast.walk(ast.parse(path.read_text())):
            if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                    and node.func.attr == "step" and isinstance(node.func.value, ast.Attribute
                                                                | ast.Name)
                    and "sim" in ast.unparse(node.func.value)):
                found.append(mod)
    assert set(found) <= allowed, sorted(set(found) - allowed)


def test_rollout_models_live_in_models_and_controllers_in_control():
    names = {p.stem for p in (SRC / "planners").glob("*.py")}
    assert not names & {"oracle", "function", "tracking"}, names
    assert {"oracle", "function"} <= {p.stem for p in (SRC / "models").glob("*.py")}
    assert (SRC / "control" / "tracking.py").is_file()


def main() -> None:
    sizes = {m: len(p.read_text().splitlines()) for m, p in modules().items()}
    by_pkg: dict[str, int] = {}
    for m, n in sizes.items():
        by_pkg[package_of(m)] = by_pkg.get(package_of(m), 0) + n
    print("modules (lines), largest first:")
    for m, n in sorted(sizes.items(), key=lambda kv: -kv[1])[:25]:
        print(f"  {n:5d}  {m}")
    print(f"  ... {len(sizes)} modules, {sum(sizes.values())} lines")
    print("packages (lines):", ", ".join(f"{p} {n}" for p, n in
                                          sorted(by_pkg.items(), key=lambda kv: -kv[1])))
    g = import_graph()
    pg = package_graph(g)
    runtime_pg = package_graph(import_graph(type_checking=False))
    print("package-level import cycles (every import; [type-only] if it needs the imports "
          "under TYPE_CHECKING):")
    for c in cycles(pg) or [["none"]]:
        tag = "" if c == ["none"] or c in cycles(runtime_pg) else " [type-only]"
        print(f"  {c}{tag}" + (f"  via {edges_within(pg, c)}" if len(c) > 1 else ""))
    print("module-level import cycles:")
    for c in cycles(g) or [["none"]]:
        print(f"  {c}")
    print("report -> experiments imports:",
          sorted((m, d) for m, deps in g.items() if package_of(m) == "report"
                 for d in deps if package_of(d) == "experiments") or "none")


if __name__ == "__main__":
    main()
