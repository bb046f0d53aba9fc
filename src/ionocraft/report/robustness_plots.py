"""The figure of the robustness section (:mod:`ionocraft.report.robustness_section`): per
preset, one column per effect; top row each controller's yaw as a share of its own on the
robot without effects, bottom row its crash rate, against the effect's strength."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ionocraft.report.plots import plt, save_figure
from ionocraft.report.robustness_section import KEEP, LABELS, STRENGTH_ORDER, crash_rate

STYLE = {"black_box": ("tab:blue", "o", "-"), "grey_box": ("tab:cyan", "s", "-"),
         "tracking": ("tab:green", "^", "-"), "black_box/oracle": ("tab:gray", "o", ":"),
         "tracking/oracle": ("tab:olive", "^", ":"), "stabilised": ("tab:red", "D", "--"),
         "student": ("tab:purple", "v", "--")}
"""(colour, marker, line style) per line: learned solid, exact-model dotted, nominal-robot
designs dashed."""


def plot_robustness(rows: list[dict[str, Any]], preset: str, path: Path) -> Path | None:
    """The figure for ``preset`` (module doc), or None without any effect's rows."""
    sel = [r for r in rows if r["preset"] == preset]
    effects = [e for e in dict.fromkeys(r["effect"] for r in sel) if e != "none"]
    if not effects:
        return None
    lines = [ln for ln in LABELS if any(r["line"] == ln for r in sel)]
    width = max(8.0, 2.6 * len(effects) + 1.0)
    fig, axes = plt.subplots(2, len(effects), figsize=(width, 6.2),
                             sharex=True, sharey="row", squeeze=False, layout="constrained")
    for col, effect in enumerate(effects):
        top, bottom = axes[0, col], axes[1, col]
        for line in lines:
            pts = sorted(((STRENGTH_ORDER.index(r["strength"]), r) for r in sel
                          if r["line"] == line and r["effect"] in (effect, "none")
                          and r["strength"] in STRENGTH_ORDER), key=lambda p: p[0])
            if len(pts) < 2:
                continue
            color, marker, ls = STYLE.get(line, ("black", "x", "-"))
            xs = [x for x, _ in pts]
            top.plot(xs, [100 * (1.0 if r["strength"] == "none" else r["yaw_share"])
                          for _, r in pts], color=color, marker=marker, ls=ls, lw=1.4)
            bottom.plot(xs, [100 * crash_rate(r["crashes"], r["flights"]) for _, r in pts],
                        color=color, marker=marker, ls=ls, lw=1.4)
        top.axhline(100 * KEEP, color="black", lw=0.8, ls=(0, (1, 3)))
        top.set_title(effect, fontsize=11)
        bottom.set_xticks(range(len(STRENGTH_ORDER)), STRENGTH_ORDER)
        bottom.set_ylim(-5, 105)
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=9)
    axes[0, 0].set_ylabel("yaw, % of nominal robot's", fontsize=10)
    axes[1, 0].set_ylabel("crashed (%)", fontsize=10)
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=STYLE.get(ln, ("black", "x", "-"))[0],
                      marker=STYLE.get(ln, ("black", "x", "-"))[1],
                      ls=STYLE.get(ln, ("black", "x", "-"))[2], label=LABELS[ln])
               for ln in lines]
    handles.append(Line2D([], [], color="black", lw=0.8, ls=(0, (1, 3)),
                          label=f"target: {100 * KEEP:.0f} % (learned, mid)"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4 if width >= 12 else 2,
               fontsize=10,
               frameon=False)
    return save_figure(fig, path, dpi=120)


__all__ = ["STYLE", "plot_robustness"]
