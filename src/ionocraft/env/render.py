"""Drawing of one robot for ``IonocraftEnv.render``: body-axis triad and attitude traces.

Matplotlib is imported only when a frame is drawn; :func:`_display_available` tells whether a
window can be opened at all.
"""

from __future__ import annotations

import math
import os
import sys
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.params import PHI, PSI, THETA

RENDER_MODES = ("human", "rgb_array")


def _display_available() -> bool:
    """Whether a GUI window can be opened (X11/Wayland on Linux and BSD; assumed elsewhere)."""
    if sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


_NON_INTERACTIVE_BACKENDS = {"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"}


def _rotation(psi: float, theta: float, phi: float) -> NDArray[np.float64]:
    """Q_B/I = R_z(psi) R_y(theta) R_x(phi) (body -> inertial), (3, 3); as in dynamics."""
    cps, sps = math.cos(psi), math.sin(psi)
    cth, sth = math.cos(theta), math.sin(theta)
    cph, sph = math.cos(phi), math.sin(phi)
    return np.array([
        [cth * cps, cps * sth * sph - cph * sps, sph * sps + cph * cps * sth],
        [cth * sps, cph * cps + sth * sph * sps, cph * sth * sps - cps * sph],
        [-sth, cth * sph, cth * cph],
    ])


def _wrap_deg(deg: Any) -> NDArray[np.float64]:
    """Angles (deg) wrapped into [-180, 180)."""
    return (np.asarray(deg, dtype=float) + 180.0) % 360.0 - 180.0


