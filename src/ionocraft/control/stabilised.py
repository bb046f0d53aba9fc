"""Lie-bracket yaw controller with an attitude feedback loop (stabilised variant).

The open-loop bracket (:class:`~ionocraft.control.lie_bracket.LieBracketController`) holds
torques, so each cycle leaves a net drift in roll and pitch and the robot reaches the 45 deg
stop within seconds (paper Table II). The paper notes that a secondary attitude controller
is needed in practice. Here the bracket primitives are the feed-forward and a PD loop on
roll and pitch is added on top:

    alpha_x = -(w_n^2 phi   + 2 zeta w_n omega_x)      (rad/s^2, desired extra angular
    alpha_y = -(w_n^2 theta + 2 zeta w_n omega_y)       acceleration about body x, y)
    tau_x = I_xx alpha_x,  tau_y = I_yy alpha_y         (N m, nominal inertia of ``params``)

mapped to thruster forces with the minimum-norm inverse of the mixing matrix
(tau_x = a (-F1 + F2 + F3 - F4), tau_y = a (-F1 - F2 + F3 + F4), a = torque arm):

    dF = (tau_x [-1, 1, 1, -1] + tau_y [-1, -1, 1, 1]) / (4 a)      (collective thrust and
                                                                    tau_z unchanged)

and u = clip(u_bracket + dF, 0, F_max). The loop uses the robot's measured state (with
noise, if the simulator adds it) and the *nominal* inertia, so inertia variation is a model
error to the controller, as on hardware. Yaw is not fed back: it comes only from the
bracket.

What it does (``paper`` preset, published primitives, w_n = 4 rad/s, zeta = 0.7): with the
drift removed, the sustained yaw rate is the bracket's own, which grows as eps^3 (per cycle
the (theta, phi) loop area scales as (alpha eps^2)^2, over a period 4 eps): 1.1 deg/s at
eps = 0.08 s, 8.1 deg/s at 0.16 s, 15.0 deg/s at 0.2 s (nominal robot, no noise), for the
full 10 s without a crash and within 24 deg of attitude; with +-15 % inertia variation and
random initial attitude 1.4, 10.2 and 18.6 deg/s, no crash in 100 robots. The open-loop
Table II rates are larger at small eps because they include the drift itself (yaw picked up
while the robot tips over), which cannot be sustained.

The gains are preset-specific: the ``physical`` preset's torques are 141x larger, and the
default w_n = 4 rad/s does not hold it; w_n = 40 rad/s with the ``text`` primitives does
(no crash for eps = 0.01 .. 0.04 s).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.lie_bracket import DEFAULT_ORDER, DEFAULT_PHASE, LieBracketController
from ionocraft.params import OMEGA_X, OMEGA_Y, PAPER, PHI, THETA, IonocraftParams

SIGN_X = np.array([-1.0, 1.0, 1.0, -1.0])
"""tau_x row of the mixing matrix divided by the torque arm."""
SIGN_Y = np.array([-1.0, -1.0, 1.0, 1.0])
"""tau_y row of the mixing matrix divided by the torque arm."""


def torque_to_forces(tau_x: NDArray[np.float64], tau_y: NDArray[np.float64],
                     torque_arm_m: float) -> NDArray[np.float64]:
    """Minimum-norm force change (B, 4) (N) that makes torques (tau_x, tau_y) (N m), (B,).

    Adds no collective thrust and no tau_z (the rows are orthogonal, each of norm 2).
    """
    tx = np.asarray(tau_x, dtype=float)[:, None]
    ty = np.asarray(tau_y, dtype=float)[:, None]
    return (tx * SIGN_X + ty * SIGN_Y) / (4.0 * torque_arm_m)


class StabilisedLieBracketController:
    """Bracket cycle (feed-forward) plus PD attitude feedback on roll and pitch.

    Args:
        eps_s, primitive_set, order, phase: as :class:`LieBracketController`.
        params: model the feedback is designed on (torque arm, nominal I_xx, I_yy, F_max,
            control period); default the ``paper`` preset.
        natural_frequency_rad_s: w_n of the closed attitude loop (default 4 rad/s).
        damping: zeta (default 0.7).
        bracket: ``False`` leaves only the feedback (hover at the primitives' mean
            thrust) -- the null baseline for yaw measured under noise.

    Same ``reset`` / ``act`` / ``sequence`` shape as the open-loop controller.
    """

    def __init__(self, eps_s: float = 0.08,
                 primitive_set: str | Mapping[str, Sequence[float]] = "published",
                 order: Sequence[str] = DEFAULT_ORDER, phase: int = DEFAULT_PHASE, *,
                 params: IonocraftParams = PAPER, natural_frequency_rad_s: float = 4.0,
                 damping: float = 0.7, bracket: bool = True) -> None:
        if not natural_frequency_rad_s >= 0 or not damping >= 0:
            raise ValueError("natural_frequency_rad_s and damping must be >= 0")
        self.params = params
        self.open_loop = LieBracketController(eps_s, primitive_set, order, phase,
                                              params.control_dt_s)
        self.natural_frequency_rad_s = float(natural_frequency_rad_s)
        self.damping = float(damping)
        self.bracket = bool(bracket)
        f = np.array([self.open_loop.primitives[n] for n in self.open_loop.order])
        self._hover = np.full(4, f.sum(axis=1).mean() / 4.0)
        self._ixx = float(params.inertia[0, 0])
        self._iyy = float(params.inertia[1, 1])

    @property
    def eps_s(self) -> float:
        return self.open_loop.eps_s

    @property
    def step_count(self) -> int:
        return self.open_loop.step_count

    def reset(self) -> None:
        """Back to step 0."""
        self.open_loop.reset()

    def sequence(self, n_steps: int) -> list[str]:
        """Feed-forward primitive names for the first ``n_steps`` steps."""
        return self.open_loop.sequence(n_steps)

    def feedback_forces(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """PD force correction (B, 4) (N) for states (B, 12)."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        wn, z = self.natural_frequency_rad_s, self.damping
        alpha_x = -(wn * wn * x[:, PHI] + 2.0 * z * wn * x[:, OMEGA_X])
        alpha_y = -(wn * wn * x[:, THETA] + 2.0 * z * wn * x[:, OMEGA_Y])
        return torque_to_forces(self._ixx * alpha_x, self._iyy * alpha_y,
                                self.params.torque_arm_m)

    def act(self, states: NDArray[np.float64]) -> NDArray[np.float64]:
        """Forces (B, 4) in N for states (B, 12); advances one control step."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        ff = self.open_loop.act(x)
        if not self.bracket:
            ff = np.broadcast_to(self._hover, ff.shape)
        return np.clip(ff + self.feedback_forces(x), 0.0, self.params.max_force_N)

    def __repr__(self) -> str:
        return (f"StabilisedLieBracketController(eps_s={self.eps_s}, "
                f"w_n={self.natural_frequency_rad_s}, zeta={self.damping}, "
                f"bracket={self.bracket})")
