"""MBRL part of the reproduction report, from the runs' written files.

Unit ``mbrl/<name>/<condition>/seed<k>`` wrote its run folder at
``<out>/work/mbrl__<name>__<condition>__seed<k>/`` (the unit's folder,
:meth:`ionocraft.runtime.store.UnitStore.work_path`; its files: :mod:`ionocraft.runs`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.paper import LIE_BRACKET_PEAK_DEG_S as PAPER_LIE_PEAK
from ionocraft.paper import NAIVE_REWARD_CRASH_FRACTION as PAPER_NAIVE_CRASH
from ionocraft.records import YAW_RATE
from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.sections import Section, with_prefix
from ionocraft.runs import beyond_run_names, load_trial_flights, run_settings, write_csv
from ionocraft.runs.analyses import flight_phases, mimic_similarity, run_digest
from ionocraft.runtime.store import UnitStore


def run_dir(out: Path, key: str) -> Path:
    """The run folder of MBRL unit ``key`` of the reproduction in ``out``."""
    return UnitStore(out).work_path(key)


def _no_run_folder(doc: Document, key: str, folder: Path) -> bool:
    """Say so (and return True) where the run folder that a figure reads is absent: the
    unit's result file holds its records, not its flights (e.g. result files copied alone)."""
    if folder.is_dir():
        return False
    doc.add(Paragraph(f"Not drawn for {key}: it is drawn from the run's flights, and its run "
                      f"folder ({folder.name} under work/) is not in this folder; the unit's "
                      "result file holds its records only."))
    return True


def _runs(res: dict[str, dict[str, Any]], name: str) -> list[str]:
    return sorted(k for k in res if k.startswith(f"mbrl/{name}/"))


def _f(x: float) -> str:
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def _seed_groups(res: dict[str, dict[str, Any]], name: str) -> dict[str, dict[int, str]]:
    """condition -> {seed: unit key} of the MBRL run ``name``."""
    out: dict[str, dict[int, str]] = {}
    for k in _runs(res, name):
        _, _, cond, seed = k.split("/")
        out.setdefault(cond, {})[int(seed.removeprefix("seed"))] = k
    return out


LEARNING_MODELS = (("learning_curve", "published model"), ("full_state", "12-state model"),
                   ("grey_box", "grey box"))
"""MBRL runs compared on equal terms (same pipeline, planner, reward and seeds; only the
model differs): unit name, label."""


