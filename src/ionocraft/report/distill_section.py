"""Report section: onboard students, the teacher distilled into a small network.

Reads the ``distill/<teacher>/<condition>/seed<k>`` units
(:mod:`ionocraft.experiments.distill`) and, where present, the yaw-limit unit
``yaw_limit/<preset>/free/substep/L<window>`` of the teacher's reward window. Writes
``tables/distill.csv`` / ``.json`` (one row per teacher x condition x controller),
``tables/distill_targets.csv``, ``tables/distill_labels.csv``, ``tables/distill_costs.csv``
and ``figures/distill_curves.png``, ``figures/distill_robots.png``,
``figures/distill_traces.png`` (:mod:`ionocraft.report.distill_plots`).

Aggregation over seeds. Yaw (both metrics): the median over every held-out flight of every
seed (pooled). % of the teacher: the median over seeds of (student's median / teacher's
median), on the honest metric ``yaw_rate_deg_s`` (|psi_end - psi_0| / T, T = the full flight
length). Crashes: flights that crashed / flights. Largest angle: the largest max(|theta|,
|phi|) (deg) of any flight. Fraction of the limit: pooled median yaw / the limit (deg/s).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.records import CRASHED, PUBLISHED, YAW_RATE
from ionocraft.report.document import Document, Figure, Heading, Paragraph, Table
from ionocraft.report.sections import Section, with_prefix
from ionocraft.rewards import reward_window_deg
from ionocraft.runs import write_csv
from ionocraft.runtime.store import atomic_write_json

PREFIX = "distill/"
METHODS = ("dagger", "bc")
YAW_TARGET = 0.9
"""A student should fly at least this fraction of its teacher's median yaw."""
CRASH_MARGIN = 0.01
"""... and crash at most this much more often than its teacher."""
TRACE_EVERY = 5
"""Control steps between the trace's yaw points (:data:`ionocraft.experiments.distill.
TRACE_EVERY`)."""
Units = dict[tuple[str, str], list[dict[str, Any]]]
"""(teacher, condition) -> its unit results, by seed."""


def distill_units(res: dict[str, dict[str, Any]]) -> Units:
    """The yaw-task distillation units grouped by (teacher, condition), each group's seeds in
    order; teachers of the paper preset and tracking teachers first (heading teachers are
    reported in the heading section)."""
    groups: Units = {}
    for key, r in res.items():
        parts = key.split("/")
        if (key.startswith(PREFIX) and len(parts) == 4 and r.get("teacher")
                and "heading" not in r):          # heading students: the heading section
            groups.setdefault((parts[1], parts[2]), []).append(r)
    for rs in groups.values():
        rs.sort(key=lambda r: int(r["seed"]))

    def order(k: tuple[str, str]) -> tuple[Any, ...]:
        r = groups[k][0]
        return (r.get("preset") != "paper", r.get("planner") != "tracking",
                -(reward_window_deg(str(r.get("reward", ""))) or 0), k[0],
                k[1] != "nominal", k[1])
    return {k: groups[k] for k in sorted(groups, key=order)}


def parse_controller(name: str) -> tuple[str, str, bool]:
    """``dagger_int8_2x32`` -> (``dagger``, ``2x32``, True); ``teacher`` -> (teacher, "",
    False)."""
    if name == "teacher":
        return "teacher", "", False
    method, size = name.rsplit("_", 1)
    return method.removesuffix("_int8"), size, method.endswith("_int8")


def controllers(rs: list[dict[str, Any]]) -> list[str]:
    """Teacher first, then per method and size (the unit's order) float32 then int8."""
    names = dict.fromkeys(row["controller"] for r in rs for row in r["students"])
    sizes = list(dict.fromkeys(parse_controller(n)[1] for n in names))
    out = ["teacher"]
    for m in METHODS:
        for s in sizes:
            out += [n for n in (f"{m}_{s}", f"{m}_int8_{s}") if n in names]
    return out


