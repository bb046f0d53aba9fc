"""Analyses of written MBRL runs, from the files only (:mod:`ionocraft.runs.layout`), never
by re-running them.

* :func:`run_digest` -- one comparison line per run: last/best median, crash-free-from trial,
  crashes with >= 20 s of data;
* :func:`primitive_similarity`, :func:`similarity_null` -- how closely a primitive sequence
  follows the Lie bracket, and the chance level;
* :func:`mimic_similarity` -- constrained planner vs the Lie bracket, per trial, against chance;
* :func:`flight_phases` -- roll/pitch phase and loop area of every robot's flight;
* :func:`horizon_errors` -- a run's learned model, rolled out open loop over the planning
  horizon on flights of the run (its own, or its oracle's): where the yaw is lost.

Depends on the data layer, NumPy and the Lie-bracket definitions only.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.analysis.oscillation import attitude_phase
from ionocraft.control.lie_bracket import PRIMITIVE_NAMES, LieBracketController
from ionocraft.records import YAW_RATE
from ionocraft.runs.layout import RunLayout, load_trial_flights, read_csv


def primitive_similarity(chosen: Sequence[str], reference: Sequence[str],
                         cycle: Sequence[str] = ("+pitch", "+roll", "-pitch", "-roll")) -> (
    dict[str, Any]
):
    """How closely a primitive sequence follows a Lie-bracket sequence.

    ``match``: the largest fraction of steps at which ``chosen`` equals the reference after
    relabelling the reference by one of the 8 symmetries of the 4-cycle (4 rotations, i.e.
    which primitive the cycle starts from, times 2 directions, i.e. which way the robot
    yaws) and shifting it by up to one hold period in time. Both the cycle's phase and its
    direction are free for an MPC, so they are not held against it. ``transition``: of the
    steps where ``chosen`` switches between two cycle primitives, the fraction that moves to
    a neighbour of the cycle (the Lie-bracket pattern) rather than to the opposite primitive.
    """
    cyc = list(cycle)
    n = min(len(chosen), len(reference))
    chosen, reference = list(chosen)[:n], list(reference)[:n]
    best, best_map = 0.0, None
    hold = 1
    for k in range(1, n):
        if reference[k] != reference[0]:
            hold = k
            break
    for direction in (1, -1):
        for rot in range(len(cyc)):
            mapping = {c: cyc[(direction * i + rot) % len(cyc)] for i, c in enumerate(cyc)}
            for shift in range(-hold, hold + 1):
                ref = [mapping.get(reference[min(max(k - shift, 0), n - 1)],
                                   reference[min(max(k - shift, 0), n - 1)]) for k in range(n)]
                m = float(np.mean([a == b for a, b in zip(chosen, ref, strict=True)])) if n else 0
                if m > best:
                    best, best_map = m, (direction, rot, shift)
    switches = [(a, b) for a, b in zip(chosen[:-1], chosen[1:], strict=True)
                if a != b and a in cyc and b in cyc]
    neighbour = [abs(cyc.index(a) - cyc.index(b)) in (1, len(cyc) - 1) for a, b in switches]
    return {"match": best, "alignment": best_map, "n_steps": n,
            "transition": float(np.mean(neighbour)) if neighbour else float("nan"),
            "n_switches": len(switches)}


def similarity_null(reference: Sequence[str], names: Sequence[str], n_draws: int = 2000,
                    seed: int = 0) -> dict[str, float]:
    """:func:`primitive_similarity` of uniformly random primitive sequences (chance level)."""
    rng = np.random.default_rng(seed)
    vals = [primitive_similarity([names[i] for i in rng.integers(len(names), size=len(
        reference))], reference)["match"] for _ in range(n_draws)]
    return {"mean": float(np.mean(vals)), "p95": float(np.percentile(vals, 95))}


def run_digest(records: Sequence[dict[str, Any]], min_data_s: float = 20.0) -> dict[str, Any]:
    """One line per run for comparing models and planners (MPC trials only, trial >= 1).

    ``final_median`` / ``final_crash_rate``: the last trial. ``best_median``: the best trial's
    median. ``max``: the largest single-robot yaw rate. ``crash_free_from``: the first trial
    from which no robot crashes in any later trial (None if the last trial has crashes) --
    "how fast it learns to stay up". ``trained_crash_rate``: crash fraction of the flights
    whose model had >= ``min_data_s`` seconds of data (the paper: 0 with the sliding reward).
    ``trained_median``: median yaw rate of those flights.
    """
    rows = [r for r in records if int(r["trial"]) >= 1]
    if not rows:
        return {"trials": 0}
    trials = sorted({int(r["trial"]) for r in rows})

    def at(t: int) -> list[dict[str, Any]]:
        return [r for r in rows if int(r["trial"]) == t]

    med = {t: float(np.median([float(r[YAW_RATE]) for r in at(t)])) for t in trials}
    crash = {t: float(np.mean([bool(r["crashed"]) for r in at(t)])) for t in trials}
    free_from = None
    for t in reversed(trials):
        if crash[t] > 0:
            break
        free_from = t
    trained = [r for r in rows if float(r.get("model_data_s", 0.0) or 0.0) >= min_data_s]
    return {
        "trials": trials[-1], "final_median": med[trials[-1]],
        "final_crash_rate": crash[trials[-1]], "best_median": max(med.values()),
        "best_trial": max(med, key=lambda t: med[t]),
        "max": float(max(float(r[YAW_RATE]) for r in rows)),
        "crash_free_from": free_from,
        "trained_flights": len(trained),
        "trained_crash_rate": (float(np.mean([bool(r["crashed"]) for r in trained]))
                               if trained else float("nan")),
        "trained_median": (float(np.median([float(r[YAW_RATE]) for r in trained]))
                           if trained else float("nan")),
        "medians": [med[t] for t in trials], "crash_rates": [crash[t] for t in trials],
    }


def mimic_similarity(run_dir: str | Path, n_steps: int = 25, starts: Sequence[int] = (0, 500),
                     lie_eps_s: float = 0.05,
                     names: Sequence[str] = PRIMITIVE_NAMES,
                     n_draws: int = 2000) -> list[dict[str, Any]]:
    """How Lie-bracket-like a constrained-planner run's choices are, per MPC trial and window.

    For every robot whose flight covers steps ``start .. start + n_steps``, the chosen
    primitives are scored with :func:`primitive_similarity` against the Lie-bracket sequence
    that holds each primitive ``lie_eps_s`` (paper: 0.05 s = 5 steps). Chance levels: the
    match of uniformly random primitive sequences (:func:`similarity_null`) and, for the
    transitions, 2/3 (two of the three other cycle primitives are neighbours).

    Rows: trial, start, robots scored, mean / median match, fraction of robots above the
    chance 95th percentile, mean neighbour-transition share, share of u_equil choices,
    chance mean and 95th percentile.
    """
    run_dir = Path(run_dir)
    lie = LieBracketController(eps_s=lie_eps_s).sequence(n_steps)
    null = similarity_null(lie, names, n_draws=n_draws)
    rows = []
    trials = sorted({int(r["trial"]) for r in read_csv(RunLayout(run_dir).trials)} - {0})
    for t in trials:
        fl = load_trial_flights(run_dir, t)
        for start in starts:
            match, trans, equil = [], [], []
            for ch in fl.choices[:, start:start + n_steps]:
                if len(ch) < n_steps or (ch < 0).any():
                    continue
                chosen = [names[i] for i in ch]
                s = primitive_similarity(chosen, lie)
                match.append(s["match"])
                trans.append(s["transition"])
                equil.append(np.mean([c == "equil" for c in chosen]))
            if not match:
                continue
            rows.append({"trial": t, "start": int(start), "n_steps": int(n_steps),
                         "robots": len(match),
                         "match_mean": float(np.mean(match)),
                         "match_median": float(np.median(match)),
                         "above_chance_p95": float(np.mean(np.array(match) > null["p95"])),
                         "neighbour_transitions": float(np.nanmean(trans)),
                         "equil_share": float(np.mean(equil)),
                         "chance_mean": null["mean"], "chance_p95": null["p95"],
                         "chance_transitions": 2 / 3})
    return rows


def flight_phases(run_dir: str | Path, trial: int | None = None, min_steps: int = 400,
                  min_coherence: float = 0.5) -> dict[str, Any]:
    """Roll/pitch phase statistics (:func:`ionocraft.analysis.oscillation.attitude_phase`)
    over the robots of one MPC trial (default: the last) that flew >= ``min_steps`` steps.

    Phases are summarised over the robots whose pitch and roll share an oscillation
    (coherence >= ``min_coherence``); ``quarter_share`` is the fraction of those within
    45-135 deg (chance for a random phase: 0.5). Loop areas and coherences over all scored
    robots.
    """
    run_dir = Path(run_dir)
    if trial is None:
        trial = max(int(r["trial"]) for r in read_csv(RunLayout(run_dir).trials))
    fl = load_trial_flights(run_dir, trial)
    stats = []
    for r in range(len(fl.steps)):
        x = fl.states[r, : int(fl.steps[r]) + 1]
        if int(fl.steps[r]) >= min_steps and np.isfinite(x[:, 4:6]).all():
            stats.append(attitude_phase(x[:, 4], x[:, 5]))
    coherent = [s for s in stats if s["coherence"] >= min_coherence]
    out: dict[str, Any] = {"trial": trial, "robots": len(stats), "coherent": len(coherent)}
    if not stats:
        return out
    ph = np.abs([s["phase_deg"] for s in coherent])
    out.update({
        "abs_phase_median_deg": float(np.median(ph)) if len(ph) else float("nan"),
        "quarter_share": float(np.mean((ph > 45) & (ph < 135))) if len(ph) else float("nan"),
        "coherence_median": float(np.median([s["coherence"] for s in stats])),
        "frequency_median_hz": float(np.median([s["frequency_hz"] for s in stats])),
        "loop_area_median": float(np.median([s["loop_area_rad2"] for s in stats])),
        "abs_loop_area_median": float(np.median(np.abs([s["loop_area_rad2"] for s in stats]))),
    })
    return out


def horizon_errors(run_dir: str | Path, flights: str = "trial", *, model: str = "last",
                   horizons: Sequence[int] = (1, 5, 10, 20)) -> dict[str, Any]:
    """Open-loop k-step prediction error of a run's learned model on the run's own flights.

    ``model``: ``"last"`` or ``"trial_K"`` (a model the run kept under ``models/``);
    ``flights``: ``"trial"`` (the flights of the trial that model flew) or a reference name
    (``"oracle"``: the oracle MPC's flights, the trajectories the planner wants to follow).
    Every robot's model is scored on that robot's flight (at least max(horizons) steps long)
    with
    :func:`ionocraft.models.logs.multistep_errors` (own predictions fed back, the flown forces),
    and the squared errors are pooled over robots. Returns ``{"horizons", "robots",
    "groups": {name: {"unit", "model", "persistence", "per_state": {state: model RMSE per
    k}}}}``, RMSE per k in deg (angles), deg/s
    (rates); "persistence" predicts x_(s+k) = x_s, the baseline a model has to beat.
    """
    from ionocraft.models import load_dynamics
    from ionocraft.models.logs import FlightLog, multistep_errors
    from ionocraft.runs.layout import load_flights

    layout = RunLayout(Path(run_dir))
    dyn = load_dynamics(layout.model(model))
    if flights == "trial":
        trials = sorted({int(r["trial"]) for r in read_csv(layout.trials)})
        k = trials[-1] if model == "last" else int(model.split("_")[-1])
        fl = load_trial_flights(run_dir, k)
    else:
        fl = load_flights(layout.reference_flights(flights))
    pooled: dict[str, dict[str, Any]] = {}
    used = 0
    for r in range(min(fl.states.shape[0], dyn.n_robots)):
        n = int(fl.steps[r])
        if n < max(horizons):
            continue
        log = FlightLog(fl.states[r, :n + 1], fl.actions[r, :n], fl.control_dt_s,
                        np.arange(n + 1, dtype=np.float64) * fl.control_dt_s)
        e = multistep_errors(dyn, [log], horizons, robot=r)
        used += 1
        for g, v in e["groups"].items():
            acc = pooled.setdefault(g, {"unit": v["unit"], "model": 0.0, "persistence": 0.0,
                                        "per_state": {}})
            acc["model"] = acc["model"] + np.square(v["model"])
            acc["persistence"] = acc["persistence"] + np.square(v["persistence"])
            for name, errs in v["per_state"].items():
                acc["per_state"][name] = acc["per_state"].get(name, 0.0) + np.square(errs)
    groups = {g: {"unit": v["unit"],
                  "model": np.sqrt(v["model"] / used).tolist(),
                  "persistence": np.sqrt(v["persistence"] / used).tolist(),
                  "per_state": {n: np.sqrt(q / used).tolist()
                                for n, q in v["per_state"].items()}}
              for g, v in pooled.items()} if used else {}
    return {"horizons": sorted({int(h) for h in horizons}), "robots": used, "model": model,
            "flights": flights, "groups": groups}


__all__ = ["flight_phases", "horizon_errors", "mimic_similarity", "primitive_similarity",
           "run_digest",
           "similarity_null"]
