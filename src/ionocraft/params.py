"""Physical parameters of the ionocraft and the named presets.

Everything is SI: kilograms, metres, seconds, newtons, amperes, volts, radians. Field names
carry their unit. Derived quantities (hover force, torque arm, inertia inverse, substeps per
control step, ...) are properties, never stored defaults, so a preset cannot disagree with
itself.

Presets
-------
``physical``
    SI-consistent with the paper's equations (eqs. thrust, dynam, forces) and Table I:
    torque = l * (signed sum of thruster forces) with l = 1 cm, RK4 integration, the paper's
    text values for initial attitude (U(+-22.5 deg)) and the planner's sampling range
    (U(0, 0.3) mN). This is the honest model of the robot.
``paper``
    Reproduces the published numbers (Table II, learning curves). It carries every known
    deviation of the published implementation from the paper's text (all listed in
    ``docs/definitions.md``):

    * pitch/roll torque with the lever arm applied twice, ``l * (l / sqrt(2)) * sum``
      (angular accelerations about 141x smaller than ``physical``);
    * forward-Euler integration with ten 1 ms substeps per 10 ms control step;
    * random initial roll/pitch U(+-pi/16) instead of the text's +-22.5 deg, and initial body
      rates U(+-0.01) rad/s wherever the attitude is randomised (``initial_rate_rad_s``);
    * planner actions sampled over the code's full thruster range, 0 to 0.75 mN,
      instead of the text's 0 to 0.3 mN.

Both presets share the thrust model (beta = 0.6, d = 500 um, mu = 2e-4 m^2/(V s),
i in [0, 0.5] mA, so F_max = 0.75 mN per thruster), a 50 mg flight mass (the mass the paper
designs its Lie-bracket primitives for), Table I's "no IMU" inertia
(I_xx = I_yy = 1.967e-9, I_zz = 3.775e-9 kg m^2), Gaussian state noise sigma = 0.01 added to
every state once per control step, and +-15 % inertia variation on I_xx and I_yy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

Matrix3 = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]

STATE_NAMES: tuple[str, ...] = (
    "X", "Y", "Z", "psi", "theta", "phi", "v_x", "v_y", "v_z", "omega_x", "omega_y", "omega_z",
)
"""Paper state order. Units: m (X, Y, Z), rad (psi yaw, theta pitch, phi roll), m/s, rad/s."""
N_STATES = 12
N_ACTIONS = 4
PSI, THETA, PHI = 3, 4, 5
OMEGA_X, OMEGA_Y, OMEGA_Z = 9, 10, 11


EFFECT_FIELDS: tuple[str, ...] = (
    "drag_translation_N_s_m", "drag_rotation_N_m_s", "drag_variation", "com_offset_m",
    "thruster_lag_s", "thruster_dead_zone_N", "tether_stiffness_N_m_rad",
    "tether_damping_N_m_s_rad", "tether_torque_std_N_m",
)
"""The :class:`IonocraftParams` fields of the effects the paper did not model (all off by
default; see :mod:`ionocraft.effects`)."""


def _diag(a: float, b: float, c: float) -> Matrix3:
    return ((a, 0.0, 0.0), (0.0, b, 0.0), (0.0, 0.0, c))


@dataclass(frozen=True)
class InertiaSet:
    """One column of the paper's Table I (values there in g mm^2; here kg m^2)."""

    name: str
    mass_kg: float
    inertia_kg_m2: Matrix3


G_MM2 = 1e-9  # 1 g mm^2 in kg m^2
NO_IMU = InertiaSet("no_imu", 26e-6, _diag(1.967 * G_MM2, 1.967 * G_MM2, 3.775 * G_MM2))
IMU_CENTER = InertiaSet("imu_center", 46e-6, _diag(1.984 * G_MM2, 1.983 * G_MM2, 3.804 * G_MM2))
IMU_5MM_X_ERROR = InertiaSet(
    "imu_5mm_x_error", 46e-6, _diag(2.262 * G_MM2, 1.983 * G_MM2, 4.083 * G_MM2)
)
TABLE_I: dict[str, InertiaSet] = {s.name: s for s in (NO_IMU, IMU_CENTER, IMU_5MM_X_ERROR)}


