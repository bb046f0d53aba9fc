"""The ionocraft's rigid-body dynamics: the one implementation of the physics.

State x = [X, Y, Z, psi, theta, phi, v_x, v_y, v_z, omega_x, omega_y, omega_z]
(m, rad, m/s, rad/s; psi yaw, theta pitch, phi roll; v and omega in the body frame),
action u = [F_1, F_2, F_3, F_4] thruster forces (N). With c = cos, s = sin (paper eq. dynam):

    [X', Y', Z']             = Q_B/I v
    [psi', theta', phi']     = W^-1 omega
    v'                       = F / m - omega x v,      F = [0, 0, F_z] + Q_B/I^T [0, 0, -m g]
    I_B omega'               = tau - omega x (I_B omega)

    Q_B/I = [[c(th)c(ps),  c(ps)s(th)s(ph) - c(ph)s(ps),  s(ph)s(ps) + c(ph)c(ps)s(th)],
             [c(th)s(ps),  c(ph)c(ps) + s(th)s(ph)s(ps),  c(ph)s(th)s(ps) - c(ps)s(ph)],
             [-s(th),      c(th)s(ph),                    c(th)c(ph)]]
    W^-1  = 1/c(th) [[0, s(ph), c(ph)], [0, c(ph)c(th), -s(ph)c(th)],
                     [c(th), s(ph)s(th), c(ph)s(th)]]

Mixing (paper eq. forces), with a the torque arm (``IonocraftParams.torque_arm_m``):

    F_z = F_1 + F_2 + F_3 + F_4,   tau_z = 0,
    tau_y = a (-F_1 - F_2 + F_3 + F_4),   tau_x = a (-F_1 + F_2 + F_3 - F_4).

Effects the paper did not model (each zero, i.e. off, by default; a zero coefficient adds an
exact zero, so a robot without them integrates bit for bit as before):

* drag, linear in the body velocities (c_v per body axis, N s/m; c_w, N m s/rad):
  ``v' += -c_v v / m`` and ``tau += -c_w omega``;
* a centre-of-mass offset r (m, body frame, from the thrusters' centre). The equations are
  written about the centre of mass, so each thruster's lever arm p_k becomes p_k - r and the
  thrust's torque gains ``-r x [0, 0, F_z]`` = ``[-r_y F_z, r_x F_z, 0]``. Gravity acts at
  the centre of mass and makes no torque about it; about the thrusters' centre the same
  physics reads as gravity's torque r x m g, which this term balances at hover
  (F_z = m g). The inertia about the offset centre of mass is the robot's own
  (``inertia_kg_m2``; :func:`ionocraft.effects.imu_offset` moves both together, as in
  Table I's "IMU 5mm x-error" column);
* the power tether: a torsional spring and damper about the inertial vertical plus a random
  torque tau_r (N m) held over the control step (drawn by the simulator):
  ``tau_I = -k_t psi - c_t psi' + tau_r``, applied in the body frame as
  ``tau += tau_I Q_B/I^T e_z = tau_I [q_20, q_21, q_22]``.

The thrusters' own lag and dead zone act on the forces before they enter these equations
(:mod:`ionocraft.thrust`, applied by :class:`ionocraft.sim.BatchSimulator`).

``rhs_into`` holds the equations once. It is written so that the same source runs on
struct-of-arrays NumPy batches (each ``s[i]`` a row of B robots), on scalars inside the Numba
kernels of :mod:`ionocraft.sim` (compiled from this very function), and on torch tensors
(:func:`torch_rhs`, the same code object with torch's trig functions bound).

Packed per-robot parameters ``p`` (length ``N_PACKED``):
``[m, g, a, I_00 .. I_22 (row-major), J_00 .. J_22, c_v (3), c_w (3), r (3), k_t, c_t,
tau_r]`` with J = I_B^-1 (indices: :data:`P_DRAG_V`, :data:`P_DRAG_W`, :data:`P_COM`,
:data:`P_TETHER`).
"""

from __future__ import annotations

import functools
import types
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy import cos, sin
from numpy.typing import NDArray

from ionocraft.params import N_ACTIONS, N_STATES, IonocraftParams

