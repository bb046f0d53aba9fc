"""Paper Table II (Lie-bracket eps vs yaw rate vs simulation stop), the crash claim, and the
stabilised bracket. Pure compute: every function returns plain data (lists of dicts).

Conditions (paper Sec. "Analytical Control: Lie Bracket" and ``docs/definitions.md``):

* Table II: zero state noise, the robot at rest at the origin, nominal inertia, the
  ``published`` primitives (0.5 / 0.25 mN) each held eps, stop when |theta| or |phi| > 45 deg
  (:func:`ionocraft.rewards.crashed`) or after ``max_steps`` (1000 = 10 s).
  yaw rate = |psi_stop - psi_0| / t_stop (deg/s); stop time = t_stop (s).
* Crash claim ("with assembly variation and random initial states the Lie-bracket controller
  reaches the stop condition in over 90 % of N = 100 trials before 1000 steps"): N robots
  drawn once from ``np.random.default_rng(seed)`` -- inertia variation
  (:meth:`ionocraft.robots.RobotBatch.sample`) then initial roll/pitch
  (:func:`ionocraft.robots.initial_states`, ``random_attitude=True``) -- flown with every eps
  (the same robots for each eps), with the noise the caller names (drawn per eps from
  ``noise_generator(seed, eps)``).

All eps values (and all robots) fly as one batch through :func:`ionocraft.rollout.rollout`
(one controller per group of robots, :class:`ionocraft.rollout.GroupPolicy`); a robot that has
stopped is no longer stepped, so it can neither reach the Euler-angle singularity nor affect
the others; one that reaches it within a step stops there (a crash, stop reason SINGULAR).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.lie_bracket import DEFAULT_ORDER, DEFAULT_PHASE, LieBracketController
from ionocraft.control.stabilised import StabilisedLieBracketController
from ionocraft.paper import TABLE_II
from ionocraft.params import PAPER, IonocraftParams
from ionocraft.records import YAW_RATE
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.rollout import GroupPolicy, Rollout, rollout
from ionocraft.seeding import labelled_rng
from ionocraft.sim import BatchSimulator

TABLE_EPS: tuple[float, ...] = (0.01, 0.02, 0.03, 0.04, 0.06, 0.08)
"""The hold times eps (s) of the paper's Table II."""

PAPER_TABLE_II = TABLE_II
"""The paper's Table II, verbatim (:data:`ionocraft.paper.TABLE_II`)."""

STABILISED_EPS: tuple[float, ...] = (0.01, 0.02, 0.04, 0.08, 0.12, 0.16, 0.2)
"""Hold times for the stabilised bracket: Table II's range and beyond (its yaw grows as
eps^3 once the drift is removed, so longer holds are where it is useful)."""


class Controller(Protocol):
    def reset(self) -> None: ...

    def act(self, states: NDArray[np.float64]) -> NDArray[np.float64]: ...


Flight = Rollout
"""The record of a batched flight (:class:`ionocraft.rollout.Rollout`): stop steps and
reasons, yaw rates (|psi_stop - psi_0| / t_stop, signed, second half), largest attitude."""


noise_generator = labelled_rng
"""The noise generator of one group of a batch: seeded by (``seed``, ``tag``)
(:func:`ionocraft.seeding.labelled_rng`).

``tag`` is the group's eps (s), or a name; a group's noise therefore does not depend on which
other groups share its batch (a row of :func:`crash_rate` is the same whether it is run alone
or with the whole table)."""


def fly_groups(params: IonocraftParams, robots: RobotBatch, x0: NDArray[np.float64],
        groups: Sequence[tuple[Controller, int]], *, noise_std: float = 0.0,
        noise_rngs: Sequence[np.random.Generator] | None = None,
        max_steps: int | None = None) -> Rollout:
    """Fly B robots as one batch; ``groups`` assigns consecutive robots to controllers.

    Args:
        params: preset; robots: B robots; x0: (B, 12) initial states.
        groups: (controller, count) pairs, counts summing to B; each controller is reset and
            then called once per control step with its flying robots' states.
        noise_std: state-noise sigma per control step, added to every state after each step,
            drawn per group from ``noise_rngs`` (one generator per group, required when
            sigma > 0), so that each group's noise is independent of the others.
        max_steps: step limit (default ``params.max_steps``).
    """
    n = len(robots)
    if sum(c for _, c in groups) != n:
        raise ValueError("group counts must add up to the number of robots")
    if noise_std > 0 and (noise_rngs is None or len(noise_rngs) != len(groups)):
        raise ValueError("state noise needs one numpy.random.Generator per group")
    steps = params.max_steps if max_steps is None else int(max_steps)
    sim = BatchSimulator(params, robots, noise_std=noise_std,
                         rng=list(noise_rngs) if noise_std > 0 and noise_rngs else None,
                         noise_blocks=[c for _, c in groups]
                         if noise_std > 0 and noise_rngs else None)
    return rollout(GroupPolicy(groups), sim, x0, steps)


