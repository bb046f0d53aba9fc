"""Figures of MBRL runs, drawn only from the files a run wrote (never by re-running it).

* :func:`plot_learning_curves` -- median yaw rate per trial, 35-65th and 5-95th percentile
  bands, one curve per run (condition), reference lines (paper's ideal Lie bracket 13.2 deg/s,
  our Lie bracket under the run's noise, hover null baseline, oracle MPC);
* :func:`plot_crash_rates` -- crash fraction per trial;
* :func:`plot_seed_curves` -- learning curves over seeds (median with 95 % bootstrap band,
  both metrics, crash rate), one line per model and condition, hover null baseline;
* :func:`plot_euler_response` -- yaw, pitch, roll of one MBRL flight;
* :func:`plot_primitives` -- the constrained planner's primitives over the first steps beside
  the Lie-bracket sequence;
* :func:`plot_run_comparison` -- median yaw rate per trial of several runs (model x planner),
  one panel per condition, crash-free trials marked;
* :func:`plot_planner_ceiling` -- oracle-MPC yaw rate against the planning horizon.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ionocraft.control.lie_bracket import PRIMITIVE_NAMES  # noqa: E402
from ionocraft.paper import LIE_BRACKET_PEAK_DEG_S as PAPER_LIE_BRACKET_DEG_S  # noqa: E402
from ionocraft.records import CRASHED, PUBLISHED, YAW_RATE, FlightMetric, TrialRow  # noqa: E402
from ionocraft.report.plots import (  # noqa: E402
    COLORS,
    integer_ticks,
    plot_euler_angles,
    save_figure,
)
from ionocraft.runs import (  # noqa: E402
    RunLayout,
    load_trial_flights,
    read_references,
    read_trials,
    run_settings,
)
from ionocraft.runs.analyses import primitive_similarity  # noqa: E402

RUN_COLORS = [(220 / 255, 170 / 255, 0.0), (0.0, 0.0, 200 / 255), (0.2, 0.6, 0.2),
              (0.7, 0.1, 0.1), (0.4, 0.4, 0.4), (0.5, 0.2, 0.7)]
METRIC_LABELS = {YAW_RATE: "yaw rate |psi_end - psi_0| / flight time (deg/s)",
                 PUBLISHED: "published metric max|psi| / 10 s (deg/s)"}


def _label(run_dir: Path) -> str:
    cfg = run_settings(run_dir)
    if cfg is None:
        return run_dir.name
    extra = "" if cfg["model"]["ensemble"] == 1 else f", E={cfg['model']['ensemble']}"
    if cfg["model"].get("angles") == "kinematic":
        extra += ", grey box"
    return f"{cfg['condition']} ({cfg['planner']['name']}, {cfg['reward']}{extra})"


def _per_trial(rows: Sequence[TrialRow], metric: FlightMetric) -> tuple[np.ndarray,
                                                                       list[np.ndarray]]:
    trials = sorted({int(r["trial"]) for r in rows})
    vals = [np.array([float(r[metric]) for r in rows if int(r["trial"]) == t]) for t in trials]
    return np.array(trials), vals


def plot_learning_curves(run_dirs: Sequence[str | Path], path: str | Path,
                         metric: FlightMetric = YAW_RATE, title: str = "") -> Path:
    """Median ``metric`` per trial with 35-65 / 5-95 percentile bands; reference lines."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9.5, 4), constrained_layout=True)
    ref_done: set[str] = set()
    n_robots = 0
    for i, d in enumerate(Path(p) for p in run_dirs):
        rows = read_trials(d)
        if not rows:
            continue
        color = RUN_COLORS[i % len(RUN_COLORS)]
        t, vals = _per_trial(rows, metric)
        med = np.array([np.nanmedian(v) for v in vals])
        for lo, hi, alpha in ((35, 65, 0.35), (5, 95, 0.15)):
            ax.fill_between(t, [np.nanpercentile(v, lo) for v in vals],
                            [np.nanpercentile(v, hi) for v in vals], color=color, alpha=alpha,
                            lw=0)
        ax.plot(t, med, "o-", color=color, label=f"MBRL {_label(d)} median", ms=4)
        n_robots = max(n_robots, max(len(v) for v in vals))
        _, crashes = _per_trial(rows, CRASHED)
        share = np.array([np.mean(c) for c in crashes])
        every = share >= 1.0
        if every.any():  # |psi| / T of short crashing flights can look spectacular
            ax.plot(t[every], med[every], "x", color="k", ms=9, mew=1.5,
                    label="every flight of the trial crashed" if i == 0 else None)
        for tk, mk, sh in zip(t, med, share, strict=True):
            if sh > 0:
                ax.annotate(f"{100 * sh:.0f}%", (tk, mk), textcoords="offset points",
                            xytext=(0, 6), ha="center", fontsize=6, color=color)
        refs = read_references(d)
        styles = {"hover": ("hover null baseline", ":", "0.4"),
                  "level": ("kept level by oracle, yaw-blind (noise only)", (0, (3, 1, 1, 1)),
                            "0.55"),
                  "lie_bracket": ("Lie bracket eps 0.08 s, same noise", "-.", "k"),
                  "oracle": ("oracle MPC (true model)", "--", (0.7, 0.1, 0.1))}
        for ctrl, (lab, ls, c) in styles.items():
            v = [float(r[metric]) for r in refs if r["controller"] == ctrl]
            if v:
                cond = _label(d).split(" ")[0]
                ax.axhline(float(np.median(v)), ls=ls, color=c if len(run_dirs) == 1 else color,
                           lw=1, label=f"{lab} ({cond}): {np.median(v):.1f}")
        if metric == YAW_RATE and "paper_lb" not in ref_done:
            v = [float(r[metric]) for r in refs if r["controller"] == "lie_bracket_noise_free"]
            if v:
                ax.axhline(v[0], ls=(0, (1, 1)), color="k", lw=0.8,
                           label=f"Lie bracket eps 0.08 s, no noise (ours): {v[0]:.1f}")
                ref_done.add("paper_lb")
    ax.axhline(PAPER_LIE_BRACKET_DEG_S, ls="--", color="k", lw=1.2,
               label=f"paper: ideal Lie bracket {PAPER_LIE_BRACKET_DEG_S} deg/s")
    ax.set_xlabel("trial (1000 steps = 10 s each; trial 0 random actions; labels: % crashed)")
    ax.set_ylabel(METRIC_LABELS.get(metric, metric))
    integer_ticks(ax)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)
    ax.set_title(title or f"MBRL yaw control: median of {n_robots} robots, 35-65 / 5-95th "
                          "percentiles")
    return save_figure(fig, path, dpi=140)


