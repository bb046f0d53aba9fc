"""The yaw limit's flights: the noise-free verification of a pattern and its robustness under
noise, both through the one rollout engine (:func:`ionocraft.rollout.rollout`).

Verification (:func:`fly_schedule`): the schedule flown from rest in ``BatchSimulator`` with zero
noise; every reported rate is |psi_end - psi_0| / T (deg/s, T = steps x control_dt s). The
attitude between control steps comes from replaying the same Numba kernel one substep at a
time. Robustness (:func:`robustness`): R flights under the preset's state noise with
:class:`~ionocraft.control.periodic.PeriodicPatternController` (PD on roll and pitch around
the nominal trajectory), and the noise-only null (hover forces, zero reference). Flight k
draws its noise from its own stream (:func:`ionocraft.seeding.flight_rngs`: a function of
the seed and k), the same stream for the tracked flight and its null, so a flight's
numbers do not depend on how many fly. A flight ends at |theta| or |phi| >
``max_attitude_rad`` (:attr:`~ionocraft.rollout.StopReason.ATTITUDE`) or when it leaves the
model's domain (``SINGULAR``); both count as crashes. Method: ``docs/yaw_limit.md``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.periodic import PeriodicPattern, PeriodicPatternController
from ionocraft.params import PHI, PSI, THETA, IonocraftParams

if TYPE_CHECKING:
    from ionocraft.rollout import Rollout


class ScheduleReplay:
    """Open-loop policy for :func:`ionocraft.rollout.rollout`: at control step k every robot
    flying gets row k of ``forces`` (N_steps, 4) (N); past the end, the last row."""

    def __init__(self, forces: NDArray[np.float64]) -> None:
        self.forces = np.asarray(forces, dtype=float).reshape(-1, 4)
        self.step_count = 0

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.step_count = 0

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        k = min(self.step_count, len(self.forces) - 1)
        self.step_count += 1
        return np.repeat(self.forces[k][None], len(index), axis=0)


def fly_schedule(params: IonocraftParams, forces: NDArray[np.float64]) -> dict[str, Any]:
    """Fly a force schedule (N, 4) from rest in ``BatchSimulator`` (noise 0, one robot).

    Also integrates the same schedule one substep at a time with the simulator's kernel
    (:func:`ionocraft.sim.advance` with one substep) to see the attitude between control
    steps. Returns control-step states (N + 1, 12), substep (theta, phi) (N * substeps, 2)
    and the largest gap between the two at control steps (should be ~0). The flight has no
    attitude limit; one that leaves the model's domain raises
    :class:`~ionocraft.sim.SimulationError`.
    """
    from ionocraft.robots import RobotBatch
    from ionocraft.rollout import StopReason, rollout
    from ionocraft.sim import BatchSimulator, SimulationError, advance

    forces = np.asarray(forces, dtype=float).reshape(-1, 4)
    if not len(forces):
        return {"ctrl": np.zeros((1, 12)), "sub": np.empty((0, 2)), "substep_gap": 0.0}
    sim = BatchSimulator(params, noise_std=0.0)
    flight = rollout(ScheduleReplay(forces), sim, np.zeros((1, 12)), len(forces),
                     crash_angle_rad=math.inf)
    if flight.stop[0] != StopReason.TIME_LIMIT:
        raise SimulationError(f"the noise-free flight of the schedule left the model's domain "
                              f"at control step {int(flight.steps[0])} of {len(forces)}")
    ctrl = flight.states[0]
    packed = np.ascontiguousarray(RobotBatch.nominal(params, 1).packed)
    x = np.zeros((1, 12))
    sub = np.empty((len(forces) * params.substeps, 2))
    gap = 0.0
    lo, hi = sim.low, sim.high
    for k, f in enumerate(forces):
        u = np.ascontiguousarray(np.clip(f, lo, hi)[None])
        for j in range(params.substeps):
            advance(x, u, packed, params.dynamics_dt_s, 1, params.integrator)
            sub[k * params.substeps + j] = x[0, [THETA, PHI]]
        gap = max(gap, float(np.abs(x[0] - ctrl[k + 1]).max()))
    return {"ctrl": ctrl, "sub": sub, "substep_gap": gap}


def loop_stats(ctrl: NDArray[np.float64], sub: NDArray[np.float64], period_steps: int,
               n_sub: int, control_dt_s: float) -> dict[str, float]:
    """One period of a flight: amplitudes, phase (phi relative to theta, fundamental), yaw per
    period and the loop integrals oint phi d theta and oint tan(phi) sec(theta) d theta."""
    p = int(period_steps)
    th_c, ph_c = ctrl[:p, THETA], ctrl[:p, PHI]
    k = np.arange(p)
    e = np.exp(-2j * np.pi * k / p)
    th1, ph1 = (th_c * e).sum() * 2 / p, (ph_c * e).sum() * 2 / p
    seg = np.concatenate([ctrl[:1, [THETA, PHI]], sub[:p * n_sub]])
    th, ph = seg[:, 0], seg[:, 1]
    dth = np.diff(th)
    mid_ph = 0.5 * (ph[1:] + ph[:-1])
    mid_th = 0.5 * (th[1:] + th[:-1])
    return {"theta_amp_deg": float(np.degrees(np.abs(th).max())),
            "phi_amp_deg": float(np.degrees(np.abs(ph).max())),
            "theta_fundamental_deg": float(np.degrees(abs(th1))),
            "phi_fundamental_deg": float(np.degrees(abs(ph1))),
            "phase_deg": float(np.degrees(np.angle(ph1 / th1))) if abs(th1) > 0 else float("nan"),
            "yaw_per_period_rad": float(ctrl[p, PSI] - ctrl[0, PSI]),
            "loop_area_rad": float(np.sum(mid_ph * dth)),
            "loop_weighted_rad": float(np.sum(np.tan(mid_ph) / np.cos(mid_th) * dth)),
            "period_s": p * control_dt_s}


def feedback_frequency(params: IonocraftParams) -> float:
    """The default w_n (rad/s) of the PD tracking around a pattern: 4 on ``paper`` (its
    doubled lever arm makes the attitude slow), 40 on ``physical``."""
    return 4.0 if params.lever_arm_applied_twice else 40.0


def noisy_flights(params: IonocraftParams, ctl: PeriodicPatternController, n_flights: int,
                  seed: int, steps: int) -> Rollout:
    """``n_flights`` nominal robots flown from rest under ``ctl`` and the preset's state
    noise, flight k with the stream ``flight_rngs(seed, n)[k]``
    (:func:`ionocraft.seeding.flight_rngs`), for ``steps`` control steps or until it crashes
    (:class:`~ionocraft.rollout.StopReason` ``ATTITUDE`` or ``SINGULAR``)."""
    from ionocraft.robots import RobotBatch
    from ionocraft.rollout import GroupPolicy, rollout
    from ionocraft.seeding import flight_rngs
    from ionocraft.sim import BatchSimulator

    sim = BatchSimulator(params, RobotBatch.nominal(params, n_flights), noise_std=None,
                         rng=flight_rngs(seed, n_flights))
    return rollout(GroupPolicy([(ctl, n_flights)]), sim, np.zeros((n_flights, 12)), steps)


def flight_stats(flight: Rollout, sign: float) -> dict[str, Any]:
    """Crash rate, yaw rates |psi_end - psi_0| / T over the whole horizon T = max_steps x
    control_dt (deg/s; a crashed robot's yaw counts until it stopped), their signed mean
    (``sign``: the pattern's direction), the median largest |theta| or |phi| (deg) and the
    first crash time (s, None without one)."""
    t = flight.max_steps * flight.control_dt_s
    psi = flight.psi_end - flight.psi0
    rates = np.degrees(np.abs(psi)) / t
    crashed = flight.crashed
    alive = ~crashed
    return {"crash_rate": float(crashed.mean()),
            "yaw_deg_s_survivors": float(rates[alive].mean()) if alive.any() else float("nan"),
            "yaw_deg_s_all": float(rates.mean()),
            "signed_yaw_deg_s_all": float((np.degrees(sign * psi) / t).mean()),
            "max_attitude_deg_median": float(np.degrees(np.median(flight.max_attitude_rad))),
            "first_crash_s": (float(flight.steps[crashed].min() * flight.control_dt_s)
                              if crashed.any() else None)}


def robustness(params: IonocraftParams, pattern: PeriodicPattern, n_flights: int = 20,
               seed: int = 0, *, horizon_steps: int | None = None,
               natural_frequency_rad_s: float | None = None, damping: float = 0.7,
               force_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """The pattern under ``params.noise_std`` with PD tracking of its nominal trajectory.

    ``n_flights`` robots from rest (nominal model), flight k's noise from its own stream
    (:func:`ionocraft.seeding.flight_rngs`); a robot crashes when |theta| or |phi| exceeds
    ``params.max_attitude_rad`` at a control step, or its state leaves the model's domain,
    and its flight ends there (its yaw counts until the crash). Returns the crash rate, the
    mean |psi_end - psi_0| / T over survivors and over all robots (deg/s), its signed mean
    over all robots (positive: the nominal pattern's direction; ~0 for the null), the median
    over robots of the largest |theta| or |phi| at a control step (deg), the nominal rate,
    and the same statistics for the noise-only null (hover forces, zero reference).
    """
    n = int(horizon_steps or params.max_steps)
    if n_flights < 1:
        raise ValueError(f"n_flights must be >= 1, got {n_flights}")
    wn = natural_frequency_rad_s
    if wn is None:
        wn = feedback_frequency(params)
    forces = pattern.schedule(n)
    nominal = fly_schedule(params, forces)["ctrl"]
    t = n * params.control_dt_s
    out: dict[str, Any] = {"n_flights": int(n_flights), "natural_frequency_rad_s": wn,
                           "damping": damping, "noise_std": params.noise_std,
                           "nominal_deg_s": float(np.degrees(abs(nominal[-1, PSI]) / t))}
    sign = 1.0 if nominal[-1, PSI] >= 0 else -1.0  # the pattern's direction
    hover = np.full((1, 4), params.hover_force_N)
    for name, ff, ref in (("tracked", forces, nominal), ("null", hover, None)):
        ctl = PeriodicPatternController(ff, ref, params, natural_frequency_rad_s=wn,
                                        damping=damping, force_range=force_range)
        out[name] = flight_stats(noisy_flights(params, ctl, int(n_flights), seed, n), sign)
    out["kept_fraction"] = (out["tracked"]["yaw_deg_s_survivors"] / out["nominal_deg_s"]
                            if out["nominal_deg_s"] > 0 else float("nan"))
    return out


__all__ = ["ScheduleReplay", "feedback_frequency", "flight_stats", "fly_schedule", "loop_stats",
           "noisy_flights", "robustness"]
