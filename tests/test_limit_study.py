"""Issue-11 part 2 pieces: the progress reward with its window barrier, window rewards by
NAME@DEG, and the CLI's reward check."""

import math

import numpy as np
import pytest
import torch

from ionocraft.rewards import PROGRESS_PENALTY, get_reward


def test_window_rewards_take_their_window_from_the_name():
    x = np.zeros((2, 12))
    x[:, 3] = 0.3
    x[1, 4] = math.radians(15)  # outside 10 deg, inside 20 deg
    np.testing.assert_allclose(get_reward("sliding_sq")(x), [0.09, -math.radians(15) ** 2])
    np.testing.assert_allclose(get_reward("sliding_sq@20")(x), [0.09, 0.09])
    np.testing.assert_allclose(get_reward("sliding@20")(x), [0.3, 0.3])


def test_progress_reward_is_signed_yaw_inside_and_a_barrier_outside():
    x = np.zeros((4, 12))
    x[:, 3] = [0.5, -0.5, 0.5, 0.5]
    x[2, 5] = math.radians(25)       # roll 5 deg past a 20 deg window
    x[3, 4] = -math.radians(19.9)    # pitch just inside
    r = get_reward("progress@20")(x)
    np.testing.assert_allclose(r[[0, 1, 3]], [0.5, -0.5, 0.5])
    assert r[2] == pytest.approx(0.5 - PROGRESS_PENALTY * (1 + 5 / 20))
    # any step outside costs more than the largest yaw a 40-step horizon can gain at 1000 deg/s
    assert PROGRESS_PENALTY > 40 * math.radians(1000) * 0.01
    # the same numbers on torch tensors (the planners' backend)
    torch.testing.assert_close(get_reward("progress@20")(torch.tensor(x)), torch.tensor(r))


@pytest.mark.parametrize("name, match", [
    ("progress@95", r"window must be degrees in \(0, 90\)"),
    ("progress@ten", "window must be degrees"),
    ("naive@10", "has no attitude window"),
    ("speed", "unknown reward"),
])
def test_bad_reward_names(name, match):
    with pytest.raises(ValueError, match=match):
        get_reward(name)


def test_mbrl_config_and_cli_check_the_reward():
    from ionocraft.cli import main
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.runtime.config import ConfigError

    assert MBRLConfig(reward="progress@20").reward == "progress@20"
    with pytest.raises(ConfigError, match="reward"):
        MBRLConfig(reward="progress@0")
    with pytest.raises(SystemExit):
        main(["mbrl", "--reward", "progress@100", "--robots", "1"])


# ------------------------------------------------------------------------ pattern planner
def _pattern(p=6):
    """A period of p steps: pair A differential +d then -d, pair B a quarter later."""
    t = np.arange(p)
    d = 1e-4 * np.sign(np.sin(2 * np.pi * (t + 0.5) / p))
    e = 1e-4 * np.sign(np.cos(2 * np.pi * (t + 0.5) / p))
    m = 3e-4
    return np.stack([m - d, m + e, m + d, m - e], axis=1)


class _Recorder:
    n_robots = 2

    def returns(self, states, actions, reward, index=None):
        self.actions = actions
        return actions[..., 0, 2] - actions[..., 0, 0]  # prefers the largest s_A first step


def test_pattern_candidates_are_every_phase_and_scale():
    from ionocraft.planners import PatternShooting

    pat = _pattern()
    pl = PatternShooting(_Recorder(), "progress@20", pattern=pat, horizon=4,
                         scales=(0.5, 1.0, 2.0), low=0.0, high=7.5e-4)
    assert pl.n_candidates == 6 * 3
    c = pl.candidates.double().numpy().reshape(6, 3, 4, 4)
    for k in range(6):
        np.testing.assert_allclose(c[k, 1], pat[(k + np.arange(4)) % 6], rtol=1e-6)
        # pair means (hence the collective) kept; the differentials scaled
        for s_i, s in enumerate((0.5, 2.0)):
            j = 0 if s_i == 0 else 2
            np.testing.assert_allclose(c[k, j, :, 0] + c[k, j, :, 2], c[k, 1, :, 0] + c[k, 1, :, 2],
                                       rtol=1e-6)
            np.testing.assert_allclose(c[k, j, :, 2] - c[k, j, :, 0],
                                       s * (c[k, 1, :, 2] - c[k, 1, :, 0]), rtol=1e-5)
    u = pl.plan(np.zeros((2, 12)))
    assert u.shape == (2, 4)
    assert not hasattr(pl, "last_choice")  # not a primitive index (the MBRL flights record those)
    assert np.all(pl.last_scale == 2.0) and pl.last_phase.shape == (2,)
    assert np.all(pl.last_scale == 2.0) and u[0, 2] - u[0, 0] == pytest.approx(4e-4, rel=1e-5)


@pytest.mark.parametrize("kw, match", [
    ({"scales": ()}, "scales"), ({"scales": (1.0, -1.0)}, "scales"),
    ({"pattern": np.zeros((3, 3))}, "pattern"), ({"pattern": np.full((2, 4), np.nan)}, "finite"),
])
def test_pattern_planner_bad_arguments(kw, match):
    from ionocraft.planners import PatternShooting

    args = {"pattern": _pattern(), **kw}
    with pytest.raises(ValueError, match=match):
        PatternShooting(_Recorder(), "progress@20", **args)


