"""Readers of flight-log files (``.csv`` and ``.npz``) into :class:`FlightLog` in SI units."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ionocraft.models.data import Transitions
from ionocraft.models.logs.checks import (
    _check_plausible,
    _check_time,
    _check_values,
    _err,
    _factor,
    _unwrap_yaw,
)
from ionocraft.models.logs.schema import (
    _CONVERT,
    _SUFFIX,
    ACTION_NAMES,
    ACTION_UNIT,
    DT_TOLERANCE,
    OPTIONAL_STATES,
    STATE_UNITS,
    FlightLog,
)
from ionocraft.params import N_ACTIONS, N_STATES, STATE_NAMES


def _csv_column(header: list[str], base: str, expected: str, path: Path,
                optional: bool) -> tuple[int | None, float]:
    """Index and unit factor of ``base_<unit>`` in ``header`` (None if optional and absent)."""
    hits = [(i, h[len(base) + 1:]) for i, h in enumerate(header)
            if h.startswith(base + "_") and h[len(base) + 1:] in _CONVERT[expected]]
    if len(hits) > 1:
        raise _err(path, f"columns {', '.join(header[i] for i, _ in hits)} all give {base}; "
                         "keep one")
    if not hits:
        if optional:
            return None, 1.0
        near = [h for h in header if h.startswith(base + "_")]
        hint = f" (found {', '.join(near)}: unit suffix not understood)" if near else ""
        want = f"{base}_{_SUFFIX[expected]}"
        raise _err(path, f"missing column {want}{hint}; a flight-log CSV needs t_s, the "
                         "attitude columns psi_rad, theta_rad, phi_rad, omega_x_rad_s, "
                         "omega_y_rad_s, omega_z_rad_s and the forces F1_N .. F4_N (see "
                         "ionocraft.models.logs)")
    i, unit = hits[0]
    return i, _factor(path, f"column {header[i]}", unit, expected)


def _read_csv(path: Path) -> FlightLog:
    with open(path, newline="") as fh:
        lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    reader = csv.reader(lines)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise _err(path, "empty file (no header row)") from None
    body = list(reader)
    if not body:
        raise _err(path, "no data rows after the header")
    if "t_s" not in header:
        raise _err(path, "missing column t_s (time in s)")
    cols: list[tuple[int | None, float]] = []
    names: list[str] = []
    for i, (name, unit) in enumerate(zip(STATE_NAMES, STATE_UNITS, strict=True)):
        cols.append(_csv_column(header, name, unit, path, optional=i in OPTIONAL_STATES))
    for a in ACTION_NAMES:
        cols.append(_csv_column(header, a, ACTION_UNIT, path, optional=False))
    for (idx, _), base in zip(cols, (*STATE_NAMES, *ACTION_NAMES), strict=True):
        names.append(header[idx] if idx is not None else base)
    n = len(body)
    data = np.full((n, 1 + N_STATES + N_ACTIONS), np.nan)
    t_idx = header.index("t_s")
    for r, row in enumerate(body):
        if len(row) != len(header):
            raise _err(path, f"data row {r} has {len(row)} fields, the header {len(header)}")
        for c, (idx, factor) in enumerate([(t_idx, 1.0), *cols]):
            if idx is None:
                continue
            cell = row[idx].strip()
            if cell == "" or cell.lower() == "nan":
                continue
            try:
                data[r, c] = float(cell) * factor
            except ValueError:
                col = "t_s" if c == 0 else names[c - 1]
                raise _err(path, f"column {col}: {cell!r} in data row {r} is not a number"
                           ) from None
    t = data[:, 0]
    dt = _check_time(path, t)
    states, actions = data[:, 1:1 + N_STATES], data[:-1, 1 + N_STATES:]
    _check_values(path, states, actions, names, "data row")
    states = _unwrap_yaw(states)
    _check_plausible(path, states, actions, dt, names, [f == 1.0 for _, f in cols],
                     "data row")
    return FlightLog(states, actions, dt, t, path)


def _read_npz(path: Path) -> FlightLog:
    states, actions, dt_arr, units, t = _npz_arrays(path)
    actions, dt = _check_npz_shapes(path, states, actions, dt_arr, units)
    names = [*STATE_NAMES, *ACTION_NAMES]
    expected = [*STATE_UNITS, *[ACTION_UNIT] * N_ACTIONS]
    f = np.array([_factor(path, f"units[{i}] ({names[i]})", u, e)
                  for i, (u, e) in enumerate(zip(units, expected, strict=True))])
    states = states * f[:N_STATES]
    actions = actions * f[N_STATES:]
    t = _npz_time(path, t, states.shape[0], dt)
    _check_values(path, states, actions, names, "sample")
    states = _unwrap_yaw(states)
    _check_plausible(path, states, actions, dt, names, list(f == 1.0), "sample")
    return FlightLog(states, actions, dt, t, path)


_NpzArrays = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], list[str],
                   NDArray[np.float64] | None]


def _npz_arrays(path: Path) -> _NpzArrays:
    """The archive's states, actions, dt_s, units and (optional) t_s, as read: real arrays
    (units as strings), shapes not yet checked."""
    import zipfile

    unreadable = (OSError, ValueError, EOFError, zipfile.BadZipFile)  # truncated, garbled
    try:
        z = np.load(path, allow_pickle=False)
    except unreadable as exc:
        raise _err(path, f"not a readable .npz file ({exc})") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise _err(path, "not an .npz archive (a single .npy array?); a flight-log .npz "
                         "is written by numpy.savez with states, actions, dt_s and units")

    def real(name: str) -> NDArray[np.float64]:
        try:
            a = np.asarray(z[name])
        except unreadable as exc:
            raise _err(path, f"{name}: cannot be read ({exc})") from None
        if a.dtype.kind not in "biuf":
            raise _err(path, f"{name}: holds {a.dtype} values; a flight log holds real "
                             "numbers (float or integer arrays)")
        return a.astype(float)

    with z:
        missing = [k for k in ("states", "actions", "dt_s", "units") if k not in z.files]
        if missing:
            raise _err(path, f"missing array(s) {', '.join(missing)}; a flight-log .npz "
                             "holds states (T + 1, 12), actions (T, 4), dt_s and units (16,)")
        states = real("states")
        actions = real("actions")
        dt_arr = real("dt_s")
        try:
            units = [str(u) for u in np.asarray(z["units"]).ravel()]
        except unreadable as exc:
            raise _err(path, f"units: cannot be read ({exc})") from None
        t = real("t_s") if "t_s" in z.files else None
    return states, actions, dt_arr, units, t


def _check_npz_shapes(path: Path, states: NDArray[np.float64], actions: NDArray[np.float64],
                      dt_arr: NDArray[np.float64],
                      units: list[str]) -> tuple[NDArray[np.float64], float]:
    """States (T + 1, 12), actions (T, 4) (a final row of forces dropped), one positive dt_s
    and 16 units; returns the actions and dt (s)."""
    if states.ndim != 2 or states.shape[1] != N_STATES:
        raise _err(path, f"states: expected shape (T + 1, {N_STATES}), got {states.shape}")
    if actions.ndim != 2 or actions.shape[1] != N_ACTIONS:
        raise _err(path, f"actions: expected shape (T, {N_ACTIONS}), got {actions.shape}")
    if actions.shape[0] == states.shape[0]:  # a final row of forces: ignored
        actions = actions[:-1]
    if actions.shape[0] != states.shape[0] - 1:
        raise _err(path, f"actions: expected T = {states.shape[0] - 1} rows (one fewer than "
                         f"states), got {actions.shape[0]}")
    if dt_arr.size != 1 or not float(dt_arr) > 0:
        raise _err(path, f"dt_s: expected one positive number, got {dt_arr!r}")
    dt = float(dt_arr)
    if len(units) != N_STATES + N_ACTIONS:
        raise _err(path, f"units: expected {N_STATES + N_ACTIONS} strings (12 states, then 4 "
                         f"forces), got {len(units)}")
    return actions, dt


def _npz_time(path: Path, t: NDArray[np.float64] | None, n: int,
              dt: float) -> NDArray[np.float64]:
    """The ``n`` sample times (s): ``t_s`` when given (one per state, spaced ``dt``), else
    ``k dt``."""
    if t is None:
        return np.asarray(np.arange(n) * dt, dtype=np.float64)
    if t.shape != (n,):
        raise _err(path, f"t_s: expected shape ({n},), got {t.shape}")
    dt_t = _check_time(path, t)
    if abs(dt_t - dt) > DT_TOLERANCE * dt:
        raise _err(path, f"dt_s = {dt:g} s but t_s is spaced {dt_t:g} s")
    return t


def read_flight_log(path: str | Path) -> FlightLog:
    """Read one flight-log file (``.csv`` or ``.npz``; see the module doc) into SI units."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such flight log")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return _read_csv(path)
    if suffix == ".npz":
        return _read_npz(path)
    raise _err(path, f"unknown flight-log format {path.suffix!r}; use .csv or .npz")