def _table_flight(params: IonocraftParams, eps_list: Sequence[float], phases: Sequence[int],
                  primitive_set: str | Mapping[str, Sequence[float]], order: Sequence[str],
                  noise_std: float, seed: int, max_steps: int | None) -> (
    tuple[Flight, list[tuple[int, float]]]
):
    keys = [(ph, float(e)) for ph in phases for e in eps_list]
    groups = [(LieBracketController(e, primitive_set, order, ph, params.control_dt_s), 1)
              for ph, e in keys]
    robots = RobotBatch.nominal(params, len(keys))
    x0 = initial_states(params, len(keys))
    rngs = [noise_generator(seed, f"phase{ph}-eps{e}") for ph, e in keys]
    return fly_groups(params, robots, x0, groups, noise_std=noise_std, noise_rngs=rngs,
               max_steps=max_steps), keys


def lie_table(params: IonocraftParams = PAPER, eps_list: Sequence[float] = TABLE_EPS, *,
              phase: int = DEFAULT_PHASE,
              primitive_set: str | Mapping[str, Sequence[float]] = "published",
              order: Sequence[str] = DEFAULT_ORDER, noise_std: float = 0.0, seed: int = 0,
              max_steps: int | None = None) -> list[dict[str, Any]]:
    """Table II: one open-loop flight per eps, from rest, nominal robot.

    Returns one dict per eps: ``eps_s``, ``yaw_rate_deg_s``, ``stop_time_s``, ``crashed``
    (False: flew all ``max_steps``), ``final_yaw_deg``, ``max_attitude_deg``, ``phase``,
    ``hold_steps``. ``noise_std`` defaults to 0 (the paper's Table II condition); ``seed``
    matters only with noise.
    """
    return lie_table_phases(params, eps_list, phases=(phase,), primitive_set=primitive_set,
                            order=order, noise_std=noise_std, seed=seed,
                            max_steps=max_steps)[int(phase) % len(order)]


def lie_table_phases(params: IonocraftParams = PAPER, eps_list: Sequence[float] = TABLE_EPS,
                     *, phases: Sequence[int] = (0, 1, 2, 3),
                     primitive_set: str | Mapping[str, Sequence[float]] = "published",
                     order: Sequence[str] = DEFAULT_ORDER, noise_std: float = 0.0,
                     seed: int = 0, max_steps: int | None = None) -> (
    dict[int, list[dict[str, Any]]]
):
    """:func:`lie_table` for several starting phases at once (one batch): {phase: rows}."""
    phases = [int(p) % len(order) for p in phases]
    flight, keys = _table_flight(params, eps_list, phases, primitive_set, order, noise_std,
                                 seed, max_steps)
    out: dict[int, list[dict[str, Any]]] = {p: [] for p in phases}
    rate = flight.yaw_rate_deg_s
    for i, (ph, e) in enumerate(keys):
        out[ph].append({
            "eps_s": e,
            YAW_RATE: float(rate[i]),
            "stop_time_s": float(flight.flight_time_s[i]),
            "crashed": bool(flight.crashed[i]),
            "final_yaw_deg": float(np.degrees(flight.psi_end[i])),
            "max_attitude_deg": float(np.degrees(flight.max_attitude_rad[i])),
            "phase": ph,
            "hold_steps": int(round(e / params.control_dt_s)),
        })
    return out


def compare_with_paper(rows: Sequence[Mapping[str, Any]], tolerance: float = 0.05) -> (
    list[dict[str, Any]]
):
    """Rows of :func:`lie_table` with the paper's Table II beside them.

    Adds ``paper_yaw_rate_deg_s``, ``paper_stop_time_s``, relative deviations
    ``yaw_rate_rel_dev`` and ``stop_time_rel_dev`` ((ours - paper) / paper) and
    ``within_tolerance`` (both |dev| <= ``tolerance``); eps values not in the table get None.
    """
    paper = {round(r["eps_s"], 9): r for r in PAPER_TABLE_II}
    out = []
    for row in rows:
        ref = paper.get(round(float(row["eps_s"]), 9))
        new = dict(row)
        if ref is None:
            new.update(paper_yaw_rate_deg_s=None, paper_stop_time_s=None,
                       yaw_rate_rel_dev=None, stop_time_rel_dev=None, within_tolerance=None)
        else:
            dy = (row[YAW_RATE] - ref[YAW_RATE]) / ref[YAW_RATE]
            dt = (row["stop_time_s"] - ref["stop_time_s"]) / ref["stop_time_s"]
            new.update(paper_yaw_rate_deg_s=ref[YAW_RATE],
                       paper_stop_time_s=ref["stop_time_s"], yaw_rate_rel_dev=float(dy),
                       stop_time_rel_dev=float(dt),
                       within_tolerance=bool(abs(dy) <= tolerance and abs(dt) <= tolerance))
        out.append(new)
    return out


