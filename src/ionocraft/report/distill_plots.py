"""Figures of the distillation section (:mod:`ionocraft.report.distill_section`): learning
curves, student against teacher per held-out robot, yaw and force traces. Each function takes
the grouped units and the PNG path to write."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.records import CRASHED, YAW_RATE
from ionocraft.report.distill_section import (
    METHODS,
    TRACE_EVERY,
    YAW_TARGET,
    Units,
    controllers,
    curve_points,
    flights,
    parse_controller,
    sizes,
    width,
)
from ionocraft.report.plots import plt, save_figure


def _save(fig: Any, path: Path) -> Path:
    return save_figure(fig, path, dpi=130)


def _panels(n: int, max_cols: int, row_in: float, extra_in: float) -> tuple[Any, Any]:
    """A figure 10 in wide with n panels in rows of at most ``max_cols`` (the unused ones
    hidden), ``row_in`` inches per row plus ``extra_in`` for the legend."""
    ncol = min(max_cols, n)
    nrow = -(-n // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(10, row_in * nrow + extra_in), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def plot_curves(units: Units, path: Path) -> Path:
    keys = list(units)
    fig, axes = _panels(len(keys), 3, 3.2, 0.9)
    for ax, key in zip(axes.flat, keys, strict=False):
        rs = units[key]
        t_med = float(np.median([np.median([f[YAW_RATE] for f in flights(r, "teacher")])
                                 for r in rs]))
        ax.axhline(t_med, color="k", lw=1.2, label="teacher (median over seeds)")
        ax.axhline(YAW_TARGET * t_med, color="k", lw=0.9, ls=":", label="90 % of the teacher")
        for j, s in enumerate(sizes(rs)):
            for m, ls in zip(METHODS, ("-", "--"), strict=True):
                for r in rs:
                    c = [x for x in r["curves"] if (x["method"], x["size"]) == (m, s)]
                    ax.plot([x["labels"] for x in c], [x["median_yaw_deg_s"] for x in c],
                            ls=ls, color=f"C{j}", lw=0.6, alpha=0.35)
                pts = curve_points(rs, m, s)
                ax.plot([p["labels"] for p in pts], [p["median_yaw_deg_s"] for p in pts],
                        ls=ls, marker="o", ms=3, color=f"C{j}", lw=1.8,
                        label=f"{'DAgger' if m == 'dagger' else 'BC'} {s}")
        ax.set_xscale("log")
        ticks = sorted({p["labels"] for s in sizes(rs) for m in METHODS
                        for p in curve_points(rs, m, s)})
        if len(ticks) <= 6:                 # else (crashes shorten flights) the log ticks
            ax.set_xticks(ticks, [f"{t / 1000:.3g}k" if t >= 1000 else f"{t:g}"
                                  for t in ticks])
            ax.minorticks_off()
        ax.set_title(f"{key[0]}, {key[1]} ({len(rs)} seed(s))", fontsize=9)
        ax.set_xlabel("teacher labels", fontsize=9)
        ax.set_ylabel("held-out median yaw (deg/s)", fontsize=9)
        ax.grid(alpha=0.3, which="both")
    h, lab = axes.flat[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", ncol=3, fontsize=9, frameon=False)
    return _save(fig, path)


def largest(rs: list[dict[str, Any]], method: str = "dagger") -> str | None:
    names = [c for c in controllers(rs) if parse_controller(c)[0] == method
             and not parse_controller(c)[2]]
    return max(names, key=lambda c: width({"size": parse_controller(c)[1]}), default=None)


def plot_robots(units: Units, path: Path) -> Path:
    keys = [k for k in units if largest(units[k])]
    fig, axes = _panels(len(keys), 4, 2.9, 0.7)
    for ax, key in zip(axes.flat, keys, strict=False):
        rs, name = units[key], largest(units[key])
        assert name is not None
        for r in rs:
            t = {f["robot"]: f for f in flights(r, "teacher")}
            pairs = [(t[f["robot"]], f) for f in flights(r, name) if f["robot"] in t]
            ok = [p for p in pairs if not (p[0][CRASHED] or p[1][CRASHED])]
            bad = [p for p in pairs if p[0][CRASHED] or p[1][CRASHED]]
            ax.plot([a[YAW_RATE] for a, _ in ok], [b[YAW_RATE] for _, b in ok], "o", ms=4,
                    color=f"C{int(r['seed'])}", label=f"seed {r['seed']}")
            ax.plot([a[YAW_RATE] for a, _ in bad], [b[YAW_RATE] for _, b in bad], "x", ms=6,
                    color="red", label="crashed (either)" if bad else None)
        lo, hi = ax.get_xlim()
        lo, hi = min(lo, ax.get_ylim()[0]), max(hi, ax.get_ylim()[1])
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.8, label="y = x")
        ax.set(xlim=(lo, hi), ylim=(lo, hi))
        ax.set_title(f"{key[0]}, {key[1]}: {name.replace('_', ' ')}", fontsize=9)
        ax.set_xlabel("teacher yaw (deg/s)", fontsize=9)
        ax.set_ylabel("student yaw (deg/s)", fontsize=9)
        ax.grid(alpha=0.3)
    legend: dict[str, Any] = {}
    for ax in axes.flat[:len(keys)]:
        for hh, ll in zip(*ax.get_legend_handles_labels(), strict=True):
            legend.setdefault(ll, hh)
    fig.legend(list(legend.values()), list(legend), loc="outside lower center", ncol=6,
               fontsize=9, frameon=False)
    return _save(fig, path)


def plot_traces(key: tuple[str, str], r: dict[str, Any], path: Path) -> Path:
    tr = r["traces"]
    teacher = flights(r, "teacher")
    dt = max(float(f["flight_time_s"]) for f in teacher) / int(r["max_steps"])
    student = largest([r]) or next(c for c in tr if c != "teacher")
    fig, axes = plt.subplots(1, 3, figsize=(10.5, 3.6), layout="constrained",
                             gridspec_kw={"width_ratios": [1.3, 1, 1]})
    ax = axes[0]
    sizes = list(dict.fromkeys(parse_controller(c)[1] for c in tr if c != "teacher"))
    for c in ["teacher"] + [c for c in controllers([r]) if c in tr and c != "teacher"
                            and parse_controller(c)[0] == "dagger"]:
        psi = np.asarray(tr[c]["psi_deg"])
        _, size, int8 = parse_controller(c)
        ax.plot(np.arange(len(psi)) * TRACE_EVERY * dt, psi, lw=2.0 if c == "teacher" else 1,
                color="k" if c == "teacher" else f"C{sizes.index(size)}",
                ls=":" if int8 else "-", label="yaw: " + c.replace("_", " "))
    ax.set_xlabel("time (s)", fontsize=9)
    ax.set_ylabel("yaw psi - psi_0 (deg)", fontsize=9)
    ax.set_title("yaw, held-out robot 0", fontsize=9)
    ax.grid(alpha=0.3)
    for a, c in zip(axes[1:], ("teacher", student), strict=True):
        f = np.asarray(tr[c]["forces_mN"])
        for k in range(f.shape[1]):
            a.step(np.arange(len(f)) * dt, f[:, k], where="post", lw=1, color=f"C{k + 4}",
                   label=f"force: thruster {k + 1}")
        a.set_title(f"forces, {c.replace('_', ' ')}", fontsize=9)
        a.set_xlabel("time (s)", fontsize=9)
        a.set_ylabel("force (mN)", fontsize=9)
        a.grid(alpha=0.3)
    axes[2].sharey(axes[1])
    h0, l0 = axes[0].get_legend_handles_labels()
    h1, l1 = axes[1].get_legend_handles_labels()
    fig.legend(h0 + h1, l0 + l1, loc="outside lower center", ncol=5, fontsize=8,
               frameon=False)
    fig.suptitle(f"{key[0]}, {key[1]}, seed {r['seed']}", fontsize=10)
    return _save(fig, path)


__all__ = ["largest", "plot_curves", "plot_robots", "plot_traces"]
