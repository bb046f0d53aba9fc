"""Physics of the one dynamics function."""

import numpy as np
import pytest

from conftest import random_states
from ionocraft import reference_dynamics as reference
from ionocraft.dynamics import pack_params, rotation_body_to_inertial, state_derivative
from ionocraft.params import PAPER, PHYSICAL
from ionocraft.robots import RobotBatch

PRESETS = [PHYSICAL, PAPER]


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_hover_equilibrium(params):
    x = np.zeros((1, 12))
    u = np.full((1, 4), params.hover_force_N)
    np.testing.assert_allclose(state_derivative(x, u, params), 0.0, atol=1e-15)


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_more_thrust_climbs_less_falls(params):
    x = np.zeros((2, 12))
    u = np.array([[1.1] * 4, [0.9] * 4]) * params.hover_force_N
    dx = state_derivative(x, u, params)
    assert dx[0, 8] > 0 > dx[1, 8]
    np.testing.assert_allclose(dx[:, 8], [0.1 * params.gravity_m_s2, -0.1 * params.gravity_m_s2])


def test_symmetric_forces_make_no_torque(rng):
    x = np.zeros((50, 12))
    x[:, 3:6] = rng.uniform(-0.5, 0.5, size=(50, 3))
    u = np.repeat(rng.uniform(0, 0.7e-3, size=(50, 1)), 4, axis=1)
    dx = state_derivative(x, u, PHYSICAL)
    np.testing.assert_allclose(dx[:, 9:12], 0.0, atol=1e-12)


def test_torques_match_mixing_matrix():
    # u+roll in the paper's table: F1, F2 high -> tau_y = l * (-F1 - F2 + F3 + F4) < 0.
    p = PHYSICAL
    hi, lo = 0.5e-3, 0.25e-3
    u = np.array([[hi, hi, lo, lo], [hi, lo, lo, hi]])
    dx = state_derivative(np.zeros((2, 12)), u, p)
    ixx, iyy = p.inertia[0, 0], p.inertia[1, 1]
    np.testing.assert_allclose(dx[0, 9:12], [0, -p.arm_m * 0.5e-3 / iyy, 0], rtol=1e-12)
    np.testing.assert_allclose(dx[1, 9:12], [-p.arm_m * 0.5e-3 / ixx, 0, 0], rtol=1e-12)


def test_paper_preset_applies_lever_arm_twice():
    u = np.array([[0.5e-3, 0.25e-3, 0.25e-3, 0.5e-3]])
    a_phys = state_derivative(np.zeros((1, 12)), u, PHYSICAL)[0, 9]
    a_paper = state_derivative(np.zeros((1, 12)), u, PAPER)[0, 9]
    np.testing.assert_allclose(a_phys / a_paper, np.sqrt(2) / 0.01, rtol=1e-12)


def test_no_yaw_torque_and_omega_z_stays_zero(rng):
    """tau_z = 0 always; a symmetric body from rest never spins up about z."""
    from ionocraft.sim import BatchSimulator

    x = random_states(rng, 100)
    u = rng.uniform(0, 0.75e-3, size=(100, 4))
    x[:, 9:12] = 0.0
    dx = state_derivative(x, u, PHYSICAL)
    np.testing.assert_allclose(dx[:, 11], 0.0, atol=1e-12)
    sim = BatchSimulator(PAPER, RobotBatch.nominal(PAPER, 8), noise_std=0.0)
    sim.reset(np.zeros((8, 12)))
    for _ in range(100):
        sim.step(rng.uniform(0, 0.75e-3, size=(8, 4)))
    np.testing.assert_allclose(sim.state[:, 11], 0.0, atol=1e-12)


