"""Matplotlib figures. Every function takes data (arrays or loaded tables) and a path.

Also small helpers other figure modules share: :func:`integer_ticks` (trial axes),
:data:`CRASH_LIMIT_DEG` (the |pitch|, |roll| limit drawn on Euler-angle plots),
:func:`note_if_sparse` (a visible note on a panel with fewer than two data points) and
:func:`save_figure`, which every figure goes through: it writes the PNG with what a reader
of the page needs checked in its text chunks (:data:`META_LEGEND_PX`, :data:`META_POINTS`,
:data:`META_PERCENT`, :data:`META_NOTE`; the browser test of the report reads them).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.text import Text  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

# Paper's colours: roll blue, pitch orange, yaw green.
COLORS = {"roll": (0.0, 0.0, 200 / 255), "pitch": (200 / 255, 130 / 255, 0.0),
          "yaw": (10 / 255, 200 / 255, 20 / 255)}
CRASH_LIMIT_DEG = 45.0
"""A flight ends when |pitch| or |roll| exceeds this (``IonocraftParams.max_attitude_rad``)."""


META_LEGEND_PX = "ionocraft:min_legend_px"
"""PNG text key: the smallest legend font of the figure in image pixels,
``fontsize_pt * dpi / 72`` (absent: no legend). Shown at display width w of an image n pixels
wide, the legend's text is ``min_legend_px * w / n`` screen pixels tall."""
META_POINTS = "ionocraft:max_points"
"""PNG text key: the most data points any one panel draws (finite points of lines and
scatters in data coordinates, positive on a log axis; bars; images count as many)."""
META_PERCENT = "ionocraft:max_percent"
"""PNG text key: the largest ``N %`` any text of the figure shows (absent: none)."""
META_NOTE = "ionocraft:note"
"""PNG text key: the notes drawn on the figure by :func:`note_if_sparse` (absent: none)."""
NOTE_GID = "ionocraft-note"
_PERCENT = re.compile(r"(\d+(?:\.\d+)?)\s*%")


def note_if_sparse(ax: Any, what: str) -> bool:
    """Write a note across ``ax`` when it draws fewer than two data points (a single point
    or none is not a curve); True if it did. ``what`` says what is missing, e.g.
    ``"one window measured: the table has its value"``."""
    if _panel_points(ax) >= 2:
        return False
    ax.text(0.5, 0.5, f"not enough data to draw: {what}", transform=ax.transAxes,
            ha="center", va="center", fontsize=10, wrap=True, gid=NOTE_GID,
            bbox={"facecolor": "white", "edgecolor": "0.5"})
    return True


def _panel_points(ax: Any) -> int:
    """Data points one axes draws (see :data:`META_POINTS`)."""
    logx, logy = ax.get_xscale() == "log", ax.get_yscale() == "log"

    def visible(xy: Any) -> int:
        a = np.asarray(xy, dtype=float).reshape(-1, 2)
        ok = np.isfinite(a).all(axis=1)
        if logx:
            ok &= a[:, 0] > 0
        if logy:
            ok &= a[:, 1] > 0
        return int(ok.sum())

    n = 0
    for ln in ax.lines:
        if ln.get_transform() == ax.transData:
            n = max(n, visible(ln.get_xydata()))
    for c in ax.collections:
        offs = c.get_offsets()
        n = max(n, visible(offs) if len(offs) > 1 else len(c.get_paths()))
    n = max(n, len(ax.patches) - (1 if ax.patch in ax.patches else 0))
    if ax.images:
        n = max(n, 2)
    return n


