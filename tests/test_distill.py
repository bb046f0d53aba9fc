"""Distillation (issue 28): the onboard observation, the student controller's memory, DAgger's
mixture, the student's fit, the loop end to end on a tiny oracle teacher, the config checks,
the state-phase tracking law, the reproduction units and the command."""

import json

import numpy as np
import pytest
import torch

from ionocraft.control.periodic import PeriodicPattern, orbit_phase
from ionocraft.control.stabilised import SIGN_X, SIGN_Y
from ionocraft.control.tracking import PatternTracking
from ionocraft.distill import (
    ActionMemory,
    ActionScale,
    DistillConfig,
    MixedController,
    StudentController,
    StudentNet,
    StudentPolicy,
    distill,
    fit_student,
    observation_names,
    observe,
)
from ionocraft.mbrl import MBRLConfig
from ionocraft.mbrl.controllers import ConstantController
from ionocraft.models import TrueDynamics
from ionocraft.params import OMEGA_X, OMEGA_Y, OMEGA_Z, PAPER, PHI, PSI, THETA
from ionocraft.robots import RobotBatch
from ionocraft.runtime.config import ConfigError
from ionocraft.sim import BatchSimulator

SCALE = ActionScale(0.0, 0.75e-3)


def _policy(last_actions=2, hidden=(8, 8), seed=0):
    net = StudentNet(5 + 4 * last_actions, hidden, torch.Generator().manual_seed(seed))
    return StudentPolicy.from_net(net, last_actions=last_actions, scale=SCALE,
                                  control_dt_s=0.01)


def test_observation_is_attitude_rates_and_applied_actions_only():
    x = np.arange(24, dtype=float).reshape(2, 12)
    past = np.arange(16, dtype=float).reshape(2, 2, 4)
    o = observe(x, past)
    np.testing.assert_array_equal(o[:, :5], x[:, [THETA, PHI, OMEGA_X, OMEGA_Y, OMEGA_Z]])
    np.testing.assert_array_equal(o[:, 5:], past.reshape(2, 8))
    names = observation_names(2)
    assert names[:5] == ("theta", "phi", "omega_x", "omega_y", "omega_z")
    assert names[5:9] == ("a1_prev1", "a2_prev1", "a3_prev1", "a4_prev1") and len(names) == 13
    assert "psi" not in names and not any(n.startswith(("X", "v_")) for n in names)


def test_action_scale_maps_the_force_range_onto_minus_one_one():
    np.testing.assert_allclose(SCALE.to_forces([-1.0, 0.0, 1.0]), [0.0, 0.375e-3, 0.75e-3])
    f = np.array([0.1e-3, 0.6e-3])
    np.testing.assert_allclose(SCALE.to_forces(SCALE.to_actions(f)), f, rtol=1e-12)
    with pytest.raises(ValueError, match="force range"):
        ActionScale(1.0, 0.5)


def test_student_remembers_what_it_applied_newest_first():
    pol = _policy()
    ctrl = StudentController(pol, 3, PAPER.hover_force_N)
    hover = pol.hover_action(PAPER.hover_force_N)
    np.testing.assert_allclose(ctrl.memory.past, np.broadcast_to(hover, (3, 2, 4)))
    x = np.zeros((3, 12))
    idx = np.array([0, 2])
    f1 = ctrl.act(x[idx], idx)
    np.testing.assert_allclose(ctrl.memory.past[idx, 0], SCALE.to_actions(f1), atol=1e-12)
    np.testing.assert_allclose(ctrl.memory.past[1], np.broadcast_to(hover, (2, 4)))  # not flown
    f2 = ctrl.act(x[idx] + 0.01, idx)
    np.testing.assert_allclose(ctrl.memory.past[idx, 1], SCALE.to_actions(f1), atol=1e-12)
    np.testing.assert_allclose(ctrl.memory.past[idx, 0], SCALE.to_actions(f2), atol=1e-12)
    assert np.all((f1 >= 0) & (f1 <= 0.75e-3))
    ctrl.reset()
    np.testing.assert_allclose(ctrl.memory.past, np.broadcast_to(hover, (3, 2, 4)))


