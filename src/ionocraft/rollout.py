"""One rollout engine: a policy flies a batch of robots until each stops; one record.

Every experiment flies through :func:`rollout`: the MBRL trials and their references, the
Lie-bracket table, the crash claim and the stabilised bracket. All robots step together in one
kernel call per control step (:class:`~ionocraft.sim.BatchSimulator`, stepping only the robots
still flying); a robot's numbers do not depend on the others' (the kernels are row-independent
and noise comes from per-robot or per-block generators).

A robot stops (:class:`StopReason`) when

* ``ATTITUDE``: |theta| or |phi| > the crash limit (default 45 deg,
  :func:`ionocraft.rewards.crashed`), checked after every control step;
* ``SINGULAR``: its state left the model's valid domain within a step (non-finite, or pitch at
  the Euler-angle singularity |theta| -> 90 deg); it is far past the crash limit, so it counts
  as a crash;
* ``TIME_LIMIT``: it flew ``max_steps`` control steps.

Metrics (defined here once; units deg/s, s):

* ``yaw_rate_deg_s`` = |psi_end - psi_0| / T, T = steps x control_dt (the honest metric;
  psi_end is the last finite yaw);
* ``published_metric_deg_s`` = max_t |psi_t| / (max_steps x control_dt) (the published code's,
  a fixed 10 s denominator for a 1000-step trial);
* ``signed_yaw_rate_deg_s``, ``late_yaw_rate_deg_s`` (second half of a full flight),
  ``max_attitude_deg`` (largest |theta| or |phi|; 90 for a singular stop).
"""

from __future__ import annotations

import enum
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import N_ACTIONS, N_STATES, PHI, PSI, THETA
from ionocraft.records import (
    CRASHED,
    FLIGHT_TIME,
    MAX_PHI,
    MAX_THETA,
    PHI0,
    PSI_END,
    PUBLISHED,
    STEPS,
    THETA0,
    YAW_RATE,
)


class StopReason(enum.IntEnum):
    """Why (or whether) a robot's flight ended."""

    RUNNING = 0
    ATTITUDE = 1
    SINGULAR = 2
    TIME_LIMIT = 3


@runtime_checkable
class Policy(Protocol):
    """``act(states (k, 12), index (k,)) -> forces (k, 4)`` for the k robots still flying
    (``index``: their rows in the batch); ``reset(index)`` before a flight (None: all)."""

    def reset(self, index: NDArray[np.int64] | None = None) -> None: ...

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ): ...


class GroupPolicy:
    """Consecutive blocks of robots, each flown by its own controller with ``reset()`` and
    ``act(states (b, 12)) -> (b, 4)`` (e.g. one Lie-bracket controller per eps). Each block's
    controller is called once per control step while any of its robots flies."""

    def __init__(self, groups: Sequence[tuple[Any, int]]) -> None:
        self.controllers = [c for c, _ in groups]
        counts = [int(n) for _, n in groups]
        if any(n < 1 for n in counts):
            raise ValueError(f"group sizes must be >= 1, got {counts}")
        self.bounds = np.cumsum([0, *counts])

    @property
    def n_robots(self) -> int:
        return int(self.bounds[-1])

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        for c in self.controllers:
            c.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        out = np.empty((len(index), N_ACTIONS))
        block = np.searchsorted(self.bounds, index, side="right") - 1
        for g, c in enumerate(self.controllers):
            rows = np.flatnonzero(block == g)
            if rows.size:
                out[rows] = c.act(states[rows])
        return out


