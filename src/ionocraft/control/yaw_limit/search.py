"""The yaw limit's search: candidate periods, the orbit per period, the start-up from rest,
and the front end :func:`yaw_limit` that verifies the result in ``BatchSimulator``.

1. Periods (even numbers of control steps) around the small-angle ZOH optimum
   (:func:`~ionocraft.control.yaw_limit.theory.small_angle_optimum`), extended while the best
   is at an edge of the searched set, refined once; restarts at the best period.
2. Per period the orbit optimiser of :mod:`~ionocraft.control.yaw_limit.shooting`.
3. Start-up from rest onto the orbit (:mod:`~ionocraft.control.yaw_limit.startup`).
4. Verification (:mod:`~ionocraft.control.yaw_limit.verify`): the start-up, then the period
   repeated, flown for T = ``horizon_s``; yaw_rate_deg_s = |psi_end - psi_0| / T (deg/s).

Method and results: ``docs/yaw_limit.md``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, cast

import numpy as np

from ionocraft.control.periodic import PeriodicPattern
from ionocraft.control.yaw_limit.shooting import (
    _Setup,
    _solve_orbit,
)
from ionocraft.control.yaw_limit.startup import start_up
from ionocraft.control.yaw_limit.theory import (
    COLLECTIVES,
    ENFORCE_MODES,
    Actuation,
    actuation_for,
    predicted_rate,
    small_angle_optimum,
)
from ionocraft.control.yaw_limit.verify import fly_schedule, loop_stats, robustness
from ionocraft.params import PHI, PSI, THETA, IonocraftParams, get_preset
from ionocraft.records import YawLimitRow

DEFAULT_WINDOWS_DEG = (10.0, 20.0, 30.0, 45.0)


@dataclass
class YawLimitResult:
    """A verified yaw limit. Rates in deg/s, angles in deg, from the BatchSimulator flight."""

    preset: str
    window_deg: float
    collective: str
    enforce: str
    force_range_N: tuple[float, float]
    yaw_rate_deg_s: float
    """|psi_end - psi_0| / T of the verified 10 s flight from rest."""
    orbit_yaw_rate_deg_s: float
    """Yaw per period / period of the periodic orbit (the sustained rate)."""
    period_steps: int
    period_s: float
    startup_steps: int
    theta_amp_deg: float
    phi_amp_deg: float
    phase_deg: float
    respected_control: bool
    respected_substep: bool
    max_attitude_control_deg: float
    max_attitude_substep_deg: float
    altitude_change_m: float
    mean_thrust_over_weight: float
    predicted_deg_s: float
    """Scaling law (4), small angles, continuous time."""
    predicted_zoh_deg_s: float
    """Small-angle optimum at the preset's control rate and sampling."""
    loop_area_rad: float
    loop_weighted_rad: float
    yaw_per_period_rad: float
    periods_searched: list[int]
    rates_by_period_deg_s: dict[int, float]
    best_period_at_edge: bool
    torque_scale: float
    startup_residual: float
    substep_gap: float
    horizon_s: float
    wall_s: float
    pattern: PeriodicPattern = field(repr=False)
    robustness: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def claimed_respected(self) -> bool:
        """Window respected at the samples it was optimised for (``enforce``)."""
        return self.respected_substep if self.enforce == "substep" else self.respected_control

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pattern"] = self.pattern.to_dict()
        d["rates_by_period_deg_s"] = {str(k): v for k, v in self.rates_by_period_deg_s.items()}
        d["force_range_N"] = list(self.force_range_N)
        d["claimed_respected"] = self.claimed_respected
        return d

    def row(self) -> YawLimitRow:
        """The table's fields (plain values)."""
        d = self.to_dict()
        d.pop("pattern")
        return cast(YawLimitRow, d)


MIN_WINDOW_DEG = 0.01
"""The smallest attitude window (deg): 0.17 mrad, finer than an IMU on this robot resolves;
far below it the optimiser's scaling underflows (a window of 1e-300 deg divided by zero)."""