@pytest.mark.parametrize("beta", [0.0, 1.0, 0.5])
def test_mixture_labels_every_step_with_the_teacher_and_applies_by_beta(beta):
    pol = _policy()
    teacher = ConstantController([0.2e-3] * 4, "const")
    memory = ActionMemory(4, 2, pol.hover_action(PAPER.hover_force_N))
    student = StudentController(pol, 4, PAPER.hover_force_N)
    mix = MixedController(teacher, student, beta, memory, SCALE,
                          [np.random.default_rng(r) for r in range(4)])
    x = np.zeros((4, 12))
    idx = np.arange(4)
    applied = np.concatenate([mix.act(x, idx) for _ in range(50)])
    obs, labels, robots = mix.dataset()
    assert obs.shape == (200, 13) and labels.shape == (200, 4) and robots.shape == (200,)
    np.testing.assert_allclose(labels, SCALE.to_actions(np.full((200, 4), 0.2e-3)))
    is_teacher = np.all(np.isclose(applied, 0.2e-3), axis=1)
    if beta == 1.0:
        assert is_teacher.all() and mix.teacher_steps == 200
    elif beta == 0.0:
        assert not is_teacher.any() and mix.teacher_steps == 0
    else:
        assert 60 < is_teacher.sum() < 140 and mix.teacher_steps == is_teacher.sum()
    # the observation's memory holds what was applied the step before
    np.testing.assert_allclose(obs[4:, 5:9], SCALE.to_actions(applied[:-4]), atol=1e-12)


def test_fit_student_learns_a_smooth_map_and_is_deterministic():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, 5))
    target = np.tanh(obs[:, :4] @ rng.normal(size=(4, 4)) * 0.5)
    a, loss_a = fit_student(obs, target, (32,), torch.Generator().manual_seed(1), epochs=40,
                            batch_size=128, lr=1e-2)
    b, loss_b = fit_student(obs, target, (32,), torch.Generator().manual_seed(1), epochs=40,
                            batch_size=128, lr=1e-2)
    assert loss_a == loss_b and loss_a < 0.02 * float(np.mean(target ** 2))
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    with pytest.raises(ValueError, match="non-finite"):
        fit_student(np.full((3, 5), np.nan), np.zeros((3, 4)), (4,), torch.Generator())


def _tiny(**kw):
    teacher = MBRLConfig.from_dict({
        "condition": "variation", "oracle": True, "max_steps": 25, "n_trials": 1,
        "reward": "progress@20", "planner": {"name": "random", "horizon": 3,
                                             "n_candidates": 16}})
    base = dict(teacher=teacher, n_train=2, n_test=2, hidden=((8, 8),), last_actions=1,
                iterations=2, beta=(1.0, 0.5), epochs=3, batch_size=16)
    return DistillConfig(**{**base, **kw})


def test_distill_end_to_end_is_deterministic_and_counts_labels():
    cfg = _tiny(methods=("dagger", "bc"))
    a = distill(cfg)
    b = distill(cfg)
    assert a.curves == b.curves
    rows = {(r["method"], r["iteration"]): r for r in a.curves}
    # iteration 0 is the teacher's own flights for both methods: the same data and fit
    assert rows[("dagger", 0)] == {**rows[("bc", 0)], "method": "dagger"}
    assert rows[("dagger", 0)]["labels"] <= 2 * 25
    assert rows[("dagger", 1)]["labels"] > rows[("dagger", 0)]["labels"]
    assert set(a.students) == {("dagger", "2x8"), ("dagger_int8", "2x8"), ("bc", "2x8"),
                               ("bc_int8", "2x8")}
    assert a.students[("dagger_int8", "2x8")].quantization == "int8_per_row"
    assert a.teacher_eval.n_robots == 2 and a.evals[("dagger", "2x8")].n_robots == 2
    assert a.teacher_macs is None          # the oracle integrates the equations


