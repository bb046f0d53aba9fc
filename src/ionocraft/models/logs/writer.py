"""The writer of flight-log files (``ionocraft demo``'s ``flight.csv``)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from ionocraft.models.logs.schema import (
    ACTION_UNIT,
    CSV_COLUMNS,
    SCHEMA_VERSION,
    STATE_UNITS,
)
from ionocraft.params import N_ACTIONS, N_STATES


def write_flight_log(path: str | Path, states: ArrayLike, actions: ArrayLike, dt_s: float,
                     *, t0_s: float = 0.0, comment: str | None = None) -> Path:
    """Write one flight in the schema: ``.csv`` (columns :data:`CSV_COLUMNS`, the last row's
    forces empty; ``comment`` as a leading ``#`` line) or ``.npz`` (SI units)."""
    path = Path(path)
    x = np.asarray(states, dtype=float)
    u = np.asarray(actions, dtype=float)
    if x.ndim != 2 or x.shape[1] != N_STATES or u.shape != (x.shape[0] - 1, N_ACTIONS):
        raise ValueError(f"expected states (T + 1, {N_STATES}) and actions (T, {N_ACTIONS}); "
                         f"got {x.shape} and {u.shape}")
    t = t0_s + np.arange(x.shape[0]) * dt_s
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".npz":
        np.savez(path, states=x, actions=u, dt_s=np.float64(dt_s), t_s=t,
                 units=np.array([*STATE_UNITS, *[ACTION_UNIT] * N_ACTIONS]),
                 schema_version=np.int64(SCHEMA_VERSION))
        return path
    if path.suffix.lower() != ".csv":
        raise ValueError(f"{path}: use a .csv or .npz name")
    with open(path, "w", newline="") as fh:
        if comment:
            for line in comment.splitlines():
                fh.write(f"# {line}\n")
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for k in range(x.shape[0]):
            forces = [repr(float(v)) for v in u[k]] if k < u.shape[0] else [""] * N_ACTIONS
            w.writerow([repr(round(float(t[k]), 9)), *(repr(float(v)) for v in x[k]),
                        *forces])
    return path