def test_batch_equals_loop(rng):
    robots = RobotBatch.sample(PHYSICAL, 20, rng)
    x = random_states(rng, 20)
    u = rng.uniform(0, 0.75e-3, size=(20, 4))
    batch = state_derivative(x, u, robots)
    loop = np.array([state_derivative(x[i], u[i], robots.subset(slice(i, i + 1)))
                     for i in range(20)])
    np.testing.assert_allclose(batch, loop, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("params", PRESETS, ids=lambda p: p.name)
def test_matches_matrix_form_reference(params, rng):
    robots = RobotBatch.sample(params, 30, rng)
    x = random_states(rng, 30, angle=1.2)
    u = rng.uniform(0, 0.75e-3, size=(30, 4))
    ours = state_derivative(x, u, robots)
    ref = reference.state_derivative(x, u, params, robots.inertia)
    np.testing.assert_allclose(ours, ref, rtol=1e-10, atol=1e-10)


def test_full_inertia_tensor_off_diagonal(rng):
    """Off-diagonal inertia couples axes: tau_x alone accelerates about y too."""
    inertia = PHYSICAL.inertia.copy()
    inertia[0, 1] = inertia[1, 0] = 0.2e-9
    p = PHYSICAL.replace(inertia_kg_m2=inertia.tolist())
    u = np.array([[0.3e-3, 0.1e-3, 0.1e-3, 0.3e-3]])  # pure tau_x
    dx = state_derivative(np.zeros((1, 12)), u, p)[0]
    tau = np.array([PHYSICAL.arm_m * (-0.3e-3 + 0.1e-3 + 0.1e-3 - 0.3e-3), 0, 0])
    np.testing.assert_allclose(dx[9:12], np.linalg.solve(inertia, tau), rtol=1e-12)
    assert abs(dx[10]) > 0


def test_rotation_is_orthonormal(rng):
    for psi, theta, phi in rng.uniform(-np.pi, np.pi, size=(20, 3)):
        q = rotation_body_to_inertial(psi, theta, phi)
        np.testing.assert_allclose(q @ q.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(q) == pytest.approx(1.0)


def test_euler_rates_agree_with_finite_difference_of_rotation(rng):
    """Q^T dQ/dt = skew(omega) along an Euler-angle path integrated with W^-1 omega."""
    p = pack_params(PHYSICAL)[0]
    from ionocraft.dynamics import rhs_into

    for _ in range(10):
        s = np.zeros(12)
        s[3:6] = rng.uniform(-1.0, 1.0, 3)
        s[9:12] = rng.uniform(-2, 2, 3)
        out = np.empty(12)
        rhs_into(out, s, np.zeros(4), p)
        h = 1e-6
        angles = s[3:6]
        qp = rotation_body_to_inertial(*(angles + h * out[3:6]))
        qm = rotation_body_to_inertial(*(angles - h * out[3:6]))
        q = rotation_body_to_inertial(*angles)
        skew = q.T @ (qp - qm) / (2 * h)
        omega = np.array([skew[2, 1], skew[0, 2], skew[1, 0]])
        np.testing.assert_allclose(omega, s[9:12], rtol=1e-6, atol=1e-7)


def test_torque_free_asymmetric_body_conserves_energy_and_momentum(rng):
    """Torque- and force-free: 0.5 w.Iw and |Q I w| (inertial angular momentum) constant."""
    from ionocraft.integrators import integrate

    inertia = np.array([[1.9, 0.1, 0.05], [0.1, 2.3, -0.08], [0.05, -0.08, 3.9]]) * 1e-9
    p = PHYSICAL.replace(inertia_kg_m2=inertia.tolist())
    packed = pack_params(p)
    x = np.zeros((1, 12))
    x[0, 9:12] = [2.0, -1.0, 3.0]
    from ionocraft.dynamics import rhs_into

    def invariants(x):
        w = x[0, 9:12]
        q = rotation_body_to_inertial(*x[0, 3:6])
        return 0.5 * w @ inertia @ w, q @ inertia @ w

    e0, l0 = invariants(x)
    x1 = integrate(rhs_into, x, np.zeros((1, 4)), packed, 1e-4, 5000, "rk4")  # 0.5 s
    e1, l1 = invariants(x1)
    assert e1 == pytest.approx(e0, rel=1e-8)
    np.testing.assert_allclose(l1, l0, rtol=1e-6, atol=1e-6 * np.linalg.norm(l0))
    assert not np.allclose(x1[0, 9:12], x[0, 9:12], atol=1e-3)  # it really tumbled


def test_bad_shapes_raise():
    with pytest.raises(ValueError, match="expected x"):
        state_derivative(np.zeros((2, 11)), np.zeros((2, 4)), PHYSICAL)


def test_torch_rhs_matches_numpy(rng):
    import torch

    from ionocraft.dynamics import torch_rhs

    robots = RobotBatch.sample(PHYSICAL, 10, rng)
    x = random_states(rng, 10)
    u = rng.uniform(0, 0.75e-3, size=(10, 4))
    out = torch.empty(12, 10, dtype=torch.float64)
    torch_rhs()(out, torch.from_numpy(x.T.copy()), torch.from_numpy(u.T.copy()),
                torch.from_numpy(robots.packed.T.copy()))
    np.testing.assert_allclose(out.numpy().T, state_derivative(x, u, robots), rtol=1e-12)
