"""Report section: commanded heading, learned control against the exact-model controller.

Reads the heading MBRL units ``mbrl/heading_<task>/<condition>/seed<k>``
(:func:`ionocraft.experiments.units.mbrl_unit` of a run whose configuration has a
``heading`` command) and the fastest-turn units ``heading_fastest/<preset>/L<window>``
(:func:`ionocraft.heading.fastest.fastest_turn`). Writes ``tables/heading_targets.csv``,
``tables/heading_metrics.csv``, ``tables/heading_fastest.csv`` and
``figures/heading_vs_time.png`` (:mod:`ionocraft.report.heading_plots`).

Pooling. *Learned*: every robot of every MPC trial whose model had at least
:data:`DATA_S` (20 s) of flight data (``model_data_s``), over all seeds of the run and
condition; *oracle*: the ``oracle`` reference flights (the same controller on the true
simulator, same robots, trial 1's start states and noise streams), over the same seeds.
Per-flight metrics (:mod:`ionocraft.heading.metrics`): time to within 5 deg (a flight that
never gets there counts as infinitely slow, so a median "never" means over half never did),
overshoot, settled RMS error (from 0.5 s after first reaching 5 deg; medians over the flights
that have one), held (within 5 deg from then to the end of the 10 s flight).

Targets, per run and condition: learned median time <= :data:`RATIO` (1.2) x the oracle's;
learned median settled RMS <= 1.2 x the oracle's (ramps: the RMS only, as a ramp starts on
its command); no learned crash.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.report.document import Document, Figure, Heading, Paragraph, Table
from ionocraft.report.sections import Section
from ionocraft.report.sections import flag as _bool
from ionocraft.report.sections import number as _num
from ionocraft.runs import run_settings, write_csv
from ionocraft.runtime.store import UnitStore

PREFIX = "mbrl/heading_"
FASTEST = "heading_fastest/"
DATA_S = 20.0
"""Learned flights are judged once their model had this much flight data (s)."""
RATIO = 1.2
"""Learned control should be within this factor of the exact-model controller."""
TARGET_RUNS = {"paper": ("heading_step90_L20", "heading_ramp_L20"),
               "physical": ("heading_physical_step90_L20", "heading_physical_step180_L20",
                            "heading_physical_ramp_L20")}
"""The runs the targets are set on, per preset."""
HOLD_RUNS = ("heading_hold_L20", "heading_physical_hold_L20")
Groups = dict[tuple[str, str], list[tuple[str, dict[str, Any]]]]
"""(run name, condition) -> [(unit key, unit result)] by seed."""


def is_heading_run(key: str, result: dict[str, Any] | None = None,
                   config: dict[str, Any] | None = None) -> bool:
    """Whether an MBRL unit flew a commanded heading (its yaw rate is not its objective):
    its configuration has a ``heading`` command, its result heading traces, or its records
    the ``heading@`` reward."""
    if config and config.get("heading"):
        return True
    r = result or {}
    if "heading_traces" in r:
        return True
    rows = r.get("trials") or []
    return bool(rows) and str(rows[0].get("reward", "")).startswith("heading")


def heading_units(res: dict[str, dict[str, Any]]) -> Groups:
    """The heading MBRL units grouped by (run, condition), seeds in order; paper first, then
    the target runs, holds, the others by name; nominal before variation."""
    groups: Groups = {}
    for key, r in res.items():
        parts = key.split("/")
        if (len(parts) == 4 and key.startswith("mbrl/") and r.get("trials")
                and is_heading_run(key, r)):
            groups.setdefault((parts[1], parts[2]), []).append((key, r))
    for rs in groups.values():
        rs.sort(key=lambda kr: int(kr[0].rsplit("seed", 1)[1]))
    known = [n for p in TARGET_RUNS.values() for n in p] + list(HOLD_RUNS)

    def order(k: tuple[str, str]) -> tuple[Any, ...]:
        return (preset_of(groups[k]) != "paper",
                known.index(k[0]) if k[0] in known else len(known), k[0],
                k[1] != "nominal", k[1])
    return {k: groups[k] for k in sorted(groups, key=order)}


def preset_of(rs: list[tuple[str, dict[str, Any]]]) -> str:
    return str(rs[0][1]["trials"][0].get("preset") or "paper")


def command_of(rs: list[tuple[str, dict[str, Any]]], out: Path | None = None) -> str:
    """The run's heading command spec (from its traces, else its run folder's config)."""
    for _, r in rs:
        c = r.get("heading_traces", {}).get("command")
        if c:
            return str(c)
    cfg = run_config(out, rs[0][0]) if out is not None else {}
    return str(cfg.get("heading") or "?")


def run_config(out: Path, key: str) -> dict[str, Any]:
    """The ``mbrl`` part of a unit's run-folder config.json ({} without one)."""
    return run_settings(UnitStore(out).work_path(key)) or {}