@dataclass(frozen=True)
class Rollout:
    """R flights of up to ``max_steps`` control steps.

    states (R, T + 1, 12) (NaN after a robot's end; a singular stop's last state may be
    non-finite), actions (R, T, 4) N as the policy gave them (NaN after the end), choices
    (R, T) primitive indices (-1 = none), steps (R,) control steps flown, stop (R,)
    :class:`StopReason` values, control_dt_s, max_steps, plan_ms (mean policy time per step
    and robot).
    """

    states: NDArray[np.float64]
    actions: NDArray[np.float64]
    choices: NDArray[np.int64]
    steps: NDArray[np.int64]
    stop: NDArray[np.int64]
    control_dt_s: float = 0.01
    max_steps: int = 0
    plan_ms: float = float("nan")

    @property
    def crashed(self) -> NDArray[np.bool_]:
        return np.isin(self.stop, (StopReason.ATTITUDE, StopReason.SINGULAR))

    @property
    def n_robots(self) -> int:
        return int(self.states.shape[0])

    @property
    def flight_time_s(self) -> NDArray[np.float64]:
        return np.round(self.steps * self.control_dt_s, 9)

    def valid_steps(self) -> NDArray[np.int64]:
        """Per robot: the last step whose state is finite (steps, or steps - 1 when a
        singular stop left a non-finite state)."""
        r = np.arange(self.n_robots)
        last = self.states[r, self.steps]
        return self.steps - (~np.isfinite(last).all(axis=1)).astype(np.int64)

    @property
    def psi0(self) -> NDArray[np.float64]:
        return self.states[:, 0, PSI]

    @property
    def psi_end(self) -> NDArray[np.float64]:
        """Yaw at the stop (the last finite state) (rad)."""
        return self.states[np.arange(self.n_robots), self.valid_steps(), PSI]

    @property
    def yaw_rate_deg_s(self) -> NDArray[np.float64]:
        """|psi_end - psi_0| / T (deg/s), T = flight time (at least one step)."""
        t = np.maximum(self.flight_time_s, self.control_dt_s)
        return np.degrees(np.abs(self.psi_end - self.psi0)) / t

    @property
    def signed_yaw_rate_deg_s(self) -> NDArray[np.float64]:
        """(psi_end - psi_0) / T (deg/s): zero-mean noise averages out of its mean over
        robots, a controlled yaw does not."""
        t = np.maximum(self.flight_time_s, self.control_dt_s)
        return np.degrees(self.psi_end - self.psi0) / t

    @property
    def psi_half(self) -> NDArray[np.float64]:
        """Yaw at step ``max_steps // 2`` (NaN if the robot stopped at or before it, unless
        the flight is only that long)."""
        h = self.max_steps // 2
        flew = (self.steps > h) | ((self.steps == h) & (self.stop == StopReason.TIME_LIMIT))
        return np.where(flew, self.states[:, h, PSI], np.nan)

    @property
    def late_yaw_rate_deg_s(self) -> NDArray[np.float64]:
        """|psi_end - psi_half| / (second half's duration) (deg/s); NaN if it crashed."""
        half_s = (self.max_steps - self.max_steps // 2) * self.control_dt_s
        rate = np.degrees(np.abs(self.psi_end - self.psi_half)) / half_s
        return np.where(self.crashed, np.nan, rate)

    @property
    def published_metric_deg_s(self) -> NDArray[np.float64]:
        """max_t |psi_t| / (max_steps x control_dt) (deg/s), the published metric."""
        return self.published_metric()

    def published_metric(self, steps: int | None = None) -> NDArray[np.float64]:
        """max_t |psi_t| / (``steps`` x control_dt) (deg/s); ``steps`` default max_steps."""
        with np.errstate(invalid="ignore"):
            peak = np.nanmax(np.abs(self.states[:, :, PSI]), axis=1)
        return np.degrees(peak) / ((steps or self.max_steps) * self.control_dt_s)

    @property
    def max_attitude_rad(self) -> NDArray[np.float64]:
        """Largest |theta| or |phi| over the flight (pi / 2 for a non-finite singular stop)."""
        att = np.nan_to_num(np.abs(self.states[:, :, [THETA, PHI]]), nan=0.0,
                            posinf=np.pi / 2)
        peak = att.max(axis=(1, 2))
        return np.where(self.valid_steps() < self.steps, np.maximum(peak, np.pi / 2), peak)

    def metrics(self, published_steps: int | None = None) -> dict[str, NDArray[np.float64]]:
        """Per robot: the record columns every experiment writes (see the module
        docstring; one robot's values are a :class:`~ionocraft.records.FlightRow`, keys
        :data:`~ionocraft.records.FLIGHT_COLUMNS`); ``published_steps``: the published
        metric's denominator in steps (default max_steps; an MBRL trial 0 shorter than the
        trials keeps their 10 s)."""
        return {
            STEPS: self.steps.astype(float),
            FLIGHT_TIME: self.flight_time_s,
            CRASHED: self.crashed.astype(float),
            PSI_END: np.degrees(self.psi_end),
            YAW_RATE: self.yaw_rate_deg_s,
            PUBLISHED: self.published_metric(published_steps),
            MAX_THETA: np.degrees(np.nanmax(np.abs(self.states[:, :, THETA]), 1)),
            MAX_PHI: np.degrees(np.nanmax(np.abs(self.states[:, :, PHI]), 1)),
            THETA0: np.degrees(self.states[:, 0, THETA]),
            PHI0: np.degrees(self.states[:, 0, PHI]),
        }

    def with_rows(self, rows: ArrayLike, other: Rollout) -> Rollout:
        """A copy with ``other``'s flights (one per entry of ``rows``) in those robots'
        places (same max_steps)."""
        rows = np.asarray(rows, dtype=np.int64)
        arrays = {}
        for name in ("states", "actions", "choices", "steps", "stop"):
            a = getattr(self, name).copy()
            a[rows] = getattr(other, name)
            arrays[name] = a
        return replace(self, **arrays)

    @classmethod
    def concat(cls, parts: Sequence[Rollout]) -> Rollout:
        """The flights of all ``parts``, in order (same max_steps and time step); plan_ms is
        their mean weighted by robot-steps flown."""
        if not parts:
            raise ValueError("concat needs at least one Rollout")
        first = parts[0]
        if any((p.max_steps, p.control_dt_s, p.states.shape[1:])
               != (first.max_steps, first.control_dt_s, first.states.shape[1:])
               for p in parts[1:]):
            raise ValueError("concat: the rollouts differ in max_steps, time step or length")

        def cat(name: str) -> NDArray[Any]:
            return np.concatenate([getattr(p, name) for p in parts])

        n = np.array([p.steps.sum() for p in parts], dtype=float)  # per robot-step
        plan = np.array([p.plan_ms for p in parts], dtype=float)
        ok = np.isfinite(plan)
        plan_ms = float(np.sum(plan[ok] * n[ok]) / np.sum(n[ok])) if ok.any() else float("nan")
        return replace(first, states=cat("states"), actions=cat("actions"),
                       choices=cat("choices"), steps=cat("steps"), stop=cat("stop"),
                       plan_ms=plan_ms)

    def to_arrays(self) -> dict[str, NDArray[Any]]:
        return {"states": self.states, "actions": self.actions, "choices": self.choices,
                "steps": self.steps, "crashed": self.crashed, "stop": self.stop,
                "plan_ms": np.asarray(self.plan_ms),
                "control_dt_s": np.asarray(self.control_dt_s),
                "max_steps": np.asarray(self.max_steps)}

    @classmethod
    def from_arrays(cls, d: Any) -> Rollout:
        """From :meth:`to_arrays` (files written before stop reasons existed hold only
        ``crashed``: a crash reads as ATTITUDE, the rest as TIME_LIMIT)."""
        names = set(getattr(d, "files", d))
        steps = np.asarray(d["steps"])
        if "stop" in names:
            stop = np.asarray(d["stop"])
        else:
            stop = np.where(np.asarray(d["crashed"]), StopReason.ATTITUDE,
                            StopReason.TIME_LIMIT).astype(np.int64)
        states = np.asarray(d["states"])
        return cls(states, np.asarray(d["actions"]), np.asarray(d["choices"]), steps, stop,
                   float(np.asarray(d["control_dt_s"])) if "control_dt_s" in names else 0.01,
                   int(np.asarray(d["max_steps"])) if "max_steps" in names
                   else states.shape[1] - 1,
                   float(np.asarray(d["plan_ms"])))


def rollout(policy: Any, sim: Any, x0: ArrayLike, max_steps: int, *,
            crash_angle_rad: float | None = None) -> Rollout:
    """Fly ``sim``'s robots from ``x0`` (R, 12) under ``policy`` until each stops.

    Args:
        policy: a :class:`Policy` (``choices()``, if it has one, gives the primitive index it
            chose at the last step, recorded per robot).
        sim: a :class:`~ionocraft.sim.BatchSimulator` (its noise streams, robots, preset).
        x0: start states.
        max_steps: control-step limit.
        crash_angle_rad: attitude limit (default: the preset's ``max_attitude_rad``).
    """
    from ionocraft.rewards import crashed

    n = sim.n
    steps_max = int(max_steps)
    if steps_max < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps!r}")
    limit = sim.params.max_attitude_rad if crash_angle_rad is None else float(crash_angle_rad)
    states = np.full((n, steps_max + 1, N_STATES), np.nan)
    actions = np.full((n, steps_max, N_ACTIONS), np.nan)
    choices = np.full((n, steps_max), -1, dtype=np.int64)
    steps = np.zeros(n, dtype=np.int64)
    stop = np.zeros(n, dtype=np.int64)
    states[:, 0] = sim.reset(x0)
    policy.reset(None)
    alive = np.ones(n, dtype=bool)
    plan_time, plan_count = 0.0, 0
    for t in range(steps_max):
        idx = np.flatnonzero(alive)
        if idx.size == 0:
            break
        t0 = time.perf_counter()
        u = np.asarray(policy.act(states[idx, t], idx), dtype=float)
        plan_time += time.perf_counter() - t0
        plan_count += idx.size
        ch = policy.choices() if hasattr(policy, "choices") else None
        x = sim.step(u, idx, on_invalid="mask")
        valid = sim.last_valid
        states[idx, t + 1] = x
        actions[idx, t] = u
        if ch is not None and len(ch) == idx.size:
            choices[idx, t] = ch
        steps[idx] += 1
        bad = idx[~valid]
        stop[bad] = StopReason.SINGULAR
        down = idx[valid & np.asarray(crashed(x, limit))]
        stop[down] = StopReason.ATTITUDE
        alive[bad] = alive[down] = False
    stop[alive] = StopReason.TIME_LIMIT
    plan_ms = 1e3 * plan_time / plan_count if plan_count else float("nan")
    return Rollout(states, actions, choices, steps, stop, sim.params.control_dt_s, steps_max,
                   plan_ms)