def _robots_and_states(params: IonocraftParams, n: int, rng: np.random.Generator,
                       variation: bool, random_attitude: bool) -> (
    tuple[RobotBatch, NDArray[np.float64]]
):
    robots = RobotBatch.sample(params, n, rng) if variation else RobotBatch.nominal(params, n)
    x0 = initial_states(params, n, rng, random_attitude=random_attitude)
    return robots, x0


def _tile(robots: RobotBatch, x0: NDArray[np.float64], k: int) -> (
    tuple[RobotBatch, NDArray[np.float64]]
):
    tiled = RobotBatch(robots.params, np.tile(robots.inertia, (k, 1, 1)),
                       np.tile(robots.mass_kg, k), np.tile(robots.beta, (k, 1)),
                       np.tile(robots.drag, (k, 1)))
    return tiled, np.tile(x0, (k, 1))


def crash_rate(params: IonocraftParams = PAPER, eps_list: Sequence[float] = TABLE_EPS,
               n_robots: int = 100, seed: int = 0, *, noise_std: float | None = None,
               variation: bool = True, random_attitude: bool = True,
               phase: int = DEFAULT_PHASE,
               primitive_set: str | Mapping[str, Sequence[float]] = "published",
               order: Sequence[str] = DEFAULT_ORDER, max_steps: int | None = None,
               claim_fraction: float = 0.9) -> list[dict[str, Any]]:
    """How often the open-loop bracket reaches the stop condition before ``max_steps``.

    ``n_robots`` robots (inertia variation if ``variation``, initial roll/pitch
    U(+-``params.initial_attitude_rad``) if ``random_attitude``) drawn from
    ``np.random.default_rng(seed)``, the same robots for every eps; ``noise_std`` None means
    the preset's (0.01 for both presets), drawn per eps from :func:`noise_generator`
    (``seed``, eps), so a row does not depend on the other eps values in the list. Returns
    one dict per eps: ``eps_s``, ``n_robots``, ``n_crashed``, ``crash_fraction``,
    ``claim_holds`` (crash_fraction > ``claim_fraction``), stop-time statistics of the
    crashed robots (s), ``mean_yaw_rate_deg_s``, and the conditions (``seed``,
    ``noise_std``, ``variation``, ``random_attitude``, ``phase``).
    """
    sigma = params.noise_std if noise_std is None else float(noise_std)
    steps = params.max_steps if max_steps is None else int(max_steps)
    rng = np.random.default_rng(seed)
    robots, x0 = _robots_and_states(params, n_robots, rng, variation, random_attitude)
    robots, x0 = _tile(robots, x0, len(eps_list))
    groups = [(LieBracketController(e, primitive_set, order, phase, params.control_dt_s),
               n_robots) for e in eps_list]
    rngs = [noise_generator(seed, float(e)) for e in eps_list]
    flight = fly_groups(params, robots, x0, groups, noise_std=sigma, noise_rngs=rngs,
                 max_steps=steps)
    out = []
    for j, e in enumerate(eps_list):
        sl = slice(j * n_robots, (j + 1) * n_robots)
        c = flight.crashed[sl]
        t = flight.flight_time_s[sl][c]
        out.append({
            "eps_s": float(e),
            "n_robots": int(n_robots),
            "n_crashed": int(c.sum()),
            "crash_fraction": float(c.mean()),
            "claim_holds": bool(c.mean() > claim_fraction),
            "mean_stop_time_s": float(t.mean()) if t.size else None,
            "median_stop_time_s": float(np.median(t)) if t.size else None,
            "max_stop_time_s": float(t.max()) if t.size else None,
            "mean_yaw_rate_deg_s": float(flight.yaw_rate_deg_s[sl].mean()),
            "max_steps": steps,
            "seed": int(seed),
            "noise_std": sigma,
            "variation": bool(variation),
            "random_attitude": bool(random_attitude),
            "phase": int(phase) % len(order),
        })
    return out


