"""Report section: robustness to the effects the paper did not model.

Reads the units ``robustness/<preset>/<robot>/<controller>/seed<k>``
(:mod:`ionocraft.experiments.robustness`; robot: ``none`` or ``<effect>_<strength>``). Writes
``tables/robustness.csv``, ``tables/robustness_targets.csv`` and one figure per preset,
``figures/robustness_<preset>.png`` (:mod:`ionocraft.report.robustness_plots`).

Lines (one controller each), per unit:

* *learned*: the flights of the unit's last MPC trial (its models had the most flight data),
  named by the unit's controller (``black_box``, ``grey_box``, ``tracking``), trained on the
  perturbed robots' own flights;
* its references, flown on the same robots with the same start states and noise streams:
  ``oracle`` (the same planner over the true, perturbed simulator; for ``tracking``, the same
  law with the exact inertia), ``stabilised`` (the Lie bracket with attitude feedback designed
  on the nominal robot) and a distilled student (``student=PATH``, trained on nominal robots).

Per line and robot: the median yaw |psi_end - psi_0| / T (deg/s, T the flight's length, so a
crash keeps only the yaw made before it), the crash fraction, and the yaw as a share of the
same line's on the robot without effects (``none``, same preset and seeds).

Targets, per preset and effect at the middle strength, for each learned line: yaw >=
:data:`KEEP` (80 %) of its nominal-robot yaw, and crashes no more often than on the nominal
robot.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.sections import Section, with_prefix
from ionocraft.report.sections import flag as _crashed
from ionocraft.report.sections import number as _num
from ionocraft.runs import write_csv

PREFIX = "robustness/"
KEEP = 0.8
"""Learned control should keep this share of its nominal-robot yaw at the middle strength."""
LEARNED = ("black_box", "grey_box", "tracking")
STRENGTH_ORDER = ("none", "low", "mid", "high")
LABELS = {"black_box": "black box (learned)", "grey_box": "grey box (learned)",
          "tracking": "tracking (learned)", "black_box/oracle": "oracle MPC (true model)",
          "tracking/oracle": "tracking law, exact inertia", "stabilised": "stabilised bracket "
          "(nominal design)", "student": "onboard student (nominal)"}
ABOVE_NOMINAL = ("A share above 100 % of the nominal-robot yaw: the effect raised that "
                 "controller's yaw (the median of few flights also scatters by tens of per "
                 "cent).")
"""The captions' explanation of a share above 100 %."""
EXACT_MODEL = ("black_box/oracle",)
"""Lines that plan over the true, perturbed simulator (knowing every effect); the tracking
law with the exact inertia is not one: it knows the inertia, not the effect."""
HAND_DESIGNED = ("stabilised", "student")
"""Lines designed or trained on the nominal robot (they know nothing of the effect)."""


def parse(key: str) -> dict[str, str] | None:
    """``robustness/<preset>/<robot>/<controller>/seed<k>`` as its parts (None: not one)."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != "robustness" or not parts[4].startswith("seed"):
        return None
    effect, _, strength = parts[2].partition("_")
    return {"preset": parts[1], "robot": parts[2], "effect": effect,
            "strength": strength or "none", "controller": parts[3]}


def _line_of(unit_controller: str, row_controller: str) -> str | None:
    """The line a reference row belongs to (None: not one the section reports)."""
    c = str(row_controller)
    if c == "oracle":
        return f"{unit_controller}/oracle"
    if c == "stabilised":
        return "stabilised"
    if c.startswith("student="):
        return "student"
    return None


def flights(res: dict[str, dict[str, Any]]) -> dict[tuple[str, str, str], list[dict[str, Any]]]:
    """(preset, robot, line) -> the flights (record rows), seeds pooled."""
    out: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for key, r in res.items():
        p = parse(key)
        if p is None:
            continue
        trials = r.get("trials") or []
        mpc = [row for row in trials if int(row.get("trial", 0)) >= 1]
        if mpc:
            last = max(int(row["trial"]) for row in mpc)
            out.setdefault((p["preset"], p["robot"], p["controller"]), []).extend(
                row for row in mpc if int(row["trial"]) == last)
        for row in r.get("references") or []:
            line = _line_of(p["controller"], row.get("controller", ""))
            if line is not None:
                out.setdefault((p["preset"], p["robot"], line), []).append(row)
    return out


def stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median yaw (deg/s), crashes, flights and the models' data (s) of ``rows``."""
    yaw = np.array([_num(r.get("yaw_rate_deg_s")) for r in rows])
    yaw = yaw[np.isfinite(yaw)]
    data = [_num(r.get("model_data_s")) for r in rows if "model_data_s" in r]
    angle = [max(_num(r.get("max_abs_theta_deg")), _num(r.get("max_abs_phi_deg")))
             for r in rows]
    angle = [a for a in angle if a == a]
    return {"flights": len(rows), "yaw_deg_s": float(np.median(yaw)) if yaw.size else math.nan,
            "max_angle_deg": float(np.median(angle)) if angle else math.nan,
            "crashes": int(sum(_crashed(r.get("crashed")) for r in rows)),
            "data_s": float(np.median(data)) if data else math.nan}


