"""The flight-log schema: columns, units and their conversions, and :class:`FlightLog`.

The file formats are described in :mod:`ionocraft.models.logs`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ionocraft.models.data import Transitions
from ionocraft.params import N_STATES, STATE_NAMES

SCHEMA_VERSION = 1
STATE_UNITS: tuple[str, ...] = ("m", "m", "m", "rad", "rad", "rad", "m/s", "m/s", "m/s",
                                "rad/s", "rad/s", "rad/s")
ACTION_NAMES: tuple[str, ...] = ("F1", "F2", "F3", "F4")
ACTION_UNIT = "N"
OPTIONAL_STATES: tuple[int, ...] = (0, 1, 2, 6, 7, 8)
"""Position and velocity: may be missing from a log (NaN then)."""
_SUFFIX = {"m": "m", "m/s": "m_s", "rad": "rad", "rad/s": "rad_s", "N": "N"}
_CONVERT: dict[str, dict[str, float]] = {
    "m": {"m": 1.0, "mm": 1e-3},
    "m/s": {"m/s": 1.0, "m_s": 1.0, "mm/s": 1e-3, "mm_s": 1e-3},
    "rad": {"rad": 1.0, "deg": math.pi / 180},
    "rad/s": {"rad/s": 1.0, "rad_s": 1.0, "deg/s": math.pi / 180, "deg_s": math.pi / 180},
    "N": {"N": 1.0, "mN": 1e-3},
}
DT_TOLERANCE = 0.01
"""Largest relative deviation of one sample interval from the median interval."""
CSV_COLUMNS: tuple[str, ...] = (
    "t_s", *(f"{n}_{_SUFFIX[u]}" for n, u in zip(STATE_NAMES, STATE_UNITS, strict=True)),
    *(f"{a}_{ACTION_UNIT}" for a in ACTION_NAMES))
"""The columns :func:`write_flight_log` writes, in order (SI units)."""


class FlightLogError(ValueError):
    """A flight log that does not follow the schema (the message names file and column)."""


@dataclass
class FlightLog:
    """One logged flight in simulator units: ``states`` (T + 1, 12), ``actions`` (T, 4) N,
    ``dt_s``, ``t_s`` (T + 1,), and the file it came from."""

    states: NDArray[np.float64]
    actions: NDArray[np.float64]
    dt_s: float
    t_s: NDArray[np.float64]
    path: Path | None = None

    @property
    def n_transitions(self) -> int:
        return int(self.actions.shape[0])

    def transitions(self, drop_final: bool = False) -> Transitions:
        """All transitions (without the last one with ``drop_final``)."""
        n = self.n_transitions - (1 if drop_final and self.n_transitions > 0 else 0)
        return Transitions.from_flight(self.states[: n + 1], self.actions[:n])

    def segment(self, start: int, stop: int | None = None) -> FlightLog:
        """Transitions ``start .. stop - 1`` as a flight (states ``start .. stop``)."""
        stop = self.n_transitions if stop is None else stop
        return FlightLog(self.states[start:stop + 1], self.actions[start:stop], self.dt_s,
                         self.t_s[start:stop + 1], self.path)

    def split_newest(self, holdout: float) -> tuple[FlightLog, FlightLog]:
        """(oldest part, newest ``round(holdout * T)`` transitions): a time-ordered split
        whose two parts share the boundary state."""
        if not 0.0 <= holdout < 1.0:
            raise ValueError(f"holdout must lie in [0, 1), got {holdout!r}")
        k = self.n_transitions - int(round(holdout * self.n_transitions))
        return self.segment(0, k), self.segment(k)

    def missing_states(self) -> list[str]:
        """Names of the states this log does not hold (all NaN)."""
        return [STATE_NAMES[i] for i in range(N_STATES) if np.isnan(self.states[:, i]).all()]
