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

``rhs_into`` holds the equations once. It is written so that the same source runs on
struct-of-arrays NumPy batches (each ``s[i]`` a row of B robots), on scalars inside the Numba
kernels of :mod:`ionocraft.sim` (compiled from this very function), and on torch tensors
(:func:`torch_rhs`, the same code object with torch's trig functions bound).

Packed per-robot parameters ``p`` (length ``N_PACKED``):
``[m, g, a, I_00 .. I_22 (row-major), J_00 .. J_22]`` with J = I_B^-1.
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

N_PACKED = 21


def rhs_into(out: Any, s: Any, u: Any, p: Any) -> None:
    """Write dx/dt into ``out`` (same layout as ``s``); see the module docstring.

    Args:
        out, s: state derivative / state, indexable as ``s[0] .. s[11]``.
        u: thruster forces ``u[0] .. u[3]`` (N).
        p: packed parameters ``p[0] .. p[20]``.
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
    out[6] = -g * q20 - (wy * vz - wz * vy)
    out[7] = -g * q21 - (wz * vx - wx * vz)
    out[8] = fz / m - g * q22 - (wx * vy - wy * vx)

    # Rotation: I w' = tau - w x (I w), full inertia tensor.
    tau_x = a * (-f1 + f2 + f3 - f4)
    tau_y = a * (-f1 - f2 + f3 + f4)
    hx = p[3] * wx + p[4] * wy + p[5] * wz
    hy = p[6] * wx + p[7] * wy + p[8] * wz
    hz = p[9] * wx + p[10] * wy + p[11] * wz
    rx = tau_x - (wy * hz - wz * hy)
    ry = tau_y - (wz * hx - wx * hz)
    rz = -(wx * hy - wy * hx)  # tau_z = 0: the thrusters make no yaw torque
    out[9] = p[12] * rx + p[13] * ry + p[14] * rz
    out[10] = p[15] * rx + p[16] * ry + p[17] * rz
    out[11] = p[18] * rx + p[19] * ry + p[20] * rz


def pack_params(params: IonocraftParams, inertia: NDArray[np.float64] | None = None,
                mass_kg: NDArray[np.float64] | float | None = None) -> NDArray[np.float64]:
    """Packed parameters, shape (B, N_PACKED) (B = 1 without per-robot arrays)."""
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