def test_pattern_planner_in_the_mbrl_config():
    from ionocraft.mbrl import MBRLConfig, PlannerConfig
    from ionocraft.runtime.config import ConfigError

    cfg = MBRLConfig(reward="progress@10",
                     planner=PlannerConfig("pattern", 10, None, {"window_deg": 10.0}))
    assert cfg.planner.n_candidates == 0  # checked on a stand-in: no optimisation here
    with pytest.raises(ConfigError, match="leave n_candidates at 0"):
        PlannerConfig("pattern", 10, 50)
    with pytest.raises(ConfigError, match="scales"):
        MBRLConfig(planner=PlannerConfig("pattern", 10, None, {"scales": [0.0]}))
    with pytest.raises(ConfigError, match="unknown option"):
        MBRLConfig(planner=PlannerConfig("pattern", 10, None, {"period": 4}))


def test_pattern_planner_on_the_true_model_yaws_the_commanded_way():
    """Oracle MPC over a small-window limit pattern: positive yaw, inside the window."""
    from ionocraft.models import TrueDynamics
    from ionocraft.params import PAPER
    from ionocraft.planners import PatternShooting
    from ionocraft.robots import RobotBatch
    from ionocraft.sim import BatchSimulator

    pat = _pattern(20)
    robots = RobotBatch.nominal(PAPER, 2)
    pl = PatternShooting(TrueDynamics(PAPER, robots), "progress@5", pattern=pat, horizon=5,
                         scales=(0.5, 1.0), low=0.0, high=7.5e-4)
    sim = BatchSimulator(PAPER, robots, noise_std=0.0)
    sim.reset(np.zeros((2, 12)))
    att = []
    for _ in range(150):
        sim.step(pl.plan(sim.state))
        att.append(np.abs(sim.state[:, 4:6]).max())
    # this loop's bracket law (5/48) alpha^2 eps^3 gives ~0.15 deg/s: ~0.2 deg in 1.5 s
    assert np.all(sim.state[:, 3] > math.radians(0.08))  # psi grew, in the + direction
    assert max(att) < math.radians(5.0)


def test_reward_window_of_a_reward_name():
    from ionocraft.report.yaw_limit_section import reward_window_deg

    assert reward_window_deg("progress@20") == 20.0
    assert reward_window_deg("sliding_sq") == pytest.approx(10.0)
    assert reward_window_deg("naive") is None


def test_cli_builds_the_limit_study_config():
    from ionocraft.cli import build_parser
    from ionocraft.commands.mbrl import build_config

    args = build_parser().parse_args([
        "mbrl", "--reward", "progress@20", "--planner", "pattern", "--horizon", "20",
        "--planner-option", "window_deg=20", "--noise-std", "0"])
    cfg = build_config(args)
    assert (cfg.reward, cfg.noise_std, cfg.planner.name, cfg.planner.n_candidates) == (
        "progress@20", 0.0, "pattern", 0)
    assert cfg.planner.options == {"window_deg": 20} and cfg.params.noise_std == 0.0


def test_horizon_errors_of_a_run_match_a_direct_one_step_computation(tmp_path):
    """k = 1: the model's one-step predictions on its own trial, computed here directly."""
    import torch

    from ionocraft.experiments.mbrl import run_experiment
    from ionocraft.mbrl import MBRLConfig, ModelConfig, PlannerConfig, TrainConfig
    from ionocraft.models import load_dynamics
    from ionocraft.runs import RunLayout, load_trial_flights
    from ionocraft.runs.analyses import horizon_errors

    cfg = MBRLConfig(n_robots=2, n_trials=1, max_steps=30, random_steps=30, seed=2,
                     planner=PlannerConfig("random", horizon=2, n_candidates=8),
                     model=ModelConfig(hidden=8, layers=1), train=TrainConfig(epochs=1))
    out = run_experiment(cfg, tmp_path / "run", references=[])
    e = horizon_errors(out, "trial", horizons=(1, 3))
    fl = load_trial_flights(out, 1)
    dyn = load_dynamics(RunLayout(out).model("last"))
    sq = []
    for r in range(2):
        n = int(fl.steps[r])
        if n < 3:
            continue
        x = torch.as_tensor(fl.states[r, :n], dtype=torch.float32)[None]
        u = torch.as_tensor(fl.actions[r, :n], dtype=torch.float32)[None]
        pred = dyn.predict(x, u, index=torch.tensor([r]))[0].double().numpy()
        sq.append(np.mean((pred[:, 3:6] - fl.states[r, 1:n + 1, 3:6]) ** 2))
    assert e["robots"] == len(sq) >= 1 and e["horizons"] == [1, 3]
    ang = e["groups"]["angles"]
    assert ang["unit"] == "deg"
    assert ang["model"][0] == pytest.approx(math.degrees(math.sqrt(np.mean(sq))), rel=1e-5)
    assert all(v >= 0 for v in ang["persistence"]) and ang["persistence"][1] > 0


def test_fraction_rows_put_an_mbrl_run_against_its_own_presets_limit():
    """Trial records name their preset; records without one (older runs) are paper's."""
    from ionocraft.report.yaw_limit_section import _controller_rows

    def unit(**extra):
        t = {"condition": "nominal", "seed": 0, "trial": 3, "reward": "progress@20",
             "controller": "mbrl_tracking", "flight_time_s": 10.0, "psi_end_deg": 100.0,
             "crashed": False, "max_abs_theta_deg": 19.0, "max_abs_phi_deg": 18.0, **extra}
        return {"trials": [t], "references": []}

    rows = _controller_rows({"mbrl/a/nominal/seed0": unit(preset="physical"),
                             "mbrl/b/nominal/seed0": unit()})
    assert [r["preset"] for r in rows] == ["physical", "paper"]
    assert rows[0]["yaw_deg_s"] == 10.0 and rows[0]["window_deg"] == 19.0
