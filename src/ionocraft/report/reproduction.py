"""The reproduction report: paper numbers beside ours, drawn only from written results.

:func:`write_report` reads ``<out>/units/*.json`` (and the MBRL run folders under
``<out>/work/``), writes ``tables/``, ``figures/``, ``report.md`` and a self-contained
``report.html``. It never runs an experiment, so ``ionocraft report <out>`` redraws a report
at any time -- also from a partial run (missing experiments are listed as missing).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from ionocraft import paper as _paper
from ionocraft.records import YAW_RATE
from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.plots import plt, save_figure
from ionocraft.report.sections import Section, draw_sections, with_prefix
from ionocraft.runs import run_is_quick, write_csv
from ionocraft.runtime.store import atomic_write_json, atomic_write_text

DEFAULT_PHASE = "1"
PAPER_CLAIMS = {
    "controllability_rank": _paper.CONTROLLABILITY_RANK,
    "bracket_at_hover": list(_paper.BRACKET_AT_HOVER),
    "crash_claim": _paper.CRASH_CLAIM_FRACTION,
    "lie_peak_deg_s": _paper.LIE_BRACKET_PEAK_DEG_S,
    "mbrl_median": _paper.MBRL_MEDIAN,
    "mbrl_max_deg_s": _paper.MBRL_MAX_DEG_S,
    "naive_crash_fraction": _paper.NAIVE_REWARD_CRASH_FRACTION,
}
"""The paper's claims by name (:mod:`ionocraft.paper` holds the numbers)."""


def load_results(out: Path) -> dict[str, dict[str, Any]]:
    """Every stored unit result of ``out`` (checked: a corrupt unit file is an error naming
    it)."""
    from ionocraft.runtime.store import UnitStore

    return UnitStore(out).load_all()


def _pct(x: float | None) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f} %"


def _dev(ours: float, paper: float) -> str:
    return f"{100 * (ours - paper) / paper:+.1f} %"


