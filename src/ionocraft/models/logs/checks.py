"""Checks of a flight log's values: units, time base, finite and plausible values.

Every problem raises :class:`~ionocraft.models.logs.schema.FlightLogError` naming the file,
and the column or row where there is one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ionocraft.models.logs.schema import (
    _CONVERT,
    ACTION_UNIT,
    DT_TOLERANCE,
    OPTIONAL_STATES,
    STATE_UNITS,
    FlightLogError,
)
from ionocraft.params import N_ACTIONS, N_STATES, IonocraftParams


def _err(path: Path | str, msg: str) -> FlightLogError:
    return FlightLogError(f"{path}: {msg}")


def _factor(path: Path | str, what: str, unit: str, expected: str) -> float:
    try:
        return _CONVERT[expected][unit]
    except KeyError:
        ok = ", ".join(repr(u) for u in _CONVERT[expected])
        raise _err(path, f"{what}: unit {unit!r} not understood; use one of {ok}") from None


def _check_time(path: Path | str, t: NDArray[np.float64]) -> float:
    if t.size < 2:
        raise _err(path, f"needs at least two samples, got {t.size}")
    if not np.isfinite(t).all():
        row = int(np.flatnonzero(~np.isfinite(t))[0])
        raise _err(path, f"column t_s: not a number in sample {row}")
    d = np.diff(t)
    dt = float(np.median(d))
    if not dt > 0:
        raise _err(path, "column t_s: time must increase")
    bad = np.flatnonzero(np.abs(d - dt) > DT_TOLERANCE * dt)
    if bad.size:
        i = int(bad[0])
        raise _err(path, f"column t_s: sampling is not uniform: samples {i} -> {i + 1} are "
                         f"{d[i]:.6g} s apart, the median interval is {dt:.6g} s (resample "
                         "the log to a fixed period first)")
    return dt


def _check_values(path: Path | str, states: NDArray[np.float64],
                  actions: NDArray[np.float64], names: Sequence[str], rows: str) -> None:
    for i in range(N_STATES):
        col = states[:, i]
        if i in OPTIONAL_STATES and np.isnan(col).all():
            continue
        bad = np.flatnonzero(~np.isfinite(col))
        if bad.size:
            raise _err(path, f"{names[i]}: not a finite number in {rows} {int(bad[0])}")
    for j in range(N_ACTIONS):
        bad = np.flatnonzero(~np.isfinite(actions[:, j]))
        if bad.size:
            raise _err(path, f"{names[N_STATES + j]}: not a finite number in {rows} "
                             f"{int(bad[0])} (only the last sample may leave forces empty)")


PLAUSIBLE: dict[str, tuple[float, str]] = {
    "m": (1000.0, "mm in a metre column"),
    "m/s": (100.0, "mm/s in an m/s column"),
    "rad": (math.pi, "degrees in a radian column"),
    "rad/s": (200.0, "deg/s in a rad/s column"),
    "N": (10 * IonocraftParams().max_force_N, "mN in a newton column"),
}
"""Largest physical magnitude per unit (after conversion to SI), and the unit mistake a
larger value most likely is. Position 1 km and velocity 100 m/s are far beyond a 4 cm
flyer's room; pitch and roll are Z-Y-X Euler angles (|theta| <= pi/2, |phi| <= pi), so a
value beyond pi is not an angle in radians (yaw is unwrapped and may grow: its step-to-step
change, as a rate, is checked against the rate bound); 200 rad/s is 32 turns a second;
forces: ten times the largest thruster force, 0.75 mN (``IonocraftParams.max_force_N``)."""


def _check_plausible(path: Path | str, states: NDArray[np.float64],
                     actions: NDArray[np.float64], dt: float, names: Sequence[str],
                     si: Sequence[bool], rows: str) -> None:
    """Refuse values no flight of this robot can have, naming the column, the value, the
    limit and, for a column given in SI units (``si``), the likely unit mistake
    (:data:`PLAUSIBLE`)."""
    cols = [(states[:, i], names[i], STATE_UNITS[i], si[i]) for i in range(N_STATES)
            if i != 3]
    cols += [(np.abs(np.diff(states[:, 3])) / dt, f"{names[3]} (its change per step as a "
              "rate)", "rad/s", si[3])]
    cols += [(actions[:, j], names[N_STATES + j], ACTION_UNIT, si[N_STATES + j])
             for j in range(N_ACTIONS)]
    for col, name, unit, in_si in cols:
        limit, mistake = PLAUSIBLE[unit]
        with np.errstate(invalid="ignore"):
            bad = np.flatnonzero(np.abs(col) > limit)
        if bad.size:
            k = int(bad[np.argmax(np.abs(col[bad]))])
            hint = (f"{mistake}? Name the column's unit (see the flight-log schema)"
                    if in_si else "check the data and its unit")
            raise _err(path, f"{name}: {col[k]:.4g} {unit} in {rows} {k} is not physical for "
                             f"this robot (limit {limit:g} {unit}); {hint}")


def _unwrap_yaw(states: NDArray[np.float64]) -> NDArray[np.float64]:
    states = states.copy()
    states[:, 3] = np.unwrap(states[:, 3])
    return states
