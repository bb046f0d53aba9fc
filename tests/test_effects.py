"""The effects the paper did not model: each one's law, its backends, its draws, its names."""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp

from ionocraft.analysis.symbolic import symbolic_model
from ionocraft.dynamics import N_PACKED, P_COM, P_DRAG_V, P_TETHER, pack_params, state_derivative
from ionocraft.effects import EFFECTS, STRENGTHS, effect_params, effect_table, imu_offset
from ionocraft.models.oracle import TrueDynamics
from ionocraft.params import IMU_5MM_X_ERROR, PHYSICAL, get_preset, robot_params
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator
from ionocraft.thrust import lag_step

ALL_ON = dict(
    drag_translation_N_s_m=(1e-5, 2e-5, 3e-4), drag_rotation_N_m_s=(1e-10, 2e-10, 3e-11),
    com_offset_m=(1e-3, -2e-3, 0.5e-3), tether_stiffness_N_m_rad=3e-9,
    tether_damping_N_m_s_rad=6e-10, thruster_lag_s=5e-3,
    thruster_dead_zone_N=(1e-5, 2e-5, 3e-5, 4e-5), tether_torque_std_N_m=3e-10)


def _random_states(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 12)) * 0.3
    u = rng.uniform(0, 3e-4, size=(n, 4))
    return x, u


def _diff(params_on, x, u):
    """dx/dt with the effect on minus the same robot without it."""
    return state_derivative(x, u, params_on) - state_derivative(x, u, PHYSICAL)


def test_every_effect_is_off_by_default_and_packs_as_zeros():
    p = pack_params(PHYSICAL)
    assert p.shape == (1, N_PACKED)
    assert not p[0, P_DRAG_V:].any()
    assert not PHYSICAL.has_thruster_dynamics
    assert "thruster_lag_s" not in PHYSICAL.to_dict()  # records as before the effects


def test_translational_and_rotational_drag_are_linear_in_the_body_rates():
    c_v, c_w = (1e-5, 2e-5, 3e-4), (1e-10, 2e-10, 3e-11)
    on = get_preset("physical", drag_translation_N_s_m=c_v, drag_rotation_N_m_s=c_w)
    x, u = _random_states(6)
    d = _diff(on, x, u)
    np.testing.assert_allclose(d[:, 6:9], -np.array(c_v) * x[:, 6:9] / on.mass_kg, rtol=1e-9,
                               atol=1e-15)
    torque = (on.inertia @ d[:, 9:12].T).T  # I (omega'_on - omega'_off) = tau_drag
    np.testing.assert_allclose(torque, -np.array(c_w) * x[:, 9:12], rtol=1e-7, atol=1e-22)
    assert not d[:, :6].any()  # drag touches only the velocities' rates


def test_centre_of_mass_offset_moves_the_lever_arms_by_minus_r_cross_thrust():
    r = (1.5e-3, -2e-3, 0.7e-3)
    on = get_preset("physical", com_offset_m=r)
    x, u = _random_states(6, 1)
    torque = (on.inertia @ _diff(on, x, u)[:, 9:12].T).T
    fz = u.sum(axis=1)
    expected = -np.cross(np.array(r), np.stack([0 * fz, 0 * fz, fz], -1))
    np.testing.assert_allclose(torque, expected, rtol=1e-7, atol=1e-22)


def test_level_hover_with_an_offset_needs_the_gravity_torque_of_the_offset():
    """Level and at rest, the robot holds still only with forces whose torque about the
    thrusters' centre balances gravity's, a (F2 + F3 - F1 - F4) = r_y m g."""
    on = get_preset("physical", com_offset_m=(0.0, 1e-3, 0.0))
    w = on.hover_force_N
    delta = on.com_offset_m[1] * on.weight_N / (4 * on.torque_arm_m)  # per thruster
    u = np.array([w - delta, w + delta, w + delta, w - delta])
    dx = state_derivative(np.zeros(12), u, on)
    assert np.abs(dx).max() < 1e-12
    assert np.abs(state_derivative(np.zeros(12), np.full(4, w), on)[9]) > 1.0


def test_imu_offset_of_5_mm_gives_table_one_column():
    table = imu_offset(5e-3)
    got = np.diag(np.array(table["inertia_kg_m2"]))
    want = np.diag(np.array(IMU_5MM_X_ERROR.inertia_kg_m2))
    np.testing.assert_allclose(got, want, rtol=5e-3)
    assert table["com_offset_m"][1] == pytest.approx(5e-3 * 20 / 46)


