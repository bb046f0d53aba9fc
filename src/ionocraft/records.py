"""The rows that cross modules, typed: one flight's metrics, an MBRL trial or reference row,
a summary row, a yaw-limit row -- and the metric and column names, spelled once.

The CSV column lists derive from these types (:data:`TRIAL_COLUMNS` is the required keys of
:class:`TrialRow`, in its order), so a misspelt column is a type error, not a ``KeyError``
hours later. The readers of :mod:`ionocraft.runs` return these types; the values are the
plain numbers, strings and booleans the tables hold.

Columns (units in the names; rates deg/s, angles deg, times s):

* a flight (:meth:`ionocraft.rollout.Rollout.metrics`, one value per robot):
  ``yaw_rate_deg_s`` = |psi_end - psi_0| / T with T = steps x control_dt (the honest metric),
  ``published_metric_deg_s`` = max_t |psi_t| / (max_steps x control_dt) (the published
  code's), ``crashed`` (attitude past the crash limit or a singular state), ...;
* a trial or reference row: the run's keys (condition, seed, trial, robot, controller), the
  reward, the flight's metrics, then what the trial adds (data, NLLs, re-flights, timings);
* a summary row (:func:`ionocraft.mbrl.stats.summarize`): per controller and trial, the
  percentiles of the yaw rate, the published metric's median and max, the crash rate.

The ground floor: this module imports only the standard library.
"""

from typing import Any, Final, Literal, NotRequired, Required, TypedDict

# --------------------------------------------------------------------------- metric names
STEPS: Final = "steps"
"""Control steps flown."""
FLIGHT_TIME: Final = "flight_time_s"
"""steps x control_dt (s)."""
CRASHED: Final = "crashed"
"""Attitude past the crash limit, or a singular state."""
PSI_END: Final = "psi_end_deg"
"""The last finite yaw (deg)."""
YAW_RATE: Final = "yaw_rate_deg_s"
"""|psi_end - psi_0| / T (deg/s): the honest metric."""
PUBLISHED: Final = "published_metric_deg_s"
"""max_t |psi_t| / (max_steps x control_dt) (deg/s): the published code's metric."""
MAX_THETA: Final = "max_abs_theta_deg"
MAX_PHI: Final = "max_abs_phi_deg"
THETA0: Final = "theta0_deg"
PHI0: Final = "phi0_deg"


# --------------------------------------------------------------------------- a flight
class FlightRow(TypedDict):
    """One robot's flight metrics, as :meth:`~ionocraft.rollout.Rollout.metrics` holds them
    (per robot, as floats; ``steps`` and ``crashed`` too)."""

    steps: float
    flight_time_s: float
    crashed: float
    psi_end_deg: float
    yaw_rate_deg_s: float
    published_metric_deg_s: float
    max_abs_theta_deg: float
    max_abs_phi_deg: float
    theta0_deg: float
    phi0_deg: float


FLIGHT_COLUMNS: tuple[str, ...] = tuple(FlightRow.__annotations__)
"""The metric columns every flight record holds, in the order they are written."""

FlightMetric = Literal["steps", "flight_time_s", "crashed", "psi_end_deg", "yaw_rate_deg_s",
                       "published_metric_deg_s", "max_abs_theta_deg", "max_abs_phi_deg",
                       "theta0_deg", "phi0_deg"]
"""A flight metric's name (a key of :class:`FlightRow`, and of every trial and reference row):
a function that reads "some metric" of rows takes one of these, so a misspelt one is a type
error."""


# --------------------------------------------------------------------------- run tables
class _FlightRecord(TypedDict, total=False):
    """What every flight record of a run table starts with (trials.csv, references.csv); the
    required keys are the columns a reader checks."""

    condition: Required[str]
    seed: Required[int]
    trial: Required[int]
    robot: Required[int]
    controller: Required[str]
    reward: str
    steps: Required[int]
    flight_time_s: float
    crashed: bool
    psi_end_deg: float
    yaw_rate_deg_s: float
    published_metric_deg_s: float
    max_abs_theta_deg: float
    max_abs_phi_deg: float
    theta0_deg: float
    phi0_deg: float


class ReferenceRow(_FlightRecord, total=False):
    """One robot's reference flight (references.csv, :func:`ionocraft.mbrl.run_reference`);
    the required keys are the columns a reader checks (:data:`REFERENCE_COLUMNS`)."""

    plan_ms: float


