"""A plain-NumPy, matrix-form implementation of the paper's equations.

Not used by the simulator. It exists for two reasons: as the baseline the benchmarks compare
the compiled kernels against (same equations, same process), and as an independent test
oracle -- it builds Q_B/I, W^-1, the mixing matrix and I_B^-1 as matrices exactly as the
paper prints them, where :func:`ionocraft.dynamics.rhs_into` expands them by hand.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ionocraft.params import IonocraftParams


def rotation(psi: NDArray, theta: NDArray, phi: NDArray) -> NDArray:
    """Q_B/I, shape (B, 3, 3), from the paper's matrix."""
    c, s = np.cos, np.sin
    cps, sps, cth, sth, cph, sph = c(psi), s(psi), c(theta), s(theta), c(phi), s(phi)
    return np.stack([
        np.stack([cth * cps, cps * sth * sph - cph * sps, sph * sps + cph * cps * sth], -1),
        np.stack([cth * sps, cph * cps + sth * sph * sps, cph * sth * sps - cps * sph], -1),
        np.stack([-sth, cth * sph, cth * cph], -1),
    ], -2)


def euler_rate_matrix(theta: NDArray, phi: NDArray) -> NDArray:
    """W^-1, shape (B, 3, 3), mapping body rates to [psi', theta', phi']."""
    c, s = np.cos, np.sin
    cth, sth, cph, sph = c(theta), s(theta), c(phi), s(phi)
    zero = np.zeros_like(theta)
    m = np.stack([
        np.stack([zero, sph, cph], -1),
        np.stack([zero, cph * cth, -sph * cth], -1),
        np.stack([cth, sph * sth, cph * sth], -1),
    ], -2)
    return m / cth[:, None, None]


def mixing_matrix(arm: float) -> NDArray:
    """Rows [F_z, tau_z, tau_y, tau_x] from the four thruster forces (paper eq. forces)."""
    a = arm
    return np.array([[1, 1, 1, 1], [0, 0, 0, 0], [-a, -a, a, a], [-a, a, a, -a]], dtype=float)


def state_derivative(x: NDArray, u: NDArray, params: IonocraftParams,
                     inertia: NDArray | None = None) -> NDArray:
    """dx/dt for x (B, 12), u (B, 4) N; ``inertia`` (B, 3, 3) overrides the preset's."""
    b = x.shape[0]
    inertia = np.broadcast_to(params.inertia if inertia is None else inertia, (b, 3, 3))
    psi, theta, phi = x[:, 3], x[:, 4], x[:, 5]
    v, w = x[:, 6:9], x[:, 9:12]
    q = rotation(psi, theta, phi)
    wrench = u @ mixing_matrix(params.torque_arm_m).T  # (B, 4): F_z, tau_z, tau_y, tau_x
    gravity_body = np.einsum("bji,j->bi", q, np.array([0.0, 0.0, -params.weight_N]))
    force = gravity_body + np.stack([np.zeros(b), np.zeros(b), wrench[:, 0]], -1)
    tau = np.stack([wrench[:, 3], wrench[:, 2], wrench[:, 1]], -1)
    h = np.einsum("bij,bj->bi", inertia, w)
    dx = np.empty_like(x)
    dx[:, 0:3] = np.einsum("bij,bj->bi", q, v)
    dx[:, 3:6] = np.einsum("bij,bj->bi", euler_rate_matrix(theta, phi), w)
    dx[:, 6:9] = force / params.mass_kg - np.cross(w, v)
    dx[:, 9:12] = np.linalg.solve(inertia, (tau - np.cross(w, h))[..., None])[..., 0]
    return dx


def euler_control_step(x: NDArray, u: NDArray, params: IonocraftParams, substeps: int,
                       inertia: NDArray | None = None) -> NDArray:
    """``substeps`` forward-Euler steps of ``params.dynamics_dt_s``."""
    dt = params.dynamics_dt_s
    for _ in range(substeps):
        x = x + dt * state_derivative(x, u, params, inertia)
    return x


def rk4_control_step(x: NDArray, u: NDArray, params: IonocraftParams, substeps: int,
                     inertia: NDArray | None = None) -> NDArray:
    """``substeps`` RK4 steps of ``params.dynamics_dt_s``."""
    dt = params.dynamics_dt_s
    for _ in range(substeps):
        k1 = state_derivative(x, u, params, inertia)
        k2 = state_derivative(x + 0.5 * dt * k1, u, params, inertia)
        k3 = state_derivative(x + 0.5 * dt * k2, u, params, inertia)
        k4 = state_derivative(x + dt * k3, u, params, inertia)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x