@dataclass(frozen=True)
class IonocraftParams:
    """Parameters of one ionocraft model and its simulation.

    Attributes (units in the names):
        name, description: what the preset is.
        mass_kg: flight mass m.
        inertia_kg_m2: full 3x3 body inertia tensor I_B (off-diagonal terms allowed).
        arm_m: distance l from the centre of mass to each thruster centre.
        lever_arm_applied_twice: published bug; torque arm becomes l * (l / sqrt(2)) with l
            taken as a plain number (see ``torque_arm_m``).
        gravity_m_s2: g.
        beta: per-thruster EHD force coefficient beta_k (dimensionless).
        gap_m: air gap d. ion_mobility_m2_V_s: mu.
        max_current_A: ion current at full command.
        corona_onset_V, max_voltage_V: voltage range over which current rises 0 -> max.
        dynamics_dt_s: integrator substep (1 ms). control_dt_s: zero-order-hold period (10 ms).
        integrator: "rk4" or "euler".
        noise_std: Gaussian state noise sigma, added to every state once per control step
            (in each state's own unit).
        max_attitude_rad: crash when |theta| or |phi| exceeds it.
        max_steps: episode length in control steps.
        initial_attitude_rad: half-width of U(-a, a) for initial roll and pitch under variation.
        initial_rate_rad_s: half-width of U(-w, w) for each initial body rate wherever the
            attitude is randomised (0 = start with zero rates).
        inertia_variation: I_xx, I_yy each scaled by its own U(1 - v, 1 + v) under variation.
        beta_spread: beta_k scaled by its own U(1 - s, 1 + s) under variation (0 = paper).
        planner_force_range_N: (low, high) force per thruster that planners sample from.

    Effects the paper did not model, each off (zero) by default; the equations are in
    :mod:`ionocraft.dynamics` (drag, centre of mass, tether) and :mod:`ionocraft.thrust`
    (lag, dead zone), the studied strengths in :mod:`ionocraft.effects`:

        drag_translation_N_s_m: linear drag c_v per body axis (x, y, z): F = -c_v v.
        drag_rotation_N_m_s: linear rotational drag c_w per body axis: tau = -c_w omega.
        drag_variation: each robot's c_v and c_w scaled by one U(1 - s, 1 + s) per
            coefficient under variation.
        com_offset_m: the centre of mass's offset r from the thrusters' centre, body frame.
        thruster_lag_s: first-order time constant of each thruster's force (0: none).
        thruster_dead_zone_N: per-thruster onset force: a thruster asked for less makes 0.
        tether_stiffness_N_m_rad, tether_damping_N_m_s_rad: torsional spring k_t and damper
            c_t of the power tether on yaw, about the inertial vertical.
        tether_torque_std_N_m: sigma of a random tether torque about the vertical, drawn
            once per control step and held over it.
    """

    name: str = "custom"
    description: str = ""
    mass_kg: float = 50e-6
    inertia_kg_m2: Matrix3 = NO_IMU.inertia_kg_m2
    arm_m: float = 0.01
    lever_arm_applied_twice: bool = False
    gravity_m_s2: float = 9.81
    beta: tuple[float, float, float, float] = (0.6, 0.6, 0.6, 0.6)
    gap_m: float = 500e-6
    ion_mobility_m2_V_s: float = 2e-4
    max_current_A: float = 0.5e-3
    corona_onset_V: float = 1650.0
    max_voltage_V: float = 2100.0
    dynamics_dt_s: float = 1e-3
    control_dt_s: float = 1e-2
    integrator: str = "rk4"
    noise_std: float = 0.01
    max_attitude_rad: float = math.radians(45.0)
    max_steps: int = 1000
    initial_attitude_rad: float = math.radians(22.5)
    initial_rate_rad_s: float = 0.0
    inertia_variation: float = 0.15
    beta_spread: float = 0.0
    planner_force_range_N: tuple[float, float] = (0.0, 0.3e-3)
    drag_translation_N_s_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_rotation_N_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    drag_variation: float = 0.0
    com_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    thruster_lag_s: float = 0.0
    thruster_dead_zone_N: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    tether_stiffness_N_m_rad: float = 0.0
    tether_damping_N_m_s_rad: float = 0.0
    tether_torque_std_N_m: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def __post_init__(self) -> None:
        self._check_inertia()
        self._check_ranges()
        self._check_steps_and_limits()
        self._check_effects()

    def _check_effects(self) -> None:
        """The unmodelled effects: drag, lag, dead zone and tether finite and >= 0 with the
        right lengths, the drag spread in [0, 1), the dead zone below the largest force and
        the centre-of-mass offset finite and (in x, y) inside the torque arm, where the
        thrusters could no longer hold the robot level."""
        for key, n in (("drag_translation_N_s_m", 3), ("drag_rotation_N_m_s", 3),
                       ("thruster_dead_zone_N", 4)):
            value = tuple(getattr(self, key))
            if len(value) != n or not all(math.isfinite(v) and v >= 0 for v in value):
                raise ValueError(f"{key} must be {n} finite numbers >= 0, got {value!r}")
        for key in ("thruster_lag_s", "tether_stiffness_N_m_rad", "tether_damping_N_m_s_rad",
                    "tether_torque_std_N_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{key} must be a finite number >= 0, got {value!r}")
        if not 0 <= self.drag_variation < 1:
            raise ValueError(f"drag_variation must be in [0, 1), got {self.drag_variation}")
        if max(self.thruster_dead_zone_N) >= self.max_force_N:
            raise ValueError(f"thruster_dead_zone_N {self.thruster_dead_zone_N} must stay "
                             f"below max_force_N={self.max_force_N:.3g}")
        r = tuple(self.com_offset_m)
        if len(r) != 3 or not all(math.isfinite(v) for v in r):
            raise ValueError(f"com_offset_m must be 3 finite numbers (m), got {r!r}")
        if math.hypot(r[0], r[1]) >= self.torque_arm_m:
            raise ValueError(f"com_offset_m {r} must lie inside the torque arm "
                             f"({self.torque_arm_m:.3g} m) in x and y")

    @property
    def has_thruster_dynamics(self) -> bool:
        """Whether the thrusters lag or have a dead zone (the simulator then filters forces)."""
        return self.thruster_lag_s > 0 or any(d > 0 for d in self.thruster_dead_zone_N)

    def _check_inertia(self) -> None:
        """I_B is a symmetric positive-definite 3 x 3 matrix (kg m^2)."""
        inertia = np.asarray(self.inertia_kg_m2, dtype=float)
        if inertia.shape != (3, 3):
            raise ValueError(f"inertia_kg_m2 must be 3x3, got shape {inertia.shape}")
        if not np.allclose(inertia, inertia.T, rtol=1e-9, atol=0.0):
            raise ValueError("inertia_kg_m2 must be symmetric")
        if np.any(np.linalg.eigvalsh(inertia) <= 0):
            raise ValueError("inertia_kg_m2 must be positive definite")

    def _check_ranges(self) -> None:
        """Each field in its own range: mass, lengths, mobility, current, time steps and the
        attitude limit positive and finite; four positive beta; a known integrator; noise and
        initial conditions finite and >= 0; the spreads in [0, 1)."""
        for key in ("mass_kg", "arm_m", "gap_m", "ion_mobility_m2_V_s", "max_current_A",
                    "dynamics_dt_s", "control_dt_s", "max_attitude_rad"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be a positive finite number, got {value!r}")
        if len(self.beta) != 4 or any(not (b > 0) for b in self.beta):
            raise ValueError(f"beta must be four positive numbers, got {self.beta!r}")
        if self.integrator not in ("rk4", "euler"):
            raise ValueError(f"integrator must be 'rk4' or 'euler', got {self.integrator!r}")
        if not (self.noise_std >= 0 and math.isfinite(self.noise_std)):
            raise ValueError(f"noise_std must be a finite number >= 0, got {self.noise_std!r}")
        for key in ("initial_attitude_rad", "initial_rate_rad_s"):
            value = getattr(self, key)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{key} must be a finite number >= 0, got {value!r}")
        if not 0 <= self.inertia_variation < 1:
            raise ValueError(f"inertia_variation must be in [0, 1), got {self.inertia_variation}")
        if not 0 <= self.beta_spread < 1:
            raise ValueError(f"beta_spread must be in [0, 1), got {self.beta_spread}")

    def _check_steps_and_limits(self) -> None:
        """Fields against each other: max voltage above corona onset, the control step a
        whole multiple of the dynamics step, at least one step, the planner's force range
        within [0, max_force_N]."""
        if self.max_voltage_V <= self.corona_onset_V:
            raise ValueError("max_voltage_V must exceed corona_onset_V")
        ratio = self.control_dt_s / self.dynamics_dt_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"control_dt_s ({self.control_dt_s}) must be a whole multiple of "
                f"dynamics_dt_s ({self.dynamics_dt_s})"
            )
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        lo, hi = self.planner_force_range_N
        if not 0 <= lo < hi <= self.max_force_N + 1e-15:
            raise ValueError(
                f"planner_force_range_N {self.planner_force_range_N} must lie in "
                f"[0, max_force_N={self.max_force_N:.3g}]"
            )

    # ----------------------------------------------------------------- derived quantities
    @property
    def inertia(self) -> NDArray[np.float64]:
        """I_B as a (3, 3) array, kg m^2."""
        return np.array(self.inertia_kg_m2, dtype=float)

    @property
    def torque_arm_m(self) -> float:
        """Effective lever arm multiplying the signed force sums of the mixing matrix.

        ``physical``: l (m). ``paper``: l * (l / sqrt(2)), the published double application
        (numerically 7.07e-5 for l = 1 cm), kept so the published numbers reproduce.
        """
        if self.lever_arm_applied_twice:
            return self.arm_m * (self.arm_m / math.sqrt(2.0))
        return self.arm_m

    @property
    def weight_N(self) -> float:
        return self.mass_kg * self.gravity_m_s2

    @property
    def hover_force_N(self) -> float:
        """Per-thruster force that holds hover: m g / 4."""
        return self.weight_N / 4.0

    @property
    def max_force_N(self) -> float:
        """Force of one thruster at full current and nominal beta: beta * i_max * d / mu."""
        return max(self.beta) * self.max_current_A * self.gap_m / self.ion_mobility_m2_V_s

    @property
    def substeps(self) -> int:
        """Integrator substeps per control step (10 for 1 kHz dynamics, 100 Hz control)."""
        return int(round(self.control_dt_s / self.dynamics_dt_s))

    @property
    def episode_s(self) -> float:
        return self.max_steps * self.control_dt_s

    def replace(self, **changes: Any) -> IonocraftParams:
        """A copy with fields changed; an unknown field name raises ``ValueError`` naming it."""
        known = {f.name for f in dataclasses.fields(self)}
        unknown = sorted(set(changes) - known)
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown}; known: {sorted(known)}")
        for key in ("beta", "planner_force_range_N", "drag_translation_N_s_m",
                    "drag_rotation_N_m_s", "com_offset_m", "thruster_dead_zone_N"):
            if key in changes:
                changes[key] = tuple(float(v) for v in changes[key])
        if "inertia_kg_m2" in changes:
            changes["inertia_kg_m2"] = tuple(
                tuple(float(v) for v in row) for row in changes["inertia_kg_m2"]
            )
        return dataclasses.replace(self, **changes)

    def with_inertia_set(self, inertia_set: str | InertiaSet, *, mass: bool = False) -> (
        IonocraftParams
    ):
        """Swap in one of Table I's inertia sets (and, if ``mass``, its mass too)."""
        s = TABLE_I[inertia_set] if isinstance(inertia_set, str) else inertia_set
        changes: dict[str, Any] = {"inertia_kg_m2": s.inertia_kg_m2}
        if mass:
            changes["mass_kg"] = s.mass_kg
        return self.replace(**changes)

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain values; an effect field (:data:`EFFECT_FIELDS`) only where it
        is switched on, so a robot without them is recorded as before they existed."""
        d = dataclasses.asdict(self)
        d.pop("extra", None)
        defaults = IonocraftParams.__dataclass_fields__
        for key in EFFECT_FIELDS:
            if d[key] == defaults[key].default:
                del d[key]
        return d


PHYSICAL = IonocraftParams(
    name="physical",
    description=(
        "SI-consistent with the paper's equations and Table I: torque = l * sum(F), l = 1 cm, "
        "RK4, initial roll/pitch U(+-22.5 deg), planner forces U(0, 0.3) mN."
    ),
)

PAPER = IonocraftParams(
    name="paper",
    description=(
        "Published implementation: lever arm applied twice (torque = l*(l/sqrt2)*sum(F)), "
        "forward Euler with ten 1 ms substeps, initial roll/pitch U(+-pi/16) and body rates "
        "U(+-0.01) rad/s, planner forces U(0, 0.75) mN."
    ),
    lever_arm_applied_twice=True,
    integrator="euler",
    initial_attitude_rad=math.pi / 16,
    initial_rate_rad_s=0.01,
    planner_force_range_N=(0.0, 0.75e-3),
)

PRESETS: dict[str, IonocraftParams] = {"physical": PHYSICAL, "paper": PAPER}


def get_preset(name: str | IonocraftParams, **overrides: Any) -> IonocraftParams:
    """Look up a preset by name (``"physical"``, ``"paper"``) and apply overrides.

    ``inertia_set="no_imu" | "imu_center" | "imu_5mm_x_error"`` swaps in a Table I column.
    """
    if isinstance(name, IonocraftParams):
        params = name
    else:
        try:
            params = PRESETS[name]
        except KeyError:
            raise ValueError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}") from None
    inertia_set = overrides.pop("inertia_set", None)
    if inertia_set is not None:
        if inertia_set not in TABLE_I:
            raise ValueError(f"unknown inertia_set {inertia_set!r}; choose from {sorted(TABLE_I)}")
        params = params.with_inertia_set(inertia_set)
    return params.replace(**overrides) if overrides else params


# ------------------------------------------------------------------------ the robot table
ROBOT_TABLE_CHOICES: dict[str, tuple[str, ...]] = {"integrator": ("rk4", "euler"),
                                                   "inertia_set": tuple(TABLE_I)}
"""The robot-table keys that take a name, and the names each takes."""


def robot_table_keys() -> tuple[str, ...]:
    """The keys of a robot table: every :class:`IonocraftParams` field but ``name``,
    ``description`` and ``extra``, plus ``inertia_set`` (a Table I column by name)."""
    skip = ("name", "description", "extra")
    return tuple(f.name for f in dataclasses.fields(IonocraftParams)
                 if f.name not in skip) + ("inertia_set",)


def _plain(value: Any) -> Any:
    """NumPy scalars and arrays as Python values (an env's kwargs may hold them)."""
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def check_robot_overrides(table: Any, where: str = "robot") -> dict[str, Any]:
    """A robot table checked key by key, returned with its values in the fields' own types
    (tuples for ``beta``, ``planner_force_range_N``, ``inertia_kg_m2``; floats where the field
    is a float).

    Keys: :func:`robot_table_keys`. Values: the field's type (floats finite, integers,
    booleans, tuples of the field's length, the names of :data:`ROBOT_TABLE_CHOICES`).
    ``inertia_set`` and ``inertia_kg_m2`` exclude each other. Every problem is a
    :class:`~ionocraft.runtime.config.ConfigError` (a ``ValueError``) naming ``where.KEY``;
    the values' ranges are checked when the parameters are built (:func:`robot_params`).
    """
    from typing import get_type_hints

    from ionocraft.runtime.config import ConfigError, parse_value

    if not isinstance(table, dict):
        raise ConfigError(f"{where}: expected a table, got {type(table).__name__}")
    known = robot_table_keys()
    unknown = sorted(str(k) for k in set(table) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) "
                          f"{', '.join(f'{where}.{k}' for k in unknown)}; known: {list(known)}")
    hints = {**get_type_hints(IonocraftParams), "inertia_set": str}
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{where}.{key}"
        out[key] = parse_value(_plain(value), hints[key], name)
        choices = ROBOT_TABLE_CHOICES.get(key)
        if choices is not None and out[key] not in choices:
            raise ConfigError(f"{name}: must be one of {list(choices)}, got {out[key]!r}")
    if "inertia_set" in out and "inertia_kg_m2" in out:
        raise ConfigError(f"{where}: give {where}.inertia_set or {where}.inertia_kg_m2, "
                          "not both")
    return out


def robot_params(preset: str | IonocraftParams, table: Any = None,
                 where: str = "robot") -> IonocraftParams:
    """``get_preset(preset, **table)`` after :func:`check_robot_overrides`; a value out of
    its range is a ``ConfigError`` naming ``where.KEY`` (or ``where`` alone for a bad
    combination, e.g. a planner force range above the changed maximum force)."""
    from ionocraft.runtime.config import ConfigError

    checked = check_robot_overrides({} if table is None else table, where)
    if not checked:
        return get_preset(preset)
    base = get_preset(preset)
    try:
        return get_preset(base, **checked)
    except ValueError as exc:
        culprits = []
        for key, value in checked.items():
            try:
                get_preset(base, **{key: value})
            except ValueError:
                culprits.append(f"{where}.{key}")
        raise ConfigError(f"{', '.join(culprits) or where}: {exc}") from None