def plot_crash_rates(run_dirs: Sequence[str | Path], path: str | Path) -> Path:
    """Fraction of robots that crashed, per trial and run."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6, 3), constrained_layout=True)
    for i, d in enumerate(Path(p) for p in run_dirs):
        rows = read_trials(d)
        if not rows:
            continue
        t, vals = _per_trial(rows, CRASHED)
        ax.plot(t, [100 * np.mean(v) for v in vals], "o-", ms=4,
                color=RUN_COLORS[i % len(RUN_COLORS)], label=_label(d))
    ax.set_xlabel("trial")
    ax.set_ylabel("crashed (%)")
    integer_ticks(ax)
    ax.set_ylim(-3, 103)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False)
    return save_figure(fig, path, dpi=140)


def plot_seed_curves(curves: dict[str, list[dict[str, Any]]], path: str | Path,
                     nulls: dict[str, float] | None = None, title: str = "") -> Path:
    """Learning curves over seeds (:func:`ionocraft.analysis.learning.seed_curve` rows per
    label): published metric, |psi_end - psi_0| / T and crash rate per trial, each median with
    its 95 % band; ``nulls``: label -> hover median of the published metric (noise only)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.6), layout="constrained")
    panels = ((PUBLISHED, "published metric max|psi| / 10 s (deg/s)"),
              (YAW_RATE, "|psi_end - psi_0| / T (deg/s)"), ("crash", "crashed (%)"))
    for i, (label, rows) in enumerate(curves.items()):
        if not rows:
            continue
        color = RUN_COLORS[i % len(RUN_COLORS)]
        t = [r["trial"] for r in rows]
        for ax, (key, _) in zip(axes, panels, strict=True):
            scale = 100.0 if key == "crash" else 1.0
            mid = "crash_rate" if key == "crash" else f"{key}_median"
            lo, hi = ("crash_lo", "crash_hi") if key == "crash" else (f"{key}_lo", f"{key}_hi")
            ax.fill_between(t, [scale * r[lo] for r in rows], [scale * r[hi] for r in rows],
                            color=color, alpha=0.2, lw=0)
            ax.plot(t, [scale * r[mid] for r in rows], "o-", ms=3.5, color=color,
                    label=f"{label} ({rows[0]['seeds']} seeds)")
        if nulls and label in nulls:
            axes[0].axhline(nulls[label], color=color, ls=":", lw=1,
                            label=f"hover, noise only ({label}): {nulls[label]:.1f}")
    axes[0].axhline(PAPER_LIE_BRACKET_DEG_S, ls="--", color="k", lw=1.2,
                    label=f"paper: ideal Lie bracket {PAPER_LIE_BRACKET_DEG_S} deg/s")
    for ax, (_key, ylabel) in zip(axes, panels, strict=True):
        ax.set_xlabel("trial (trial 0: random actions)")
        ax.set_ylabel(ylabel)
        integer_ticks(ax)
        ax.grid(alpha=0.3)
    axes[2].set_ylim(-3, 103)
    # one legend under the panels (the runs, their noise-only nulls, the paper's line), in
    # type the page shows at >= 9 px
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=9, frameon=False)
    fig.suptitle(title or "MBRL over seeds: median of all flights, 95 % hierarchical "
                          "bootstrap band (seeds, then robots)", fontsize=10)
    return save_figure(fig, path, dpi=140)