def table_rows(res: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per preset, robot and line, with its share of the line's nominal-robot yaw."""
    fl = flights(res)
    rows = []
    for (preset, robot, line), sel in fl.items():
        s = stats(sel)
        base = fl.get((preset, "none", line))
        b = stats(base) if base else {"yaw_deg_s": math.nan, "crashes": 0, "flights": 0}
        effect, _, strength = robot.partition("_")
        share = (s["yaw_deg_s"] / b["yaw_deg_s"]
                 if b["yaw_deg_s"] == b["yaw_deg_s"] and b["yaw_deg_s"] > 0 else math.nan)
        rows.append({"preset": preset, "robot": robot, "effect": effect,
                     "strength": strength or "none", "line": line, **s,
                     "nominal_yaw_deg_s": b["yaw_deg_s"], "nominal_crashes": b["crashes"],
                     "nominal_flights": b["flights"], "yaw_share": share})
    rows.sort(key=lambda r: (r["preset"] != "paper", r["preset"], r["effect"] != "none",
                             r["effect"], STRENGTH_ORDER.index(r["strength"])
                             if r["strength"] in STRENGTH_ORDER else 9, _line_key(r["line"])))
    return rows


def _line_key(line: str) -> int:
    order = list(LABELS)
    return order.index(line) if line in order else len(order)


def crash_rate(crashes: int, n: int) -> float:
    return crashes / n if n else math.nan


def targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per preset, effect (middle strength) and learned line: the yaw share and crash checks."""
    out = []
    for r in rows:
        if r["strength"] != "mid" or r["line"] not in LEARNED or not r["nominal_flights"]:
            continue
        mid = crash_rate(r["crashes"], r["flights"])
        nom = crash_rate(r["nominal_crashes"], r["nominal_flights"])
        out.append({"preset": r["preset"], "effect": r["effect"], "line": r["line"],
                    "yaw_share": r["yaw_share"],
                    "yaw_met": bool(r["yaw_share"] >= KEEP - 1e-12),
                    "yaw_numbers": f"{_f(r['yaw_deg_s'])} vs {_f(r['nominal_yaw_deg_s'])}",
                    "crashes": f"{r['crashes']}/{r['flights']}",
                    "nominal_crashes": f"{r['nominal_crashes']}/{r['nominal_flights']}",
                    "crash_met": bool(mid <= nom + 1e-12)})
    return out


def _f(x: Any, nd: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{nd}f}"


def _pct(x: float) -> str:
    return "-" if x != x else f"{100 * x:.0f} %"


def effect_statements(rows: list[dict[str, Any]]) -> list[str]:
    """Per preset and effect: where the nominal-robot designs lose yaw (< KEEP of theirs) or
    crash more than on the nominal robot, and whether the learned lines do too."""
    def loses(r: dict[str, Any]) -> bool:
        more = crash_rate(r["crashes"], r["flights"]) > crash_rate(
            r["nominal_crashes"], r["nominal_flights"]) + 1e-12
        return bool(r["yaw_share"] < KEEP or more)

    texts = []
    keys = sorted({(r["preset"], r["effect"]) for r in rows if r["effect"] != "none"},
                  key=lambda k: (k[0] != "paper", k))
    for preset, effect in keys:
        sel = [r for r in rows if r["preset"] == preset and r["effect"] == effect]
        hand = [r for r in sel if r["line"] in HAND_DESIGNED and loses(r)]
        learned = [r for r in sel if r["line"] in LEARNED]
        parts = []
        for line in HAND_DESIGNED:
            lost = [r for r in hand if r["line"] == line]
            if lost:
                parts.append(f"{LABELS[line]} loses at " + ", ".join(
                    f"{r['strength']} ({_pct(r['yaw_share'])} of its yaw, crashed "
                    f"{r['crashes']}/{r['flights']})" for r in lost))
        held = [r for r in learned if not loses(r)]
        lost_l = [r for r in learned if loses(r)]
        flown = [r for r in sel if r["line"] in HAND_DESIGNED and r["yaw_share"] == r["yaw_share"]]
        if parts:
            head = "; ".join(parts)
        elif flown:
            head = "the nominal-robot designs keep their yaw and crash no more at every strength"
        else:
            head = "no nominal-robot design flew here"
        tail = []
        if held:
            tail.append("learned keeps it at " + ", ".join(
                f"{r['strength']} ({LABELS[r['line']]}: {_pct(r['yaw_share'])})" for r in held))
        if lost_l:
            tail.append("learned loses at " + ", ".join(
                f"{r['strength']} ({LABELS[r['line']]}: {_pct(r['yaw_share'])}, crashed "
                f"{r['crashes']}/{r['flights']})" for r in lost_l))
        text = f"**{effect}** (`{preset}`): {head}. " + ("; ".join(tail) + "." if tail else "")
        mid = [r for r in sel if r["strength"] == "mid"]
        exact = [r for r in mid if r["line"] in EXACT_MODEL]
        if exact and all(loses(r) for r in mid):
            text += (" Every controller loses here at the middle strength, the exact-model one "
                     "too: the effect limits what this robot can do, not what a controller "
                     "knows of it.")
        if any(r["yaw_share"] > 1.0 for r in held + lost_l + hand):
            text += " " + ABOVE_NOMINAL
        texts.append(text)
    return texts


def _draw(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.robustness_plots import plot_robustness

    rows = table_rows(res)
    write_csv(out / "tables" / "robustness.csv", rows)
    tg = targets(rows)
    doc.add(Paragraph(
        "Each effect the paper did not model (docs/robustness.md: the equations, the "
        "strengths and why), flown in the variation condition. Learned controllers are "
        "trained on the perturbed robots' own flights (their last MPC trial is shown); the "
        "stabilised bracket and the onboard student were designed or trained on the nominal "
        "robot; the oracle plans over the true, perturbed simulator. Yaw: median "
        "|psi_end - psi_0| / T over the flights; share: of the same controller's yaw on the "
        "robot without effects. " + ABOVE_NOMINAL))
    if tg:
        write_csv(out / "tables" / "robustness_targets.csv", tg)
        doc.add(Table(["preset", "effect (mid)", "controller", "yaw share", "",
                       "yaw (deg/s) vs nominal robot", "crashed vs nominal robot", ""],
                      [[t["preset"], t["effect"], LABELS[t["line"]], _pct(t["yaw_share"]),
                        "met" if t["yaw_met"] else "**not met**", t["yaw_numbers"],
                        f"{t['crashes']} vs {t['nominal_crashes']}",
                        "met" if t["crash_met"] else "**not met**"] for t in tg],
                      caption=f"Targets at the middle strength of every effect: learned "
                              f"controllers keep >= {100 * KEEP:.0f} % of their nominal-robot "
                              "yaw and crash no more often than on the nominal robot (one seed "
                              "and 6-10 flights per robot: a single crash decides the crash "
                              "check). " + ABOVE_NOMINAL))
    for text in effect_statements(rows):
        doc.add(Paragraph(text))
    for preset in sorted({r["preset"] for r in rows}, key=lambda p: p != "paper"):
        path = plot_robustness(rows, preset, out / "figures" / f"robustness_{preset}.png")
        if path is not None:
            doc.add(Figure(path, caption=f"`{preset}`: each controller's yaw as a share of its "
                                         "own on the robot without effects (top) and its crash "
                                         "rate (bottom), by effect and strength. "
                                         + ABOVE_NOMINAL))
        body = [[r["robot"], LABELS.get(r["line"], r["line"]), f"{r['flights']}",
                 _f(r["yaw_deg_s"]), _pct(r["yaw_share"]), _f(r["max_angle_deg"]),
                 f"{r['crashes']}/{r['flights']}", _f(r["data_s"], 0)]
                for r in rows if r["preset"] == preset]
        doc.add(Table(["robot", "controller", "flights", "yaw median (deg/s)",
                       "share of nominal-robot yaw", "largest angle, median (deg)",
                       "crashed", "model data (s)"], body,
                      caption=f"`{preset}`, every robot and controller (seeds pooled; "
                              "largest angle: the median over flights of max(|theta|, |phi|); "
                              "model data: the learned flights' median seconds of flight "
                              "data behind their model). " + ABOVE_NOMINAL + " A larger "
                              "largest angle beside a larger share says how: a bigger loop."))


SECTION = Section("Robustness to unmodelled effects", _draw, with_prefix(PREFIX))