def figure_checks(fig: Any) -> dict[str, str]:
    """The PNG text chunks :func:`save_figure` writes (see the ``META_*`` keys), measured
    on the drawn figure."""
    fig.canvas.draw()
    dpi = float(fig.dpi)
    legends = [lg for ax in fig.axes for lg in [ax.get_legend()] if lg is not None]
    legends += list(fig.legends)
    sizes = [t.get_fontsize() for lg in legends for t in lg.get_texts()]
    texts = [t.get_text() for t in fig.findobj(Text) if t.get_visible()]
    pct = [float(m.group(1)) for t in texts for m in _PERCENT.finditer(t)]
    notes = [t.get_text() for t in fig.findobj(Text) if t.get_gid() == NOTE_GID]
    meta = {META_POINTS: str(max((_panel_points(ax) for ax in fig.axes), default=0))}
    if sizes:
        meta[META_LEGEND_PX] = f"{min(sizes) * dpi / 72:.2f}"
    if pct:
        meta[META_PERCENT] = f"{max(pct):g}"
    if notes:
        meta[META_NOTE] = " | ".join(notes)
    return meta


def save_figure(fig: Any, path: str | Path, dpi: int = 130) -> Path:
    """Save ``fig`` as PNG at ``path`` (folders made) with :func:`figure_checks`'s text
    chunks, and close it. A figure none of whose panels draws two data points gets
    :func:`note_if_sparse`'s note on each panel (never a lone dot without a word)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.set_dpi(dpi)
    meta = figure_checks(fig)
    if int(meta[META_POINTS]) < 2 and META_NOTE not in meta:
        for ax in fig.axes:
            if ax.get_visible():
                note_if_sparse(ax, "fewer than two data points")
        meta = figure_checks(fig)
    fig.savefig(path, dpi=dpi, metadata=meta)
    plt.close(fig)
    return path


def integer_ticks(ax: Any, axis: str = "x") -> None:
    """Only whole-number ticks on ``axis`` ("x", "y" or "both"): for trial numbers."""
    loc = MaxNLocator(integer=True)
    if axis in ("x", "both"):
        ax.xaxis.set_major_locator(loc)
    if axis in ("y", "both"):
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))


def crash_limit_lines(ax: Any, limit_deg: float = CRASH_LIMIT_DEG, label: bool = True) -> None:
    """Dashed grey lines at +-``limit_deg`` (the |pitch|/|roll| crash limit)."""
    for sign in (1, -1):
        ax.axhline(sign * limit_deg, color="0.45", lw=0.9, ls="--", zorder=0,
                   label=f"crash limit $\\pm${limit_deg:g}$\\degree$"
                   if label and sign > 0 else None)


def plot_euler_angles(t_s: ArrayLike, yaw_rad: ArrayLike, pitch_rad: ArrayLike,
                      roll_rad: ArrayLike, path: str | Path, title: str = "", *,
                      limit_deg: float | None = CRASH_LIMIT_DEG) -> Path:
    """Yaw, pitch and roll (deg) against time (s), saved as PNG at ``path``.

    Dashed lines mark the +-``limit_deg`` crash limit of pitch and roll (None: none). The
    legend sits outside the axes, clear of the data.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7.6, 3.2), constrained_layout=True)
    t = np.asarray(t_s)
    ax.plot(t, np.degrees(roll_rad), color=COLORS["roll"], label="roll $\\phi$")
    ax.plot(t, np.degrees(pitch_rad), color=COLORS["pitch"], label="pitch $\\theta$")
    ax.plot(t, np.degrees(yaw_rad), color=COLORS["yaw"], label="yaw $\\psi$")
    if limit_deg is not None:
        crash_limit_lines(ax, limit_deg)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False, fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figure(fig, path, dpi=130)


def loop_area_rate(theta_rad: ArrayLike, phi_rad: ArrayLike, dt_s: float) -> float:
    """Mean signed area swept per second by (theta, phi), rad^2/s: to second order the yaw
    rate (rad/s) the loop makes (see :mod:`ionocraft.analysis.oscillation`)."""
    th = np.asarray(theta_rad, dtype=float)
    ph = np.asarray(phi_rad, dtype=float)
    if th.size < 2:
        return float("nan")
    dth, dph = np.gradient(th, dt_s), np.gradient(ph, dt_s)
    return float(0.5 * np.mean(ph * dth - th * dph))