def test_tether_torque_acts_about_the_vertical():
    k, c = 3e-9, 6e-10
    on = get_preset("physical", tether_stiffness_N_m_rad=k, tether_damping_N_m_s_rad=c)
    x, u = _random_states(6, 2)
    d = _diff(on, x, u)
    psi, th, ph = x[:, 3], x[:, 4], x[:, 5]
    psi_dot = state_derivative(x, u, PHYSICAL)[:, 3]
    tau_i = -k * psi - c * psi_dot
    ez_body = np.stack([-np.sin(th), np.cos(th) * np.sin(ph), np.cos(th) * np.cos(ph)], -1)
    torque = (on.inertia @ d[:, 9:12].T).T
    np.testing.assert_allclose(torque, tau_i[:, None] * ez_body, rtol=1e-7, atol=1e-22)


def test_tether_spring_oscillates_at_its_natural_frequency_and_decays_by_its_damping():
    k, zeta = 3e-9, 0.1
    izz = PHYSICAL.inertia[2, 2]
    c = 2 * zeta * math.sqrt(k * izz)
    on = get_preset("physical", tether_stiffness_N_m_rad=k, tether_damping_N_m_s_rad=c)
    sim = BatchSimulator(on, noise_std=0.0)
    x0 = np.zeros(12)
    x0[3] = 0.2
    sim.reset(x0)
    psi = [sim.step(np.full(4, on.hover_force_N))[0, 3] for _ in range(3000)]
    psi = np.array([0.2, *psi])
    up = np.flatnonzero((psi[:-1] < 0) & (psi[1:] >= 0))  # upward zero crossings
    period = np.diff(up).mean() * on.control_dt_s
    wd = math.sqrt(k / izz) * math.sqrt(1 - zeta**2)
    assert period == pytest.approx(2 * math.pi / wd, rel=0.01)
    peaks = [psi[a:b].max() for a, b in zip(up[:-1], up[1:], strict=True)]
    ratio = peaks[1] / peaks[0]
    assert ratio == pytest.approx(math.exp(-zeta * math.sqrt(k / izz) * period), rel=0.02)


def test_tether_random_torque_random_walks_the_yaw_rate_at_its_sigma():
    sigma, n, steps = 1e-9, 2000, 50
    on = get_preset("physical", tether_torque_std_N_m=sigma)
    sim = BatchSimulator(on, RobotBatch.nominal(on, n), noise_std=0.0,
                         rng=np.random.default_rng(3))
    sim.reset(np.zeros((n, 12)))
    for _ in range(steps):
        sim.step(np.full((n, 4), on.hover_force_N))
    per_step = sigma * on.control_dt_s / on.inertia[2, 2]
    assert sim.state[:, 11].std() == pytest.approx(per_step * math.sqrt(steps), rel=0.06)
    assert not sim.robots.packed[:, P_TETHER + 2].any()  # the draws stay in the simulator


def test_dead_zone_makes_nothing_below_each_thrusters_onset():
    onset = (1e-5, 2e-5, 3e-5, 4e-5)
    on = get_preset("physical", thruster_dead_zone_N=onset)
    sim = BatchSimulator(on, noise_std=0.0)
    sim.reset(np.zeros(12))
    sim.step(np.array([0.9e-5, 2.5e-5, 2.9e-5, 4e-5]))
    np.testing.assert_array_equal(sim.last_forces[0], [0.0, 2.5e-5, 0.0, 4e-5])


def test_thruster_lag_is_the_exact_first_order_response():
    tau, dt = 5e-3, PHYSICAL.control_dt_s
    on = get_preset("physical", thruster_lag_s=tau)
    sim = BatchSimulator(on, noise_std=0.0)
    sim.reset(np.zeros(12))
    f0, fc = on.hover_force_N, 2.0 * on.hover_force_N
    means = []
    for _ in range(3):
        sim.step(np.full(4, fc))
        means.append(sim.last_forces[0, 0])
    # the step's mean of F(t) = Fc + (F0 - Fc) exp(-t / tau), integrated numerically
    t = np.linspace(0, 3 * dt, 300001)
    f = fc + (f0 - fc) * np.exp(-t / tau)
    for n in range(3):
        sel = (t >= n * dt) & (t <= (n + 1) * dt)
        assert means[n] == pytest.approx(np.trapezoid(f[sel], t[sel]) / dt, rel=1e-8)
    mean, end = lag_step(f0, fc, tau, dt)
    assert end == pytest.approx(fc + (f0 - fc) * math.exp(-dt / tau), rel=1e-15)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_every_backend_integrates_the_effects_as_the_numba_kernel(backend):
    on = get_preset("physical", **ALL_ON)
    runs = {}
    for be in ("numba", backend):
        sim = BatchSimulator(on, RobotBatch.nominal(on, 3), rng=np.random.default_rng(1),
                             backend=be)
        sim.reset(np.zeros((3, 12)))
        u = np.full((3, 4), 1.01 * on.hover_force_N)
        u[1, 0] = 0.5e-5  # inside the dead zone
        for _ in range(30):
            sim.step(u)
        runs[be] = sim.state.copy()
    np.testing.assert_allclose(runs[backend], runs["numba"], rtol=1e-12, atol=1e-13)


