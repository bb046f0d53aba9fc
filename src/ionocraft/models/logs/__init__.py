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
:func:`read_flight_logs` also reads an MBRL run's own flights files (``flights/*.npz``:
one log per robot, :func:`read_run_flights`), so ``ionocraft fit-model`` takes them as they are.
:func:`read_flight_log` keeps the flight (:class:`FlightLog`); :func:`write_flight_log`
writes one (``ionocraft demo`` writes its ``flight.csv`` with it). Every problem raises
:class:`FlightLogError` naming the file, and the column or row where there is one -- also a
value no flight of this robot can have (:data:`PLAUSIBLE`: e.g. a pitch beyond pi "rad" is
likely degrees in a radian column, a force above 7.5 mN "N" likely millinewtons), and arrays
that are not real numbers (complex, strings).

:func:`fit_flight_logs` trains a model of a profile on logs and scores it on each log's
newest part with open-loop multi-step rollouts (:func:`multistep_errors`); this is
``ionocraft fit-model``.

Modules: :mod:`~ionocraft.models.logs.schema` (columns, units, :class:`FlightLog`),
:mod:`~ionocraft.models.logs.checks` (time base, finite and plausible values),
:mod:`~ionocraft.models.logs.readers` (CSV and NPZ), :mod:`~ionocraft.models.logs.writer`,
:mod:`~ionocraft.models.logs.fit` (``ionocraft fit-model``).
"""

from __future__ import annotations

from ionocraft.models.logs.checks import PLAUSIBLE
from ionocraft.models.logs.fit import (
    DEFAULT_HORIZONS,
    STATE_GROUPS,
    LogFit,
    fit_flight_logs,
    multistep_errors,
)
from ionocraft.models.logs.readers import (
    load_flight_log,
    read_flight_log,
    read_flight_logs,
    read_run_flights,
)
from ionocraft.models.logs.schema import (
    ACTION_NAMES,
    ACTION_UNIT,
    CSV_COLUMNS,
    DT_TOLERANCE,
    OPTIONAL_STATES,
    SCHEMA_VERSION,
    STATE_UNITS,
    FlightLog,
    FlightLogError,
)
from ionocraft.models.logs.writer import write_flight_log

__all__ = ["ACTION_NAMES", "ACTION_UNIT", "CSV_COLUMNS", "DEFAULT_HORIZONS", "DT_TOLERANCE",
           "OPTIONAL_STATES", "PLAUSIBLE", "SCHEMA_VERSION", "STATE_GROUPS", "STATE_UNITS",
           "FlightLog", "FlightLogError", "LogFit", "fit_flight_logs", "load_flight_log",
           "multistep_errors", "read_flight_log", "read_flight_logs", "read_run_flights",
           "write_flight_log"]