def pick_flight(run_dir: str | Path, trial: int | None = None) -> tuple[int, int]:
    """(trial, robot) of a representative flight: the last trial, the non-crashed robot with
    the median yaw rate (any robot if all crashed)."""
    rows = read_trials(run_dir)
    if not rows:
        raise FileNotFoundError(f"no trials in {RunLayout(Path(run_dir)).trials}")
    t = max(int(r["trial"]) for r in rows) if trial is None else int(trial)
    cand = [r for r in rows if int(r["trial"]) == t and not r[CRASHED]] or [
        r for r in rows if int(r["trial"]) == t]
    cand.sort(key=lambda r: float(r[YAW_RATE]))
    return t, int(cand[len(cand) // 2]["robot"])


def plot_euler_response(run_dir: str | Path, path: str | Path, trial: int | None = None,
                        robot: int | None = None, seconds: float | None = 2.0) -> Path:
    """Yaw, pitch, roll of one MBRL flight (first ``seconds``; None = whole flight)."""
    t_pick, r_pick = pick_flight(run_dir, trial)
    robot = r_pick if robot is None else robot
    fl = load_trial_flights(run_dir, t_pick)
    n = int(fl.steps[robot])
    if seconds is not None:
        n = min(n, int(round(seconds / 0.01)))
    x = fl.states[robot, : n + 1]
    tt = np.arange(n + 1) * 0.01
    return plot_euler_angles(tt, x[:, 3], x[:, 4], x[:, 5], path,
                             title=f"MBRL flight, trial {t_pick}, robot {robot} "
                                   f"({_label(Path(run_dir))})")


def plot_primitives(run_dir: str | Path, path: str | Path, trial: int | None = None,
                    robot: int | None = None, n_steps: int = 25,
                    names: Sequence[str] = PRIMITIVE_NAMES,
                    lie_eps_s: float = 0.05, start: int = 0) -> Path:
    """Chosen primitive per step (``n_steps`` from step ``start``; the paper shows the first
    25) beside the Lie-bracket sequence that holds each primitive ``lie_eps_s`` (paper:
    0.05 s = 5 steps)."""
    from ionocraft.control.lie_bracket import LieBracketController

    t_pick, r_pick = pick_flight(run_dir, trial)
    robot = r_pick if robot is None else robot
    fl = load_trial_flights(run_dir, t_pick)
    ch = fl.choices[robot, start:start + n_steps]
    chosen = [names[i] if i >= 0 else "none" for i in ch]
    lie = LieBracketController(eps_s=lie_eps_s).sequence(n_steps)
    sim = primitive_similarity(chosen, lie)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 2.8), constrained_layout=True)
    k = start + np.arange(len(chosen))
    ax.plot(k, [names.index(c) if c in names else np.nan for c in chosen], "+",
            color=COLORS["roll"], ms=9, mew=2, label="MBRL actions (constrained)")
    ax.plot(k[:len(lie)], [names.index(c) for c in lie][:len(k)], "o", mfc="none",
            color=COLORS["pitch"], ms=8,
            label=f"Lie bracket (eps = {lie_eps_s} s)")
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels([f"u{n}" if n != "equil" else "u_equil" for n in names])
    ax.set_xlabel("control step")
    ax.set_title(f"trial {t_pick}, robot {robot}: match {sim['match']:.0%} (best of 8 cycle "
                 f"symmetries x shifts), neighbour transitions {sim['transition']:.0%}",
                 fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, frameon=False, loc="upper right")
    return save_figure(fig, path, dpi=140)