def test_distill_config_checks_name_the_key():
    with pytest.raises(ConfigError, match="beta: one value per iteration"):
        _tiny(beta=(1.0,))
    with pytest.raises(ConfigError, match=r"beta\[0\]"):
        _tiny(beta=(0.5, 0.5))
    with pytest.raises(ConfigError, match="unknown distill config key"):
        DistillConfig.from_dict({"epoch": 3})
    with pytest.raises(ConfigError, match="eval_trial"):
        _tiny(eval_trial=101)
    with pytest.raises(ConfigError, match=r"hidden\[0\]\[1\]"):
        _tiny(hidden=((8, 0),))
    cfg = _tiny()
    again = DistillConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg


@pytest.fixture(scope="module")
def loop():
    """A short bracket-like loop (P = 20), as tests/test_tracking.py's."""
    h, d, p = PAPER.hover_force_N, 0.08e-3, 20
    t = np.arange(p)
    sq_y = np.where((t // 5) % 4 < 2, 1.0, -1.0)
    sq_x = np.roll(sq_y, 5)
    f = h + d * (sq_x[:, None] * SIGN_X[None] + sq_y[:, None] * SIGN_Y[None]) / 2
    return PeriodicPattern(f[:10] * 0 + h, f, PAPER.control_dt_s)


def test_orbit_phase_finds_each_step_of_the_loop(loop):
    pl = PatternTracking(TrueDynamics(PAPER, RobotBatch.nominal(PAPER, 1)), pattern=loop)
    pl.plan(np.zeros((1, 12)))
    s, p = loop.startup_steps, loop.period_steps
    ref = pl._ref[s:s + p]
    np.testing.assert_array_equal(orbit_phase(ref, ref, p * PAPER.control_dt_s), np.arange(p))


def test_state_phase_tracking_is_a_law_of_the_state_and_still_yaws(loop):
    """With phase="state" the same state gives the same forces at any time (no clock), and
    noise-free flight from rest still makes yaw in the clock law's direction."""
    robots = RobotBatch.nominal(PAPER, 1)
    state = PatternTracking(TrueDynamics(PAPER, robots), pattern=loop, phase="state")
    x = np.zeros((1, 12))
    x[0, THETA] = 0.01
    a = state.plan(x)
    state.step_count = 37
    np.testing.assert_array_equal(state.plan(x), a)
    yaws = {}
    for phase in ("clock", "state"):
        pl = PatternTracking(TrueDynamics(PAPER, robots), pattern=loop, phase=phase)
        sim = BatchSimulator(PAPER, robots, noise_std=0.0)
        sim.reset(np.zeros((1, 12)))
        for _ in range(300):
            sim.step(pl.plan(sim.state))
        yaws[phase] = sim.state[0, PSI]
    assert abs(yaws["clock"]) > 0 and np.sign(yaws["state"]) == np.sign(yaws["clock"])
    assert abs(yaws["state"]) > 0.25 * abs(yaws["clock"])   # a crude square loop
    with pytest.raises(ValueError, match="phase"):
        PatternTracking(TrueDynamics(PAPER, robots), pattern=loop, phase="time")


def test_reproduce_builds_distill_units_only_beyond():
    from ionocraft.experiments.reproduce import build_units
    from ionocraft.experiments.reproduce_config import load_config

    assert not [u for u in build_units(load_config(quick=True)) if u.key.startswith("distill")]
    units = [u for u in build_units(load_config(quick=True, beyond=True))
             if u.key.startswith("distill")]
    keys = {u.key for u in units}
    assert "distill/tracking_L20/variation/seed0" in keys
    assert "distill/grey_box_L20/nominal/seed0" in keys
    for u in units:
        cfg = DistillConfig.from_dict(u.kwargs["settings"])
        assert cfg.teacher.max_steps == 150 and cfg.n_train <= 4


def test_distill_command_prints_config_and_refuses_unknown_teachers(capsys):
    from ionocraft.cli import main

    assert main(["distill", "--teacher", "tracking_L10", "--set", "n_test=4",
                 "--print-config"]) == 0
    cfg = json.loads(capsys.readouterr().out)
    assert cfg["n_test"] == 4 and cfg["teacher"]["reward"] == "progress@10"
    assert cfg["teacher"]["planner"]["options"]["phase"] == "state"
    assert main(["distill", "--teacher", "nope", "--print-config"]) == 2
    assert "unknown teacher 'nope'; choose from ['tracking_L20'" in capsys.readouterr().err


@pytest.mark.slow
def test_state_phase_keeps_the_limit_patterns_yaw():
    """On the optimised 16 deg pattern (paper, oracle inertia, noise), the state-phase law
    keeps >= 90 % of the clock law's yaw and the window's margin (measured: 97 %)."""
    from ionocraft.mbrl.controllers import PlannerController
    from ionocraft.rollout import rollout

    robots = RobotBatch.sample(PAPER, 6, np.random.default_rng(5))
    out = {}
    for phase in ("clock", "state"):
        pl = PatternTracking(TrueDynamics(PAPER, robots), window_deg=16.0, authority=0.8,
                             phase=phase)
        sim = BatchSimulator(PAPER, robots, noise_std=PAPER.noise_std,
                             rng=[np.random.default_rng(r) for r in range(6)])
        out[phase] = rollout(PlannerController(pl), sim, np.zeros((6, 12)), 1000)
    clock, state = (float(np.median(out[p].yaw_rate_deg_s)) for p in ("clock", "state"))
    assert state >= 0.9 * clock
    assert not out["state"].crashed.any()
    assert np.degrees(out["state"].max_attitude_rad).max() < 25.0


def test_student_flies_the_gymnasium_env_in_newtons_and_normalised(tmp_path):
    import gymnasium as gym

    from ionocraft.distill.agent import StudentAgent

    pol = _policy()
    for normalize in (False, True):
        env = gym.make("ionocraft/Ionocraft-v0", variation=True, max_episode_steps=30,
                       normalize_actions=normalize)
        agent = StudentAgent(pol, env)
        twin = StudentController(pol, 1, PAPER.hover_force_N)
        obs, _ = env.reset(seed=1)
        agent.reset()
        for _ in range(30):
            a = agent(obs)
            assert env.action_space.contains(a)
            f = twin.act(np.asarray(obs, float)[None], np.zeros(1, dtype=np.int64))[0]
            if normalize:
                base = env.unwrapped
                lo, hi = base._command_low, base._command_high
                np.testing.assert_allclose(lo + (a + 1) * (hi - lo) / 2, f, rtol=1e-6)
            else:
                np.testing.assert_allclose(a, f, rtol=1e-12)
            obs, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                break
        env.close()
    with pytest.raises(ValueError, match="actuation='force'"):
        StudentAgent(pol, gym.make("ionocraft/Ionocraft-v0", actuation="voltage"))


def test_student_is_an_mbrl_reference_with_its_own_flight_file(tmp_path):
    from ionocraft.experiments.mbrl import run_experiment
    from ionocraft.runs import RunLayout, read_references

    path = _policy().save(tmp_path / "tiny.policy.safetensors")
    cfg = MBRLConfig.from_dict({"n_robots": 2, "n_trials": 1, "max_steps": 20,
                                "planner": {"n_candidates": 8, "horizon": 2},
                                "train": {"epochs": 1}})
    kind = f"student={path}"
    out = run_experiment(cfg, tmp_path / "run", references=[kind], reference_trials=1)
    rows = read_references(out)
    assert {r["controller"] for r in rows} == {kind} and len(rows) == 2
    assert RunLayout(out).reference_flights(kind).name == "ref_student_tiny.policy.safetensors.npz"
    assert RunLayout(out).reference_flights(kind).is_file()
    run_experiment(cfg, out, references=[kind], reference_trials=1, resume=True)  # accepted
    with pytest.raises(ValueError, match="student=PATH"):
        run_experiment(cfg, tmp_path / "bad", references=["studnet"])


def _tampered(tmp_path, change, quantized=False):
    from safetensors.numpy import save

    pol = _policy()
    pol = pol.quantized() if quantized else pol
    meta = pol.describe()
    tensors = {k: np.ascontiguousarray(v) for k, v in pol.tensors().items()}
    change(meta, tensors)
    path = tmp_path / "bad.policy.safetensors"
    path.write_bytes(save(tensors, metadata={"ionocraft": json.dumps(meta)}))
    return path


@pytest.mark.parametrize("change, quantized, message", [
    (lambda m, t: m.update(activation="relu"), False, "activation is 'relu'"),
    (lambda m, t: m.update(hidden=[8, 9]), False, "implies float32"),
    (lambda m, t: m.update(last_actions=2.7), False, "last_actions must be an integer"),
    (lambda m, t: m.update(control_dt_s=-5), False, "control_dt_s must be"),
    (lambda m, t: t.update(extra=np.zeros(2, np.float32)), False, "does not name: \\['extra'\\]"),
    (lambda m, t: t.update({"layers.0.weight": t["layers.0.weight"].astype(np.float64)}), False,
     "is float64"),
    (lambda m, t: t.update({"layers.0.weight_q": t["layers.0.weight_q"].astype(np.int16)}), True,
     "is int16"),
    (lambda m, t: t.update({"layers.0.weight_scale": t["layers.0.weight_scale"][:1]}), True,
     r"\(1,\)"),
    (lambda m, t: m.update(macs_per_step=1), False, "macs_per_step is 1"),
])
def test_a_tampered_policy_file_is_refused_naming_the_problem(tmp_path, change, quantized,
                                                              message):
    from ionocraft.distill import PolicyFileError

    path = _tampered(tmp_path, change, quantized)
    with pytest.raises(PolicyFileError, match=message) as err:
        StudentPolicy.load(path)
    assert "bad.policy.safetensors" in str(err.value)


def test_a_student_made_for_another_robot_is_refused_or_warned(tmp_path):
    import gymnasium as gym

    from ionocraft.distill.agent import StudentAgent, student_reference
    from ionocraft.mbrl.references import is_student

    paper = _policy()
    paper.provenance["preset"] = "paper"
    with pytest.warns(UserWarning, match="distilled on preset 'paper'; the env flies 'physical'"):
        StudentAgent(paper, gym.make("ionocraft/Ionocraft-v0", preset="physical"))
    strong = StudentPolicy(paper.weights, paper.biases, paper.obs_mean, paper.obs_std,
                           last_actions=2, scale=ActionScale(0.0, 5e-3), control_dt_s=0.01)
    path = strong.save(tmp_path / "p.policy.safetensors")
    with pytest.raises(ValueError, match=r"not inside the run \(paper\)'s .* clipped"):
        student_reference(f"student={path}", MBRLConfig(), 1)
    slow = StudentPolicy(paper.weights, paper.biases, paper.obs_mean, paper.obs_std,
                         last_actions=2, scale=SCALE, control_dt_s=0.02)
    with pytest.raises(ValueError, match="steps every 0.02 s, the env every 0.01 s"):
        StudentAgent(slow, gym.make("ionocraft/Ionocraft-v0"))
    ok = paper.save(tmp_path / "ok.policy.safetensors")
    assert student_reference(f"student={ok}", MBRLConfig(), 1).policy.hidden == (8, 8)
    assert not is_student("student= ") and is_student(f"student={ok}")


def test_two_students_with_one_file_name_are_refused_as_references(tmp_path):
    from ionocraft.experiments.mbrl import run_experiment

    a = _policy().save((tmp_path / "a").mkdir() or tmp_path / "a" / "x.policy.safetensors")
    b = _policy(seed=1).save((tmp_path / "b").mkdir() or tmp_path / "b" / "x.policy.safetensors")
    with pytest.raises(ValueError, match="two students with one file name"):
        run_experiment(MBRLConfig(n_robots=1), tmp_path / "run",
                       references=[f"student={a}", f"student={b}"])
