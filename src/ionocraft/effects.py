"""The effects the paper did not model, and the strengths the robustness study flies.

The paper: "Other sources of variation, such as different forces per thruster, as modeled by
beta_k, airframe flexibility, and robot-specific drag models, are not studied", and the real
robot's yaw "is currently constrained by the power tethers required for flight". Each effect
is a set of :class:`~ionocraft.params.IonocraftParams` fields (all off by default; equations in
:mod:`ionocraft.dynamics` and :mod:`ionocraft.thrust`), so a robot table
(``[robot]``, ``--set robot.KEY=VALUE``, the env's ``robot=``) can switch any of them on.

:data:`EFFECTS` names three strengths per effect ("low", "mid", "high") spanning what is
plausible for a 4 cm^2 (2 cm x 2 cm), 50 mg ionocraft; :func:`effect_table` returns the robot
table of one. The derivations (air density rho = 1.2 kg/m^3):

``beta`` -- per-thruster force coefficient, drawn per robot under variation: beta_k x
    U(1 - s, 1 + s), s = 0.05, 0.10, 0.167. The paper gives beta in [0.5, 0.7] around the
    nominal 0.6, i.e. +-16.7 %: the high strength.
``drag`` -- linear drag about a reference speed, F = 1/2 rho C A v^2 linearised (its
    slope c = rho C A v_ref; as F = -c v through zero, twice the quadratic drag at v_ref).
    Body z (broadside, A = 4 cm^2, flat-plate C_d = 1.2):
    c_z = 5.76e-4 v_ref N s/m; body x, y (edgewise, two faces of skin friction, C_f = 0.05 at
    Re ~ 10^2 - 10^3): c_x = c_y = 2 rho C_f A v_ref = 4.8e-5 v_ref. Pitch and roll (a square
    plate of side L = 2 cm turning about an in-plane axis, tau = rho C_d omega^2 L^5 / 64):
    c_w = rho C_d L^5 omega_ref / 32 = 1.44e-10 omega_ref N m s; yaw (in-plane, friction only)
    a tenth of that. Reference speeds v_ref, omega_ref = 0.1 m/s, 1 rad/s (low), 0.3 m/s,
    3 rad/s (mid: the drift and attitude rates of a 10 s flight under the preset's noise),
    1 m/s, 10 rad/s (high: the physical preset's yaw patterns). Each robot's six coefficients
    drawn x U(0.7, 1.3) under variation (``drag_variation`` = 0.3).
``com`` -- the centre of mass off the thrusters' centre, from the IMU (20 mg of the 46 mg of
    Table I) mounted d = 1, 2.5, 5 mm off along body y (Table I's "IMU 5mm x-error" column
    raises I_xx and I_zz: an offset along y): r_y = d x 20/46, and the inertia about the new
    centre of mass gains mu d^2 on I_xx and I_zz, mu = 26 x 20 / 46 mg (:func:`imu_offset`;
    at 5 mm this gives Table I's column within 0.3 %). On ``paper``, whose torque arm is the
    published double application (7.07e-5 m, under a twentieth of a millimetre), the offset is
    the same fraction of its torque arm as on ``physical`` (4 %, 11 %, 22 %): a millimetre
    there would exceed the arm, beyond what any thruster could hold level.
``thruster`` -- each thruster's force lags its command with time constant tau = 2, 5, 10 ms
    (the ion transit across the 500 um gap takes under a microsecond; the high-voltage
    supply's bandwidth, some 15-80 Hz through a tether, sets the lag) and has a dead zone
    below 1 %, 3 %, 6 % of the largest force (a corona discharge does not run steadily near
    onset), thrusters 1-4 at 0.8, 1.0, 1.2, 1.0 times that (the onset varies with each
    emitter wire).
``tether`` -- the power tether as a torsional spring on yaw. Two 25 um copper wires, 0.5 m,
    attached 5 mm off the axis: their hanging weight's tension gives k ~ T r^2 / L ~ 1e-9
    N m/rad, their own torsion G J / L ~ 3e-9 each. k_t = 3e-10, 3e-9, 3e-8 N m/rad (natural
    frequency sqrt(k_t / I_zz) = 0.28, 0.89, 2.8 rad/s for I_zz = 3.8e-9 kg m^2), damping ratio
    0.1 (c_t = 0.2 sqrt(k_t I_zz)), and a random torque sigma = 0.1 k_t x 1 rad per control
    step.
"""

from __future__ import annotations

import math
from typing import Any

from ionocraft.params import IMU_CENTER, NO_IMU, PRESETS, IonocraftParams, get_preset

STRENGTHS: tuple[str, ...] = ("low", "mid", "high")
"""The three named strengths of every effect."""