if TYPE_CHECKING:
    from ionocraft.robots import RobotBatch

P_DRAG_V = 21
"""Packed index of c_v (3 entries, N s/m)."""
P_DRAG_W = 24
"""Packed index of c_w (3 entries, N m s/rad)."""
P_COM = 27
"""Packed index of the centre-of-mass offset r (3 entries, m)."""
P_TETHER = 30
"""Packed index of the tether's k_t (N m/rad), c_t (N m s/rad) and this step's tau_r (N m)."""
P_TETHER_TORQUE = P_TETHER + 2
N_PACKED = 33


def rhs_into(out: Any, s: Any, u: Any, p: Any) -> None:
    """Write dx/dt into ``out`` (same layout as ``s``); see the module docstring.

    Args:
        out, s: state derivative / state, indexable as ``s[0] .. s[11]``.
        u: thruster forces ``u[0] .. u[3]`` (N).
        p: packed parameters ``p[0] .. p[32]``.
    """
    psi = s[3]
    theta = s[4]
    phi = s[5]
    vx = s[6]
    vy = s[7]
    vz = s[8]
    wx = s[9]
    wy = s[10]
    wz = s[11]
    m = p[0]
    g = p[1]
    a = p[2]

    cps = cos(psi)
    sps = sin(psi)
    cth = cos(theta)
    sth = sin(theta)
    cph = cos(phi)
    sph = sin(phi)

    # Q_B/I (body -> inertial)
    q00 = cth * cps
    q01 = cps * sth * sph - cph * sps
    q02 = sph * sps + cph * cps * sth
    q10 = cth * sps
    q11 = cph * cps + sth * sph * sps
    q12 = cph * sth * sps - cps * sph
    q20 = -sth
    q21 = cth * sph
    q22 = cth * cph
    out[0] = q00 * vx + q01 * vy + q02 * vz
    out[1] = q10 * vx + q11 * vy + q12 * vz
    out[2] = q20 * vx + q21 * vy + q22 * vz

    # W^-1 (Euler rates); 1/cos(theta) is singular at |theta| = 90 deg.
    yaw_term = (sph * wy + cph * wz) / cth
    out[3] = yaw_term
    out[4] = cph * wy - sph * wz
    out[5] = wx + yaw_term * sth

    # Translation in the body frame: thrust along body z, gravity rotated into the body frame.
    f1 = u[0]
    f2 = u[1]
    f3 = u[2]
    f4 = u[3]
    fz = f1 + f2 + f3 + f4
    out[6] = -g * q20 - (wy * vz - wz * vy) - p[21] * vx / m
    out[7] = -g * q21 - (wz * vx - wx * vz) - p[22] * vy / m
    out[8] = fz / m - g * q22 - (wx * vy - wy * vx) - p[23] * vz / m

    # Rotation: I w' = tau - w x (I w), full inertia tensor. The thrusters make no yaw
    # torque; the centre-of-mass offset moves their lever arms, drag and tether add theirs.
    tether = -p[30] * psi - p[31] * yaw_term + p[32]
    tau_x = a * (-f1 + f2 + f3 - f4) - p[28] * fz - p[24] * wx + tether * q20
    tau_y = a * (-f1 - f2 + f3 + f4) + p[27] * fz - p[25] * wy + tether * q21
    tau_z = -p[26] * wz + tether * q22
    hx = p[3] * wx + p[4] * wy + p[5] * wz
    hy = p[6] * wx + p[7] * wy + p[8] * wz
    hz = p[9] * wx + p[10] * wy + p[11] * wz
    rx = tau_x - (wy * hz - wz * hy)
    ry = tau_y - (wz * hx - wx * hz)
    rz = tau_z - (wx * hy - wy * hx)
    out[9] = p[12] * rx + p[13] * ry + p[14] * rz
    out[10] = p[15] * rx + p[16] * ry + p[17] * rz
    out[11] = p[18] * rx + p[19] * ry + p[20] * rz