def _check_inputs(window_deg: Any, collective: str, enforce: str) -> None:
    try:
        w = float(window_deg)
    except (TypeError, ValueError):
        w = float("nan")
    if isinstance(window_deg, bool) or not (math.isfinite(w) and MIN_WINDOW_DEG <= w < 90):
        raise ValueError(f"window_deg must be in [{MIN_WINDOW_DEG:g}, 90) degrees, got "
                         f"{window_deg!r}")
    if collective not in COLLECTIVES:
        raise ValueError(f"unknown collective {collective!r}; choose from {COLLECTIVES}")
    if enforce not in ENFORCE_MODES:
        raise ValueError(f"unknown enforce mode {enforce!r}; choose from {ENFORCE_MODES}")


def _samples_for(q: int, period_steps: int) -> int:
    """Window samples per step in the small-angle problem: all substeps for short periods,
    fewer for long ones (the QP's size; the full-physics optimiser checks every sample)."""
    return max(1, min(q, 40 // max(1, period_steps)))


def candidate_periods(params: IonocraftParams, act: Actuation, window_rad: float,
                      collective: str, enforce: str, n_periods: int = 4,
                      seed: int = 0) -> tuple[list[int], dict[int, dict[str, Any]]]:
    """Even periods around the small-angle ZOH optimum, and that optimum per period."""
    pred = predicted_rate(act, window_rad, collective)
    dt = params.control_dt_s
    gamma = act.gamma if collective == "hover" else math.inf
    q = params.substeps if enforce == "substep" else 1
    p_c = max(2.0, pred["period_s"] / dt)
    cache: dict[int, dict[str, Any]] = {}

    def solve(pp: int) -> dict[str, Any]:
        if pp not in cache:
            cache[pp] = small_angle_optimum(pp, dt, act.alpha_x, act.alpha_y, window_rad,
                                            gamma, _samples_for(q, pp), starts=1, seed=seed)
        return cache[pp]

    if p_c >= 16:  # ZOH barely matters: the continuous-time T* is a good centre
        grid = sorted({max(2, 2 * int(round(p_c * f / 2))) for f in (0.8, 1.0, 1.25)})
    else:  # a few control steps per loop: scan every even period
        grid = list(range(2, max(8, 2 * math.ceil(1.25 * p_c)) + 1, 2))
    rates = {pp: solve(pp)["rate_rad_s"] for pp in grid}
    best = max(rates, key=lambda k: rates[k])
    # refine around the best with the requested number of periods
    step = max(2, 2 * int(round(0.1 * best / 2)))
    picks = [best]
    k = 1
    while len(picks) < n_periods:
        for cand in (best + k * step, best - k * step):
            if cand >= 2 and cand not in picks and len(picks) < n_periods:
                picks.append(cand)
        k += 1
    for pp in picks:
        solve(pp)
    return sorted(picks), cache


def _checked_setup(preset: str | IonocraftParams, window_deg: float, collective: str,
                   enforce: str, force_range: str | tuple[float, float], authority: float,
                   starts: int, maxiter: int, n_periods: int, noise_flights: int,
                   horizon_s: float) -> tuple[IonocraftParams, Actuation, Actuation, int]:
    """:func:`yaw_limit`'s arguments checked: (params, the full actuation, the pattern's
    actuation at ``authority``, control steps of the verified flight)."""
    _check_inputs(window_deg, collective, enforce)
    params = get_preset(preset)
    full = actuation_for(params, force_range)
    if not 0.0 < authority <= 1.0:
        raise ValueError(f"authority must be in (0, 1], got {authority}")
    act = full if authority == 1.0 else actuation_for(
        params, (full.lo, full.lo + authority * full.span))
    if starts < 1 or maxiter < 1 or n_periods < 1:
        raise ValueError("starts, maxiter and n_periods must be >= 1")
    if isinstance(noise_flights, bool) or not isinstance(noise_flights, int | np.integer) or (
            noise_flights < 0):
        raise ValueError(f"noise_flights must be an integer >= 0, got {noise_flights!r}")
    n_steps = horizon_s / params.control_dt_s
    if not (horizon_s > 0 and abs(n_steps - round(n_steps)) < 1e-9):
        raise ValueError(f"horizon_s must be a positive multiple of {params.control_dt_s} s")
    return params, full, act, int(round(n_steps))


log = logging.getLogger("ionocraft.yaw_limit")
Progress = Callable[[str, dict[str, Any]], None]
"""``progress(event, info)``: ``period`` (an orbit solved: its period, start, rate and
whether it met the window) and ``stage`` (``start-up``, ``verify``, ``robustness``)."""


class _PeriodSearch:
    """The period search of :func:`yaw_limit`: the orbit of each period tried, from its
    small-angle warm start; extended while the best period is at the edge of the set, refined
    once halfway to its better neighbour, then restarted (perturbed) at the best period. One
    generator, drawn in that order, seeds the perturbed starts."""

    def __init__(self, st: _Setup, periods: list[int] | None, n_periods: int, maxiter: int,
                 seed: int, progress: Progress | None = None) -> None:
        self.st, self.maxiter, self.seed = st, maxiter, seed
        self.progress = progress
        self.t0 = time.perf_counter()
        self.auto = periods is None
        self.warm: dict[int, dict[str, Any]]
        if periods is not None:
            periods = sorted({int(p) for p in periods})
            if not periods or any(p < 2 or p % 2 for p in periods):
                raise ValueError(f"periods must be even numbers >= 2, got {periods}")
            self.warm = {}
        else:
            periods, self.warm = candidate_periods(st.params, st.act, st.window, st.collective,
                                                   st.enforce, n_periods, seed)
        self.periods = periods
        self.gamma = st.act.gamma if st.collective == "hover" else math.inf
        self.q = st.params.substeps if st.enforce == "substep" else 1
        self.rng = np.random.default_rng(seed)
        self.orbits: dict[int, dict[str, Any]] = {}

    def run(self, pp: int, perturb: float = 0.0) -> None:
        """Solve the orbit of period ``pp`` (kept if better than the one there)."""
        st, orbits = self.st, self.orbits
        if pp not in self.warm:
            self.warm[pp] = small_angle_optimum(pp, st.params.control_dt_s, st.act.alpha_x,
                                                st.act.alpha_y, st.window, self.gamma,
                                                _samples_for(self.q, pp), 1, self.seed)
        r = _solve_orbit(st, self.warm[pp], self.maxiter, perturb, self.rng)
        r["starts"] = orbits[pp]["starts"] + 1 if pp in orbits else 1
        if pp not in orbits or (r["ok"], r["rate_rad_s"]) > (orbits[pp]["ok"],
                                                            orbits[pp]["rate_rad_s"]):
            orbits[pp] = r
        else:
            orbits[pp]["starts"] = r["starts"]
        info = {"window_deg": math.degrees(st.window), "collective": st.collective,
                "enforce": st.enforce, "period_steps": pp, "start": r["starts"],
                "rate_deg_s": math.degrees(r["rate_rad_s"]), "ok": bool(r["ok"]),
                "tried": len(orbits), "elapsed_s": time.perf_counter() - self.t0}
        log.info("yaw limit L=%g deg %s/%s: period %d (start %d) %.1f deg/s%s; %d periods "
                 "tried, %.0f s", info["window_deg"], st.collective, st.enforce, pp,
                 r["starts"], info["rate_deg_s"], "" if r["ok"] else " (window or orbit not met)",
                 len(orbits), info["elapsed_s"])
        if self.progress is not None:
            self.progress("period", info)

    def best_period(self) -> int:
        orbits = self.orbits
        good = [pp for pp in orbits if orbits[pp]["ok"]] or list(orbits)
        return max(good, key=lambda k: orbits[k]["rate_rad_s"])

    def run_all(self, extend: int, starts: int) -> None:
        orbits = self.orbits
        for pp in self.periods:
            self.run(pp)
        for _ in range(extend if self.auto else 0):
            good = [pp for pp in orbits if orbits[pp]["ok"]]
            if not good:
                break
            bp = max(good, key=lambda k: orbits[k]["rate_rad_s"])
            have = sorted(orbits)
            step = max(2, 2 * int(round(0.1 * bp / 2)))
            if bp == have[-1]:
                self.run(bp + step)
            elif bp == have[0] and bp - step >= 2:
                self.run(bp - step)
            else:
                break
        if self.auto:  # one refinement: halfway to the better neighbour of the best period
            bp, have = self.best_period(), sorted(orbits)
            i = have.index(bp)
            nbrs = [have[j] for j in (i - 1, i + 1) if 0 <= j < len(have)]
            if nbrs:
                nb = max(nbrs, key=lambda k: orbits[k]["rate_rad_s"] if orbits[k]["ok"]
                         else -1e300)
                mid = 2 * int(round((bp + nb) / 4))
                if mid not in orbits:
                    self.run(mid)
        # restarts (perturbed small-angle optima) where it matters: at the best period
        bp = self.best_period()
        for _ in range(starts - 1):
            self.run(bp, 0.3)


def yaw_limit(preset: str | IonocraftParams = "paper", window_deg: float = 20.0,
              collective: str = "free", *, enforce: str = "substep",
              periods: list[int] | None = None, n_periods: int = 3, starts: int = 2,
              maxiter: int = 60, startup_fraction: float = 0.5, seed: int = 0,
              horizon_s: float = 10.0, force_range: str | tuple[float, float] = "planner",
              noise_flights: int = 0, extend: int = 4, authority: float = 1.0,
              feedback_rad_s: float | None = None,
              progress: Progress | None = None) -> YawLimitResult:
    """The highest yaw rate sustained inside the window, verified in ``BatchSimulator``.

    Args:
        preset: ``"paper"``, ``"physical"`` or parameters (nominal robot).
        window_deg: L in degrees, 0 < L < 90.
        collective: ``"free"`` or ``"hover"`` (mean thrust over each period = m g, exactly).
        enforce: window at every ``"substep"`` (1 ms) or every ``"control"`` step.
        periods: periods P (even numbers of control steps) to search; default ``n_periods``
            around the small-angle ZOH optimum, extended (at most ``extend`` times) while the
            best is at the edge of the set, then refined once halfway to the best's better
            neighbour.
        starts: SLSQP starts at the best period: the small-angle optimum, then perturbed
            copies of it (every other period gets the small-angle start only).
        maxiter: SLSQP iterations per start (orbit and start-up).
        startup_fraction: start-up length S = max(4, ceil(fraction * P)) control steps
            (doubled once if the orbit cannot be reached in the window).
        seed: seeds the perturbed starts (same seed, same result).
        horizon_s: flight length T of the verified rate (10 s).
        force_range: ``"planner"`` (``params.planner_force_range_N``), ``"actuator"``
            (0 .. ``max_force_N``) or (lo, hi) in N.
        noise_flights: if > 0, also run :func:`robustness` with this many noisy flights.
        authority: share of the force range the pattern may use: it is optimised over
            (lo, lo + authority (hi - lo)), while the feedback of :func:`robustness` keeps the
            whole range (lo, hi) -- headroom for tracking under noise.
        feedback_rad_s: w_n of that feedback (default: 4 rad/s for ``paper``, 40 for
            ``physical``).
        progress: called after each orbit solved and at each later stage
            (:data:`Progress`); every step is also logged at INFO (``ionocraft -v``).
    """
    t_start = time.perf_counter()
    params, full, act, n_steps = _checked_setup(preset, window_deg, collective, enforce,
                                                force_range, authority, starts, maxiter,
                                                n_periods, noise_flights, horizon_s)
    big_l = math.radians(window_deg)
    st = _Setup(params, act, big_l, collective, enforce)
    notes: list[str] = []
    search = _PeriodSearch(st, periods, n_periods, maxiter, seed, progress)
    search.run_all(extend, starts)

    def stage(name: str) -> None:
        log.info("yaw limit L=%g deg %s/%s: %s, %.0f s", window_deg, collective, enforce,
                 name, time.perf_counter() - t_start)
        if progress is not None:
            progress("stage", {"stage": name, "window_deg": float(window_deg),
                               "elapsed_s": time.perf_counter() - t_start})

    orbits, warm = search.orbits, search.warm
    good_orbits = [o for o in orbits.values() if o["ok"]]
    if not good_orbits:
        notes.append("no orbit met periodicity and the window; the best is reported")
    orbit = max(good_orbits or list(orbits.values()), key=lambda o: o["rate_rad_s"])
    p = orbit["period_steps"]
    searched = sorted(orbits)
    edge = len(searched) > 1 and p in (searched[0], searched[-1])
    if edge:
        notes.append(f"best period {p} is at the edge of the searched set {searched}")
    stage("start-up")
    su = start_up(st, orbit, max(4, math.ceil(startup_fraction * p)), maxiter, notes)
    stage("verify")
    period_forces = np.roll(orbit["flight"]["forces"], -su["phase"], axis=0)
    pattern = PeriodicPattern(su["forces"], period_forces, params.control_dt_s)
    schedule = pattern.schedule(n_steps)
    flight = fly_schedule(params, schedule)
    ctrl, sub = flight["ctrl"], flight["sub"]
    t_flight = n_steps * params.control_dt_s
    max_c = float(np.abs(ctrl[:, [THETA, PHI]]).max())
    max_s = float(max(np.abs(sub).max(), max_c))
    tail = ctrl[pattern.startup_steps:]
    sub_tail = sub[pattern.startup_steps * params.substeps:]
    stats = loop_stats(tail, sub_tail, p, params.substeps, params.control_dt_s)
    pred = predicted_rate(act, big_l, collective)
    zoh = max(v["rate_rad_s"] for v in warm.values())
    by_period = {pp: math.degrees(o["rate_rad_s"]) for pp, o in sorted(orbits.items())
                 if o["ok"]}
    if flight["substep_gap"] > 1e-9:
        notes.append(f"substep replay differs from BatchSimulator by {flight['substep_gap']:.2e}")
    result = YawLimitResult(
        preset=params.name, window_deg=float(window_deg), collective=collective,
        enforce=enforce, force_range_N=(act.lo, act.hi),
        yaw_rate_deg_s=float(np.degrees(abs(ctrl[-1, PSI] - ctrl[0, PSI])) / t_flight),
        orbit_yaw_rate_deg_s=float(np.degrees(stats["yaw_per_period_rad"]) / stats["period_s"]),
        period_steps=p, period_s=p * params.control_dt_s, startup_steps=pattern.startup_steps,
        theta_amp_deg=stats["theta_amp_deg"], phi_amp_deg=stats["phi_amp_deg"],
        phase_deg=stats["phase_deg"],
        respected_control=max_c <= big_l, respected_substep=max_s <= big_l,
        max_attitude_control_deg=math.degrees(max_c), max_attitude_substep_deg=math.degrees(max_s),
        altitude_change_m=float(ctrl[-1, 2] - ctrl[0, 2]),
        mean_thrust_over_weight=float(schedule.sum(axis=1).mean() / params.weight_N),
        predicted_deg_s=math.degrees(pred["rate_rad_s"]), predicted_zoh_deg_s=math.degrees(zoh),
        loop_area_rad=stats["loop_area_rad"], loop_weighted_rad=stats["loop_weighted_rad"],
        yaw_per_period_rad=stats["yaw_per_period_rad"], periods_searched=searched,
        rates_by_period_deg_s=by_period, best_period_at_edge=edge,
        torque_scale=float(orbit["scale"]), startup_residual=float(su["residual"]),
        substep_gap=float(flight["substep_gap"]), horizon_s=t_flight, wall_s=0.0,
        pattern=pattern, notes=notes)
    if noise_flights > 0:
        stage("robustness")
        result.robustness = robustness(params, pattern, noise_flights, seed,
                                       horizon_steps=n_steps, force_range=(full.lo, full.hi),
                                       natural_frequency_rad_s=feedback_rad_s)
    result.wall_s = time.perf_counter() - t_start
    return result


def yaw_limit_rows(preset: str = "paper", windows: tuple[float, ...] = DEFAULT_WINDOWS_DEG,
                   collectives: tuple[str, ...] = COLLECTIVES, seed: int = 0, *,
                   enforce: tuple[str, ...] = ("substep",), noise_flights: int = 0,
                   **kwargs: Any) -> list[YawLimitRow]:
    """One plain dict per (window, collective, enforce): :meth:`YawLimitResult.row` plus the
    pattern's forces; deterministic for a given seed. ``kwargs`` go to :func:`yaw_limit`."""
    rows = []
    for e in enforce:
        for c in collectives:
            for w in windows:
                r = yaw_limit(preset, w, c, enforce=e, seed=seed, noise_flights=noise_flights,
                              **kwargs)
                d = r.row()
                d["pattern"] = r.pattern.to_dict()
                rows.append(d)
    return rows


__all__ = ["DEFAULT_WINDOWS_DEG", "MIN_WINDOW_DEG", "YawLimitResult", "candidate_periods",
           "yaw_limit", "yaw_limit_rows"]
