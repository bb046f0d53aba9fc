"""Report section: the model-free baseline (PPO, SAC) against MBRL, per second of flight data.

Reads the units ``model_free/<algo>/<condition>/seed<k>``
(:func:`ionocraft.experiments.model_free.model_free_run`) and, where the same results hold
them, the MBRL units ``mbrl/learning_curve/<condition>/seed<k>`` (the published pipeline)
and ``mbrl/grey_box/<condition>/seed<k>``. Writes ``tables/model_free.csv`` (every
checkpoint of every unit), ``tables/model_free_curves.csv`` (seeds pooled, with MBRL per
trial), ``tables/model_free_vs_mbrl.csv`` (the answer) and ``figures/model_free.png``.

Pooling. Model-free, per algorithm, condition and checkpoint: the held-out robots of every
seed pooled (median yaw |psi_end - psi_0| / T, crash fraction), with the smallest and
largest seed median as the spread. MBRL, per run, condition and MPC trial: every robot of
every seed pooled, at the median of their models' ``model_data_s`` (each robot's agent
learns from its own flights).

The answer. MBRL's mark: its last trial whose median ``model_data_s`` is at most
:data:`MBRL_DATA_S` (100 s); its pooled median yaw and crash fraction. Model-free reaches
it at the smallest checkpoint whose pooled median yaw is at least the mark's with a crash
fraction no higher, else "not within" its largest checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.report.document import Document, Figure, Paragraph, Table
from ionocraft.report.plots import plt, save_figure
from ionocraft.report.sections import Section, with_prefix
from ionocraft.report.sections import flag as _flag
from ionocraft.runs import write_csv

PREFIX = "model_free/"
MBRL_DATA_S = 100.0
"""MBRL's mark is its last trial with at most this much flight data per model (s)."""
MBRL_RUNS = (("learning_curve", "MBRL, published pipeline"), ("grey_box", "MBRL, grey box"))
ALGO_LABELS = {"ppo": "PPO", "sac": "SAC"}
Curve = list[dict[str, Any]]


def _groups(res: dict[str, dict[str, Any]], prefix: str) -> dict[tuple[str, str], list[Any]]:
    """(name, condition) -> unit results by seed, of the keys ``<prefix><name>/<cond>/seedk``."""
    out: dict[tuple[str, str], list[tuple[int, Any]]] = {}
    for key, r in res.items():
        parts = key.removeprefix(prefix).split("/")
        if key.startswith(prefix) and len(parts) == 3 and parts[2].startswith("seed"):
            out.setdefault((parts[0], parts[1]), []).append((int(parts[2][4:]), r))
    return {k: [r for _, r in sorted(v, key=lambda sr: sr[0])] for k, v in sorted(out.items())}


def model_free_curve(units: list[dict[str, Any]]) -> Curve:
    """Per checkpoint (by index; the seeds share the checkpoints): data seconds, pooled
    median yaw and crash fraction, seed medians' range."""
    rows = []
    for i in range(min(len(u["checkpoints"]) for u in units)):
        cs = [u["checkpoints"][i] for u in units]
        yaw = [v for c in cs for v in c["yaw_rate_deg_s"]]
        crashed = [bool(v) for c in cs for v in c["crashed"]]
        seed_med = [c["yaw_rate_deg_s_median"] for c in cs]
        rows.append({"data_s": float(np.median([c["data_s"] for c in cs])),
                     "yaw_rate_deg_s_median": float(np.median(yaw)),
                     "yaw_lo": float(min(seed_med)), "yaw_hi": float(max(seed_med)),
                     "crash_fraction": float(np.mean(crashed)), "flights": len(yaw),
                     "seeds": len(cs)})
    return rows


def mbrl_curve(units: list[dict[str, Any]]) -> Curve:
    """Per MPC trial (>= 1): median model data seconds, pooled median yaw, crash fraction."""
    by_trial: dict[int, list[dict[str, Any]]] = {}
    for u in units:
        for row in u.get("trials", []):
            if int(row["trial"]) >= 1:
                by_trial.setdefault(int(row["trial"]), []).append(row)
    rows = []
    for t, fl in sorted(by_trial.items()):
        seed_med = [float(np.median([float(r["yaw_rate_deg_s"]) for r in fl
                                     if r.get("seed") == s]))
                    for s in sorted({r.get("seed") for r in fl}, key=str)]
        rows.append({"trial": t,
                     "data_s": float(np.median([float(r["model_data_s"]) for r in fl])),
                     "yaw_rate_deg_s_median": float(np.median(
                         [float(r["yaw_rate_deg_s"]) for r in fl])),
                     "yaw_lo": min(seed_med), "yaw_hi": max(seed_med),
                     "crash_fraction": float(np.mean([_flag(r["crashed"]) for r in fl])),
                     "flights": len(fl), "seeds": len(units)})
    return rows


