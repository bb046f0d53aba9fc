"""Matplotlib figures. Every function takes data (arrays or loaded tables) and a path."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike  # noqa: E402

# Paper's colours: roll blue, pitch orange, yaw green.
COLORS = {"roll": (0.0, 0.0, 200 / 255), "pitch": (200 / 255, 130 / 255, 0.0),
          "yaw": (10 / 255, 200 / 255, 20 / 255)}


def plot_euler_angles(t_s: ArrayLike, yaw_rad: ArrayLike, pitch_rad: ArrayLike,
                      roll_rad: ArrayLike, path: str | Path, title: str = "") -> Path:
    """Yaw, pitch and roll (deg) against time (s), saved as PNG at ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
    t = np.asarray(t_s)
    ax.plot(t, np.degrees(roll_rad), color=COLORS["roll"], label="roll $\\phi$")
    ax.plot(t, np.degrees(pitch_rad), color=COLORS["pitch"], label="pitch $\\theta$")
    ax.plot(t, np.degrees(yaw_rad), color=COLORS["yaw"], label="yaw $\\psi$")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", frameon=False)
    if title:
        ax.set_title(title)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path