# ------------------------------------------------------------------------ sections
def _controllability(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    rows = []
    for key, r in sorted(res.items()):
        if not key.startswith("controllability/"):
            continue
        acc = r.get("accessibility_rank_at_hover")
        rows.append([r["preset"], str(r["n_states"]), str(r["linear_controllability_rank"]),
                     str(r.get("hautus_rank_at_uncontrollable_eigenvalue", "")),
                     ", ".join(r["uncontrollable_direction"]),
                     "[" + ", ".join(r["bracket_fg_symbolic"]) + "]",
                     str([round(v, 6) for v in r["bracket_fg_at_hover"]]), str(acc)])
        atomic_write_json(out / "tables" / f"controllability_{r['preset']}.json", r)
    doc.add(Table(["preset", "n", "rank W_c (Kalman)", "rank [A - 0 I, B] (Hautus)",
                   "uncontrollable", "[f, g] (symbolic)", "[f, g] at hover",
                   "Lie-algebra rank at hover"], rows,
                  caption="Paper: rank n - 1 with the yaw mode uncontrollable; "
                          "[f, g] = [cos(phi)/cos(theta), -sin(phi), cos(phi) tan(theta)], "
                          "[1, 0, 0] at hover."))
    first = next(r for k, r in sorted(res.items()) if k.startswith("controllability/"))
    doc.add(Paragraph(first.get("paper_claim", "")))
    mis = first.get("paper_misprints")
    if mis:
        doc.add(Paragraph("Misprints found in the paper's derivation (they do not change "
                          "[f, g]): " + " ".join(mis if isinstance(mis, list) else [str(mis)])))


def _lie_table(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    keys = sorted(k for k in res if k.startswith("lie_table/"))
    panels: list[_Panel] = []
    for key in keys:
        r = res[key]
        phases = r["phases"]
        main = phases.get(DEFAULT_PHASE) or next(iter(phases.values()))
        flat = [dict(row, preset=r["preset"]) for ph in phases.values() for row in ph]
        write_csv(out / "tables" / f"table2_{r['preset']}.csv", flat)
        atomic_write_json(out / "tables" / f"table2_{r['preset']}.json", main)
        rows = []
        compare = r["preset"] == "paper"
        for row in main:
            py, ps = row.get("paper_yaw_rate_deg_s"), row.get("paper_stop_time_s")
            if compare:
                rows.append([f"{row['eps_s']:.2f}", f"{py}" if py is not None else "",
                             f"{row['yaw_rate_deg_s']:.2f}",
                             _dev(row[YAW_RATE], py) if py else "",
                             f"{ps}" if ps is not None else "", f"{row['stop_time_s']:.2f}",
                             _dev(row["stop_time_s"], ps) if ps else ""])
            else:
                rows.append([f"{row['eps_s']:.2f}", f"{row['yaw_rate_deg_s']:.2f}",
                             f"{row['stop_time_s']:.2f}", f"{row['max_attitude_deg']:.0f}"])
        ok = all(row.get("within_tolerance") for row in main)
        conditions = (f"preset `{r['preset']}`, phase {main[0]['phase']} (cycle starts with "
                      "u+roll), zero noise, robot at rest, nominal inertia. ")
        if compare:
            doc.add(Table(["eps (s)", "paper yaw (deg/s)", "ours", "dev", "paper stop (s)",
                           "ours", "dev"], rows, caption=conditions + (
                               "Every row within 5 % of the paper." if ok else
                               "Not every row is within 5 % of the paper.")))
        else:
            doc.add(Table(["eps (s)", "yaw rate (deg/s)", "stop (s)", "attitude at stop (deg)"],
                          rows, caption=conditions + "No paper numbers to compare: the paper's "
                          "table was made with the published code (preset `paper`)."))
        eps = [row["eps_s"] for row in main]
        panels.append((r["preset"], main, phases))
        if r["preset"] == "paper":
            spread = {e: [x[YAW_RATE] for rows_ in phases.values() for x in rows_
                          if x["eps_s"] == e] for e in eps}
            big = max(eps)
            doc.add(Paragraph(
                f"The starting phase of the cycle matters at large eps: at eps = {big:.2f} s "
                f"the four phases give {', '.join(f'{v:.1f}' for v in spread[big])} deg/s "
                "(file `tables/table2_paper.csv` has every phase). Phase 1 matches the "
                "published table; the paper does not say which phase it used."))
    path = _plot_table2(panels, out / "figures" / "table2.png")
    doc.add(Figure(path, "Table II: ours (lines) beside the paper (open circles), one row of "
                         "panels per preset, each with its own y-axis."))
    if any(res[k]["preset"] == "physical" for k in keys):
        doc.add(Paragraph(
            "With the `physical` preset (lever arm applied once, RK4) the same primitives make "
            "about 141x larger angular accelerations, so the robot reaches 45 deg within a few "
            "control steps at every eps: the published table is a property of the published "
            "code's torque bug, not of the robot."))


_Panel = tuple[str, list[dict[str, Any]], dict[str, list[dict[str, Any]]]]
"""(preset, the default phase's Table II rows, rows by phase) of one preset."""


def _plot_table2(panels: list[_Panel], path: Path) -> Path:
    """One row of panels per preset (yaw rate, simulation stop), each with its own y-axis:
    the paper preset's 2-13 deg/s and the physical preset's hundreds of deg/s never share
    one. The paper's Table II (dots) is drawn beside the preset it was made with."""
    from matplotlib.ticker import FuncFormatter

    n = len(panels)
    fig, axes = plt.subplots(n, 2, figsize=(9, 3.0 * n), constrained_layout=True,
                             squeeze=False)
    for (preset, main, phases), (ax_yaw, ax_stop) in zip(panels, axes, strict=True):
        eps = [row["eps_s"] for row in main]
        color = "C0" if preset == "paper" else "C1"
        if preset == "paper":
            for ph, rows_ in phases.items():
                if ph != DEFAULT_PHASE:
                    ax_yaw.plot([x["eps_s"] for x in rows_],
                                [x[YAW_RATE] for x in rows_], ":", color="gray",
                                alpha=0.6, label=f"phase {ph}")
        ax_yaw.plot(eps, [row[YAW_RATE] for row in main], "-", marker=".",
                    color=color, label=f"ours, phase {main[0].get('phase', DEFAULT_PHASE)}")
        ax_stop.plot(eps, [row["stop_time_s"] for row in main], "-", marker=".",
                     color=color, label="ours")
        if preset == "paper":
            pe = [r["eps_s"] for r in _paper.TABLE_II]
            ax_yaw.plot(pe, [r[YAW_RATE] for r in _paper.TABLE_II], "ko", ms=5,
                        mfc="none", label="paper Table II")
            ax_stop.plot(pe, [r["stop_time_s"] for r in _paper.TABLE_II], "ko", ms=5,
                         mfc="none", label="paper Table II")
        ax_yaw.set(xlabel="hold time eps (s)", ylabel="yaw rate (deg/s)",
                   title=f"{preset} preset: yaw rate")
        ax_stop.set(xlabel="hold time eps (s)", ylabel="simulation stop (s)", yscale="log",
                    title=f"{preset} preset: simulation stop")
        plain = FuncFormatter(lambda v, _: f"{v:g}")
        ax_stop.yaxis.set_major_formatter(plain)
        ax_stop.yaxis.set_minor_formatter(plain)
        ax_stop.tick_params(axis="y", which="minor", labelsize=7)
        for ax in (ax_yaw, ax_stop):
            ax.grid(alpha=0.3)
            ax.title.set_fontsize(9)
            ax.legend(fontsize=7, frameon=False, loc="best")
    return save_figure(fig, path, dpi=130)


def _crash_claim(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    keys = sorted(k for k in res if k.startswith("crash_claim/"))
    by_noise = {res[k]["noise_std"]: res[k]["rows"] for k in keys}
    eps = [row["eps_s"] for row in next(iter(by_noise.values()))]
    header = ["eps (s)"] + [f"crashed, sigma = {s:g}" for s in by_noise] + ["paper"]
    rows = []
    for i, e in enumerate(eps):
        rows.append([f"{e:.2f}"] + [f"{_pct(r[i]['crash_fraction'])} "
                                    f"({r[i]['n_crashed']}/{r[i]['n_robots']})"
                                    for r in by_noise.values()] + ["> 90 %"])
    flat = [row for rs in by_noise.values() for row in rs]
    write_csv(out / "tables" / "crash_claim.csv", flat)
    n = flat[0]["n_robots"]
    doc.add(Table(header, rows, caption=(
        f"N = {n} robots (I_xx, I_yy x U(0.85, 1.15), initial roll/pitch U(+-pi/16)), "
        f"seed {flat[0]['seed']}, stop = |pitch| or |roll| > 45 deg before 1000 steps.")))
    holds = all(r["claim_holds"] for r in flat)
    doc.add(Paragraph("The claim holds at every eps and noise level." if holds else
                      "The claim does not hold at every eps and noise level (see table)."))


def _stabilised(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    keys = sorted(k for k in res if k.startswith("stabilised/"))
    rows = []
    flat = []
    for k in keys:
        r = res[k]
        for row in r["rows"]:
            flat.append({"variation": r["variation"], "eps_s": row["eps_s"],
                         "crash_fraction": row["crash_fraction"],
                         "yaw_rate_median_deg_s": row[YAW_RATE]["median"],
                         "yaw_rate_max_deg_s": row[YAW_RATE]["max"],
                         "null_yaw_rate_median_deg_s":
                             row["null_baseline"][YAW_RATE]["median"]})
            rows.append(["variation" if r["variation"] else "nominal", f"{row['eps_s']:.2f}",
                         f"{row['yaw_rate_deg_s']['median']:.2f}",
                         f"{row['yaw_rate_deg_s']['max']:.2f}", _pct(row["crash_fraction"]),
                         f"{row['null_baseline']['yaw_rate_deg_s']['median']:.2f}"])
    write_csv(out / "tables" / "stabilised.csv", flat)
    doc.add(Table(["condition", "eps (s)", "yaw rate median (deg/s)", "max", "crashed",
                   "feedback only (null)"], rows,
                  caption="Sustained yaw rate over the full 10 s flight (|psi_end - psi_0| / "
                          "T) and crash rate; the null column is the same feedback without "
                          "the bracket."))


def _run_time(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    """Each unit's wall time and peak memory, and each invocation's (``timings.json``)."""
    from ionocraft.runtime.store import UnitStore

    timings = UnitStore(out).timings()
    units = {k: t for k, t in timings["units"].items() if k in res and isinstance(t, dict)
             and isinstance(t.get("wall_s"), int | float)}
    if not units:
        doc.add(Paragraph("*No unit timings recorded* (units stored by a version that did not "
                          "record them)."))
    else:
        flat = [{"unit": k, **t} for k, t in sorted(units.items(),
                                                      key=lambda kv: -kv[1]["wall_s"])]
        write_csv(out / "tables" / "unit_timings.csv", flat)
        shown = flat[:15]
        rows = [[r["unit"], f"{r['wall_s']:.1f}", f"{float(r.get('peak_rss_mib', 0)):.0f}",
                 str(r.get("executor", "")), str(r.get("finished", ""))] for r in shown]
        total = sum(float(r["wall_s"]) for r in flat)
        doc.add(Table(["unit", "wall (s)", "peak RSS (MiB)", "executor", "finished"], rows,
                      caption=(f"The {len(shown)} longest of {len(flat)} timed units (all in "
                               f"tables/unit_timings.csv); their unit times add up to "
                               f"{total / 60:.1f} min. Peak RSS is that of the process that "
                               "ran the unit (in-process: the run's peak so far).")))
    runs = [r for r in timings["runs"] if isinstance(r, dict)]
    if runs:
        doc.add(Table(["started", "wall (min)", "executor", "workers", "units run",
                       "peak RSS (MiB)"],
                      [[str(r.get("started", "")), f"{float(r.get('wall_s', 0)) / 60:.1f}",
                        str(r.get("executor", "")), str(r.get("workers", "")),
                        str(r.get("units_run", "")), f"{float(r.get('peak_rss_mib', 0)):.0f}"]
                       for r in runs[-10:]],
                      caption="Invocations of ionocraft reproduce on this folder (the last "
                              "10); a resumed run adds a row. Peak RSS: the main process."))


def sections() -> tuple[Section, ...]:
    """The report's sections, in order: the analytic ones, the MBRL ones
    (:mod:`~ionocraft.report.mbrl_section`), the yaw limit
    (:mod:`~ionocraft.report.yaw_limit_section`), the onboard students
    (:mod:`~ionocraft.report.distill_section`), the commanded heading
    (:mod:`~ionocraft.report.heading_section`), the robustness study
    (:mod:`~ionocraft.report.robustness_section`), the model-free baseline
    (:mod:`~ionocraft.report.model_free_section`), the run's time and memory."""
    from ionocraft.report.distill_section import SECTION as DISTILL
    from ionocraft.report.heading_section import SECTION as HEADING
    from ionocraft.report.mbrl_section import SECTIONS as MBRL
    from ionocraft.report.model_free_section import SECTION as MODEL_FREE
    from ionocraft.report.robustness_section import SECTION as ROBUSTNESS
    from ionocraft.report.yaw_limit_section import SECTION as YAW_LIMIT

    return (
        Section("Linear controllability and the Lie bracket", _controllability,
                with_prefix("controllability/")),
        Section("Table II: Lie-bracket hold time vs yaw rate vs simulation stop", _lie_table,
                with_prefix("lie_table/")),
        Section("Crash claim: open-loop Lie bracket with assembly variation", _crash_claim,
                with_prefix("crash_claim/")),
        Section("Stabilised Lie bracket (bracket + attitude feedback)", _stabilised,
                with_prefix("stabilised/")),
        *MBRL, YAW_LIMIT, DISTILL, HEADING, ROBUSTNESS, MODEL_FREE,
        Section("Run time and memory", _run_time, lambda res, out: True))


def write_report(out: str | Path, results: dict[str, dict[str, Any]] | None = None, *,
                 quick: bool | None = None, source: str | None = None) -> Path:
    """Write tables, figures, report.md and report.html for the results in ``out``.

    ``source`` names where the units came from in place of the time stamp, so the same units
    give the same page byte for byte (the docs' results page is written this way)."""
    out = Path(out)
    res = load_results(out) if results is None else results
    (out / "tables").mkdir(parents=True, exist_ok=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    if quick is None:
        quick = run_is_quick(out)
    doc = Document("ionocraft: reproduction of Lambert et al., nonholonomic yaw control")
    doc.add(Paragraph(
        (f"Generated {time.strftime('%Y-%m-%d %H:%M')} from the result files in this folder "
         if source is None else f"Generated from {source} ")
        + f"({len(res)} units of work). "
        + ("**Quick run: reduced sizes; numbers are indicative only.** " if quick else "")
        + "Every number below was measured by this run; the paper's numbers are quoted "
          "beside them. Settings: `config.toml`. Presets: `paper` reproduces the published "
          "implementation (lever arm applied twice, forward Euler, initial attitude "
          "U(+-pi/16), planner forces 0-0.75 mN); `physical` is the SI-consistent model."))
    draw_sections(doc, sections(), res, out)
    md = out / "report.md"
    atomic_write_text(md, doc.to_markdown(relative_to=out))
    atomic_write_text(out / "report.html", doc.to_html())
    return md


__all__ = ["load_results", "write_report"]