def mbrl_mark(curve: Curve) -> dict[str, Any] | None:
    """MBRL's last trial with median model data <= :data:`MBRL_DATA_S` (None: none)."""
    within = [r for r in curve if r["data_s"] <= MBRL_DATA_S + 1e-9]
    return within[-1] if within else None


def first_reaching(checkpoints: Sequence[dict[str, Any]], yaw_deg_s: float,
                   crash_fraction: float) -> float:
    """The smallest ``data_s`` whose median yaw is >= ``yaw_deg_s`` with a crash fraction
    <= ``crash_fraction`` (inf if none)."""
    for c in sorted(checkpoints, key=lambda c: c["data_s"]):
        if (c["yaw_rate_deg_s_median"] >= yaw_deg_s - 1e-12
                and c["crash_fraction"] <= crash_fraction + 1e-12):
            return float(c["data_s"])
    return math.inf


def answers(mf: dict[tuple[str, str], Curve], mbrl: dict[tuple[str, str], Curve]) -> (
    list[dict[str, Any]]
):
    """Per algorithm x condition x MBRL run of that condition: the mark and the smallest
    model-free checkpoint that meets it (``reached_s``; inf: none)."""
    rows = []
    for (algo, cond), curve in mf.items():
        for (run, mcond), mc in mbrl.items():
            mark = mbrl_mark(mc) if mcond == cond else None
            if mark is None:
                continue
            reached = first_reaching(curve, mark["yaw_rate_deg_s_median"],
                                     mark["crash_fraction"])
            rows.append({"algo": algo, "condition": cond, "mbrl_run": run,
                         "mbrl_trial": mark["trial"], "mbrl_data_s": mark["data_s"],
                         "mbrl_yaw_deg_s": mark["yaw_rate_deg_s_median"],
                         "mbrl_crash_fraction": mark["crash_fraction"],
                         "reached_s": reached,
                         "largest_checkpoint_s": max(c["data_s"] for c in curve),
                         "seeds": curve[0]["seeds"] if curve else 0})
    return rows


def _sentence(r: dict[str, Any]) -> str:
    who = f"{ALGO_LABELS.get(r['algo'], r['algo'])} ({r['condition']}, {r['seeds']} seed(s))"
    mark = (f"{dict(MBRL_RUNS).get(r['mbrl_run'], r['mbrl_run'])}'s "
            f"{r['mbrl_yaw_deg_s']:.1f} deg/s with {100 * r['mbrl_crash_fraction']:.0f} % "
            f"crashed (trial {r['mbrl_trial']}, {r['mbrl_data_s']:.0f} s of data)")
    if math.isinf(r["reached_s"]):
        return (f"{who} does not reach {mark}: not within {r['largest_checkpoint_s']:.0f} s "
                "of flight data.")
    ratio = r["reached_s"] / r["mbrl_data_s"] if r["mbrl_data_s"] > 0 else float("nan")
    return (f"{who} reaches {mark} at {r['reached_s']:.0f} s of flight data, {ratio:.0f}x "
            "MBRL's.")


def plot_model_free(mf: dict[tuple[str, str], Curve], mbrl: dict[tuple[str, str], Curve],
                    path: Path) -> Path:
    """Per condition (rows): yaw (left, log x) and crash rate (right) against seconds of
    flight data; model-free lines with their seed range, MBRL per trial."""
    conds = sorted({c for _, c in mf} | {c for _, c in mbrl}, key=lambda c: c != "nominal")
    fig, axes = plt.subplots(len(conds), 2, figsize=(9, 3.2 * len(conds)), squeeze=False,
                             constrained_layout=True)
    styles = {**{a: f"C{i}" for i, a in enumerate(ALGO_LABELS)},
              **{r: f"C{i + 2}" for i, (r, _) in enumerate(MBRL_RUNS)}}
    for cond, (ax_y, ax_c) in zip(conds, axes, strict=True):
        series = [(ALGO_LABELS.get(a, a), styles.get(a, "C5"), "-", c)
                  for (a, cc), c in mf.items() if cc == cond]
        series += [(dict(MBRL_RUNS).get(r, r), styles.get(r, "C6"), "--", c)
                   for (r, cc), c in mbrl.items() if cc == cond]
        for label, color, ls, curve in series:
            if not curve:
                continue
            x = [max(r["data_s"], 1e-2) for r in curve]
            ax_y.plot(x, [r["yaw_rate_deg_s_median"] for r in curve], ls, marker=".",
                      color=color, label=label)
            ax_y.fill_between(x, [r["yaw_lo"] for r in curve], [r["yaw_hi"] for r in curve],
                              color=color, alpha=0.15, lw=0)
            ax_c.plot(x, [100 * r["crash_fraction"] for r in curve], ls, marker=".",
                      color=color, label=label)
        ax_y.set(xscale="log", xlabel="seconds of flight data", ylabel="median yaw (deg/s)",
                 title=f"{cond}: yaw abs(psi_end - psi_0) / T")
        ax_c.set(xscale="log", xlabel="seconds of flight data", ylabel="crashed (%)",
                 ylim=(-3, 103), title=f"{cond}: crash rate")
        for ax in (ax_y, ax_c):
            ax.axvline(MBRL_DATA_S, color="gray", ls=":", lw=1)
            ax.grid(alpha=0.3)
            ax.title.set_fontsize(9)
            ax.legend(fontsize=7, frameon=False)
    return save_figure(fig, path)