IMU_MASS_KG = IMU_CENTER.mass_kg - NO_IMU.mass_kg
"""The IMU's mass, Table I's "IMU center" less its "no IMU" column (20 mg)."""


def imu_offset(offset_m: float, params: IonocraftParams | None = None) -> dict[str, Any]:
    """The robot table of an IMU mounted ``offset_m`` (m) off centre along body y.

    The centre of mass moves r_y = d m_IMU / (m_body + m_IMU) and the inertia about it gains
    mu d^2 on I_xx and I_zz (parallel axes; mu = m_body m_IMU / (m_body + m_IMU), Table I's
    masses), added to ``params``' inertia (default: Table I's "IMU center").
    """
    if not (math.isfinite(offset_m) and offset_m >= 0):
        raise ValueError(f"offset_m must be a finite number >= 0, got {offset_m!r}")
    body, imu = NO_IMU.mass_kg, IMU_MASS_KG
    mu = body * imu / (body + imu)
    base = IMU_CENTER.inertia_kg_m2 if params is None else params.inertia_kg_m2
    gain = mu * offset_m**2
    inertia = tuple(tuple(v + (gain if i == j and i in (0, 2) else 0.0) for j, v in enumerate(row))
                    for i, row in enumerate(base))
    return {"com_offset_m": (0.0, offset_m * imu / (body + imu), 0.0),
            "inertia_kg_m2": inertia}


_BETA = {"low": 0.05, "mid": 0.10, "high": 1.0 / 6.0}
_DRAG_REF = {"low": (0.1, 1.0), "mid": (0.3, 3.0), "high": (1.0, 10.0)}
_IMU_MM = {"low": 1.0, "mid": 2.5, "high": 5.0}
_THRUSTER = {"low": (2e-3, 0.01), "mid": (5e-3, 0.03), "high": (10e-3, 0.06)}
_TETHER_K = {"low": 3e-10, "mid": 3e-9, "high": 3e-8}
_ONSET_SHARE = (0.8, 1.0, 1.2, 1.0)


def _drag(strength: str) -> dict[str, Any]:
    v, w = _DRAG_REF[strength]
    cx = 4.8e-5 * v
    cw = 1.44e-10 * w
    return {"drag_translation_N_s_m": (cx, cx, 5.76e-4 * v),
            "drag_rotation_N_m_s": (cw, cw, 0.1 * cw), "drag_variation": 0.3}


def _com(strength: str, params: IonocraftParams) -> dict[str, Any]:
    table = imu_offset(_IMU_MM[strength] * 1e-3, params)
    r_y = table["com_offset_m"][1]
    if params.lever_arm_applied_twice:  # the same fraction of the preset's torque arm
        r_y = r_y / params.arm_m * params.torque_arm_m
    table["com_offset_m"] = (0.0, r_y, 0.0)
    return table


def _thruster(strength: str, params: IonocraftParams) -> dict[str, Any]:
    tau, share = _THRUSTER[strength]
    onset = share * params.max_force_N
    return {"thruster_lag_s": tau,
            "thruster_dead_zone_N": tuple(onset * f for f in _ONSET_SHARE)}


def _tether(strength: str, params: IonocraftParams) -> dict[str, Any]:
    k = _TETHER_K[strength]
    return {"tether_stiffness_N_m_rad": k,
            "tether_damping_N_m_s_rad": 0.2 * math.sqrt(k * params.inertia[2, 2]),
            "tether_torque_std_N_m": 0.1 * k}


EFFECTS: tuple[str, ...] = ("beta", "drag", "com", "thruster", "tether")
"""The effects of the robustness study, in report order."""


def effect_table(effect: str, strength: str, preset: str | IonocraftParams = "paper") -> (
    dict[str, Any]
):
    """The robot table (overrides of ``preset``'s parameters) of one effect at one strength.

    ``beta`` and ``drag`` act through the variation condition (their spreads are drawn per
    robot); the others are the same on every robot.
    """
    if effect not in EFFECTS:
        raise ValueError(f"unknown effect {effect!r}; choose from {list(EFFECTS)}")
    if strength not in STRENGTHS:
        raise ValueError(f"unknown strength {strength!r}; choose from {list(STRENGTHS)}")
    params = get_preset(preset) if isinstance(preset, str) else preset
    if effect == "beta":
        return {"beta_spread": _BETA[strength]}
    if effect == "drag":
        return _drag(strength)
    if effect == "com":
        return _com(strength, params)
    if effect == "thruster":
        return _thruster(strength, params)
    return _tether(strength, params)


def effect_params(effect: str, strength: str, preset: str = "paper") -> IonocraftParams:
    """``preset``'s parameters with one effect at one strength switched on."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {sorted(PRESETS)}")
    return get_preset(preset, **effect_table(effect, strength, preset))