def comparison_series(runs: dict[str, str | Path], labels: dict[str, str] | None = None) -> (
    dict[str, list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]]
):
    """condition -> [(label, MPC trials, median yaw rate, crash fraction)] of each run."""
    labels = labels or {}
    data: dict[str, list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]] = {}
    for key, d in runs.items():
        rows = [r for r in read_trials(d) if int(r["trial"]) > 0]
        if not rows:
            continue
        t, vals = _per_trial(rows, YAW_RATE)
        _, crash = _per_trial(rows, CRASHED)
        data.setdefault(str(rows[0]["condition"]), []).append(
            (labels.get(key, key), t, np.array([np.nanmedian(v) for v in vals]),
             np.array([np.mean(c) for c in crash])))
    return data


def plot_run_comparison(runs: dict[str, str | Path], path: str | Path,
                        labels: dict[str, str] | None = None) -> Path:
    """Median yaw rate per MPC trial for each run folder (``runs``: key -> folder), one panel
    per condition, a legend in each; ``labels``: key -> legend text (default: the key).
    Runs with the same label share a colour across panels.

    Filled markers: no robot crashed in that trial; open markers: some crashed.
    """
    labels = labels or {}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    data = comparison_series(runs, labels)
    conds = sorted(data) or ["(no runs)"]
    fig, axes = plt.subplots(1, len(conds), figsize=(5.5 * len(conds), 3.8), sharey=True,
                             constrained_layout=True, squeeze=False)
    names = list(dict.fromkeys(labels.get(k, k) for k in runs))
    for ax, cond in zip(axes[0], conds, strict=True):
        for label, t, med, crash in data.get(cond, []):
            color = RUN_COLORS[names.index(label) % len(RUN_COLORS)]
            ax.plot(t, med, "-", color=color, lw=1.2, label=label)
            ok = crash == 0
            ax.plot(t[ok], med[ok], "o", color=color, ms=5)
            ax.plot(t[~ok], med[~ok], "o", mfc="white", color=color, ms=5)
        ax.axhline(PAPER_LIE_BRACKET_DEG_S, ls="--", color="k", lw=1,
                   label=f"paper: Lie-bracket peak {PAPER_LIE_BRACKET_DEG_S} deg/s")
        ax.set_title(cond)
        ax.set_xlabel("MPC trial (filled: no robot crashed)")
        integer_ticks(ax)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, frameon=False, loc="lower right")
    axes[0][0].set_ylabel("median yaw rate (deg/s)")
    return save_figure(fig, path, dpi=140)