def model_free_section(doc: Document, res: dict[str, dict[str, Any]], out: Path) -> None:
    units = _groups(res, PREFIX)
    mf = {k: model_free_curve(us) for k, us in units.items()}
    runs = [name for name, _ in MBRL_RUNS]
    mbrl = {k: mbrl_curve(us) for k, us in sorted(
        _groups(res, "mbrl/").items(), key=lambda kv: (kv[0][1], runs.index(kv[0][0])
                                                       if kv[0][0] in runs else -1))
        if k[0] in runs}
    first = next(iter(units.values()))[0]
    doc.add(Paragraph(
        "How much flight data does model-free learning need for what MBRL reaches with some "
        "100 s? PPO and SAC (stable-baselines3, MlpPolicy, default hyperparameters unless "
        "listed below) learn the yaw task from scratch on the "
        f"`{first['preset']}` preset: {first['episode_s']:g} s episodes, the "
        f"`{first['reward']}` reward (the paper's sliding reward plus an alive bonus, so "
        "that crashing never pays). At each checkpoint the current policy flies "
        f"{first['eval_robots']} held-out robots (their own inertia, start states and "
        f"noise, the same at every checkpoint) for {first['eval_s']:g} s, deterministically; "
        "the metric is the paper's yaw |psi_end - psi_0| / T and the crash fraction, as for "
        "MBRL. Seconds of flight data: env steps x 0.01 s over all robots; MBRL's are each "
        "robot's model data (`model_data_s`)."))
    flat = [{"algo": r["algo"], "condition": r["condition"], "seed": r["seed"],
             "n_envs": r["n_envs"], "hyperparameters": str(r.get("hyperparameters") or {}),
             **{k: v for k, v in c.items() if not isinstance(v, list)}}
            for us in units.values() for r in us for c in r["checkpoints"]]
    write_csv(out / "tables" / "model_free.csv", flat)
    curves = [{"controller": k[0], "condition": k[1], **r}
              for d in (mf, mbrl) for k, c in d.items() for r in c]
    write_csv(out / "tables" / "model_free_curves.csv", curves)
    body = [[ALGO_LABELS.get(a, a), cond, f"{r['data_s']:.0f}",
             f"{r['yaw_rate_deg_s_median']:.2f} [{r['yaw_lo']:.2f}, {r['yaw_hi']:.2f}]",
             f"{100 * r['crash_fraction']:.0f} % of {r['flights']}"]
            for (a, cond), c in mf.items() for r in c]
    per_algo = {a: us[0] for (a, _), us in reversed(list(units.items()))}
    hp = "; ".join(f"{ALGO_LABELS.get(a, a)}: {u['n_envs']} env(s)"
                   + (f", {u['hyperparameters']}" if u.get("hyperparameters") else "")
                   for a, u in sorted(per_algo.items()))
    doc.add(Table(["learner", "condition", "flight data (s)",
                   "median yaw [seed medians' range] (deg/s)", "crashed"], body,
                  caption=f"Model-free checkpoints, seeds pooled ({hp}). Every checkpoint "
                          "of every seed: tables/model_free.csv."))
    ans = answers(mf, mbrl)
    if ans:
        write_csv(out / "tables" / "model_free_vs_mbrl.csv", ans)
        doc.add(Paragraph(f"**The answer** (MBRL's mark: its last trial with at most "
                          f"{MBRL_DATA_S:g} s of data per model, seeds pooled; model-free "
                          "reaches it at the first checkpoint with at least its median yaw "
                          "and no larger crash fraction): " + " ".join(map(_sentence, ans))))
    else:
        doc.add(Paragraph("*No MBRL learning-curve or grey-box unit of the same condition in "
                          "these results: the model-free curves stand alone "
                          "(`ionocraft reproduce --only mbrl/learning_curve`).*"))
    fig = plot_model_free(mf, mbrl, out / "figures" / "model_free.png")
    doc.add(Figure(fig, "Median yaw (left; band: the seed medians' range) and crash rate "
                        "(right) against seconds of flight data (log scale): model-free "
                        "(solid) at its checkpoints, MBRL (dashed) per trial at its models' "
                        f"median data; dotted: {MBRL_DATA_S:g} s."))


SECTION = Section("Model-free baseline (PPO, SAC)", model_free_section, with_prefix(PREFIX),
                  not_run="*Not run (`ionocraft reproduce --beyond`).*")
"""The report's model-free section (:mod:`ionocraft.report.sections`)."""

__all__ = ["MBRL_DATA_S", "MBRL_RUNS", "SECTION", "answers", "first_reaching", "mbrl_curve",
           "mbrl_mark", "model_free_curve", "model_free_section", "plot_model_free"]
