"""Build the results page and the README's headline table from the committed units.

    python docs/gen_results.py            # writes docs/results.md, docs/results/report/, README
    python docs/gen_results.py --check    # exit 1 if a page differs from what it would write

The units committed under ``docs/results/<study>/units/`` are gathered into one folder and
``ionocraft report`` (:func:`ionocraft.report.reproduction.write_report`) writes its report, tables and
figures from them, exactly as it does for a run folder. ``docs/results.md`` is that report;
its tables and figures live in ``docs/results/report/``. The README's headline table (between
its ``headline`` markers) is read from the same tables. Nothing here is typed by hand: a
results commit adds units and runs this script.
"""

from __future__ import annotations

import csv
import json
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
STUDIES = ("analytic", "paper_pipeline", "limit_study", "onboard", "heading", "robustness",
           "model_free")
"""The committed studies whose units make up the results page, in this order."""
CONFIG_FROM = "paper_pipeline"
"""The study whose effective configuration the report reads (its MBRL run names and sizes)."""
PAGE = HERE / "results.md"
ASSETS = RESULTS / "report"
README = ROOT / "README.md"
BEGIN, END = "<!-- headline:begin -->", "<!-- headline:end -->"


def gather(into: Path) -> Path:
    """One results folder with every committed unit (a unit key appears in one study only)."""
    (into / "units").mkdir(parents=True)
    for study in STUDIES:
        for f in sorted((RESULTS / study / "units").glob("*.json")):
            target = into / "units" / f.name
            if target.exists():
                raise SystemExit(f"unit {f.name} is committed in two studies")
            shutil.copyfile(f, target)
    shutil.copyfile(RESULTS / CONFIG_FROM / "config.toml", into / "config.toml")
    return into


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def _band(row: dict[str, str], key: str) -> str:
    return (f"{float(row[key + '_median']):.1f} [{float(row[key + '_lo']):.1f}, "
            f"{float(row[key + '_hi']):.1f}]")


def headline(tables: Path) -> str:
    """The README's headline table: one row per claim, every number read from ``tables``."""
    out = ["| claim | paper | ours (committed units) |", "|---|---|---|"]
    t2 = [r for r in _rows(tables / "table2_paper.csv") if r["phase"] == "1"]
    dev = max(abs(float(r["yaw_rate_rel_dev"])) for r in t2)
    stop = max(abs(float(r["stop_time_rel_dev"])) for r in t2)
    out.append(f"| Table II, {len(t2)} rows of Lie-bracket yaw rate and stop time "
               f"(`paper` preset) | 2.0-13.2 deg/s | every yaw rate within "
               f"{100 * dev:.1f} %, "
               + ("stop times exact |" if stop < 5e-4 else f"stop times within {100 * stop:.1f} % |"))
    ctrb: dict[str, Any] = json.loads((tables / "controllability_paper.json").read_text())
    out.append(f"| linear controllability at hover | rank n - 1 | Kalman rank "
               f"{ctrb['linear_controllability_rank']} of {ctrb['n_states']}, Hautus rank "
               f"{ctrb['hautus_rank_at_uncontrollable_eigenvalue']} |")
    cc = _rows(tables / "crash_claim.csv")
    for noise in sorted({r["noise_std"] for r in cc}, key=float):
        fr = [float(r["crash_fraction"]) for r in cc if r["noise_std"] == noise]
        n = cc[0]["n_robots"]
        out.append(f"| open-loop bracket with assembly variation crashes (N = {n}, noise "
                   f"sigma = {float(noise):g}) | > 90 % | {100 * min(fr):.0f}-"
                   f"{100 * max(fr):.0f} % over eps |")
    lc = _rows(tables / "learning_curves_seeds.csv")
    names = {"learning_curve": "published model", "grey_box": "grey-box model"}
    for run, label in names.items():
        rows = [r for r in lc if r["run"] == run]
        if not rows:
            continue
        last = max(int(r["trial"]) for r in rows)
        parts = []
        for r in rows:
            if int(r["trial"]) == last:
                parts.append(f"{r['condition']} {_band(r, 'published_metric_deg_s')} deg/s, "
                             f"{100 * float(r['crash_rate']):.0f} % crashed")
        out.append(f"| MBRL, the published pipeline with the {label}: median at trial {last}, "
                   f"max abs(psi) / 10 s, seeds 0-{int(rows[0]['seeds']) - 1} [95 %] | just "
                   f"below 13.2 deg/s, no crashes | {'; '.join(parts)} |")
    lim = [r for r in _rows(tables / "yaw_limit_by_window.csv")
           if r["preset"] == "paper" and r["controller"] == "limit (noise 0, from rest)"]
    if lim:
        rates = ", ".join(f"{float(r['yaw_deg_s']):.1f} deg/s at {float(r['window_deg']):g} deg"
                          for r in lim)
        out.append(f"| the yaw limit inside an attitude window (`paper` preset, noise 0) | - "
                   f"| {rates} |")
    return "\n".join(out) + "\n"


def build() -> dict[Path, str | bytes]:
    """{path: content} of every page and asset this script owns."""
    from ionocraft.report.reproduction import write_report

    with tempfile.TemporaryDirectory() as tmp:
        run = gather(Path(tmp) / "committed")
        studies = ", ".join(f"`docs/results/{s}/units/`" for s in STUDIES)
        write_report(run, source=f"the units committed in {studies} by "
                                 f"`python docs/gen_results.py`")
        md = (run / "report.md").read_text()
        rel = ASSETS.relative_to(HERE).as_posix()
        md = re.sub(r"\]\((figures|tables)/", rf"]({rel}/\1/", md)
        pages: dict[Path, str | bytes] = {PAGE: md}
        for sub in ("tables", "figures"):
            for f in sorted((run / sub).iterdir()):
                pages[ASSETS / sub / f.name] = (f.read_bytes() if f.suffix == ".png"
                                                else f.read_text())
        readme = README.read_text()
        i, j = readme.find(BEGIN), readme.find(END)
        if i < 0 or j < i:
            raise SystemExit(f"README.md has no {BEGIN} ... {END} block")
        pages[README] = (readme[:i + len(BEGIN)] + "\n" + headline(run / "tables")
                         + readme[j:])
    return pages


if __name__ == "__main__":
    from write_or_check import main

    raise SystemExit(main(build, sys.argv[1:], "gen_results.py"))
