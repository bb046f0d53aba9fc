"""The tracking planner (issue 11): identified torque gains, the rescaled feed-forward, the
tracked flight, errors, and the planner inside the MBRL loop."""

import numpy as np
import pytest
import torch

from ionocraft.control.periodic import PeriodicPattern
from ionocraft.control.stabilised import SIGN_X, SIGN_Y
from ionocraft.control.tracking import PatternTracking
from ionocraft.models import TrueDynamics
from ionocraft.params import PAPER
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator


@pytest.fixture(scope="module")
def pattern():
    """A short bracket-like loop (P = 20): pitch pair and roll pair a quarter period apart."""
    h = PAPER.hover_force_N
    d = 0.08e-3
    p = 20
    t = np.arange(p)
    sq_y = np.where((t // 5) % 4 < 2, 1.0, -1.0)         # pitch torque sign
    sq_x = np.roll(sq_y, 5)                                # roll leads by a quarter period
    f = h + d * (sq_x[:, None] * SIGN_X[None] + sq_y[:, None] * SIGN_Y[None]) / 2
    return PeriodicPattern(f[:10] * 0 + h, f, PAPER.control_dt_s)


@pytest.fixture(scope="module")
def varied():
    return RobotBatch.sample(PAPER, 4, np.random.default_rng(3))


def _true_ratio(robots):
    return robots.inertia[:, [0, 1], [0, 1]] / PAPER.inertia[[0, 1], [0, 1]]


def test_identification_recovers_each_robots_inertia(varied, pattern):
    """omega' = tau / I: one step from rest gives the slope dt / I exactly (true model)."""
    pl = PatternTracking(TrueDynamics(PAPER, varied), pattern=pattern)
    ratio = pl.identify_gains()
    np.testing.assert_allclose(ratio, _true_ratio(varied), rtol=1e-6)
    assert np.ptp(ratio) > 0.05          # the robots do differ
    off = PatternTracking(TrueDynamics(PAPER, varied), pattern=pattern, identify=False)
    np.testing.assert_array_equal(off.identify_gains(), np.ones((4, 2)))


def test_on_the_reference_the_feed_forward_is_the_pattern_rescaled(varied, pattern):
    pl = PatternTracking(TrueDynamics(PAPER, varied), pattern=pattern, high=0.75e-3)
    pl.plan(np.zeros((4, 12)))           # prepares (identification, reference)
    for k in (1, 7, 13):
        pl.step_count = k
        f = pl.plan(np.repeat(pl._ref[k][None], 4, axis=0))
        ff = pl._forces[k]
        a = PAPER.torque_arm_m
        np.testing.assert_allclose(f @ SIGN_X * a, pl.gain_ratio[:, 0] * (ff @ SIGN_X * a),
                                   rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(f @ SIGN_Y * a, pl.gain_ratio[:, 1] * (ff @ SIGN_Y * a),
                                   rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(f.sum(1), ff.sum(), rtol=1e-12)   # collective kept


def _fly(planner, robots, steps, noise=0.0):
    sim = BatchSimulator(PAPER, robots, noise_std=noise, rng=np.random.default_rng(0))
    sim.reset(np.zeros((len(robots), 12)))
    planner.reset()
    err = np.zeros(len(robots))
    for _ in range(steps):
        ref = planner._ref[min(planner.step_count, len(planner._ref) - 1)] \
            if planner._ref is not None else np.zeros(12)
        err = np.maximum(err, np.abs(sim.state[:, [4, 5]] - ref[[4, 5]]).max(1))
        x = sim.step(planner.plan(sim.state))
    return x, err


def test_identified_robots_fly_the_nominal_loop_closer(varied, pattern):
    """Noise-free: with the identified gains every varied robot follows the nominal
    attitude trajectory far closer than with the nominal gains, and yaws the same way."""
    model = TrueDynamics(PAPER, varied)
    x_id, err_id = _fly(PatternTracking(model, pattern=pattern, natural_frequency_rad_s=4.0),
                        varied, 30)
    x_no, err_no = _fly(PatternTracking(model, pattern=pattern, identify=False,
                                        natural_frequency_rad_s=4.0), varied, 30)
    assert err_id.max() < 0.2 * err_no.max()
    assert err_id.max() < np.radians(0.05)
    nominal = PatternTracking(TrueDynamics(PAPER, RobotBatch.nominal(PAPER, 1)),
                              pattern=pattern)
    x_nom, _ = _fly(nominal, RobotBatch.nominal(PAPER, 1), 30)
    assert np.all(np.sign(x_id[:, 3]) == np.sign(x_nom[0, 3]))


def test_steps_past_the_first_period_fold_back_into_it(pattern):
    pl = PatternTracking(TrueDynamics(PAPER, RobotBatch.nominal(PAPER, 1)), pattern=pattern)
    s, p = pattern.startup_steps, pattern.period_steps
    x = np.zeros((1, 12))
    pl.step_count = s + 3
    a = pl.plan(x)
    pl.step_count = s + 3 + 7 * p
    np.testing.assert_array_equal(pl.plan(x), a)


class _Flat:
    """A model that predicts no response to torque."""

    n_robots = 2

    def returns(self, states, actions, reward, index=None):
        return torch.zeros(actions.shape[0], actions.shape[1])


@pytest.fixture(scope="module")
def closed():
    """A real limit pattern whose orbit closes (3 deg window, one period of 20 steps)."""
    from ionocraft.control.yaw_limit import yaw_limit

    return yaw_limit("paper", 3.0, "free", periods=[20], starts=1, maxiter=15,
                     horizon_s=2.0).pattern


def test_a_closed_orbit_is_tracked_exactly_past_the_first_period(closed):
    """Nominal robot, no noise: three periods past the start-up the tracked flight is the
    open-loop schedule's flight (the reference folds back into the period, the PD stays 0)."""
    from ionocraft.control.yaw_limit import fly_schedule

    robot = RobotBatch.nominal(PAPER, 1)
    pl = PatternTracking(TrueDynamics(PAPER, robot), pattern=closed)
    n = closed.startup_steps + 3 * closed.period_steps
    sim = BatchSimulator(PAPER, robot, noise_std=0.0)
    sim.reset(np.zeros((1, 12)))
    states = [sim.state[0].copy()]
    for _ in range(n):
        states.append(sim.step(pl.plan(sim.state))[0].copy())
    assert pl.orbit_gap < 1e-9
    open_loop = fly_schedule(PAPER, closed.schedule(n))["ctrl"]
    np.testing.assert_allclose(np.array(states)[:, 3:6], open_loop[:, 3:6], atol=1e-9)
    assert abs(open_loop[-1, 3]) > 0          # it yaws


def test_an_orbit_that_does_not_close_is_reported(pattern, caplog):
    pl = PatternTracking(TrueDynamics(PAPER, RobotBatch.nominal(PAPER, 1)), pattern=pattern)
    with caplog.at_level("WARNING", logger="ionocraft"):
        pl.plan(np.zeros((1, 12)))
    assert "orbit does not close" in caplog.text and pl.orbit_gap > 1e-3


def test_a_learned_model_identifies_the_inertia(one_torch_thread):
    """The published model trained on 300 random-action steps per robot: I_hat / I within
    5 % of the truth for robots whose inertia differs by up to 15 %."""
    from ionocraft.models import Transitions, get_profile, train_dynamics

    robots = RobotBatch.sample(PAPER, 2, np.random.default_rng(3))
    rng = np.random.default_rng(0)
    sim = BatchSimulator(PAPER, robots, noise_std=0.0)
    s, a, n = [], [], []
    for _ in range(10):
        sim.reset(np.zeros((2, 12)))
        for _ in range(30):
            u = rng.uniform(0, 0.75e-3, (2, 4))
            s.append(sim.state.copy())
            a.append(u)
            n.append(sim.step(u).copy())
    s, a, n = (np.stack(v, 1) for v in (s, a, n))
    dyn, _ = train_dynamics([Transitions(s[i], a[i], n[i]) for i in range(2)],
                            *get_profile("published"), [0, 1])
    est = PatternTracking(dyn, pattern=None).identify_gains()
    np.testing.assert_allclose(est, _true_ratio(robots), rtol=0.05)


class _Stiff:
    """Exact rigid-body response of one robot whose inertia is ``scale`` x nominal."""

    n_robots = 1

    def __init__(self, scale):
        self.scale = np.asarray(scale, dtype=float)

    def returns(self, states, actions, reward, index=None):
        u = actions[:, :, 0].numpy()                                # (R, N, 4)
        a, dt = PAPER.torque_arm_m, PAPER.control_dt_s
        x = np.zeros(u.shape[:2] + (12,))
        x[..., 9] = dt * a * (u @ SIGN_X) / (PAPER.inertia[0, 0] * self.scale[0])
        x[..., 10] = dt * a * (u @ SIGN_Y) / (PAPER.inertia[1, 1] * self.scale[1])
        return torch.as_tensor(reward(x, None))


def test_an_implausible_ratio_falls_back_to_the_nominal_inertia(pattern):
    pl = PatternTracking(_Stiff([1.3, 10.0]), pattern=pattern)
    np.testing.assert_allclose(pl.identify_gains(), [[1.3, 1.0]], rtol=1e-9)
    np.testing.assert_allclose(pl.identified_ratio, [[1.3, 10.0]], rtol=1e-9)


@pytest.mark.parametrize("kw, match", [
    ({"authority": 0.0}, "authority must be in"),
    ({"authority": 1.5}, "authority must be in"),
    ({"window_deg": 95.0}, "window_deg must be in"),
    ({"natural_frequency_rad_s": -1.0}, "must be >= 0"),
    ({"low": 0.2e-3}, "hover force"),
    ({"high": 0.1e-3}, "hover force"),
    ({"damping": -0.1}, "must be >= 0"),
    ({"collective": "climb"}, "unknown collective"),
])
def test_bad_arguments(kw, match, pattern):
    with pytest.raises(ValueError, match=match):
        PatternTracking(_Flat(), pattern=pattern, **kw)


def test_a_model_without_a_torque_response_flies_the_nominal_gains(pattern, caplog):
    pl = PatternTracking(_Flat(), pattern=pattern)
    with caplog.at_level("WARNING", logger="ionocraft"):
        pl.plan(np.zeros((2, 12)))
    assert "no positive roll/pitch response to torque for robot(s) [0, 1]" in caplog.text
    np.testing.assert_array_equal(pl.gain_ratio, np.ones((2, 2)))
    assert np.isnan(pl.identified_ratio).all()
    # a re-flight's new planner over the same model says it once only; a new model again
    caplog.clear()
    with caplog.at_level("WARNING", logger="ionocraft"):
        again = PatternTracking(pl.model, pattern=pattern)
        again.plan(np.zeros((2, 12)))
    assert "no positive" not in caplog.text
    np.testing.assert_array_equal(again.gain_ratio, np.ones((2, 2)))
    with caplog.at_level("WARNING", logger="ionocraft"):
        PatternTracking(_Flat(), pattern=pattern).plan(np.zeros((2, 12)))
    assert "no positive roll/pitch response to torque for robot(s) [0, 1]" in caplog.text
    with pytest.raises(ValueError, match="model must provide"):
        PatternTracking(object(), pattern=pattern)
    ok = PatternTracking(TrueDynamics(PAPER, RobotBatch.nominal(PAPER, 2)), pattern=pattern)
    with pytest.raises(ValueError, match=r"states must be \(2, 12\)"):
        ok.plan(np.zeros((2, 11)), [0, 1])


def test_config_takes_the_tracking_planner_and_checks_it():
    from ionocraft.mbrl import MBRLConfig, PlannerConfig
    from ionocraft.runtime.config import ConfigError

    cfg = MBRLConfig(planner=PlannerConfig("tracking", options={"window_deg": 14.0,
                                                                "authority": 0.7}))
    assert cfg.planner.n_candidates == 0
    with pytest.raises(ConfigError, match="samples nothing"):
        PlannerConfig("tracking", n_candidates=10)
    with pytest.raises(ConfigError, match=r"unknown option\(s\) \['scales'\]"):
        PlannerConfig("tracking", options={"scales": [1.0]})
    with pytest.raises(ConfigError, match="authority must be in"):
        MBRLConfig(planner=PlannerConfig("tracking", options={"authority": 2.0}))


def test_tracking_in_the_mbrl_loop_is_deterministic(monkeypatch, pattern, one_torch_thread):
    """Learned grey-box model, identified gains, two runs give the same flights."""
    import ionocraft.control.tracking as tr
    from conftest import tiny_mbrl_config
    from ionocraft.mbrl import PlannerConfig, run_mbrl
    from ionocraft.models import ModelConfig

    monkeypatch.setattr(tr, "tracked_schedule", lambda *a, **k: pattern)
    cfg = tiny_mbrl_config(planner=PlannerConfig("tracking"), reward="progress@20",
                           model=ModelConfig(hidden=8, layers=1, angles="kinematic"),
                           condition="nominal")
    a = run_mbrl(cfg)
    b = run_mbrl(cfg)
    ya = [r["psi_end_deg"] for r in a.records]
    assert ya == [r["psi_end_deg"] for r in b.records]
    assert {r["controller"] for r in a.records} == {"random_actions", "mbrl_tracking"}


@pytest.fixture(scope="module")
def physical_loop():
    """A closed limit pattern of the physical preset (12 deg window, period 8 steps)."""
    from ionocraft.control.yaw_limit import yaw_limit

    return yaw_limit("physical", 12.0, "free", periods=[8], starts=1, maxiter=10,
                     horizon_s=1.0, force_range=(0.0, 0.3e-3), authority=0.8).pattern


def _fly_physical(pattern, scale=(0.87, 1.03), **options):
    import dataclasses

    from ionocraft.params import get_preset

    phys = get_preset("physical")
    robot = RobotBatch.nominal(phys, 1)
    inertia = robot.inertia.copy()
    inertia[0, 0, 0] *= scale[0]
    inertia[0, 1, 1] *= scale[1]
    robot = dataclasses.replace(robot, inertia=inertia)
    pl = PatternTracking(TrueDynamics(phys, robot), pattern=pattern, preset="physical",
                         high=0.3e-3, natural_frequency_rad_s=60.0, identify=False, **options)
    sim = BatchSimulator(phys, robot, noise_std=0.0)
    sim.reset(np.zeros((1, 12)))
    states = np.array([sim.step(pl.plan(sim.state))[0].copy() for _ in range(300)])
    kappa = (inertia[0, 0, 0] - inertia[0, 1, 1]) / inertia[0, 2, 2]
    return pl, states, kappa


def test_the_spin_trim_holds_the_gyroscopic_yaw_of_an_asymmetric_robot(physical_loop):
    """I_zz omega_z' = (I_xx - I_yy) omega_x omega_y: flown with nominal gains, a robot with
    I_xx 0.87 and I_yy 1.03 of nominal spins omega_z up; the trim measures that coupling and
    shears the loop until omega_z holds at zero mean, so the robot yaws as a symmetric robot
    flying the same loop does (the shear keeps the loop's area), inside its window."""
    _, free, _ = _fly_physical(physical_loop)
    assert abs(free[-1, 11]) > 5.0                       # rad/s, and still growing
    _, symmetric, _ = _fly_physical(physical_loop, scale=(1.0, 1.0))
    pl, trimmed, kappa = _fly_physical(physical_loop, spin_feedback_per_s=10.0)
    assert abs(trimmed[-100:, 11].mean()) < 0.02         # rad/s: no spin left
    assert np.abs(trimmed[-100:, 11]).max() < 1.0
    assert np.degrees(np.abs(trimmed[:, 4:6]).max()) < 13.0
    assert trimmed[-1, 3] == pytest.approx(symmetric[-1, 3], rel=0.1)
    # the step-mean of omega_x omega_y from two samples is coarse on an 8-step loop: the
    # estimate has the right sign and size (it only sets the trim's loop gain)
    assert 0.5 < pl.kappa_hat[0] / kappa < 2.0
    assert 0.0 < abs(pl.shear[0]) < pl.max_shear


def test_the_spin_trim_shears_the_reference_and_its_feed_forward(physical_loop):
    """With a given lambda the roll reference is phi_ref + lambda (theta_ref - mean theta),
    omega_x,ref + lambda omega_y,ref, and the roll torque gains lambda I_x tau_y,pat / I_yy."""
    from ionocraft.params import get_preset

    phys = get_preset("physical")
    robot = RobotBatch.nominal(phys, 2)
    # a wide force range, so that no force is clipped and the torques show exactly
    pls = [PatternTracking(TrueDynamics(phys, robot), pattern=physical_loop, preset="physical",
                           low=-1e-3, high=1e-3, natural_frequency_rad_s=60.0, identify=False,
                           spin_feedback_per_s=gain) for gain in (0.0, 10.0)]
    for pl in pls:
        pl.plan(np.zeros((2, 12)))
        pl.reset()
    lam = np.array([0.05, -0.05])
    pls[1]._spin_trim = lambda x, idx: lam
    k = physical_loop.startup_steps + 3
    for pl in pls:
        pl.step_count = k
    ref = pls[0]._ref[k]
    x = np.repeat(ref[None], 2, axis=0)
    sheared = x.copy()
    sheared[:, 5] = ref[5] + lam * (ref[4] - pls[1]._theta_mean)   # phi
    sheared[:, 9] = ref[9] + lam * ref[10]                          # omega_x
    # at the sheared reference the PD term vanishes: only the feed-forward torques remain
    f = pls[1].plan(sheared)
    a = phys.torque_arm_m
    tau_y_pat = pls[0]._forces[k] @ SIGN_Y * a
    np.testing.assert_allclose(f @ SIGN_X * a, pls[0]._forces[k] @ SIGN_X * a
                               + lam * phys.inertia[0, 0] * tau_y_pat / phys.inertia[1, 1],
                               rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(f @ SIGN_Y * a, np.full(2, tau_y_pat), rtol=1e-9, atol=1e-15)
    assert not np.allclose(pls[0].plan(x), pls[1].plan(x))    # lambda = 0 is another plan


def test_the_spin_trim_stays_off_on_a_symmetric_robot_under_noise(closed):
    """A nominal robot shows no gyroscopic yaw: under the preset's state noise kappa_hat stays
    within noise of zero, the trim never shears, and the flight is the untrimmed one."""
    robot = RobotBatch.nominal(PAPER, 1)
    flights, shears = [], []
    for gain in (0.0, 10.0):
        pl = PatternTracking(TrueDynamics(PAPER, robot), pattern=closed,
                             spin_feedback_per_s=gain)
        sim = BatchSimulator(PAPER, robot, rng=np.random.default_rng(5))
        sim.reset(np.zeros((1, 12)))
        run = []
        for _ in range(300):
            run.append(sim.step(pl.plan(sim.state))[0].copy())
            shears.append(pl.shear[0])
        flights.append(run)
    np.testing.assert_array_equal(flights[0], flights[1])
    assert not np.any(shears)


def test_online_gains_measure_the_inertia_a_wrong_model_misses(physical_loop):
    """I_a omega_a' = tau_a: a robot whose model names its inertia 15 % low on roll and 35 %
    high on pitch (what trained models did on the physical preset) flies a loop whose
    <omega_x omega_y> error the spin trim's clip cannot cancel, and spins; measuring the
    inertia in flight (least squares of the rate change on the applied torque) finds it to a
    per cent under the preset's noise, and the robot holds its yaw rate at zero mean."""
    import dataclasses

    from ionocraft.params import get_preset

    phys = get_preset("physical")
    scale = np.array([0.877, 1.076])
    robot = RobotBatch.nominal(phys, 2)
    inertia = robot.inertia.copy()
    inertia[:, 0, 0] *= scale[0]
    inertia[:, 1, 1] *= scale[1]
    robot = dataclasses.replace(robot, inertia=inertia)

    def fly(online):
        pl = PatternTracking(TrueDynamics(phys, robot), pattern=physical_loop,
                             preset="physical", high=0.3e-3, natural_frequency_rad_s=60.0,
                             spin_feedback_per_s=10.0, online_gains=online)
        pl.plan(np.zeros((2, 12)))
        pl._model_ratio = np.repeat((scale * [0.845, 1.347])[None], 2, axis=0)  # wrong
        pl.reset()
        sim = BatchSimulator(phys, robot, noise_std=phys.noise_std,
                             rng=[np.random.default_rng(i) for i in range(2)])
        sim.reset(np.zeros((2, 12)))
        states = np.array([sim.step(pl.plan(sim.state)).copy() for _ in range(300)])
        return pl, states

    _, wrong = fly(False)
    assert np.abs(wrong[-1, :, 11]).min() > 5.0                 # rad/s: spinning up
    pl, online = fly(True)
    np.testing.assert_allclose(pl.online_ratio, np.repeat(scale[None], 2, axis=0), rtol=0.01)
    np.testing.assert_array_equal(pl.gain_ratio, pl.online_ratio)
    assert np.abs(online[-100:, :, 11].mean(axis=0)).max() < 0.1   # rad/s: no spin
    assert np.degrees(np.abs(online[:, :, 4:6]).max()) < 16.0
    pl.reset()                                  # a new flight starts from the model's gains
    np.testing.assert_array_equal(pl.gain_ratio, pl._model_ratio)
    assert np.isnan(pl.online_ratio).all()


def test_trial_records_say_what_each_robot_flew_with(monkeypatch, physical_loop,
                                                     one_torch_thread):
    """A tracking trial's records carry, per robot, the inertia its model named, the one it
    measured in flight and the one it flew with (ratios to nominal, beside the true
    ``inertia_xx_scale``), kappa_hat and the shear. With the re-fly rule (every physical
    loop turns > 5 deg in a step, so each flight is flown again) they are the kept flight's:
    eq. (2) recomputed from the kept flight's own states and torques gives the same value."""
    import ionocraft.control.tracking as tr
    from conftest import tiny_mbrl_config
    from ionocraft.mbrl import PlannerConfig, run_mbrl
    from ionocraft.params import get_preset

    monkeypatch.setattr(tr, "tracked_schedule", lambda *a, **k: physical_loop)
    cfg = tiny_mbrl_config(
        preset="physical", condition="variation", oracle=True, n_robots=3, n_trials=1,
        max_steps=120, reward="progress@20", refly_jump_deg=5.0, refly_attempts=2,
        planner=PlannerConfig("tracking", horizon=1, n_candidates=0, options={
            "natural_frequency_rad_s": 60.0, "spin_feedback_per_s": 10.0,
            "online_gains": True}))
    run = run_mbrl(cfg)
    phys = get_preset("physical")
    a, nominal = phys.torque_arm_m, phys.inertia[0, 0]
    flights = run.flights[1]
    recs = [r for r in run.records if r["trial"] == 1]
    assert "inertia_xx_online" not in run.records[0]              # trial 0: random actions
    for j, r in enumerate(recs):
        assert r["reflown"] == 2 and not r["crashed"]
        true = np.array([r["inertia_xx_scale"], r["inertia_yy_scale"]])
        model = np.array([r["inertia_xx_model"], r["inertia_yy_model"]])
        online = np.array([r["inertia_xx_online"], r["inertia_yy_online"]])
        np.testing.assert_allclose(model, true, rtol=0.03)        # the true model's response
        np.testing.assert_allclose(online, true, rtol=0.02)
        assert [r["inertia_xx_flown"], r["inertia_yy_flown"]] == list(online)
        assert abs(r["shear"]) <= 0.5 and np.isfinite(r["kappa_hat"])
        n = int(flights.steps[j])
        w = flights.states[j, :n, 9]
        tau = flights.actions[j, : n - 1] @ SIGN_X * a
        slope = np.polyfit(tau, np.diff(w) / phys.control_dt_s, 1)[0]
        assert r["inertia_xx_online"] == pytest.approx(1.0 / (slope * nominal), rel=1e-9)
