"""MBRL part of the reproduction report, from the runs' written files.

Unit ``mbrl/<name>/<condition>/seed<k>`` wrote its run folder at
``<out>/work/mbrl__<name>__<condition>__seed<k>/`` (see :mod:`ionocraft.experiments.mbrl`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.report.document import Document, Figure, Heading, Paragraph, Table

PAPER_LIE_PEAK = 13.2
PAPER_MAX = 31.0
PAPER_NAIVE_CRASH = 0.30


def run_dir(out: Path, key: str) -> Path:
    return out / "work" / key.replace("/", "__")


def _runs(res: dict[str, dict[str, Any]], name: str) -> list[str]:
    return sorted(k for k in res if k.startswith(f"mbrl/{name}/"))


def _f(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def _summary_rows(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    from ionocraft.mbrl import summarize

    return summarize(records)


def _learning(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_crash_rates, plot_learning_curves

    keys = _runs(res, "learning_curve")
    doc.add(Heading("MBRL learning curves (Fig. yaw-learn)"))
    if not keys:
        doc.add(Paragraph("*Not run.*"))
        return
    dirs = [run_dir(out, k) for k in keys]
    fig = plot_learning_curves(dirs, out / "figures" / "learning_curves.png")
    doc.add(Figure(fig, "Median yaw rate |psi_end - psi_0| / T per trial (bands: 35-65th and "
                        "5-95th percentiles over robots), with reference controllers."))
    fig2 = plot_learning_curves(dirs, out / "figures" / "learning_curves_published_metric.png",
                                metric="published_metric_deg_s")
    doc.add(Figure(fig2, "The same with the published metric max|psi| / 10 s."))
    rows = []
    for k in keys:
        r = res[k]
        cond = k.split("/")[2]
        summ = [s for s in _summary_rows(r["trials"]) if s["controller"] != "random_actions"]
        for s in summ:
            rows.append([cond, str(s["trial"]), f"{s['model_data_s_median']:.0f}",
                         _f(s["median"]), _f(s["p65"]), _f(s["p95"]), _f(s["max"]),
                         _f(s["published_median"]), f"{100 * s['crash_rate']:.0f} %"])
        if summ:
            last = summ[-1]
            peak = max(s["max"] for s in summ)
            doc.add(Paragraph(
                f"**{cond}**: final trial median {last['median']:.1f} deg/s (paper: just below "
                f"{PAPER_LIE_PEAK}), maximum over all trials {peak:.1f} deg/s (paper: up to "
                f"{PAPER_MAX}); published metric median {last['published_median']:.1f} deg/s; "
                f"crashes in the final trial {100 * last['crash_rate']:.0f} %."))
    doc.add(Table(["condition", "trial", "data (s)", "median (deg/s)", "65th", "95th", "max",
                   "published metric median", "crashed"], rows,
                  caption="Per trial over the R robots (MPC trials; trial 0 is random actions)."))
    ref_rows = []
    for k in keys:
        cond = k.split("/")[2]
        for s in _summary_rows(res[k]["references"]):
            if s["trial"] != 1 and not s["controller"].endswith("noise_free"):
                continue
            ref_rows.append([cond, s["controller"], _f(s["median"]), _f(s["max"]),
                             _f(s["published_median"]), f"{100 * s['crash_rate']:.0f} %"])
    if ref_rows:
        doc.add(Table(["condition", "reference", "median (deg/s)", "max",
                       "published metric median", "crashed"], ref_rows,
                      caption="Reference controllers under the same noise and robots: hover "
                              "(null baseline: what noise alone scores), random actions, the "
                              "open-loop Lie bracket (eps = 0.08 s), and the oracle MPC "
                              "(the same planner on the true simulator: its ceiling)."))
    fig3 = plot_crash_rates(dirs, out / "figures" / "crash_rates.png")
    doc.add(Figure(fig3, "Crash fraction per trial."))


def _crashes(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    doc.add(Heading("Crash rates: sliding-mode vs naive reward"))
    rows = []
    for name, label in (("learning_curve", "sliding"), ("naive_reward", "naive")):
        for k in _runs(res, name):
            recs = [r for r in res[k]["trials"] if int(r["trial"]) > 0]
            trained = [r for r in recs if float(r.get("model_data_s", 0) or 0) >= 20.0]
            frac = np.mean([bool(r["crashed"]) for r in trained]) if trained else float("nan")
            rows.append([label, k.split("/")[2], str(len(trained)), f"{100 * frac:.0f} %"
                         if not math.isnan(frac) else "n/a",
                         "0 %" if label == "sliding" else f"{100 * PAPER_NAIVE_CRASH:.0f} %"])
    if not rows:
        doc.add(Paragraph("*Not run.*"))
        return
    doc.add(Table(["reward", "condition", "flights with >= 20 s of training data", "crashed",
                   "paper"], rows))


def _mimic(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_primitives

    doc.add(Heading("Learning to mimic the Lie bracket (Fig. yaw-actions)"))
    keys = _runs(res, "mimic")
    if not keys:
        doc.add(Paragraph("*Not run.*"))
        return
    for k in keys:
        d = run_dir(out, k)
        try:
            fig = plot_primitives(d, out / "figures" / f"primitives_{k.split('/')[2]}.png")
        except (FileNotFoundError, IndexError, KeyError) as exc:
            doc.add(Paragraph(f"Could not draw {k}: {exc}"))
            continue
        doc.add(Figure(fig, "First 25 primitives chosen by the constrained planner beside the "
                            "Lie-bracket sequence holding each primitive 5 steps (eps = 0.05 "
                            "s). Match: best fraction of equal steps over the 8 symmetries of "
                            "the cycle and shifts up to one hold; transitions: share of "
                            "switches to a neighbouring primitive of the cycle."))


def _response(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_euler_response

    doc.add(Heading("Euler-angle response of one MBRL flight (Fig. yaw-response)"))
    keys = _runs(res, "learning_curve")
    if not keys:
        doc.add(Paragraph("*Not run.*"))
        return
    k = keys[0]
    try:
        fig = plot_euler_response(run_dir(out, k), out / "figures" / "euler_response.png")
    except (FileNotFoundError, IndexError) as exc:
        doc.add(Paragraph(f"Could not draw: {exc}"))
        return
    doc.add(Figure(fig, f"Yaw, pitch and roll of the median robot of the last trial ({k})."))


def mbrl_sections(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    for section in (_learning, _crashes, _mimic, _response):
        section(doc, res, out)