def _stats(values: NDArray[np.float64]) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if not v.size:
        return {"mean": None, "median": None, "min": None, "max": None}
    return {"mean": float(v.mean()), "median": float(np.median(v)), "min": float(v.min()),
            "max": float(v.max())}


def stabilised_performance(params: IonocraftParams = PAPER,
                           eps_list: Sequence[float] = STABILISED_EPS, n_robots: int = 100,
                           seed: int = 0, *, variation: bool = True, noise_std: float = 0.0,
                           natural_frequency_rad_s: float = 4.0, damping: float = 0.7,
                           primitive_set: str | Mapping[str, Sequence[float]] = "published",
                           order: Sequence[str] = DEFAULT_ORDER, phase: int = DEFAULT_PHASE,
                           max_steps: int | None = None) -> list[dict[str, Any]]:
    """Sustained yaw rate and crash rate of the stabilised bracket, per eps.

    ``n_robots`` robots drawn from ``np.random.default_rng(seed)`` (with ``variation``: inertia
    variation and random initial roll/pitch, as :func:`crash_rate`; without: nominal robots
    at rest), the same robots for every eps, plus the same robots under feedback only
    (``bracket=False``): the null baseline, which under state noise shows how much "yaw" the
    noise alone produces. One batch. Returns one dict per eps with ``crash_fraction``,
    ``yaw_rate_deg_s`` (stats over robots of |psi_stop - psi_0| / t_stop),
    ``signed_yaw_rate_deg_s`` (the same with sign; its mean separates control from noise),
    ``late_yaw_rate_deg_s`` (second half of the flight, robots that flew it all),
    ``max_attitude_deg`` (stats of each robot's largest |theta| or |phi|),
    ``null_baseline`` (the same for feedback only) and the conditions.
    """
    steps = params.max_steps if max_steps is None else int(max_steps)
    rng = np.random.default_rng(seed)
    robots, x0 = _robots_and_states(params, n_robots, rng, variation, variation)
    k = len(eps_list) + 1
    robots_t, x0_t = _tile(robots, x0, k)
    kwargs: dict[str, Any] = {"params": params,
                              "natural_frequency_rad_s": natural_frequency_rad_s,
                              "damping": damping}
    groups: list[tuple[Controller, int]] = [
        (StabilisedLieBracketController(e, primitive_set, order, phase, **kwargs), n_robots)
        for e in eps_list
    ]
    groups.append((StabilisedLieBracketController(eps_list[0], primitive_set, order, phase,
                                                  bracket=False, **kwargs), n_robots))
    rngs = [noise_generator(seed, float(e)) for e in eps_list]
    rngs.append(noise_generator(seed, "null-baseline"))
    flight = fly_groups(params, robots_t, x0_t, groups, noise_std=noise_std, noise_rngs=rngs,
                 max_steps=steps)

    def summary(j: int) -> dict[str, Any]:
        sl = slice(j * n_robots, (j + 1) * n_robots)
        return {
            "crash_fraction": float(flight.crashed[sl].mean()),
            YAW_RATE: _stats(flight.yaw_rate_deg_s[sl]),
            "signed_yaw_rate_deg_s": _stats(flight.signed_yaw_rate_deg_s[sl]),
            "late_yaw_rate_deg_s": _stats(flight.late_yaw_rate_deg_s[sl]),
            "max_attitude_deg": _stats(np.degrees(flight.max_attitude_rad[sl])),
        }

    baseline = summary(len(eps_list))
    out = []
    for j, e in enumerate(eps_list):
        row: dict[str, Any] = {"eps_s": float(e), "n_robots": int(n_robots)}
        row.update(summary(j))
        row.update({
            "null_baseline": baseline,
            "natural_frequency_rad_s": float(natural_frequency_rad_s),
            "damping": float(damping),
            "variation": bool(variation),
            "noise_std": float(noise_std),
            "seed": int(seed),
            "max_steps": steps,
        })
        out.append(row)
    return out


def yaw_rate_scaling(rows: Sequence[Mapping[str, Any]], key: str = YAW_RATE) -> (
    float
):
    """Least-squares exponent p of yaw rate ~ eps^p over rows (log-log fit)."""
    e = np.array([float(r["eps_s"]) for r in rows])
    vals = [r[key] for r in rows]
    y = np.array([v["mean"] if isinstance(v, Mapping) else v for v in vals], dtype=float)
    ok = np.isfinite(y) & (y > 0)
    if ok.sum() < 2:
        return math.nan
    return float(np.polyfit(np.log(e[ok]), np.log(y[ok]), 1)[0])
