"""Periodic force patterns (the yaw limit's gait) and a tracking feedback around them.

A :class:`PeriodicPattern` is an open-loop force schedule: ``startup_N`` (S control steps
from rest) followed by ``period_N`` (P control steps) repeated. It is what
:func:`ionocraft.control.yaw_limit.yaw_limit` finds and verifies.

:class:`PeriodicPatternController` flies such a schedule with a PD loop on roll and pitch
around the pattern's *nominal* attitude trajectory (the noise-free flight of the pattern):

    alpha_x = -(w_n^2 (phi - phi_ref)   + 2 zeta w_n (omega_x - omega_x,ref))   (rad/s^2)
    alpha_y = -(w_n^2 (theta - theta_ref) + 2 zeta w_n (omega_y - omega_y,ref))
    u = clip(u_pattern + torque_to_forces(I_xx alpha_x, I_yy alpha_y, a), lo, hi)

(the minimum-norm mixing inverse of :mod:`ionocraft.control.stabilised`, nominal inertia).
Yaw is not fed back: it comes from the pattern. With no reference the loop holds zero roll
and pitch (with ``bracket=False``-like use: ``forces`` all at hover gives the noise-only null).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft.control.stabilised import torque_to_forces
from ionocraft.params import OMEGA_X, OMEGA_Y, PHI, THETA, IonocraftParams


def orbit_phase(x: NDArray[np.float64], loop: NDArray[np.float64], period_s: float) -> (
    NDArray[np.int64]
):
    """Per state (n, 12), the step k of one period of a reference loop (P, 12) nearest to it:

        k = argmin_k (theta - theta_k)^2 + (phi - phi_k)^2
                     + ((omega_x - omega_x,k)^2 + (omega_y - omega_y,k)^2) / Omega^2

    (rad^2), Omega = 2 pi / period_s (rad/s) weighing the rates like the angles of a round
    loop. The phase of the loop that the state itself is at: a tracking law using it is a
    feedback law of the state alone (no clock)."""
    cols = [THETA, PHI, OMEGA_X, OMEGA_Y]
    w = np.array([1.0, 1.0, (period_s / (2 * np.pi)) ** 2, (period_s / (2 * np.pi)) ** 2])
    d = x[:, None, cols] - loop[None, :, cols]
    return np.argmin(np.einsum("nkc,c->nk", d * d, w), axis=1).astype(np.int64)


def attitude_pd(x: NDArray[np.float64], ref: NDArray[np.float64], wn: float,
                zeta: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The PD law above: commanded roll and pitch angular accelerations (rad/s^2), each (B,),
    for states x (B, 12) around one reference state ref (12,) or one per state (B, 12)."""
    alpha_x = -(wn * wn * (x[:, PHI] - ref[..., PHI])
                + 2 * zeta * wn * (x[:, OMEGA_X] - ref[..., OMEGA_X]))
    alpha_y = -(wn * wn * (x[:, THETA] - ref[..., THETA])
                + 2 * zeta * wn * (x[:, OMEGA_Y] - ref[..., OMEGA_Y]))
    return alpha_x, alpha_y


@dataclass(frozen=True, eq=False)
class PeriodicPattern:
    """Start-up forces (S, 4) then one period (P, 4) repeated; forces in N per thruster."""

    startup_N: NDArray[np.float64]
    period_N: NDArray[np.float64]
    control_dt_s: float

    def __post_init__(self) -> None:
        s = np.asarray(self.startup_N, dtype=float).reshape(-1, 4)
        p = np.asarray(self.period_N, dtype=float).reshape(-1, 4)
        if len(p) < 1:
            raise ValueError("a periodic pattern needs at least one step in its period")
        if not (np.isfinite(s).all() and np.isfinite(p).all()):
            raise ValueError("pattern forces must be finite")
        object.__setattr__(self, "startup_N", s)
        object.__setattr__(self, "period_N", p)

    @property
    def period_steps(self) -> int:
        return int(len(self.period_N))

    @property
    def startup_steps(self) -> int:
        return int(len(self.startup_N))

    @property
    def period_s(self) -> float:
        return self.period_steps * self.control_dt_s

    def schedule(self, n_steps: int) -> NDArray[np.float64]:
        """Forces (n_steps, 4): the start-up, then the period repeated (truncated)."""
        n = int(n_steps)
        reps = max(0, -(-(n - self.startup_steps) // self.period_steps))
        full = np.concatenate([self.startup_N, np.tile(self.period_N, (reps, 1))])
        return full[:n].copy()

    def to_dict(self) -> dict[str, Any]:
        return {"startup_N": self.startup_N.tolist(), "period_N": self.period_N.tolist(),
                "control_dt_s": self.control_dt_s}


class PeriodicPatternController:
    """Feed-forward force schedule plus PD on roll/pitch around a reference trajectory.

    Args:
        forces: feed-forward forces (N_steps, 4) in N (e.g. ``PeriodicPattern.schedule``).
        reference: reference states (N_steps (+1), 12) at the start of each control step (the
            noise-free flight of ``forces``); ``None`` tracks zero roll, pitch and rates.
        params: model the feedback is designed on (torque arm, nominal I_xx, I_yy).
        natural_frequency_rad_s, damping: w_n and zeta of the attitude loop.
        force_range: (lo, hi) N per thruster the output is clipped to (default
            ``params.planner_force_range_N``).

    Past the end of ``forces`` the last step's forces and reference are held.
    """

    def __init__(self, forces: ArrayLike, reference: ArrayLike | None, params: IonocraftParams,
                 *, natural_frequency_rad_s: float = 4.0, damping: float = 0.7,
                 force_range: tuple[float, float] | None = None) -> None:
        self.forces = np.asarray(forces, dtype=float).reshape(-1, 4)
        if len(self.forces) < 1 or not np.isfinite(self.forces).all():
            raise ValueError("forces must be a non-empty finite (N, 4) array")
        self.reference = (None if reference is None
                          else np.asarray(reference, dtype=float).reshape(-1, 12))
        if not (natural_frequency_rad_s >= 0 and damping >= 0):
            raise ValueError("natural_frequency_rad_s and damping must be >= 0")
        self.params = params
        self.natural_frequency_rad_s = float(natural_frequency_rad_s)
        self.damping = float(damping)
        lo, hi = params.planner_force_range_N if force_range is None else force_range
        self.low, self.high = float(lo), float(hi)
        self._ixx = float(params.inertia[0, 0])
        self._iyy = float(params.inertia[1, 1])
        self.step_count = 0

    def reset(self) -> None:
        self.step_count = 0

    def act(self, states: ArrayLike) -> NDArray[np.float64]:
        """Forces (B, 4) in N for measured states (B, 12); advances one control step."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        k = min(self.step_count, len(self.forces) - 1)
        ref = np.zeros(12)
        if self.reference is not None:
            ref = self.reference[min(self.step_count, len(self.reference) - 1)]
        alpha_x, alpha_y = attitude_pd(x, ref, self.natural_frequency_rad_s, self.damping)
        d_f = torque_to_forces(self._ixx * alpha_x, self._iyy * alpha_y, self.params.torque_arm_m)
        self.step_count += 1
        return np.clip(self.forces[k][None] + d_f, self.low, self.high)
