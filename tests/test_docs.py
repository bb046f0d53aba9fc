"""The documentation: every generated page is what its generator writes from the committed units,
the site builds strictly, and the README stays a README (short, the two commands first, no
hand-copied measurements)."""

from __future__ import annotations

import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
HAND_WRITTEN = ("index.md", "usage.md", "simulator.md", "analysis.md", "mbrl.md", "yaw_limit.md",
                "distill.md")
"""Pages written by hand: they explain, and point to the generated pages for numbers."""
MEASUREMENT = re.compile(r"\d(?:\.\d+)? ?(?:deg/s|ms\b|GFLOP|M substeps|samples/s|calls/s|ns/call)")
"""A measured figure typed into prose (a yaw rate, a time, a rate)."""


def _generator(name: str) -> dict:
    sys.path.insert(0, str(DOCS))
    try:
        return runpy.run_path(str(DOCS / name))
    finally:
        sys.path.remove(str(DOCS))


def _stale(pages: dict) -> list[str]:
    checker = _generator("write_or_check.py")
    return [str(p.relative_to(ROOT)) for p in checker["stale"](pages)]


@pytest.mark.parametrize("script", ["gen_api.py", "gen_reproducibility.py", "gen_performance.py"])
def test_generated_pages_are_current(script):
    gen = _generator(script)
    assert _stale({gen["OUT"]: gen["build"]()}) == [], f"run python docs/{script}"


def test_results_page_and_readme_headline_are_written_from_the_committed_units():
    """docs/results.md, its tables, and the README's headline table are what
    ``python docs/gen_results.py`` writes: ``ionocraft report`` over the committed units."""
    gen = _generator("gen_results.py")
    pages = gen["build"]()
    assert _stale(pages) == [], "run python docs/gen_results.py"
    page = pages[DOCS / "results.md"]
    assert "units of work" in page and "Generated 20" not in page  # no time stamp
    for section in ("Table II", "Crash claim", "MBRL learning curves over seeds",
                    "The yaw limit"):
        assert f"## {section}" in page
    assert "*Not run.*" not in page.split("## Beyond the paper")[0], \
        "a paper section has no committed unit"
    # every figure the page shows is there
    for link in re.findall(r"\]\((results/report/figures/[^)]+)\)", page):
        assert (DOCS / link).is_file(), link
    head = pages[ROOT / "README.md"]
    block = head.split("<!-- headline:begin -->")[1].split("<!-- headline:end -->")[0]
    assert "Table II" in block and "within" in block and "grey-box" in block


def test_the_headline_reads_the_tables_it_names(tmp_path):
    """The headline's Table II row is computed from the table, not typed: change a row's
    deviation and the headline changes with it."""
    gen = _generator("gen_results.py")
    tables = tmp_path / "tables"
    shutil.copytree(DOCS / "results" / "report" / "tables", tables)
    before = gen["headline"](tables)
    csv = tables / "table2_paper.csv"
    rows = csv.read_text().splitlines()
    header = rows[0].split(",")
    col, phase = header.index("yaw_rate_rel_dev"), header.index("phase")
    for i, line in enumerate(rows[1:], 1):
        cells = line.split(",")
        if cells[phase] == "1":
            cells[col] = "0.123"
            rows[i] = ",".join(cells)
            break
    csv.write_text("\n".join(rows) + "\n")
    after = gen["headline"](tables)
    assert before != after and "within 12.3 %" in after


def test_the_site_builds_strictly(tmp_path):
    """mkdocs-material, strict: a broken link or anchor, or a page left out of the navigation,
    fails (as ``make docs`` in CI)."""
    mkdocs = Path(sys.executable).with_name("mkdocs")
    # never --quiet: mkdocs 1.6 then stops counting warnings, and --strict passes anything
    proc = subprocess.run([str(mkdocs), "build", "--strict", "--site-dir",
                           str(tmp_path / "site")], cwd=ROOT, capture_output=True, text=True,
                          env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"},
                          timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "site" / "results" / "index.html").is_file()


def test_a_broken_link_fails_the_site(tmp_path):
    """The strict build is not a formality: a page linking to a missing page fails it."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "index.md").write_text("# x\n\n[gone](nowhere.md)\n")
    (tmp_path / "mkdocs.yml").write_text("site_name: t\nstrict: true\nnav:\n  - Home: index.md\n")
    mkdocs = Path(sys.executable).with_name("mkdocs")
    proc = subprocess.run([str(mkdocs), "build", "--strict"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300,
                          env={"NO_MKDOCS_2_WARNING": "1", "PATH": "/usr/bin:/bin"})
    assert proc.returncode != 0 and "nowhere.md" in proc.stdout + proc.stderr


def test_readme_is_a_readme():
    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 200, f"README has {len(lines)} lines; details go to docs/"
    first_block = text.split("```")[1]
    assert "make run" in first_block and "make test" in first_block
    assert text.index("make run") < text.index("## ")
    for link in re.findall(r"\]\(((?:docs/)?[^)#:]+)\)", text):
        assert (ROOT / link).exists(), f"README links to missing {link}"
    prose = re.sub(r"<!-- headline:begin -->.*<!-- headline:end -->", "", text, flags=re.S)
    assert MEASUREMENT.findall(prose) == [], "a measured figure typed into the README"


@pytest.mark.parametrize("page", HAND_WRITTEN)
def test_hand_written_pages_carry_no_measured_figures(page):
    found = MEASUREMENT.findall((DOCS / page).read_text())
    assert found == [], f"docs/{page} types measured figures {found}: generate them"


def test_readme_environment_snippet_runs():
    """The README's first Python block (the Gymnasium environment) runs as printed."""
    text = (ROOT / "README.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", text, re.S) if "gym.make" in b)
    namespace: dict = {}
    exec(compile(block, "README.md", "exec"), namespace)
    assert namespace["obs"].shape == (12,)
    namespace["envs"].close()


def test_bench_table_says_whether_each_target_is_met():
    """The benchmark table (console and docs/performance.md) judges each figure that has a
    target, from the numbers, and leaves the others blank."""
    from ionocraft.commands.bench import COLUMNS, table_rows

    res = {"planning": {"profile": "published", "random_shooting": [
        {"robots": 1, "ms_per_step": 2.0, "gflops": 300.0, "fraction_of_gemm_peak": 0.8},
        {"robots": 1, "ms_per_step": 9.0, "gflops": 70.0, "fraction_of_gemm_peak": 0.8},
        {"robots": 25, "ms_per_step": 200.0, "gflops": 70.0, "fraction_of_gemm_peak": 0.4}]},
        "gemm": {"paths": {}, "threads": 2, "peak_gflops": 100.0}}
    rows = table_rows(res)
    met = COLUMNS.index("met")
    assert [r[met] for r in rows if r[0].startswith("MPC")] == ["yes", "no", "no"]
    assert [r[met] for r in rows if "GEMM" in r[0]] == [""]


def test_performance_page_names_machine_date_and_commit_of_each_unit():
    gen = _generator("gen_performance.py")
    text = gen["build"]()
    units = sorted((DOCS / "results" / "bench").glob("*.json"))
    assert units, "no committed benchmark unit"
    assert text.count("Measured on: ") == len(units)
    for line in (ln for ln in text.splitlines() if ln.startswith("Measured on: ")):
        assert "commit `" in line and "unknown" not in line and "Conditions: " in line