def learned(rs: list[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """MPC flights of trials whose model had >= :data:`DATA_S` of data, all seeds."""
    return [row for _, r in rs for row in r["trials"]
            if int(row["trial"]) >= 1 and _num(row.get("model_data_s")) >= DATA_S]


def oracle(rs: list[tuple[str, dict[str, Any]]]) -> list[dict[str, Any]]:
    """The exact-model (``oracle``) reference flights, all seeds: those flown with the start
    states and noise of the learned flights' trials (a run with ``oracle_trials`` flew every
    trial's), else all of them (trial 1's)."""
    rows = [row for _, r in rs for row in r.get("references", [])
            if row.get("controller") == "oracle"]
    trials = {int(row["trial"]) for row in learned(rs)}
    twins = [row for row in rows if int(row.get("trial", 1)) in trials]
    return twins or rows


def flight_stats(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians and counts over flights (see the module doc); NaN medians where none."""
    if not rows:
        return {"flights": 0}
    t = np.array([_num(r.get("heading_time_to_tol_s")) for r in rows])

    def med(col: str) -> float:
        v = np.array([_num(r.get(col)) for r in rows])
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else float("nan")

    return {"flights": len(rows), "reached": int(np.isfinite(t).sum()),
            "time_to_tol_s": float(np.median(np.where(np.isfinite(t), t, np.inf))),
            "overshoot_deg": med("heading_overshoot_deg"),
            "settled_rms_deg": med("heading_settled_rms_deg"),
            "held": int(sum(_num(r.get("heading_held")) >= 0.5 for r in rows)),
            "held_fraction": float(np.mean([_num(r.get("heading_held")) >= 0.5
                                            for r in rows])),
            "max_angle_deg": float(max(max(_num(r.get("max_abs_theta_deg")),
                                           _num(r.get("max_abs_phi_deg"))) for r in rows)),
            "crashes": int(sum(_bool(r.get("crashed")) for r in rows))}


def _f(x: Any, unit: str = "", nd: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "never"
    return f"{x:.{nd}f}{unit}"


def _ratio(a: float, b: float) -> float:
    if math.isnan(a) or math.isnan(b) or b <= 0:
        return float("nan")
    return a / b


def metric_rows(groups: Groups, out: Path) -> list[dict[str, Any]]:
    """One row per run x condition x controller (learned, oracle)."""
    rows = []
    for (name, cond), rs in groups.items():
        planner = run_config(out, rs[0][0]).get("planner", {}).get("name") or next(
            (str(row["controller"]).removeprefix("mbrl_") for _, r in rs for row in r["trials"]
             if str(row.get("controller", "")).startswith("mbrl_")), "?")
        for ctrl, sel in (("learned", learned(rs)), ("oracle", oracle(rs))):
            rows.append({"run": name, "condition": cond, "preset": preset_of(rs),
                         "command": command_of(rs, out), "planner": planner,
                         "controller": ctrl, "seeds": len(rs), **flight_stats(sel)})
    return rows


def targets(groups: Groups, out: Path) -> list[dict[str, Any]]:
    """The targets of :data:`TARGET_RUNS` per condition (module doc), each with its
    measured ratio or count, the numbers it is made of, and met."""
    rows = []
    for preset, names in TARGET_RUNS.items():
        for (name, cond), rs in groups.items():
            if name not in names:
                continue
            cmd = command_of(rs, out)
            ramp = cmd.startswith("ramp")
            a, o = flight_stats(learned(rs)), flight_stats(oracle(rs))
            if not a["flights"] or not o["flights"]:
                continue
            base = {"preset": preset, "run": name, "condition": cond, "command": cmd,
                    "seeds": len(rs), "learned_flights": a["flights"],
                    "oracle_flights": o["flights"]}
            checks = [] if ramp else [("time to 5 deg", "time_to_tol_s", " s")]
            checks.append(("settled RMS error", "settled_rms_deg", " deg"))
            for label, col, unit in checks:
                r = _ratio(a[col], o[col])
                rows.append(base | {
                    "target": f"learned median {label} <= {RATIO:g} x oracle's",
                    "measured": r, "met": bool(r <= RATIO + 1e-12),
                    "numbers": f"{_f(a[col], unit)} vs {_f(o[col], unit)}"})
            rows.append(base | {"target": f"no learned crash (>= {DATA_S:g} s of data)",
                                "measured": a["crashes"], "met": a["crashes"] == 0,
                                "numbers": f"{a['crashes']}/{a['flights']} "
                                           f"(oracle {o['crashes']}/{o['flights']})"})
    return rows


def _targets_table(doc: Document, groups: Groups, out: Path) -> None:
    rows = targets(groups, out)
    if not rows:
        doc.add(Paragraph("*No target run (" + ", ".join(
            n for p in TARGET_RUNS.values() for n in p) + ") in this run.*"))
        return
    write_csv(out / "tables" / "heading_targets.csv", rows)
    doc.add(Table(["preset", "run, condition", "command", "target", "measured", "",
                   "learned vs oracle"],
                  [[r["preset"], f"{r['run']}, {r['condition']}", f"`{r['command']}`",
                    r["target"], _f(r["measured"], "", 2) if isinstance(r["measured"], float)
                    else str(r["measured"]), "met" if r["met"] else "**not met**",
                    r["numbers"]] for r in rows],
                  caption=f"Targets. Learned: every robot of the trials whose model had >= "
                          f"{DATA_S:g} s of flight data, all seeds pooled; oracle: the same "
                          "controller on the true simulator (same robots, start states, "
                          "noise). Measured: the ratio learned / oracle of the medians (time: "
                          "'never' counts as infinitely slow), or the crash count."))


def _metrics_table(doc: Document, rows: list[dict[str, Any]], out: Path) -> None:
    write_csv(out / "tables" / "heading_metrics.csv", rows)
    body = []
    for r in rows:
        if not r["flights"]:
            body.append([f"{r['run']}, {r['condition']}", r["controller"], "-", "-", "-",
                         "-", "-", "-", "0/0"])
            continue
        body.append([f"{r['run']}, {r['condition']}",
                     r["controller"] if r["controller"] == "learned"
                     else f"oracle ({r['planner']}, true model)",
                     f"`{r['command']}`",
                     f"{_f(r['time_to_tol_s'], ' s', 2)} ({r['reached']}/{r['flights']})",
                     _f(r["overshoot_deg"]), _f(r["settled_rms_deg"], "", 2),
                     f"{100 * r['held_fraction']:.0f} %", _f(r["max_angle_deg"]),
                     f"{r['crashes']}/{r['flights']}"])
    doc.add(Table(["run, condition", "controller", "command",
                   "median time to 5 deg (reached)", "median overshoot (deg)",
                   "median settled RMS (deg)", "held", "largest angle (deg)", "crashed"], body,
                  caption=f"Per run and condition, seeds pooled (learned: trials with >= "
                          f"{DATA_S:g} s of model data). Held: within 5 deg from first "
                          "reaching it to the end of the 10 s flight. Largest angle: "
                          "max(|theta|, |phi|) of any flight. The grey-box random-shooting "
                          "and CEM runs' oracle is that planner on the true model."))


def loop_gain(res: dict[str, dict[str, Any]], cfg: dict[str, Any],
              preset: str) -> tuple[float, float | None]:
    """(g, K): the heading gain's share of the loop frequency and K = g 2 pi / T (1/s), T the
    loop's period from the stored yaw-limit unit of the loop's window (None without it)."""
    opts = cfg.get("planner", {}).get("options", {})
    g = float(opts.get("heading_gain", 0.25))
    w = opts.get("window_deg")
    lim = None if w is None else res.get(f"yaw_limit/{preset}/free/substep/L{float(w):g}")
    if not lim or not lim.get("period_s"):
        return g, None
    return g, g * 2 * math.pi / float(lim["period_s"])


def hold_statement(groups: Groups, res: dict[str, dict[str, Any]], out: Path) -> list[str]:
    """Per hold run: the exact-model flights held within 5 deg for the whole 10 s, and the
    noise's share in it (the random walk and an Ornstein-Uhlenbeck estimate)."""
    from ionocraft.params import get_preset

    texts = []
    for name in HOLD_RUNS:
        sel = {c: rs for (n, c), rs in groups.items() if n == name}
        if not sel:
            continue
        all_rs = [kr for rs in sel.values() for kr in rs]
        o = flight_stats(oracle(all_rs))
        if not o["flights"]:
            continue
        a = flight_stats(learned(all_rs))
        preset = preset_of(all_rs)
        cfg = run_config(out, all_rs[0][0])
        params = get_preset(preset)
        sigma = float(params.noise_std if cfg.get("noise_std") is None else cfg["noise_std"])
        dt = float(params.control_dt_s)
        if sigma <= 0:
            texts.append(f"**Holding a heading** (`{name}`): flown without state noise.")
            continue
        d = sigma ** 2 / dt                                   # rad^2/s
        walk = math.degrees(math.sqrt(d))                     # deg per sqrt(s)
        per_cond = "; ".join(f"{c}: {s['held']}/{s['flights']}" for c, s in
                             ((c, flight_stats(oracle(rs))) for c, rs in sel.items()))
        rms = o["settled_rms_deg"]
        g, k = loop_gain(res, cfg, preset)
        seeds = len({k.rsplit("seed", 1)[1] for k, _ in all_rs})
        text = (f"**Holding a heading** (`{name}`, preset `{preset}`, {seeds} seed(s) "
                "pooled): "
                f"{o['held']}/{o['flights']} = {100 * o['held_fraction']:.0f} % of the "
                f"exact-model (oracle) flights stayed within 5 deg of the start heading for "
                f"the whole 10 s ({per_cond}); learned: {a.get('held', 0)}/"
                f"{a['flights']}. The oracle's median settled RMS error is {_f(rms, ' deg', 2)}"
                f". Why not all: the state noise (sigma = {sigma:g} rad on every state each "
                f"{1000 * dt:g} ms step) makes psi itself a random walk with diffusion D = "
                f"sigma^2 / dt = {d:.3g} rad^2/s, sqrt(D) = {walk:.1f} deg per sqrt(s) "
                f"(left alone its RMS would pass 5 deg after about {(5 / walk) ** 2:.1f} s), and "
                "omega_z random-walks too, adding drift the loop must cancel. The heading "
                f"loop corrects only at its bandwidth K = g 2 pi / T, a share g = {g:g} of the "
                "loop's frequency (T its period); as an Ornstein-Uhlenbeck process the "
                "steady error has std sqrt(D / 2K), so over 10 s a few-sigma excursion past "
                "5 deg is likely whenever that std is a sizeable part of 5 deg.")
        if rms == rms and rms > 0:
            k_eff = d / (2 * math.radians(rms) ** 2)
            text += (f" The measured RMS corresponds to an effective K = D / (2 RMS^2) = "
                     f"{k_eff:.2g} /s")
            if k is not None:
                text += (f"; the design K is {k:.2g} /s, for which sqrt(D / 2K) = "
                         f"{math.degrees(math.sqrt(d / (2 * k))):.2f} deg")
            text += "."
        texts.append(text)
    return texts


def fastest_rows(res: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per fastest-turn unit x turn (paper first, then by window)."""
    keys = sorted((k for k in res if k.startswith(FASTEST)),
                  key=lambda k: (res[k].get("preset") != "paper", res[k].get("preset", ""),
                                 float(res[k].get("window_deg", 0))))
    rows = []
    for k in keys:
        u = res[k]
        for t in u.get("turns", []):
            rows.append({"preset": u["preset"], "window_deg": u["window_deg"],
                         "limit_deg_s": u.get("limit_deg_s"), "n_flights": u.get("n_flights"),
                         **{c: v for c, v in t.items() if not c.startswith(("trace",
                                                                          "noisy_traces"))}})
    return rows


def _fastest_table(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    rows = fastest_rows(res)
    if not rows:
        doc.add(Paragraph("*No fastest-turn unit (`heading_fastest/...`) in this run.*"))
        return
    write_csv(out / "tables" / "heading_fastest.csv", rows)
    doc.add(Table(["preset, window", "turn (deg)", "ideal (s)", "noise-free (s)",
                   "noisy median [10-90 %] (s)", "reached", "overshoot noise-free / noisy "
                   "(deg)", "largest angle, noise-free (deg)", "crashed"],
                  [[f"{r['preset']}, {r['window_deg']:g} deg ({_f(r['limit_deg_s'])} deg/s)",
                    f"{r['turn_deg']:g}", _f(r["ideal_s"], "", 2),
                    _f(r["noise_free_s"], "", 2),
                    f"{_f(r['noisy_median_s'], '', 2)} [{_f(r['noisy_p10_s'], '', 2)}, "
                    f"{_f(r['noisy_p90_s'], '', 2)}]",
                    f"{r['noisy_reached']}/{r['n_flights']}",
                    f"{_f(r['noise_free_overshoot_deg'])} / {_f(r['noisy_overshoot_deg'])}",
                    _f(r["noise_free_max_attitude_deg"]),
                    f"{r['noisy_crashes']}/{r['n_flights']}"] for r in rows],
                  caption="The fastest turn inside a window (the yardstick): the window's "
                          "yaw-limit pattern (its rate in brackets) flown from rest with PD "
                          "tracking and braked at 5 deg from the heading; time to within 5 "
                          "deg. Ideal: start-up + (turn - 5 deg - start-up yaw) / orbit rate; "
                          "noisy: exact model under the preset's state noise."))


STUDENTS = "distill/"


def student_rows(res: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Heading students (``distill/<teacher>/<condition>/seed<k>`` units of a heading
    teacher): per teacher, condition and controller (the teacher, each student), held-out
    flights of all seeds pooled, :func:`flight_stats` of them."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for key in sorted(res):
        r, parts = res[key], key.split("/")
        if not (key.startswith(STUDENTS) and len(parts) == 4 and "heading" in r):
            continue
        for row in [*r.get("teacher", []), *r.get("students", [])]:
            flat = {**row, "max_abs_theta_deg": row.get("max_angle_deg"),
                    "max_abs_phi_deg": row.get("max_angle_deg"), "command": r["heading"]}
            groups.setdefault((parts[1], parts[2], str(row["controller"])), []).append(flat)
    out = []
    for (teacher, cond, ctrl), rows in groups.items():
        out.append({"teacher": teacher, "condition": cond, "controller": ctrl,
                    "command": rows[0]["command"], **flight_stats(rows)})
    return out


def _students_table(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    rows = student_rows(res)
    if not rows:
        doc.add(Paragraph("*No heading student distilled in this run "
                          "(`--only distill/heading`).*"))
        return
    write_csv(out / "tables" / "heading_students.csv", rows)
    ref = {(r["teacher"], r["condition"]): r for r in rows if r["controller"] == "teacher"}
    body = []
    for r in rows:
        t = ref.get((r["teacher"], r["condition"]))
        ratio = (_ratio(r["time_to_tol_s"], t["time_to_tol_s"]) if t and r is not t
                 else float("nan"))
        body.append([f"{r['teacher']}, {r['condition']}", r["controller"], f"`{r['command']}`",
                     f"{_f(r['time_to_tol_s'], ' s', 2)} ({r['reached']}/{r['flights']})",
                     _f(ratio, "", 2), _f(r["settled_rms_deg"], "", 2),
                     f"{100 * r['held_fraction']:.0f} %", _f(r["max_angle_deg"]),
                     f"{r['crashes']}/{r['flights']}"])
    doc.add(Table(["teacher, condition", "controller", "command",
                   "median time to 5 deg (reached)", "time / teacher's",
                   "median settled RMS (deg)", "held", "largest angle (deg)", "crashed"], body,
                  caption="Onboard students of a heading teacher (DAgger and behavioural "
                          "cloning, float32 and int8), distilled in the command's frame: "
                          "they see the IMU, their last actions and psi* - psi. Held-out "
                          "robots and start states, seeds pooled; the teacher flew the "
                          "same."))


def heading_section(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.heading_plots import plot_heading_vs_time

    groups = heading_units(res)
    doc.add(Paragraph(
        "The robot has no yaw torque: a commanded heading psi*(t) can only be reached by "
        "pitch/roll loops (the Lie bracket). Each task flies a step, a ramp or a hold; the "
        "learned controller is compared with the same controller given the exact model (the "
        "oracle) on the same robots, start states and noise, and with the fastest turn the "
        "window allows."))
    if groups:
        doc.add(Heading("Targets", 3))
        _targets_table(doc, groups, out)
        doc.add(Heading("Heading metrics per run", 3))
        _metrics_table(doc, metric_rows(groups, out), out)
        for text in hold_statement(groups, res, out):
            doc.add(Paragraph(text))
    else:
        doc.add(Paragraph("*No heading MBRL run in this run.*"))
    doc.add(Heading("Onboard students", 3))
    _students_table(doc, res, out)
    doc.add(Heading("The fastest turn", 3))
    _fastest_table(doc, res, out)
    fig = plot_heading_vs_time(groups, res, out / "figures" / "heading_vs_time.png")
    if fig is not None:
        doc.add(Figure(fig, "Heading against time, seed 0 (nominal where run), last trial: "
                            "the command (black dashed), three learned flights, three "
                            "exact-model (oracle) flights (trial 1's start states and noise: "
                            "the run keeps those flights), and (steps) the noise-free fastest "
                            "90 deg turn of the 20 deg window, (ramps) that window's yaw "
                            "limit; the grey band is +-5 deg about the final heading."))


def _runs(res: dict[str, dict[str, Any]], out: Path) -> bool:
    return (any(k.startswith(FASTEST) for k in res) or bool(heading_units(res))
            or bool(student_rows(res)))


SECTION = Section("Commanded heading: turning to and holding a heading", heading_section,
                  _runs, not_run="*Not run (`ionocraft reproduce --beyond`).*")
"""The report's commanded-heading section (:mod:`ionocraft.report.sections`)."""

__all__ = ["DATA_S", "HOLD_RUNS", "RATIO", "SECTION", "TARGET_RUNS", "command_of",
           "fastest_rows", "flight_stats", "heading_section", "heading_units",
           "hold_statement", "is_heading_run", "learned", "loop_gain", "metric_rows",
           "oracle", "preset_of", "run_config", "student_rows", "targets"]