RUN_FLIGHT_KEYS = ("states", "actions", "steps", "choices")
"""Arrays that mark an MBRL run's flights file (``flights/trial_K.npz``, ``ref_*.npz``:
:meth:`ionocraft.rollout.Rollout.to_arrays`), which holds R robots' flights at once."""


def is_run_flights(path: str | Path) -> bool:
    """Whether ``path`` is an ``.npz`` of an MBRL run's flights (:data:`RUN_FLIGHT_KEYS`, no
    ``units``) rather than one flight log."""
    import zipfile

    p = Path(path)
    if p.suffix.lower() != ".npz" or not p.is_file():
        return False
    try:
        z = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return False     # the flight-log reader names what is wrong with it
    if not isinstance(z, np.lib.npyio.NpzFile):
        return False
    with z:
        return set(RUN_FLIGHT_KEYS) <= set(z.files) and "units" not in z.files


def read_run_flights(path: str | Path) -> list[FlightLog]:
    """An MBRL run's flights file as one :class:`FlightLog` per robot that flew at least one
    step (its finite states up to its stop; simulator units already, SI), each named
    ``<file>[robot j]``."""
    import zipfile

    from ionocraft.rollout import Rollout

    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            fl = Rollout.from_arrays({k: z[k] for k in z.files})
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise _err(p, f"not a readable run flights file ({exc})") from None
    logs = []
    steps = fl.valid_steps()
    for j in range(fl.n_robots):
        n = int(steps[j])
        if n < 1:
            continue
        t = np.arange(n + 1, dtype=np.float64) * float(fl.control_dt_s)
        logs.append(FlightLog(fl.states[j, : n + 1].copy(), fl.actions[j, :n].copy(),
                              float(fl.control_dt_s), t, Path(f"{p}[robot {j}]")))
    if not logs:
        raise _err(p, "no robot in this run flights file flew a step")
    return logs


def read_flight_logs(path: str | Path) -> list[FlightLog]:
    """The flight logs in one file: a flight-log ``.csv`` / ``.npz`` (one), or an MBRL
    run's flights ``.npz`` (one per robot, :func:`read_run_flights`)."""
    if is_run_flights(path):
        return read_run_flights(path)
    return [read_flight_log(path)]


def load_flight_log(path: str | Path, *, drop_final: bool = False) -> Transitions:
    """The transitions of one flight-log file (``.csv`` or ``.npz``, see the module doc).

    ``drop_final``: leave out the flight's last transition (the published training drops
    each flight's final, usually crashing, transition).
    """
    return read_flight_log(path).transitions(drop_final)
