"""The physical yardstick: the fastest heading change the robot can make inside a window.

Built on :func:`ionocraft.control.yaw_limit.yaw_limit`: its pattern is the force schedule
with the highest sustained yaw rate inside the window (start-up from rest S steps, then the
period P repeated). The fastest turn of A deg flies that pattern from rest and brakes:

1. spin-up and cruise: the start-up, then the limit pattern, with the PD loop of
   :class:`~ionocraft.control.periodic.PeriodicPatternController` around the pattern's
   noise-free attitude trajectory (w_n = 4 rad/s on ``paper``, 40 on ``physical``, as in
   :func:`~ionocraft.control.yaw_limit.robustness`);
2. braking: at the first control step with |wrap(psi - A)| <= tol (5 deg) the robot's
   controller switches to a PD loop around level attitude and rest (roll, pitch and their
   rates to zero, hover thrust), stiffer than the cruise loop (:func:`brake_frequency`:
   w_n 16 rad/s on ``paper``, 80 on ``physical``): the loop stops and with it the bracket
   yaw. Chosen from a noise-free sweep of the 20 deg window's 90 deg turn: on ``paper`` the
   cruise loop's own 4 rad/s brakes to 24.8 deg attitude (outside the window) and 5.9 deg
   past the heading, 16 rad/s to 20.1 and 0.3 deg; on ``physical`` 40 rad/s overshoots 4.6
   deg, 80 rad/s 2.8 deg, and 160 rad/s (w_n dt = 1.6 at 100 Hz) 18.6 deg.

The yardstick is t_tol, the time of step 2 (s). Its ideal value from the limit itself is
t_S + (A - tol - psi_S) / rate* (the start-up's duration and yaw, the orbit's rate); the
flight measures it, and what the braking adds (overshoot past A, deg). Flown without noise,
and under the preset's state noise (``noise_std`` on every state each control step) with the
exact model (nominal robot, the PD loop designed on its true inertia), ``n_flights`` flights
with their own streams (:func:`ionocraft.seeding.flight_rngs`). The pattern turns one way
(its sign); a turn the other way is its mirror and takes the same time. Each flight lasts
``duration_s`` (10 s), or 3 s longer than the slowest turn's ideal time where that is longer
(so that every flight can arrive: paper's 10 deg window needs 12.7 s for 180 deg).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.periodic import PeriodicPatternController
from ionocraft.control.yaw_limit.verify import feedback_frequency
from ionocraft.heading.commands import HeadingCommand
from ionocraft.heading.metrics import TOLERANCE_DEG, flight_metrics
from ionocraft.params import PSI, IonocraftParams, get_preset

TURNS_DEG = (90.0, 180.0)


def brake_frequency(params: IonocraftParams) -> float:
    """w_n (rad/s) of the braking loop (see the module docstring)."""
    return 16.0 if params.lever_arm_applied_twice else 80.0


class TurnController:
    """Per robot: the limit pattern (with PD tracking) until |wrap(psi - sign A)| <= tol,
    then PD to level and rest (see the module docstring). ``act(states, index)`` for the
    rollout engine; all robots share the clock."""

    def __init__(self, params: IonocraftParams, pattern: Any, nominal: NDArray[np.float64],
                 n_robots: int, turn_rad: float, *, tol_deg: float = TOLERANCE_DEG,
                 natural_frequency_rad_s: float | None = None) -> None:
        wn = feedback_frequency(params) if natural_frequency_rad_s is None else (
            natural_frequency_rad_s)
        n = len(nominal) - 1
        self.cruise = PeriodicPatternController(pattern.schedule(n), nominal, params,
                                                natural_frequency_rad_s=wn)
        hover = np.full((1, 4), params.hover_force_N)
        self.hold = PeriodicPatternController(hover, None, params,
                                              natural_frequency_rad_s=brake_frequency(params))
        self.target = float(turn_rad)
        self.tol = math.radians(tol_deg)
        self.braking = np.zeros(int(n_robots), dtype=bool)

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.cruise.reset()
        self.hold.reset()
        self.braking[:] = False

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        from ionocraft.rewards import wrap_angle

        idx = np.asarray(index, dtype=np.int64)
        err = np.abs(wrap_angle(states[:, PSI] - self.target))
        self.braking[idx] |= err <= self.tol
        u_cruise = self.cruise.act(states)
        u_hold = self.hold.act(states)
        return np.where(self.braking[idx][:, None], u_hold, u_cruise)


def limit_pattern_result(preset: str, window_deg: float) -> Any:
    """The verified yaw limit of ``window_deg`` (free collective, window at every substep,
    planner force range, one optimiser start): :func:`~ionocraft.control.yaw_limit.yaw_limit`."""
    from ionocraft.control.yaw_limit import yaw_limit

    return yaw_limit(preset, window_deg, "free", starts=1, force_range="planner")


def fastest_turn(preset: str, window_deg: float, *, turns_deg: tuple[float, ...] = TURNS_DEG,
                 n_flights: int = 20, seed: int = 0, duration_s: float = 10.0,
                 limit: Any = None, traces: bool = False) -> dict[str, Any]:
    """The yardstick for one preset and window: per turn, the noise-free flight's t_tol,
    overshoot and largest angle, the ideal t_tol from the limit, and under noise the median
    and 10/90 % of t_tol over ``n_flights`` flights, how many reached tol, the crashes and
    the median overshoot. ``limit``: a :class:`YawLimitResult` or its row (a dict with the
    pattern, :func:`~ionocraft.control.yaw_limit.yaw_limit_rows`) to use (default: computed).
    ``traces``: also the heading (deg, turned to the positive direction) at every control
    step of the noise-free flight and of the first three noisy ones, up to 2 s past the
    noise-free t_tol (``trace_deg``, ``noisy_traces_deg``; ``trace_dt_s``)."""
    from ionocraft.control.yaw_limit import fly_schedule
    from ionocraft.robots import RobotBatch
    from ionocraft.rollout import rollout
    from ionocraft.seeding import flight_rngs
    from ionocraft.sim import BatchSimulator

    params = get_preset(preset)
    res = limit if limit is not None else limit_pattern_result(preset, window_deg)
    if isinstance(res, dict):                       # a yaw-limit row (``yaw_limit_rows``)
        from types import SimpleNamespace

        from ionocraft.control.periodic import PeriodicPattern

        p = res["pattern"]
        res = SimpleNamespace(pattern=PeriodicPattern(np.asarray(p["startup_N"]),
                                                      np.asarray(p["period_N"]),
                                                      p["control_dt_s"]),
                              yaw_rate_deg_s=res["yaw_rate_deg_s"],
                              orbit_yaw_rate_deg_s=res["orbit_yaw_rate_deg_s"])
    pattern = res.pattern
    s = pattern.startup_steps
    rate = float(res.orbit_yaw_rate_deg_s)
    longest = s * params.control_dt_s + max(turns_deg) / rate   # the slowest turn's ideal
    duration_s = max(float(duration_s), longest + 3.0)
    steps = int(round(duration_s / params.control_dt_s))
    nominal = fly_schedule(params, pattern.schedule(steps))["ctrl"]
    sign = 1.0 if nominal[-1, PSI] >= 0 else -1.0
    psi_s = abs(float(np.degrees(nominal[s, PSI])))
    out: dict[str, Any] = {"preset": preset, "window_deg": float(window_deg),
                           "limit_deg_s": float(res.yaw_rate_deg_s), "orbit_deg_s": rate,
                           "startup_s": s * params.control_dt_s, "startup_yaw_deg": psi_s,
                           "tol_deg": TOLERANCE_DEG, "n_flights": int(n_flights),
                           "duration_s": duration_s,
                           "noise_std": params.noise_std, "turns": []}
    for turn in turns_deg:
        cmd = HeadingCommand("step", sign * float(turn))
        row: dict[str, Any] = {"turn_deg": float(turn), "ideal_s": (
            s * params.control_dt_s + max(0.0, turn - TOLERANCE_DEG - psi_s) / rate)}
        for noisy, n in ((False, 1), (True, int(n_flights))):
            ctl = TurnController(params, pattern, nominal, n, math.radians(sign * turn))
            rngs = flight_rngs(seed, n) if noisy else None
            sim = BatchSimulator(params, RobotBatch.nominal(params, n),
                                 noise_std=None if noisy else 0.0, rng=rngs)
            flight = rollout(ctl, sim, np.zeros((n, 12)), steps)
            m = flight_metrics(flight, cmd)
            t = m["time_to_tol_s"]
            psi = sign * np.degrees(flight.states[:, :, PSI])
            if not noisy:
                end = (int(round((t[0] + 2.0) / params.control_dt_s)) + 1 if np.isfinite(t[0])
                       else steps + 1)
                if traces:
                    row["trace_deg"] = np.round(psi[0, :end], 3).tolist()
                    row["trace_dt_s"] = params.control_dt_s
                row.update(noise_free_s=float(t[0]), noise_free_overshoot_deg=float(
                    m["overshoot_deg"][0]), noise_free_max_attitude_deg=float(
                    m["max_attitude_deg"][0]))
                continue
            if traces:
                row["noisy_traces_deg"] = [[None if not np.isfinite(v) else round(float(v), 3)
                                            for v in p[:end]] for p in psi[:3]]
            ok = np.isfinite(t)
            row.update(noisy_median_s=float(np.median(t[ok])) if ok.any() else float("nan"),
                       noisy_p10_s=float(np.percentile(t[ok], 10)) if ok.any() else math.nan,
                       noisy_p90_s=float(np.percentile(t[ok], 90)) if ok.any() else math.nan,
                       noisy_reached=int(ok.sum()), noisy_crashes=int(m["crashed"].sum()),
                       noisy_overshoot_deg=float(np.nanmedian(m["overshoot_deg"]))
                       if ok.any() else math.nan)
        out["turns"].append(row)
    return out


__all__ = ["TURNS_DEG", "TurnController", "brake_frequency",
           "fastest_turn", "limit_pattern_result"]