def plot_planner_ceiling(rows: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Oracle-MPC median yaw rate (35-65th percentile bars) against horizon, per planner."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    conds = sorted({str(r["condition"]) for r in rows}) or ["(no rows)"]
    planners = list(dict.fromkeys(str(r["planner"]) for r in rows))
    fig, axes = plt.subplots(1, len(conds), figsize=(4.5 * len(conds), 3.5), sharey=True,
                             constrained_layout=True, squeeze=False)
    for ax, cond in zip(axes[0], conds, strict=True):
        for i, name in enumerate(planners):
            rr = sorted((r for r in rows if r["condition"] == cond and r["planner"] == name),
                        key=lambda r: r["horizon"])
            h = np.array([r["horizon"] for r in rr], float) * (1 + 0.03 * (i - 1))
            med = np.array([r["median"] for r in rr])
            err = np.array([[m - r["p35"] for m, r in zip(med, rr, strict=True)],
                            [r["p65"] - m for m, r in zip(med, rr, strict=True)]])
            crash = [r["crash_rate"] for r in rr]
            lab = name + ("" if not any(crash) else f" (crashes up to {max(crash):.0%})")
            ax.errorbar(h, med, yerr=err, fmt="o-", capsize=3, ms=4, label=lab,
                        color=RUN_COLORS[i % len(RUN_COLORS)])
        ax.axhline(PAPER_LIE_BRACKET_DEG_S, ls="--", color="k", lw=1,
                   label=f"paper: Lie-bracket peak {PAPER_LIE_BRACKET_DEG_S}")
        ax.set_xscale("log")
        hs = sorted({int(r["horizon"]) for r in rows}) or [1]
        ax.set_xticks(hs, [str(x) for x in hs])
        ax.minorticks_off()
        ax.set_xlim(min(hs) / 1.3, max(hs) * 1.3)
        ax.set_xlabel("horizon H (10 ms steps)")
        ax.set_title(f"oracle MPC, {cond}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("median yaw rate (deg/s)")
    axes[0][-1].legend(fontsize=7, frameon=False)
    return save_figure(fig, path, dpi=140)


def plot_run(run_dirs: Sequence[str | Path], fig_dir: str | Path) -> list[Path]:
    """Every figure that the given runs' files support, into ``fig_dir``."""
    fig_dir = Path(fig_dir)
    dirs = [Path(d) for d in run_dirs]
    figs = [plot_learning_curves(dirs, fig_dir / "learning_curve.png"),
            plot_learning_curves(dirs, fig_dir / "learning_curve_published_metric.png",
                                 metric=PUBLISHED),
            plot_crash_rates(dirs, fig_dir / "crash_rate.png")]
    for d in dirs:
        if not RunLayout(d).trials.is_file():
            continue
        try:
            figs.append(plot_euler_response(d, fig_dir / f"euler_{d.name}.png"))
        except (FileNotFoundError, IndexError):
            pass
        try:
            planner = (run_settings(d) or {})["planner"]["name"]
        except (KeyError, TypeError):
            planner = ""
        if planner == "constrained":
            figs.append(plot_primitives(d, fig_dir / f"primitives_{d.name}.png"))
            try:
                figs.append(plot_primitives(d, fig_dir / f"primitives_{d.name}_step500.png",
                                            start=500))
            except (IndexError, ValueError):
                pass
    return figs
