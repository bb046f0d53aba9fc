"""Flight logs: the file schema for logged (real or simulated) flights, and its loader.

One file holds one flight sampled at a fixed period dt: states x_0 .. x_T and the thruster
forces u_0 .. u_{T-1}, u_k held from t_k to t_{k+1} (zero-order hold). Two formats:

**CSV** (``.csv``): a header row naming the columns, one row per sample. Lines starting with
``#`` are comments (free-form metadata) and are skipped.

* ``t_s``: time (s), uniformly spaced by dt (each interval within 1 % of the median);
* ``X_m``, ``Y_m``, ``Z_m``: position (m), inertial frame -- optional (see below);
* ``psi_rad``, ``theta_rad``, ``phi_rad``: yaw, pitch, roll (rad), Z-Y-X Euler angles (yaw
  may wrap at +-pi: it is unwrapped on loading);
* ``v_x_m_s``, ``v_y_m_s``, ``v_z_m_s``: body-frame velocity (m/s) -- optional;
* ``omega_x_rad_s``, ``omega_y_rad_s``, ``omega_z_rad_s``: body rates (rad/s);
* ``F1_N`` .. ``F4_N``: thruster forces (N) applied from this row's time to the next row's
  (the last row's forces are left empty, or ignored).

Other units are accepted through the suffix: ``_deg`` for angles, ``_deg_s`` for rates,
``_mN`` for forces, ``_mm`` / ``_mm_s`` for position / velocity (converted on loading).
Column order is free and other columns are ignored. Position and velocity columns may be
left out (an IMU-only log): those states are then NaN, which models that neither see nor
predict them (the ``published`` profile: psi, theta, phi, omega) do not mind;
``ionocraft fit-model`` refuses a profile that needs them.

**NPZ** (``.npz``, :func:`numpy.savez`): ``states`` (T + 1, 12) in the simulator's state
order, ``actions`` (T, 4), ``dt_s`` (scalar), ``units`` (16,) strings -- the units of the
12 states then of the 4 forces, e.g. ``["m", "m", "m", "rad", "rad", "rad", "m/s", "m/s",
"m/s", "rad/s", "rad/s", "rad/s", "N", "N", "N", "N"]`` (``deg``, ``deg/s``, ``mN``, ``mm``,
``mm/s`` are converted); optionally ``t_s`` (T + 1,).

:func:`load_flight_log` reads either into :class:`~ionocraft.models.Transitions`;
:func:`read_flight_log` keeps the flight (:class:`FlightLog`); :func:`write_flight_log`
writes one (``ionocraft demo`` writes its ``flight.csv`` with it). Every problem raises
:class:`FlightLogError` naming the file, and the column or row where there is one -- also a
value no flight of this robot can have (:data:`PLAUSIBLE`: e.g. a pitch beyond pi "rad" is
likely degrees in a radian column, a force above 7.5 mN "N" likely millinewtons), and arrays
that are not real numbers (complex, strings).

:func:`fit_flight_logs` trains a model of a profile on logs and scores it on each log's
newest part with open-loop multi-step rollouts (:func:`multistep_errors`); this is
``ionocraft fit-model``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft.models.data import Transitions
from ionocraft.params import N_ACTIONS, N_STATES, STATE_NAMES, IonocraftParams
from ionocraft.seeding import torch_seeded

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
    names = [*STATE_NAMES, *ACTION_NAMES]
    expected = [*STATE_UNITS, *[ACTION_UNIT] * N_ACTIONS]
    f = np.array([_factor(path, f"units[{i}] ({names[i]})", u, e)
                  for i, (u, e) in enumerate(zip(units, expected, strict=True))])
    states = states * f[:N_STATES]
    actions = actions * f[N_STATES:]
    if t is None:
        t = np.arange(states.shape[0]) * dt
    elif t.shape != (states.shape[0],):
        raise _err(path, f"t_s: expected shape ({states.shape[0]},), got {t.shape}")
    else:
        dt_t = _check_time(path, t)
        if abs(dt_t - dt) > DT_TOLERANCE * dt:
            raise _err(path, f"dt_s = {dt:g} s but t_s is spaced {dt_t:g} s")
    _check_values(path, states, actions, names, "sample")
    states = _unwrap_yaw(states)
    _check_plausible(path, states, actions, dt, names, list(f == 1.0), "sample")
    return FlightLog(states, actions, dt, t, path)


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


def load_flight_log(path: str | Path, *, drop_final: bool = False) -> Transitions:
    """The transitions of one flight-log file (``.csv`` or ``.npz``, see the module doc).

    ``drop_final``: leave out the flight's last transition (the published training drops
    each flight's final, usually crashing, transition).
    """
    return read_flight_log(path).transitions(drop_final)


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


# ------------------------------------------------------------------ fitting a model to logs
STATE_GROUPS: dict[str, tuple[tuple[int, ...], str, float]] = {
    "angles": ((3, 4, 5), "deg", 180 / math.pi),
    "rates": ((9, 10, 11), "deg/s", 180 / math.pi),
    "position": ((0, 1, 2), "m", 1.0),
    "velocity": ((6, 7, 8), "m/s", 1.0),
}
"""Error groups: state indices, reported unit, factor from SI to that unit."""
DEFAULT_HORIZONS: tuple[int, ...] = (1, 5, 10, 25)


def multistep_errors(dynamics: Any, logs: Sequence[FlightLog],
                     horizons: Sequence[int] = DEFAULT_HORIZONS, robot: int = 0) -> (
        dict[str, Any]):
    """Open-loop k-step prediction error of a learned model on logged flights.

    From every sample s of every log with s + k <= T, the model is rolled out k steps with the
    logged forces (its own predictions fed back, no correction) and compared with the logged
    x_{s+k}. Per state group of :data:`STATE_GROUPS` that the model predicts: the RMSE over
    all windows and the group's states, in deg (angles), deg/s (rates), m, m/s; beside it the
    same for "nothing changes" (x_{s+k} predicted as x_s), the baseline a model has to beat.

    Returns ``{"horizons", "dt_s", "windows" (per k), "groups": {name: {"unit", "states",
    "model" (per k), "persistence" (per k), "per_state": {state: per k}}}}``; NaN where no log
    is long enough.
    """
    import torch

    hs = sorted({int(k) for k in horizons})
    if not hs or hs[0] < 1:
        raise ValueError(f"horizons must be positive step counts, got {list(horizons)}")
    targets = set(int(i) for i in dynamics.target_index.tolist())
    groups = {g: v for g, v in STATE_GROUPS.items() if set(v[0]) <= targets}
    idx = sorted({i for v in groups.values() for i in v[0]})
    sq_model = np.zeros((len(hs), N_STATES))
    sq_hold = np.zeros((len(hs), N_STATES))
    count = np.zeros(len(hs))
    kmax = hs[-1]
    for log in logs:
        n = log.n_transitions
        if n < 1:
            continue
        steps = min(kmax, n)
        x_true = log.states
        starts = np.arange(n)
        x = torch.as_tensor(x_true[starts], dtype=torch.float32)[None]  # (1, K, 12)
        pad = np.concatenate([log.actions, np.repeat(log.actions[-1:], steps, axis=0)])
        for j in range(1, steps + 1):
            u = torch.as_tensor(pad[starts + j - 1], dtype=torch.float32)[None]
            x = dynamics.predict(x, u, index=torch.tensor([robot]))
            if j not in hs:
                continue
            ok = starts + j <= n
            if not ok.any():
                continue
            pred = x[0].double().cpu().numpy()[ok]
            true = x_true[starts[ok] + j]
            hold = x_true[starts[ok]]
            h = hs.index(j)
            sq_model[h] += ((pred - true) ** 2).sum(axis=0)
            sq_hold[h] += ((hold - true) ** 2).sum(axis=0)
            count[h] += int(ok.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        mse_model = sq_model / count[:, None]
        mse_hold = sq_hold / count[:, None]
    out: dict[str, Any] = {"horizons": hs, "dt_s": logs[0].dt_s if logs else None,
                           "windows": [int(c) for c in count], "groups": {}}
    for name, (states, unit, factor) in groups.items():
        sl = list(states)
        out["groups"][name] = {
            "unit": unit, "states": [STATE_NAMES[i] for i in sl],
            "model": [float(factor * np.sqrt(mse_model[h, sl].mean())) for h in range(len(hs))],
            "persistence": [float(factor * np.sqrt(mse_hold[h, sl].mean()))
                            for h in range(len(hs))],
            "per_state": {STATE_NAMES[i]: [float(factor * np.sqrt(mse_model[h, i]))
                                           for h in range(len(hs))] for i in sl},
        }
    out["state_index"] = idx
    return out


@dataclass
class LogFit:
    """What :func:`fit_flight_logs` returns: the model, its errors and the bookkeeping."""

    dynamics: Any
    errors: dict[str, Any]
    report: dict[str, Any]


def fit_flight_logs(paths: Sequence[str | Path], *, profile: str = "published",
                    holdout: float = 0.2, horizons: Sequence[int] = DEFAULT_HORIZONS,
                    seed: int = 0, model_overrides: dict[str, Any] | None = None,
                    train_overrides: dict[str, Any] | None = None) -> LogFit:
    """Train the probabilistic model of ``profile`` on logged flights; held-out errors.

    Each log is split in time: its oldest ``1 - holdout`` of transitions train one model
    (all logs together, one robot), its newest ``holdout`` are held out and scored with
    :func:`multistep_errors` and the one-step NLL. The profile's other settings apply
    (``drop_final_transition``: each log's last transition is left out); its own
    ``TrainConfig.holdout`` is replaced by this per-log split. ``model_overrides`` /
    ``train_overrides``: fields of :class:`~ionocraft.models.ModelConfig` /
    :class:`~ionocraft.models.TrainConfig` to change (e.g. ``{"epochs": 3}``).
    """
    import dataclasses
    import time

    from ionocraft.models.train import evaluate_nll, get_profile, train_dynamics

    if not paths:
        raise ValueError("no flight logs given")
    if not 0.0 < holdout < 1.0:
        raise ValueError(f"holdout must lie in (0, 1), got {holdout!r}")
    model, train = get_profile(profile)
    model = dataclasses.replace(model, **(model_overrides or {}))
    train = dataclasses.replace(train, **{**(train_overrides or {}), "holdout": 0.0})
    logs = [read_flight_log(p) for p in paths]
    dt = logs[0].dt_s
    for lg in logs[1:]:
        if abs(lg.dt_s - dt) > 1e-6 * dt:
            raise ValueError(f"{lg.path}: sampled every {lg.dt_s:g} s, but {logs[0].path} "
                             f"every {dt:g} s; one model needs one time step")
    needed = sorted(set(model.state_index) | set(model.target_index))
    for lg in logs:
        gone = [STATE_NAMES[i] for i in needed if np.isnan(lg.states[:, i]).all()]
        if gone:
            raise ValueError(f"{lg.path}: profile {profile!r} needs the states "
                             f"{', '.join(gone)}, which this log does not hold (use the "
                             "'published' profile for attitude-only logs)")
    if train.drop_final_transition:
        logs = [lg.segment(0, lg.n_transitions - 1) if lg.n_transitions > 1 else lg
                for lg in logs]
    splits = [lg.split_newest(holdout) for lg in logs]
    for lg, (tr, te) in zip(logs, splits, strict=True):
        if tr.n_transitions < 1 or te.n_transitions < 1:
            raise ValueError(f"{lg.path}: {lg.n_transitions} transitions are too few to "
                             f"split {1 - holdout:.0%} / {holdout:.0%}")
    data = Transitions.concat([tr.transitions() for tr, _ in splits])
    test = Transitions.concat([te.transitions() for _, te in splits])
    t0 = time.perf_counter()
    gen = torch_seeded(seed)
    dyn, result = train_dynamics([data], model, train, [gen], control_dt_s=dt)
    train_s = time.perf_counter() - t0
    last = np.asarray(result.epoch_nll[-1] if len(result.epoch_nll) else [0.0], dtype=float)
    if not np.isfinite(last[~np.isnan(last)]).all() or np.isnan(last).all():
        raise ValueError(f"training diverged on {', '.join(str(lg.path) for lg in logs)}: the "
                         "training NLL is not finite (check the logs' values and units)")
    errors = multistep_errors(dyn, [te for _, te in splits], horizons)
    test_nll = float(evaluate_nll(dyn, [test])[0])
    report = {
        "schema_version": SCHEMA_VERSION,
        "logs": [{"path": str(lg.path), "transitions": lg.n_transitions,
                  "train_transitions": tr.n_transitions, "test_transitions": te.n_transitions,
                  "missing_states": lg.missing_states()}
                 for lg, (tr, te) in zip(logs, splits, strict=True)],
        "dt_s": dt, "profile": profile, "model": model.to_dict(), "train": train.to_dict(),
        "holdout": holdout, "seed": int(seed), "train_s": train_s,
        "train_nll_last_epoch": (float(np.nanmean(result.epoch_nll[-1]))
                                 if len(result.epoch_nll) else None),
        "test_one_step_nll": test_nll,
        "multistep": errors,
    }
    if not math.isfinite(test_nll):
        raise ValueError("the fitted model's held-out one-step NLL is not finite (the held-out "
                         "data lie far outside the training data: check the logs' values "
                         "and units)")
    return LogFit(dyn, errors, report)


__all__ = ["ACTION_NAMES", "CSV_COLUMNS", "FlightLog", "FlightLogError", "SCHEMA_VERSION",
           "STATE_GROUPS", "STATE_UNITS", "LogFit", "fit_flight_logs", "load_flight_log",
           "multistep_errors", "read_flight_log", "write_flight_log"]