class TrialRow(_FlightRecord, total=False):
    """One robot's flight in one MBRL trial (trials.csv, :func:`ionocraft.mbrl.run_trial`);
    the required keys are the columns a reader checks (:data:`TRIAL_COLUMNS`). A planner's
    own columns (its :meth:`~ionocraft.mbrl.controllers.Controller.flight_record`) follow
    the listed ones."""

    model_data_s: float
    data_s: float
    train_nll: float
    test_nll: float
    holdout_nll: float
    reflown: int
    angle_jump: bool
    plan_ms: float
    train_s: float
    inertia_xx_scale: float
    inertia_yy_scale: float
    preset: str


def _required(row_type: Any) -> tuple[str, ...]:
    """A TypedDict's required keys, in its order."""
    return tuple(k for k in row_type.__annotations__ if k in row_type.__required_keys__)


TRIAL_COLUMNS: tuple[str, ...] = _required(TrialRow)
"""The columns a reader of trials.csv requires: ``condition, seed, trial, robot, controller,
steps``."""
REFERENCE_COLUMNS: tuple[str, ...] = _required(ReferenceRow)
"""The columns a reader of references.csv requires (those of :data:`TRIAL_COLUMNS`)."""
TRIAL_ROW_COLUMNS: tuple[str, ...] = tuple(TrialRow.__annotations__)
"""Every listed column of a trial row, in the order trials.csv holds them."""
REFERENCE_ROW_COLUMNS: tuple[str, ...] = tuple(ReferenceRow.__annotations__)
"""Every column of a reference row, in the order references.csv holds them."""
HEADING_COLUMNS: tuple[str, ...] = ("heading_time_to_tol_s", "heading_overshoot_deg",
                                    "heading_settled_rms_deg", "heading_held")
"""The columns that the trial and reference rows of a heading run add after the flight
metrics (:func:`ionocraft.heading.metrics.record_columns`: s, deg, deg, 1.0 / 0.0)."""

Record = TrialRow | ReferenceRow
"""A row :func:`ionocraft.mbrl.stats.summarize` reads: a trial's or a reference's."""


class SummaryRow(TypedDict):
    """Per controller and trial (summary.csv, :func:`ionocraft.mbrl.stats.summarize`): the
    yaw rate's median, 5/35/65/95th percentiles and max (deg/s), the published metric's
    median and max (deg/s), the crash rate, the mean flight time (s) and the median model
    data (s)."""

    controller: str
    trial: int
    n: int
    median: float
    p5: float
    p35: float
    p65: float
    p95: float
    max: float
    published_median: float
    published_max: float
    crash_rate: float
    mean_flight_time_s: float
    model_data_s_median: float


SUMMARY_COLUMNS: tuple[str, ...] = tuple(SummaryRow.__annotations__)
"""The columns of summary.csv, in order."""


# --------------------------------------------------------------------------- yaw limit
class YawLimitRow(TypedDict):
    """One verified yaw limit (:meth:`ionocraft.control.yaw_limit.YawLimitResult.row`; rows of
    :func:`~ionocraft.control.yaw_limit.yaw_limit_rows` add the ``pattern``, a unit's row the
    ``loop`` and not ``wall_s``), as :mod:`ionocraft.report.yaw_limit_section` reads it.
    Rates deg/s, angles deg, from the 10 s flight from rest."""

    preset: str
    window_deg: float
    collective: str
    enforce: str
    force_range_N: list[float]
    yaw_rate_deg_s: float
    orbit_yaw_rate_deg_s: float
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
    predicted_zoh_deg_s: float
    loop_area_rad: float
    loop_weighted_rad: float
    yaw_per_period_rad: float
    periods_searched: list[int]
    rates_by_period_deg_s: dict[str, float]
    best_period_at_edge: bool
    torque_scale: float
    startup_residual: float
    substep_gap: float
    horizon_s: float
    wall_s: NotRequired[float]
    """Left out of a unit's row (a timing, not a result)."""
    robustness: dict[str, Any] | None
    notes: list[str]
    claimed_respected: bool
    pattern: NotRequired[dict[str, Any]]
    """The pattern's forces (rows of ``yaw_limit_rows`` and of the units)."""
    loop: NotRequired[dict[str, list[float]]]
    """A unit's ``theta_deg``, ``phi_deg`` at every substep of the verified flight's last
    period (:func:`ionocraft.experiments.units.yaw_limit_unit`)."""



__all__ = ["CRASHED", "FLIGHT_COLUMNS", "FLIGHT_TIME", "MAX_PHI", "MAX_THETA", "PHI0", "PSI_END",
           "PUBLISHED", "REFERENCE_COLUMNS", "REFERENCE_ROW_COLUMNS", "STEPS", "SUMMARY_COLUMNS",
           "THETA0", "TRIAL_COLUMNS", "TRIAL_ROW_COLUMNS", "YAW_RATE",
           "FlightMetric", "FlightRow", "Record", "ReferenceRow", "SummaryRow", "TrialRow",
           "YawLimitRow"]