def _learning(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.analysis.learning import (
        pooled_reference,
        seed_curve,
        trained_crash_rate,
    )
    from ionocraft.report.mbrl_plots import plot_seed_curves

    groups = _seed_groups(res, "learning_curve")
    doc.add(Paragraph(
        "The published learning pipeline: the `paper` preset, random shooting N = 500, "
        "H = 5, the code's reward (psi^2 inside |theta|, |phi| < 10 deg, -(theta^2 + phi^2) "
        "outside), the re-fly rule (a flight with a > 5 deg one-step Euler-angle jump is flown "
        "again), and the published model (the six attitude states in and out, 3 x 250 "
        "x sigmoid(-x), orthogonal init, summed Gaussian loss with bound penalty, Adam 0.0025, "
        "batch 18, 17 epochs, lr x 0.7 every 6 epochs, oldest 80 % of the rows). Headline: the "
        "published metric max|psi| / 10 s, as in the paper's figure; beside it our "
        "|psi_end - psi_0| / T. Medians over all flights of a trial (R robots x seeds), 95 % "
        "band from a hierarchical bootstrap (seeds, then robots). The hover null baseline is "
        "what the state noise alone scores."))
    curves: dict[str, list[dict[str, Any]]] = {}
    nulls: dict[str, float] = {}
    rows, csv_rows = [], []
    for name, label in LEARNING_MODELS:
        for cond, by_seed in sorted(_seed_groups(res, name).items()):
            trials = {s: res[k]["trials"] for s, k in by_seed.items()}
            curve = seed_curve(trials)
            tag = f"{label}, {cond}"
            curves[tag] = curve
            refs = {s: res[k]["references"] for s, k in by_seed.items()}
            hover = pooled_reference(refs, "hover", "published_metric_deg_s")
            if hover.get("flights"):
                nulls[tag] = hover["median"]
            for r in curve:
                csv_rows.append({"run": name, "condition": cond,
                                 **{k: v for k, v in r.items() if not k.endswith("_medians")}})
            mpc = [r for r in curve if r["trial"] >= 1]
            if not mpc:
                continue
            last = mpc[-1]
            tc = trained_crash_rate(trials)
            rows.append([
                label, cond, f"{len(by_seed)}", str(last["trial"]),
                f"{last['published_metric_deg_s_median']:.1f} "
                f"[{last['published_metric_deg_s_lo']:.1f}, "
                f"{last['published_metric_deg_s_hi']:.1f}]",
                f"{last['yaw_rate_deg_s_median']:.1f} [{last['yaw_rate_deg_s_lo']:.1f}, "
                f"{last['yaw_rate_deg_s_hi']:.1f}]",
                f"{100 * last['crash_rate']:.0f} %",
                "n/a" if not tc["flights"] else
                f"{100 * tc['crash_rate']:.0f} % [{100 * tc['lo']:.0f}, {100 * tc['hi']:.0f}] "
                f"of {tc['flights']}",
                _f(hover.get("median", float("nan")))])
    write_csv(out / "tables" / "learning_curves_seeds.csv", csv_rows)
    fig = plot_seed_curves(curves, out / "figures" / "learning_curves_seeds.png", nulls)
    doc.add(Figure(fig, "Learning curves over seeds: published metric (left, the paper's "
                        "figure), |psi_end - psi_0| / T (middle) and crash rate (right); "
                        "bands: 95 % hierarchical bootstrap. Dotted: hover under the same "
                        "noise (null baseline); dashed: the paper's ideal Lie bracket line."))
    doc.add(Table(["model", "condition", "seeds", "last trial", "published metric median "
                   "[95 %] (deg/s)", "abs(psi_end - psi_0) / T median [95 %]", "crashed, last "
                   "trial", "crashed with >= 20 s data [95 %] (paper: 0 %)",
                   "hover null, published metric"], rows,
                  caption="Last MPC trial over seeds. The paper: median just below "
                          f"{PAPER_LIE_PEAK} deg/s (its Lie-bracket line), no crash once a "
                          "model has 20 s of data."))
    per_trial = []
    for cond in sorted(groups):
        for r in curves.get(f"published model, {cond}", []):
            per_trial.append([cond, str(r["trial"]), f"{r['model_data_s_median']:.0f}",
                              f"{r['published_metric_deg_s_median']:.1f} "
                              f"[{r['published_metric_deg_s_lo']:.1f}, "
                              f"{r['published_metric_deg_s_hi']:.1f}]",
                              " ".join(f"{v:.1f}" for v in
                                       r["published_metric_deg_s_seed_medians"]),
                              f"{r['yaw_rate_deg_s_median']:.1f} [{r['yaw_rate_deg_s_lo']:.1f},"
                              f" {r['yaw_rate_deg_s_hi']:.1f}]",
                              f"{100 * r['crash_rate']:.0f} % [{100 * r['crash_lo']:.0f}, "
                              f"{100 * r['crash_hi']:.0f}]", str(r["reflown"])])
    doc.add(Table(["condition", "trial", "data (s)", "published metric median [95 %]",
                   "per-seed medians", "abs(psi_end - psi_0) / T [95 %]", "crashed [95 %]",
                   "re-flown"], per_trial,
                  caption="The published pipeline per trial (trial 0: random actions). "
                          "Re-flown: flights discarded by the re-fly rule and flown again."))
    ref_rows = []
    for cond, by_seed in sorted(groups.items()):
        refs = {s: res[k]["references"] for s, k in by_seed.items()}
        names = sorted({str(r["controller"]) for rs in refs.values() for r in rs})
        for ctrl in names:
            pub = pooled_reference(refs, ctrl, "published_metric_deg_s")
            honest = pooled_reference(refs, ctrl, YAW_RATE)
            ref_rows.append([cond, ctrl, str(pub["flights"]), _f(pub["median"]),
                             _f(honest["median"]), f"{100 * pub['crash_rate']:.0f} %"])
    if ref_rows:
        doc.add(Table(["condition", "reference", "flights", "published metric median",
                       "abs(psi_end - psi_0) / T median", "crashed"], ref_rows,
                      caption="Reference controllers under the same noise and robots, all "
                              "seeds pooled: hover (null baseline: what noise alone scores), "
                              "random actions, the open-loop Lie bracket (eps = 0.08 s; also "
                              "noise-free), and the oracle MPC (the same planner and reward "
                              "on the true simulator: its ceiling)."))


def _crashes(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    rows = []
    for name, label in (("learning_curve", "sliding (code: psi^2)"), ("naive_reward", "naive")):
        for k in _runs(res, name):
            _, _, cond, seed = k.split("/")
            recs = [r for r in res[k]["trials"] if int(r["trial"]) > 0]
            trained = [r for r in recs if float(r.get("model_data_s", 0) or 0) >= 20.0]
            frac = np.mean([bool(r["crashed"]) for r in trained]) if trained else float("nan")
            every = np.mean([bool(r["crashed"]) for r in recs]) if recs else float("nan")
            rows.append([label, cond, seed.removeprefix("seed"),
                         "n/a" if math.isnan(every) else f"{100 * every:.0f} %",
                         str(len(trained)),
                         "n/a" if math.isnan(frac) else f"{100 * frac:.0f} %",
                         "0 % (>= 20 s data)" if name == "learning_curve"
                         else f"~{100 * PAPER_NAIVE_CRASH:.0f} % of trials"])
    doc.add(Table(["reward", "condition", "seed", "crashed, all MPC flights",
                   "flights with >= 20 s of training data", "crashed", "paper"], rows))


def _mimic(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_primitives

    keys = _runs(res, "mimic")
    for k in keys:
        d = run_dir(out, k)
        if _no_run_folder(doc, k, d):
            continue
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
        try:
            sim = mimic_similarity(d)
        except (FileNotFoundError, KeyError, ValueError) as exc:
            doc.add(Paragraph(f"Could not score {k}: {exc}"))
            continue
        if sim:
            write_csv(out / "tables" / f"mimic_similarity_{k.split('/')[2]}.csv", sim)
            doc.add(Table(
                ["trial", "steps", "robots", "match mean", "match median",
                 "robots above chance p95", "neighbour transitions", "u_equil share"],
                [[str(r["trial"]), f"{r['start']}-{r['start'] + r['n_steps'] - 1}",
                  str(r["robots"]),
                  f"{r['match_mean']:.2f}", f"{r['match_median']:.2f}",
                  f"{100 * r['above_chance_p95']:.0f} %", f"{r['neighbour_transitions']:.2f}",
                  f"{r['equil_share']:.2f}"] for r in sim],
                caption=f"Similarity of every robot's 25 chosen primitives to the Lie bracket. "
                        f"Chance (uniformly random primitives): match {sim[0]['chance_mean']:.2f} "
                        f"mean, {sim[0]['chance_p95']:.2f} 95th percentile; neighbour "
                        f"transitions 0.67. The paper shows one flight and gives no number."))


def _response(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_euler_response

    keys = _runs(res, "learning_curve")
    k = keys[0]
    d = run_dir(out, k)
    if _no_run_folder(doc, k, d):
        return
    try:
        fig = plot_euler_response(d, out / "figures" / "euler_response.png")
    except (FileNotFoundError, IndexError) as exc:
        doc.add(Paragraph(f"Could not draw: {exc}"))
        return
    doc.add(Figure(fig, f"Yaw, pitch and roll of the median robot of the last trial ({k})."))
    from ionocraft.report.mbrl_plots import pick_flight
    from ionocraft.report.plots import plot_attitude_loop

    try:
        trial, robot = pick_flight(d)
        fl = load_trial_flights(d, trial)
        n = int(fl.steps[robot])
        loop = plot_attitude_loop(fl.states[robot, : n + 1],
                                  out / "figures" / "attitude_loop.png",
                                  dt_s=fl.control_dt_s, seconds=2.0,
                                  title=f"(theta, phi) path, trial {trial}, robot {robot}")
        doc.add(Figure(loop, "The same flight's (theta, phi) path over its first 2 s: to "
                             "second order the yaw rate is the area the loop sweeps per "
                             "second (psi' ~ phi theta'), so a Lie-bracket-like flight "
                             "traces a loop and an in-phase one a line."))
    except (FileNotFoundError, IndexError, KeyError, ValueError) as exc:
        doc.add(Paragraph(f"Could not draw the attitude loop: {exc}"))

    rows = []
    for key in keys:
        try:
            st = flight_phases(run_dir(out, key))
        except (FileNotFoundError, ValueError) as exc:
            doc.add(Paragraph(f"Could not measure the phase of {key}: {exc}"))
            continue
        if st.get("robots"):
            rows.append([key.split("/")[2], str(st["trial"]),
                         f"{st['robots']} ({st['coherent']})",
                         f"{st['frequency_median_hz']:.2f}", _f(st["abs_phase_median_deg"]),
                         "n/a" if math.isnan(st["quarter_share"])
                         else f"{100 * st['quarter_share']:.0f} %",
                         f"{st['coherence_median']:.2f}",
                         f"{st['abs_loop_area_median']:.3f}"])
    if rows:
        doc.add(Table(["condition", "trial", "robots (coherent)", "frequency (Hz)",
                       "phase, abs (deg)", "phase within 45-135 deg", "coherence",
                       "loop area, abs (rad^2/s)"], rows,
                      caption="Pitch/roll phase of the robots that flew >= 4 s in the last "
                              "trial (medians; cross-spectrum peak, Welch). Phases over the "
                              "coherent robots (coherence >= 0.5; unrelated noise reads "
                              "<= 0.2). The Lie bracket is a quarter period (90 deg) out of "
                              "phase; 0 / 180 deg would be in-phase / anti-phase (no loop, no "
                              "yaw); a random phase is within 45-135 deg half the time. Loop "
                              "area: mean signed area swept per second by (theta, phi); to "
                              "second order it is the yaw rate in rad/s that the loop makes "
                              "(psi' ~ phi theta')."))


def _run_config(out: Path, key: str) -> dict[str, Any]:
    return run_settings(run_dir(out, key)) or {}


def _describe(cfg: dict[str, Any]) -> tuple[str, str]:
    """(model, planner) in words, from a run's config.json."""
    m, p = cfg.get("model", {}), cfg.get("planner", {})
    model = "grey box" if m.get("angles") == "kinematic" else "black box"
    if m.get("ensemble", 1) > 1:
        model += f", ensemble {m['ensemble']} ({m.get('propagation', 'mean')})"
    name = p.get("name", "?")
    n = p.get("n_candidates", "?")
    iters = p.get("options", {}).get("iterations", {"cem": 5, "mppi": 1}.get(name))
    planner = f"{name} N={n}" + (f" x {iters}" if iters else "") + f", H={p.get('horizon')}"
    return model, planner


def _beyond_units(res: dict[str, dict[str, Any]], out: Path) -> tuple[
        dict[str, dict[str, Any]], list[str], list[dict[str, Any]]]:
    """Each MBRL unit's run configuration, the units the comparison shows (not the
    constrained planner's, nor the commanded-heading runs', whose yaw rate is not their
    objective: :mod:`~ionocraft.report.heading_section`) and the planner-ceiling rows."""
    from ionocraft.report.heading_section import is_heading_run

    configs = {k: _run_config(out, k) for k in sorted(res) if k.startswith("mbrl/")}
    keys = [k for k, c in configs.items()
            if c and c.get("planner", {}).get("name") != "constrained"
            and not is_heading_run(k, res[k], c)]
    ceiling = [r for k in sorted(res) if k.startswith("planner_ceiling/")
               for r in res[k]["rows"]]
    return configs, keys, ceiling


def _beyond_run(res: dict[str, dict[str, Any]], out: Path) -> bool:
    _, keys, ceiling = _beyond_units(res, out)
    beyond = beyond_run_names(out)
    return bool(ceiling) or any(k.split("/")[1] in beyond for k in keys)


def _beyond(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    from ionocraft.report.mbrl_plots import plot_planner_ceiling, plot_run_comparison

    configs, keys, ceiling = _beyond_units(res, out)
    doc.add(Paragraph(
        f"The aim: on the honest yaw-rate metric, with no crash, a median at the last trial "
        f"above the Lie-bracket peak of {PAPER_LIE_PEAK} deg/s in both conditions. "
        "Black box: the paper's model (all 12 state changes learned). Grey box: the model "
        "learns the change of the body rates and velocities; the Euler-angle change is "
        "integrated from the predicted body rates with the kinematic map W^-1 (known "
        "physics, no fitted parameter). 'crash-free from' is the first trial of the run's "
        "crash-free tail: no robot crashed in that trial or any later one (how many trials "
        "it takes to learn to stay up)."))
    rows, csv_rows = [], []
    runs_for_plot: dict[str, str | Path] = {}
    labels: dict[str, str] = {}
    for k in keys:
        cfg = configs[k]
        d = run_digest(res[k]["trials"])
        if not d.get("trials"):
            continue
        model, planner = _describe(cfg)
        name, cond = k.split("/")[1], k.split("/")[2]
        oracle = [float(r[YAW_RATE]) for r in res[k]["references"]
                  if r["controller"] == "oracle"]
        aim = d["final_median"] > PAPER_LIE_PEAK and d["final_crash_rate"] == 0
        rows.append([name, cond, model, planner, str(cfg.get("reward", "?")),
                     _f(d["final_median"]), f"{_f(d['best_median'])} (trial {d['best_trial']})",
                     _f(d["max"]), f"{100 * d['final_crash_rate']:.0f} %",
                     str(d["crash_free_from"]) if d["crash_free_from"] is not None else "never",
                     f"{100 * d['trained_crash_rate']:.0f} %"
                     if not math.isnan(d["trained_crash_rate"]) else "n/a",
                     _f(float(np.median(oracle))) if oracle else "-", "yes" if aim else "no"])
        csv_rows.append({"run": name, "condition": cond, "model": model, "planner": planner,
                         "reward": cfg.get("reward"), "oracle_median": (
                             float(np.median(oracle)) if oracle else float("nan")),
                         **{kk: v for kk, v in d.items() if kk not in ("medians",
                                                                        "crash_rates")}})
        runs_for_plot[k] = run_dir(out, k)
        labels[k] = f"{name}: {model}, {planner}"
    if rows:
        write_csv(out / "tables" / "mbrl_comparison.csv", csv_rows)
        fig = plot_run_comparison(runs_for_plot, out / "figures" / "mbrl_comparison.png",
                                  labels=labels)
        doc.add(Figure(fig, "Median yaw rate per MPC trial for every MBRL run (filled marker: "
                            "no robot crashed in that trial)."))
        doc.add(Table(["run", "condition", "model", "planner", "reward", "last-trial median",
                       "best median", "max", "last-trial crashed", "crash-free from",
                       "crashed, >= 20 s data", "oracle MPC median", "aim met"], rows,
                      caption="Yaw rates in deg/s over the R robots (table: "
                              "tables/mbrl_comparison.csv)."))
    if ceiling:
        write_csv(out / "tables" / "planner_ceiling.csv", ceiling)
        fig = plot_planner_ceiling(ceiling, out / "figures" / "planner_ceiling.png")
        doc.add(Figure(fig, "Each planner on the true simulator (the oracle MPC, sliding "
                            "reward): what the planner can get out of the reward with a "
                            "perfect model. Bars: 35-65th percentiles over the robots."))
        doc.add(Table(["condition", "planner", "N x iterations", "horizon", "median",
                       "65th", "95th", "max", "crashed"],
                      [[r["condition"], r["planner"], f"{r['n_candidates']} x "
                        f"{r['iterations']}", str(r["horizon"]), _f(r["median"]),
                        _f(r["p65"]), _f(r["p95"]), _f(r["max"]),
                        f"{100 * r['crash_rate']:.0f} %"] for r in ceiling],
                      caption="Oracle-MPC yaw rate (deg/s) per planner and horizon (table: "
                              "tables/planner_ceiling.csv)."))


def _has_run(*names: str) -> Callable[[dict[str, dict[str, Any]], Path], bool]:
    return with_prefix(*(f"mbrl/{n}/" for n in names))


SECTIONS = (
    Section("MBRL learning curves over seeds (Fig. yaw-learn)", _learning,
            _has_run("learning_curve")),
    Section("Crash rates: sliding-mode vs naive reward", _crashes,
            _has_run("learning_curve", "naive_reward")),
    Section("Learning to mimic the Lie bracket (Fig. yaw-actions)", _mimic, _has_run("mimic")),
    Section("Euler-angle response of one MBRL flight (Fig. yaw-response)", _response,
            _has_run("learning_curve")),
    Section("Beyond the paper: models and planners", _beyond, _beyond_run,
            not_run="*Not run (`ionocraft reproduce --beyond`).*"),
)
"""The MBRL sections of the report, in order (:mod:`ionocraft.report.sections`)."""
