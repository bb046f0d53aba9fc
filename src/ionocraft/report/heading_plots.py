"""The figure of the commanded-heading section (:mod:`ionocraft.report.heading_section`):
heading against time per preset (columns: ``paper``, ``physical``) and task (rows: the
90 deg step, the ramp), from the units' heading traces and the fastest-turn units."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.heading.commands import HeadingCommand
from ionocraft.heading.metrics import TOLERANCE_DEG
from ionocraft.report.heading_section import FASTEST, Groups
from ionocraft.report.plots import plt, save_figure

PANELS = (("step", {"paper": "heading_step90_L20", "physical": "heading_physical_step90_L20"}),
          ("ramp", {"paper": "heading_ramp_L20", "physical": "heading_physical_ramp_L20"}))
"""Rows of the figure: (task, the run drawn per preset)."""
FASTEST_WINDOW_DEG = 20.0
COLORS = {"command": "black", "learned": "tab:blue", "oracle": "tab:orange",
          "fastest": "tab:green", "limit": "tab:green"}


def trace_unit(groups: Groups, name: str) -> dict[str, Any] | None:
    """The heading traces drawn for run ``name``: seed 0 nominal if run, else the first
    unit with traces."""
    cands = [(cond, key, r) for (n, cond), rs in groups.items() if n == name
             for key, r in rs if r.get("heading_traces", {}).get("mpc")]
    cands.sort(key=lambda c: (c[0] != "nominal", not c[1].endswith("seed0")))
    return cands[0][2]["heading_traces"] if cands else None


def _fastest(res: dict[str, dict[str, Any]], preset: str) -> dict[str, Any] | None:
    return res.get(f"{FASTEST}{preset}/L{FASTEST_WINDOW_DEG:g}")


def _lines(ax: Any, tr: dict[str, Any], kind: str) -> None:
    dt = float(tr["dt_s"])
    for i, psi in enumerate(tr.get(kind) or []):
        y = np.array([np.nan if v is None else float(v) for v in psi])
        ax.plot(np.arange(len(y)) * dt, y, color=COLORS["learned" if kind == "mpc" else kind],
                lw=1.0, alpha=0.85, label=None if i else kind)


def step_span(tr: dict[str, Any], cmd: HeadingCommand, full_s: float) -> float:
    """The time axis of a step's panel (s): twice the latest first arrival within 5 deg of
    the drawn flights (at least 2 s, at most the flight)."""
    dt, last = float(tr["dt_s"]), 0.0
    for kind in ("mpc", "oracle"):
        for psi in tr.get(kind) or []:
            y = np.array([np.nan if v is None else float(v) for v in psi])
            err = np.abs(y - cmd.at_deg(np.arange(len(y)) * dt))
            k = np.flatnonzero(err <= TOLERANCE_DEG)
            last = max(last, k[0] * dt if k.size else full_s)
    return float(min(full_s, max(2.0, 2.0 * last)))


def _panel(ax: Any, task: str, preset: str, name: str, groups: Groups,
           res: dict[str, dict[str, Any]]) -> None:
    tr = trace_unit(groups, name)
    fast = _fastest(res, preset)
    ax.set_title(f"{preset}: {task} ({name})" if tr else f"{preset}: {task}", fontsize=10)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("heading psi (deg)")
    ax.grid(alpha=0.3)
    if tr is None:
        ax.text(0.5, 0.5, f"{name}: not run", ha="center", va="center",
                transform=ax.transAxes, color="0.4")
        return
    cmd = HeadingCommand.parse(str(tr["command"]))
    n = max(len(p) for k in ("mpc", "oracle") for p in (tr.get(k) or [[]]))
    t = np.arange(max(n, 2)) * float(tr["dt_s"])
    ref = cmd.at_deg(t)
    ax.fill_between(t, ref - TOLERANCE_DEG, ref + TOLERANCE_DEG, color="0.85", lw=0,
                    zorder=0)
    ax.plot(t, ref, color=COLORS["command"], ls="--", lw=1.4, zorder=5)
    _lines(ax, tr, "mpc")
    _lines(ax, tr, "oracle")
    if cmd.kind == "step":
        span = step_span(tr, cmd, float(t[-1]))
        ax.set_xlim(-0.02 * span, span)
    if fast is None:
        return
    if cmd.kind == "step":
        turn = next((x for x in fast.get("turns", []) if x.get("trace_deg")
                     and abs(x["turn_deg"] - abs(cmd.amplitude_deg)) < 1e-9), None)
        if turn is not None:
            y = np.sign(cmd.amplitude_deg or 1.0) * np.asarray(turn["trace_deg"], float)
            ax.plot(cmd.start_s + np.arange(len(y)) * float(turn["trace_dt_s"]), y,
                    color=COLORS["fastest"], lw=2.2, zorder=4)
    elif cmd.kind == "ramp" and fast.get("limit_deg_s"):
        ax.plot(t, np.sign(cmd.amplitude_deg or 1.0) * float(fast["limit_deg_s"])
                * np.maximum(0.0, t - cmd.start_s), color=COLORS["limit"], ls=":", lw=1.6)
        top = max(float(np.nanmax(np.abs(ref))), 1.0) * 1.6
        ax.set_ylim(-0.3 * top, top) if cmd.amplitude_deg >= 0 else ax.set_ylim(-top,
                                                                                0.3 * top)


def plot_heading_vs_time(groups: Groups, res: dict[str, dict[str, Any]],
                         path: Path) -> Path | None:
    """The figure (module doc), or None when no unit has heading traces or fastest turns."""
    has = any(trace_unit(groups, n) for _, runs in PANELS for n in runs.values())
    if not has and not any(k.startswith(FASTEST) for k in res):
        return None
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(2, 2, figsize=(10, 7.2), squeeze=False, layout="constrained")
    for row, (task, runs) in enumerate(PANELS):
        for col, preset in enumerate(("paper", "physical")):
            _panel(axes[row, col], task, preset, runs[preset], groups, res)
    handles = [Line2D([], [], color=COLORS["command"], ls="--", label="command psi*(t)"),
               Line2D([], [], color=COLORS["learned"], label="learned (last trial)"),
               Line2D([], [], color=COLORS["oracle"], label="exact model (oracle)"),
               Line2D([], [], color=COLORS["fastest"], lw=2.2,
                      label=f"fastest turn, {FASTEST_WINDOW_DEG:g} deg window, noise-free"),
               Line2D([], [], color=COLORS["limit"], ls=":",
                      label=f"yaw limit, {FASTEST_WINDOW_DEG:g} deg window")]
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=10,
               frameon=False)
    return save_figure(fig, path, dpi=130)


__all__ = ["PANELS", "plot_heading_vs_time", "step_span", "trace_unit"]