def flights(r: dict[str, Any], controller: str) -> list[dict[str, Any]]:
    rows = r["teacher"] if controller == "teacher" else r["students"]
    return [row for row in rows if row["controller"] == controller]


def yaw_limit(res: dict[str, dict[str, Any]], r: dict[str, Any]) -> float | None:
    """The stored yaw limit (deg/s) of the unit's preset and reward window, if any."""
    w = reward_window_deg(str(r.get("reward", "")))
    lim = None if w is None else res.get(f"yaw_limit/{r['preset']}/free/substep/L{w:g}")
    return None if lim is None else float(lim[YAW_RATE])


def summary_rows(units: Units, res: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per teacher x condition x controller, aggregated over seeds (module doc)."""
    out = []
    for (teacher, cond), rs in units.items():
        limit = yaw_limit(res, rs[0])
        t_med = [float(np.median([f[YAW_RATE] for f in flights(r, "teacher")])) for r in rs]
        for c in controllers(rs):
            per_seed = [flights(r, c) for r in rs]
            fl = [f for fs in per_seed for f in fs]
            if not fl:
                continue
            yaw = float(np.median([f[YAW_RATE] for f in fl]))
            ratios = [float(np.median([f[YAW_RATE] for f in fs])) / t
                      for fs, t in zip(per_seed, t_med, strict=True) if fs and t > 0]
            method, size, int8 = parse_controller(c)
            out.append({"teacher": teacher, "condition": cond, "controller": c,
                        "method": method, "size": size, "int8": int8,
                        "seeds": len([fs for fs in per_seed if fs]),
                        "median_yaw_deg_s": yaw,
                        "median_published_deg_s": float(np.median([f[PUBLISHED] for f in fl])),
                        "of_teacher": float(np.median(ratios)) if ratios else None,
                        "crashed": int(sum(bool(f[CRASHED]) for f in fl)), "flights": len(fl),
                        "max_angle_deg": float(max(f["max_angle_deg"] for f in fl)),
                        "yaw_limit_deg_s": limit,
                        "of_limit": None if limit is None else yaw / limit})
    return out


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.0f} %"


ABOVE_TEACHER = ("Above 100 % of the teacher: the student yawed faster than the teacher it "
                 "imitates (it fits the teacher's forces only approximately, and a slightly "
                 "different loop can yaw more, often at larger angles).")
"""The captions' explanation of a student ratio above 100 %."""
ABOVE_LIMIT = ("Above 100 % of the window's limit: the flights left the teacher's reward "
               "window (see the largest angle), where the limit of the wider window is "
               "higher; the limit is the noise-free optimum inside the window.")
"""The students' table's explanation of a fraction of the limit above 100 %."""



def _summary_table(doc: Document, flat: list[dict[str, Any]], out: Path) -> None:
    write_csv(out / "tables" / "distill.csv", flat)
    atomic_write_json(out / "tables" / "distill.json", flat)
    for teacher, cond in dict.fromkeys((r["teacher"], r["condition"]) for r in flat):
        sel = [r for r in flat if (r["teacher"], r["condition"]) == (teacher, cond)]
        body = [[("**teacher**" if r["controller"] == "teacher" else
                  f"{r['method']} {r['size']} {'int8' if r['int8'] else 'float32'}"),
                 f"{r['median_yaw_deg_s']:.1f}", f"{r['median_published_deg_s']:.1f}",
                 _pct(r["of_teacher"]), f"{r['crashed']}/{r['flights']}",
                 f"{r['max_angle_deg']:.1f}",
                 "-" if r["yaw_limit_deg_s"] is None else
                 f"{_pct(r['of_limit'])} of {r['yaw_limit_deg_s']:.1f}"] for r in sel]
        doc.add(Table(["controller", "median yaw (deg/s)", "median published metric (deg/s)",
                       "of the teacher", "crashed", "largest angle (deg)",
                       "of the window's yaw limit (deg/s)"], body, caption=(
            f"Teacher `{teacher}`, condition `{cond}`, {sel[0]['seeds']} seed(s). Yaw: "
            "median over every held-out flight of every seed (|psi_end - psi_0| / T; the "
            "published metric beside it); of the teacher: median over seeds of the ratio "
            "of the seed's medians; largest angle: max(|theta|, |phi|) of any flight. "
            + ABOVE_TEACHER + " " + ABOVE_LIMIT)))


def targets(flat: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per teacher x condition, for DAgger and BC at the smallest and the largest size
    (float32): yaw >= 90 % of the teacher's and crash rate <= the teacher's + 1/100."""
    out = []
    for teacher, cond in dict.fromkeys((r["teacher"], r["condition"]) for r in flat):
        sel = [r for r in flat if (r["teacher"], r["condition"]) == (teacher, cond)]
        t = next(r for r in sel if r["controller"] == "teacher")
        t_crash = t["crashed"] / t["flights"]
        for m in METHODS:
            studs = [r for r in sel if r["method"] == m and not r["int8"]]
            if not studs:
                continue
            ends = {x["controller"]: x for x in (min(studs, key=width),
                                                   max(studs, key=width))}
            for r, s in ends.items():
                crash = s["crashed"] / s["flights"]
                yaw_ok = s["of_teacher"] is not None and s["of_teacher"] >= YAW_TARGET
                out.append({"teacher": teacher, "condition": cond, "controller": r,
                            "target": "student >= 90 % of teacher yaw", "met": yaw_ok,
                            "numbers": f"{_pct(s['of_teacher'])} ({s['median_yaw_deg_s']:.1f}"
                                       f" vs {t['median_yaw_deg_s']:.1f} deg/s)"})
                out.append({"teacher": teacher, "condition": cond, "controller": r,
                            "target": "crash rate <= teacher's + 1/100",
                            "met": crash <= t_crash + CRASH_MARGIN + 1e-12,
                            "numbers": f"{s['crashed']}/{s['flights']} vs "
                                       f"{t['crashed']}/{t['flights']}"})
    return out


def width(r: dict[str, Any]) -> int:
    """Hidden units of a size name (``2x32`` -> 64, ``32-64`` -> 96)."""
    s = str(r["size"])
    if "x" in s:
        n, w = s.split("x")
        return int(n) * int(w)
    return sum(int(p) for p in s.split("-"))


def _targets_table(doc: Document, flat: list[dict[str, Any]], out: Path) -> None:
    rows = targets(flat)
    if not rows:
        return
    write_csv(out / "tables" / "distill_targets.csv", rows)
    doc.add(Table(["teacher, condition", "student", "target", "", "numbers"],
                  [[f"{r['teacher']}, {r['condition']}", r["controller"].replace("_", " "),
                    r["target"], "met" if r["met"] else "**not met**", r["numbers"]]
                   for r in rows],
                  caption="Targets for the smallest and largest float32 student of each "
                          "method (yaw: median over seeds of the per-seed ratio; crashes "
                          "pooled over seeds). " + ABOVE_TEACHER))


def curve_points(rs: list[dict[str, Any]], method: str, size: str) -> list[dict[str, Any]]:
    """Per iteration the median over seeds of labels, of the student's held-out median yaw,
    of its ratio to the seed's teacher median, and the mean crash rate (the teacher's mean
    crash rate beside it)."""
    out = []
    iters = sorted({c["iteration"] for r in rs for c in r["curves"]
                    if (c["method"], c["size"]) == (method, size)})
    for i in iters:
        pts, ratios, t_crash = [], [], []
        for r in rs:
            t = flights(r, "teacher")
            t_med = float(np.median([f[YAW_RATE] for f in t]))
            for c in r["curves"]:
                if (c["method"], c["size"], c["iteration"]) == (method, size, i):
                    pts.append(c)
                    ratios.append(c["median_yaw_deg_s"] / t_med if t_med > 0 else np.nan)
                    t_crash.append(float(np.mean([bool(f[CRASHED]) for f in t])))
        out.append({"iteration": i, "labels": float(np.median([c["labels"] for c in pts])),
                    "median_yaw_deg_s": float(np.median([c["median_yaw_deg_s"] for c in pts])),
                    "of_teacher": float(np.median(ratios)),
                    "crash_rate": float(np.mean([c["crash_rate"] for c in pts])),
                    "teacher_crash_rate": float(np.mean(t_crash))})
    return out


def sizes(rs: list[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(c["size"] for r in rs for c in r["curves"]))


def _labels_table(doc: Document, units: Units, out: Path) -> None:
    body, flat = [], []
    for (teacher, cond), rs in units.items():
        for m in METHODS:
            for s in sizes(rs):
                pts = curve_points(rs, m, s)
                if not pts:
                    continue
                hit = next((p for p in pts if p["of_teacher"] >= YAW_TARGET and p["crash_rate"]
                            <= p["teacher_crash_rate"] + CRASH_MARGIN + 1e-12), None)
                flat.append({"teacher": teacher, "condition": cond, "method": m, "size": s,
                             "labels": None if hit is None else hit["labels"],
                             "iteration": None if hit is None else hit["iteration"]})
                body.append([f"{teacher}, {cond}", m, s, "not reached" if hit is None else
                             f"{hit['labels']:.0f} (iteration {hit['iteration']}: "
                             f"{_pct(hit['of_teacher'])}, crashed {_pct(hit['crash_rate'])})"])
    if body:
        write_csv(out / "tables" / "distill_labels.csv", flat)
        doc.add(Table(["teacher, condition", "method", "size", "teacher labels needed"], body,
                      caption="Teacher labels needed to reach 90 % of the teacher: the first "
                              "point of the median-over-seeds curve with yaw >= 90 % of the "
                              "teacher (median of per-seed ratios) and a crash rate (mean "
                              "over seeds) at most the teacher's + 1/100. " + ABOVE_TEACHER))


def trace_unit(units: Units) -> tuple[tuple[str, str], dict[str, Any]] | None:
    """The unit whose traces are drawn: variation seed 0 of the first teacher if run, else
    the first unit with traces."""
    cands = [(k, r) for k, rs in units.items() for r in rs if r.get("traces")]
    best = sorted(cands, key=lambda kr: (kr[0][1] != "variation", int(kr[1]["seed"]) != 0))
    return best[0] if best else None


def _teacher_cost(c: dict[str, Any]) -> str:
    macs = c.get("macs_per_step")
    if macs is None:
        return "- (oracle: integrates the simulator, no network)"
    if macs == 0:
        return "0 (a control law, no network in flight)"
    return f"{macs:,}"


def _costs_table(doc: Document, units: Units, out: Path) -> None:
    from ionocraft.distill.export import RANDOM_SHOOTING_FLOPS, RANDOM_SHOOTING_MACS

    body, flat, seen = [], [], set[Any]()
    for (teacher, _), rs in units.items():
        costs = rs[0].get("costs", {})
        if teacher not in seen and "teacher" in costs:
            seen.add(teacher)
            macs = costs["teacher"].get("macs_per_step")
            flat.append({"controller": f"teacher {teacher}", "macs_per_step": macs})
            body.append([f"teacher `{teacher}` ({costs['teacher'].get('planner')})",
                         _teacher_cost(costs["teacher"]), "-",
                         f"{RANDOM_SHOOTING_MACS / macs:,.0f}" if macs else "-", "-"])
        for name, c in costs.items():
            method, size, int8 = parse_controller(name)
            if name == "teacher" or int8 or ("student", size) in seen:
                continue
            seen.add(("student", size))
            q = costs.get(f"{method}_int8_{size}", {})
            flat.append({"controller": f"student {size}", "macs_per_step": c["macs_per_step"],
                         "weight_bytes": c["weight_bytes"],
                         "ratio_random_shooting": RANDOM_SHOOTING_MACS / c["macs_per_step"],
                         "int8_weight_bytes": q.get("weight_bytes")})
            body.append([f"student {size} (DAgger or BC)", f"{c['macs_per_step']:,}",
                         f"{c['weight_bytes']:,}",
                         f"{RANDOM_SHOOTING_MACS / c['macs_per_step']:,.0f}",
                         f"{q['weight_bytes']:,}" if q else "-"])
    if body:
        write_csv(out / "tables" / "distill_costs.csv", flat)
        doc.add(Table(["controller", "MACs per step", "weight bytes (float32)",
                       "random shooting's MACs / this", "weight bytes (int8)"], body,
                      caption=f"Cost of one control step. Random shooting (the paper's "
                              f"planner): {RANDOM_SHOOTING_MACS / 1e6:.4g} M multiply-"
                              f"accumulates = {RANDOM_SHOOTING_FLOPS / 1e6:.4g} MFLOP per step "
                              "(the ratio is the same in either unit). The C "
                              "function's measured time per call is on the performance page "
                              "(`ionocraft bench distill`)."))


def distill_section(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    units = distill_units(res)
    if not units:
        doc.add(Paragraph("*No distillation results with flights in this run.*"))
        return
    teachers = "; ".join(
        f"`{t}` ({r['planner']}{', oracle' if r.get('oracle') else ''}, preset "
        f"`{r['preset']}`, reward `{r['reward']}`: {r['n_train']} training and {r['n_test']} "
        f"held-out robots, {r['max_steps']} control steps)"
        for t, r in {k[0]: v[0] for k, v in units.items()}.items())
    doc.add(Paragraph(
        f"Teachers: {teachers}. Each was distilled into small networks pi(IMU, last actions) "
        "-> four forces, by DAgger and by behavioural cloning (BC, the same loop with the "
        "teacher always flying), each student also quantised to int8. The teacher labels the "
        "states its training robots visit; every controller is then flown on the held-out "
        "robots (their own inertia under `variation`) from held-out start states under the "
        "preset's noise, the teacher on the same start states and noise streams."))
    from ionocraft.report.distill_plots import plot_curves, plot_robots, plot_traces

    flat = summary_rows(units, res)
    doc.add(Heading("Students against their teacher", 3))
    _summary_table(doc, flat, out)
    _targets_table(doc, flat, out)
    doc.add(Heading("Learning curves", 3))
    doc.add(Figure(plot_curves(units, out / "figures" / "distill_curves.png"),
                   "Held-out median yaw against the teacher labels so far (log x); thick: "
                   "the median over seeds, thin: each seed; solid DAgger, dashed BC; black: "
                   "the teacher's median over seeds and 90 % of it."))
    _labels_table(doc, units, out)
    doc.add(Heading("Per held-out robot", 3))
    doc.add(Figure(plot_robots(units, out / "figures" / "distill_robots.png"),
                   "Per held-out robot and seed: the largest float32 DAgger student's yaw "
                   "against the teacher's on the same robot and start state (red x: either "
                   "flight crashed)."))
    pick = trace_unit(units)
    if pick is not None:
        doc.add(Figure(plot_traces(*pick, out / "figures" / "distill_traces.png"),
                       "Held-out robot 0: yaw over time (every 5th control step) of the "
                       "teacher and the DAgger students (dotted: int8), and the four thruster "
                       "forces of the first 60 control steps, teacher beside the largest "
                       "DAgger student."))
    doc.add(Heading("Cost per control step", 3))
    _costs_table(doc, units, out)


SECTION = Section("Onboard students: the controller distilled into a small network",
                  distill_section, with_prefix(PREFIX),
                  not_run="*Not run (`ionocraft reproduce --beyond`).*")
"""The report's distillation section (:mod:`ionocraft.report.sections`)."""

__all__ = ["SECTION", "controllers", "curve_points", "distill_section", "distill_units",
           "flights", "parse_controller", "sizes", "summary_rows", "targets", "trace_unit",
           "width", "yaw_limit"]