def pack_params(params: IonocraftParams, inertia: NDArray[np.float64] | None = None,
                mass_kg: NDArray[np.float64] | float | None = None,
                drag: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """Packed parameters, shape (B, N_PACKED) (B = 1 without per-robot arrays).

    ``drag``: per-robot (B, 6) [c_v, c_w] (default: the preset's). The tether's random
    torque tau_r is packed as 0; the simulator writes each step's draw into its own copy.
    """
    inertia = params.inertia[None] if inertia is None else np.asarray(inertia, dtype=float)
    if inertia.ndim == 2:
        inertia = inertia[None]
    b = inertia.shape[0]
    mass = np.broadcast_to(np.asarray(params.mass_kg if mass_kg is None else mass_kg,
                                      dtype=float), (b,))
    packed = np.empty((b, N_PACKED))
    packed[:, 0] = mass
    packed[:, 1] = params.gravity_m_s2
    packed[:, 2] = params.torque_arm_m
    packed[:, 3:12] = inertia.reshape(b, 9)
    packed[:, 12:21] = np.linalg.inv(inertia).reshape(b, 9)
    if drag is None:
        drag = np.array([*params.drag_translation_N_s_m, *params.drag_rotation_N_m_s])[None]
    packed[:, P_DRAG_V:P_COM] = np.broadcast_to(np.asarray(drag, dtype=float), (b, 6))
    packed[:, P_COM:P_TETHER] = params.com_offset_m
    packed[:, P_TETHER] = params.tether_stiffness_N_m_rad
    packed[:, P_TETHER + 1] = params.tether_damping_N_m_s_rad
    packed[:, P_TETHER_TORQUE] = 0.0
    return packed


def _packed_for(params: IonocraftParams | RobotBatch) -> NDArray[np.float64]:
    if isinstance(params, IonocraftParams):
        return pack_params(params)
    return params.packed


def state_derivative(x: NDArray[np.float64], u: NDArray[np.float64],
                     params: IonocraftParams | RobotBatch) -> NDArray[np.float64]:
    """dx/dt for a batch of robots.

    Args:
        x: states, shape (B, 12) (or (12,) for one robot).
        u: thruster forces in N, shape (B, 4) (or (4,)).
        params: one parameter set shared by all robots, or a ``RobotBatch`` of B robots.

    Returns:
        dx/dt with the shape of ``x``.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    single = x.ndim == 1
    xb = np.atleast_2d(x)
    ub = np.atleast_2d(u)
    if xb.shape[-1] != N_STATES or ub.shape[-1] != N_ACTIONS:
        raise ValueError(f"expected x (B, {N_STATES}) and u (B, {N_ACTIONS}); "
                         f"got {x.shape} and {u.shape}")
    b = max(xb.shape[0], ub.shape[0])
    xb = np.broadcast_to(xb, (b, N_STATES))
    ub = np.broadcast_to(ub, (b, N_ACTIONS))
    p = _packed_for(params)
    if p.shape[0] not in (1, b):
        raise ValueError(f"params describe {p.shape[0]} robots but x has {b}")
    out = np.empty((N_STATES, b))
    rhs_into(out, xb.T, ub.T, p.T)
    return out.T[0] if single else out.T.copy()


@functools.cache
def torch_rhs() -> Any:
    """``rhs_into`` with torch's ``sin``/``cos``: the same equations on torch tensors (built
    once per process; every torch path shares this one function)."""
    import torch

    globs = dict(rhs_into.__globals__)
    globs.update(sin=torch.sin, cos=torch.cos)
    return types.FunctionType(rhs_into.__code__, globs, "rhs_into_torch")


def rotation_body_to_inertial(psi: float, theta: float, phi: float) -> NDArray[np.float64]:
    """Q_B/I for one attitude, (3, 3), built from the same equations as ``rhs_into``.

    Obtained from the position rows of the state derivative with unit body velocities.
    """
    q = np.empty((3, 3))
    for j in range(3):
        s = np.zeros(N_STATES)
        s[3:6] = (psi, theta, phi)
        s[6 + j] = 1.0
        out = np.empty(N_STATES)
        rhs_into(out, s, np.zeros(4), pack_params(IonocraftParams())[0])
        q[:, j] = out[0:3]
    return q