def test_sympy_model_has_the_effects_of_the_numeric_one():
    on = get_preset("physical", **{k: v for k, v in ALL_ON.items()
                                   if not k.startswith("thruster")})
    model = symbolic_model(on)
    x, u = _random_states(3, 4)
    numeric = state_derivative(x, u, on)
    for i in range(3):
        subs = {**dict(zip(model.x, x[i], strict=True)), **dict(zip(model.u, u[i], strict=True))}
        got = np.array(model.rhs.subs(subs).evalf(), dtype=float).ravel()
        np.testing.assert_allclose(got, numeric[i], rtol=1e-12, atol=1e-12)
    assert model.rhs[9].has(sp.Symbol("psi", real=True))  # the tether's spring on yaw


def test_beta_spread_draws_each_robots_thrusters_under_variation():
    p = get_preset("paper", beta_spread=0.1)
    robots = RobotBatch.sample(p, 200, np.random.default_rng(0))
    ratio = robots.beta / 0.6
    assert ratio.min() >= 0.9 and ratio.max() <= 1.1 and ratio.std() > 0.04
    assert not np.allclose(robots.beta[:, 0], robots.beta[:, 1])  # per thruster


def test_drag_is_drawn_per_robot_after_everything_else():
    base = get_preset("paper")
    dragged = get_preset("paper", **effect_table("drag", "mid"))
    a = RobotBatch.sample(base, 50, np.random.default_rng(5))
    b = RobotBatch.sample(dragged, 50, np.random.default_rng(5))
    np.testing.assert_array_equal(a.inertia, b.inertia)  # same draws before the drag's
    ratio = b.drag / np.array([*dragged.drag_translation_N_s_m, *dragged.drag_rotation_N_m_s])
    assert 0.7 <= ratio.min() and ratio.max() <= 1.3 and ratio.std() > 0.1
    assert not a.drag.any()
    np.testing.assert_array_equal(b.packed[:, P_DRAG_V:P_COM], b.drag)


def test_the_oracle_knows_the_dead_zone_drag_offset_and_tether():
    on = get_preset("physical", **{k: v for k, v in ALL_ON.items()
                                   if k not in ("thruster_lag_s", "tether_torque_std_N_m")})
    robots = RobotBatch.nominal(on, 1)
    rng = np.random.default_rng(0)
    plan = rng.uniform(0, 3e-4, size=(1, 1, 5, 4))
    sim = BatchSimulator(on, robots, noise_std=0.0)
    sim.reset(np.zeros((1, 12)))
    total = 0.0
    for t in range(5):
        x = sim.step(plan[0, 0, t][None])
        total += x[0, 2]
    import torch

    got = TrueDynamics(on, robots).returns(torch.zeros(1, 12), torch.as_tensor(plan),
                                           lambda x, u: x[:, 2])
    assert float(got[0, 0]) == pytest.approx(total, rel=1e-12)


@pytest.mark.parametrize("effect", EFFECTS)
@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_every_studied_strength_is_a_valid_robot_and_grows(effect, preset):
    tables = [effect_table(effect, s, preset) for s in STRENGTHS]
    for s in STRENGTHS:
        robot_params(preset, effect_table(effect, s, preset))  # a valid robot table
        effect_params(effect, s, preset)
    first = [v for v in tables[0].values() if isinstance(v, float) and v > 0]
    last = [v for v in tables[-1].values() if isinstance(v, float) and v > 0]
    assert not first or all(b >= a for a, b in zip(first, last, strict=True))


def test_bad_effect_values_name_the_robot_key():
    from ionocraft.runtime.config import ConfigError

    with pytest.raises(ConfigError, match=r"robot\.thruster_lag_s"):
        robot_params("physical", {"thruster_lag_s": -1e-3})
    with pytest.raises(ConfigError, match=r"robot\.com_offset_m"):
        robot_params("paper", {"com_offset_m": [0.0, 1e-3, 0.0]})  # beyond paper's arm
    with pytest.raises(ValueError, match="unknown effect"):
        effect_table("wind", "mid")


def test_an_autoreset_starts_the_thrusters_lag_at_hover_again():
    from ionocraft.env import IonocraftVectorEnv

    env = IonocraftVectorEnv(num_envs=2, preset="physical", noise_std=0.0, max_steps=3,
                             robot={"thruster_lag_s": 5e-3})
    env.reset(seed=0)
    full = np.full((2, 4), env.params.max_force_N)
    for _ in range(3):
        env.step(full)  # robots end their episodes with the thrusters spun up
    env.step(full)       # the autoreset step: actions ignored
    np.testing.assert_array_equal(env.sim._lagged, env.params.hover_force_N)


def test_packed_parameters_of_the_wrong_width_are_refused():
    from ionocraft.sim import advance

    with pytest.raises(ValueError, match="packed parameters"):
        advance(np.zeros((1, 12)), np.zeros((1, 4)), np.zeros((1, 21)), 1e-3, 1)