def plot_attitude_loop(states: ArrayLike, path: str | Path, *, dt_s: float = 0.01,
                       title: str = "", seconds: float | None = None,
                       limit_deg: float | None = CRASH_LIMIT_DEG) -> Path:
    """The (theta, phi) path of one flight, coloured by time: the loop whose area makes yaw.

    Args:
        states: the flight's states (T + 1, 12) in the simulator's order (rad); rows after
            the flight's end may be NaN (they are dropped).
        path: PNG to write.
        dt_s: time between rows (s).
        title: figure title.
        seconds: only the first ``seconds`` of the flight (None: all of it).
        limit_deg: draw the crash-limit square +-``limit_deg`` when the path comes within
            60 % of it (None: never).

    The annotation gives the loop-area rate 0.5 mean(phi theta' - theta phi') in deg/s
    beside the flight's measured mean yaw rate (psi_end - psi_0) / T: the loop-area argument
    says they agree to second order in the angles (with this sign convention a clockwise
    loop in the (theta, phi) plane makes positive yaw). For a path that does not close,
    psi' ~ phi theta' = (loop-area integrand) + d(theta phi)/dt / 2, so the annotation also
    gives the open-path term 0.5 (theta phi |_end - theta phi |_0) / T.
    """
    x = np.asarray(states, dtype=float)
    if x.ndim != 2 or x.shape[1] < 6:
        raise ValueError(f"states must be (T + 1, 12), got shape {x.shape}")
    x = x[np.isfinite(x[:, 3:6]).all(axis=1)]
    if seconds is not None:
        x = x[: int(round(seconds / dt_s)) + 1]
    if len(x) < 2:
        raise ValueError("need at least two finite states to draw a loop")
    th, ph, psi = x[:, 4], x[:, 5], x[:, 3]
    t = np.arange(len(x)) * dt_s
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(4.8, 4.4), constrained_layout=True)
    pts = np.degrees(np.column_stack([th, ph]))
    from matplotlib.collections import LineCollection

    segs = np.stack([pts[:-1], pts[1:]], axis=1)
    lc = LineCollection(list(segs), cmap="viridis", linewidths=1.2)
    lc.set_array(t[:-1])
    ax.add_collection(lc)
    ax.plot(*pts[0], "o", color="k", ms=5, label="start")
    ax.plot(*pts[-1], "s", color="k", ms=5, mfc="none", label="end")
    span = max(float(np.abs(pts).max()) * 1.1, 1.0)
    if limit_deg is not None and span >= 0.6 * limit_deg:  # near the limit: show it
        span = max(span, 1.1 * limit_deg)
        sq = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1], [-1, -1]]) * limit_deg
        ax.plot(sq[:, 0], sq[:, 1], "--", color="0.45", lw=0.9,
                label=f"crash limit $\\pm${limit_deg:g}$\\degree$")
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_aspect("equal")
    ax.axhline(0, color="0.8", lw=0.6, zorder=0)
    ax.axvline(0, color="0.8", lw=0.6, zorder=0)
    ax.set_xlabel("pitch $\\theta$ (deg)")
    ax.set_ylabel("roll $\\phi$ (deg)")
    fig.colorbar(lc, ax=ax, label="time (s)", shrink=0.8)
    area = loop_area_rate(th, ph, dt_s)
    yaw = float(psi[-1] - psi[0]) / t[-1]
    open_term = 0.5 * float(th[-1] * ph[-1] - th[0] * ph[0]) / t[-1]
    ax.text(0.02, 0.02, f"loop-area rate {np.degrees(area):+.2f} deg/s\n"
                        f"open-path term {np.degrees(open_term):+.2f} deg/s\n"
                        f"mean yaw rate {np.degrees(yaw):+.2f} deg/s",
            transform=ax.transAxes, fontsize=8, va="bottom",
            bbox={"facecolor": "white", "alpha": 0.8, "edgecolor": "none"})
    ax.legend(loc="upper right", fontsize=7, frameon=False)
    if title:
        ax.set_title(title, fontsize=10)
    return save_figure(fig, path, dpi=130)