class _AttitudeView:
    """Matplotlib drawing of one robot's attitude: a body-axis triad and angle traces.

    Left: the body axes x_b, y_b, z_b (z_b = thrust) and the four-thruster plate, rotated by
    the current attitude and drawn in a fixed orthographic projection (azimuth 35 deg,
    elevation 20 deg) over the dashed world axes X, Y, Z (Z up). Right: roll phi and pitch
    theta (deg, wrapped into [-180, 180)) with the +-crash-angle lines, and yaw psi (deg,
    unwrapped: the task is to spin), over the last
    ``window_s`` seconds. The figure is made once and its artists updated per frame.
    """

    SIZE_IN = (6.4, 3.2)
    DPI = 100  # 640 x 320 px
    AZIMUTH_RAD = math.radians(35.0)
    ELEVATION_RAD = math.radians(20.0)

    def __init__(self, crash_angle_rad: float, window_s: float, human: bool) -> None:
        if human:
            import matplotlib.pyplot as plt

            self.fig = plt.figure(figsize=self.SIZE_IN, dpi=self.DPI)
            if self.fig.canvas.manager is not None:
                self.fig.canvas.manager.set_window_title("ionocraft")
            plt.show(block=False)
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=self.SIZE_IN, dpi=self.DPI)
            FigureCanvasAgg(self.fig)
        self.human = human
        self.window_s = window_s
        self.crash_deg = math.degrees(crash_angle_rad)
        az, el = self.AZIMUTH_RAD, self.ELEVATION_RAD
        self.projection = np.array([  # rows: screen right, screen up (orthographic)
            [-math.sin(az), math.cos(az), 0.0],
            [-math.sin(el) * math.cos(az), -math.sin(el) * math.sin(az), math.cos(el)],
        ])
        grid = self.fig.add_gridspec(2, 2, width_ratios=(1.0, 1.6), left=0.02, right=0.98,
                                     bottom=0.13, top=0.88, wspace=0.25, hspace=0.15)
        self.ax_triad = self.fig.add_subplot(grid[:, 0])
        self.ax_tilt = self.fig.add_subplot(grid[0, 1])
        self.ax_yaw = self.fig.add_subplot(grid[1, 1], sharex=self.ax_tilt)
        self._build_triad()
        self._build_traces()

    def _build_triad(self) -> None:
        ax = self.ax_triad
        ax.set_xlim(-1.3, 1.3)
        ax.set_ylim(-1.3, 1.3)
        ax.set_aspect("equal")
        ax.axis("off")
        for i, name in enumerate("XYZ"):
            end = self.projection @ np.eye(3)[i] * 1.1
            ax.plot([0, end[0]], [0, end[1]], ls="--", lw=0.8, color="0.6")
            ax.text(1.08 * end[0], 1.08 * end[1], name, color="0.5", ha="center", va="center",
                    fontsize=8)
        from matplotlib.patches import Polygon

        self.plate = Polygon(np.zeros((4, 2)), closed=True, fc="0.75", ec="0.3", alpha=0.6)
        ax.add_patch(self.plate)
        self.body_lines = []
        self.body_labels = []
        for color, name in zip(("tab:red", "tab:green", "tab:blue"), ("x_b", "y_b", "z_b"),
                               strict=True):
            (line,) = ax.plot([], [], lw=2.2, color=color, solid_capstyle="round")
            self.body_lines.append(line)
            self.body_labels.append(ax.text(0, 0, name, color=color, ha="center",
                                            va="center", fontsize=9))
        self.title = ax.set_title("", fontsize=8, loc="left")

    def _build_traces(self) -> None:
        ax = self.ax_tilt
        (self.roll_line,) = ax.plot([], [], lw=1.2, color="tab:orange", label="roll phi")
        (self.pitch_line,) = ax.plot([], [], lw=1.2, color="tab:purple", label="pitch theta")
        if math.isfinite(self.crash_deg):
            for sign, label in ((1, f"crash +-{self.crash_deg:g}"), (-1, None)):
                ax.axhline(sign * self.crash_deg, ls="--", lw=0.9, color="tab:red",
                           label=label)
        ax.set_ylabel("roll, pitch (deg)", fontsize=8)
        ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=7, ncol=3,
                  frameon=False, borderaxespad=0.1)
        ax.tick_params(labelsize=7, labelbottom=False)
        ax.grid(alpha=0.3)
        (self.yaw_line,) = self.ax_yaw.plot([], [], lw=1.2, color="tab:blue")
        self.ax_yaw.set_ylabel("yaw psi (deg)", fontsize=8)
        self.ax_yaw.set_xlabel("t (s)", fontsize=8)
        self.ax_yaw.tick_params(labelsize=7)
        self.ax_yaw.grid(alpha=0.3)

    def update(self, t_s: float, state: NDArray[np.float64], trace: NDArray[np.float64]) -> None:
        """Redraw for ``state`` (12,) at time ``t_s``; ``trace`` (k, 4): t (s), psi, theta, phi
        (rad)."""
        psi, theta, phi = (float(state[PSI]), float(state[THETA]), float(state[PHI]))
        rot = self.projection @ _rotation(psi, theta, phi)  # (2, 3): body axes on the screen
        for i in range(3):
            self.body_lines[i].set_data([0.0, rot[0, i]], [0.0, rot[1, i]])
            self.body_labels[i].set_position(tuple(rot[:, i] * 1.15))
        corners = 0.55 * np.array([[1, -1, 0], [1, 1, 0], [-1, 1, 0], [-1, -1, 0]], float)
        self.plate.set_xy(corners @ rot.T)  # thrusters 1..4 at (+-l, -+l) in the body frame
        theta_deg, phi_deg = _wrap_deg(np.degrees([theta, phi]))
        self.title.set_text(f"t = {t_s:.2f} s\nyaw {math.degrees(psi):.1f}, pitch "
                            f"{theta_deg:.1f}, roll {phi_deg:.1f} deg")
        t = trace[:, 0]
        deg = np.degrees(trace[:, 1:])
        deg[:, 1:] = _wrap_deg(deg[:, 1:])  # roll and pitch in [-180, 180); yaw unwrapped
        self.yaw_line.set_data(t, deg[:, 0])
        self.pitch_line.set_data(t, deg[:, 1])
        self.roll_line.set_data(t, deg[:, 2])
        t_hi = max(t_s, self.window_s)
        self.ax_tilt.set_xlim(t_hi - self.window_s, t_hi)
        tilt = float(np.abs(deg[:, 1:]).max()) if len(t) else 0.0
        crash = self.crash_deg if math.isfinite(self.crash_deg) else 10.0
        lim = min(180.0, max(4.0 / 3.0 * crash, 1.05 * tilt))
        self.ax_tilt.set_ylim(-lim, lim)
        lo, hi = (float(deg[:, 0].min()), float(deg[:, 0].max())) if len(t) else (0.0, 0.0)
        pad = max(10.0, 0.1 * (hi - lo))
        self.ax_yaw.set_ylim(lo - pad, hi + pad)

    def rgb(self) -> NDArray[np.uint8]:
        """The current frame as an (H, W, 3) uint8 array."""
        self.fig.canvas.draw()
        buffer = self.fig.canvas.buffer_rgba()  # type: ignore[attr-defined]
        return np.asarray(buffer)[..., :3].copy()

    def show(self) -> None:
        """Push the current frame to the window (human mode)."""
        import matplotlib.pyplot as plt

        if not plt.fignum_exists(self.fig.number):  # type: ignore[attr-defined]
            return  # the user closed the window: keep simulating, stop drawing
        self.fig.canvas.draw_idle()
        self.fig.canvas.flush_events()

    def close(self) -> None:
        if self.human:
            import matplotlib.pyplot as plt

            plt.close(self.fig)  # type: ignore[arg-type]
        else:
            self.fig.clear()

