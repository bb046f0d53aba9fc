"""The commanded-heading goal env ``ionocraft/IonocraftHeading-v0``: Gymnasium's and SB3's
checkers, the goal-env API (the step's reward is ``compute_reward`` on its own goals and
info, batched as hindsight relabelling calls it), the +-180 deg wrap, commands, crashes and bad
arguments."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ionocraft  # noqa: F401  (registers the envs)
from ionocraft.env import HEADING_ENV_ID, REGISTERED_MAX_EPISODE_STEPS, IonocraftHeadingEnv
from ionocraft.heading import HeadingCommand
from ionocraft.params import PAPER, PHI, PSI
from ionocraft.rewards import PROGRESS_PENALTY

HOVER = np.full(4, PAPER.hover_force_N)


def _no_warnings(fn, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]


def _state(psi_deg=0.0, phi_deg=0.0, omega_x=0.0):
    x = np.zeros(12)
    x[PSI], x[PHI], x[9] = math.radians(psi_deg), math.radians(phi_deg), omega_x
    return x


@pytest.mark.parametrize("obs_dtype", [np.float64, np.float32])
def test_gymnasium_check_env_has_no_warnings(obs_dtype):
    env = gym.make(HEADING_ENV_ID, obs_dtype=obs_dtype, normalize_actions=True).unwrapped
    _no_warnings(check_env, env, skip_render_check=True)
    _no_warnings(check_env, gym.make(HEADING_ENV_ID, command="ramp:19.6").unwrapped,
                 skip_render_check=True)


def test_sb3_check_env_has_no_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    _no_warnings(sb3_checker.check_env,
                 gym.make(HEADING_ENV_ID, obs_dtype=np.float32, normalize_actions=True).unwrapped)


def test_registration_and_spaces():
    env = gym.make(HEADING_ENV_ID)
    assert env.spec.max_episode_steps == REGISTERED_MAX_EPISODE_STEPS == 1000
    assert env.unwrapped.max_steps is None  # TimeLimit owns the episode length
    assert isinstance(env.unwrapped, IonocraftHeadingEnv)
    assert IonocraftHeadingEnv().max_steps == PAPER.max_steps
    for dtype in (np.float64, np.float32):
        space = IonocraftHeadingEnv(obs_dtype=dtype).observation_space
        assert set(space.spaces) == {"observation", "achieved_goal", "desired_goal"}
        assert space["observation"].shape == (13,) and space["achieved_goal"].shape == (2,)
        for key, box in space.spaces.items():
            assert box.dtype == dtype and np.isfinite(box.low).all(), key
            assert np.isfinite(box.high).all(), key
        assert space["observation"].high[12] == np.asarray(math.pi, dtype)
        for _ in range(5):
            assert space.sample() in space
        obs, _ = IonocraftHeadingEnv(obs_dtype=dtype).reset(seed=1)
        assert obs in space


def test_step_reward_is_compute_reward_on_batched_transitions():
    """A narrow window (1 deg) so that some steps pay the barrier; infos batched as SB3's
    HerReplayBuffer passes them (an object array of dicts), as a list, and as a dict of
    arrays."""
    env = IonocraftHeadingEnv(window_deg=1.0, normalize_actions=True, obs_dtype=np.float32)
    env.action_space.seed(0)
    env.reset(seed=0)
    ag, dg, infos, rewards, dones = [], [], [], [], []
    for _ in range(60):
        obs, r, terminated, truncated, info = env.step(env.action_space.sample())
        assert r == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert terminated == env.compute_terminated(obs["achieved_goal"],
                                                    obs["desired_goal"], info)
        ag.append(obs["achieved_goal"])
        dg.append(obs["desired_goal"])
        infos.append(info)
        rewards.append(r)
        dones.append(terminated)
        if terminated or truncated:
            env.reset()
    ag, dg, rewards = np.array(ag), np.array(dg), np.array(rewards)
    inside = np.array([i["inside_window"] for i in infos])
    assert inside.any() and not inside.all()
    assert (rewards[~inside] < -PROGRESS_PENALTY).all() and (rewards[inside] >= -math.pi).all()
    as_dict = {k: np.array([i[k] for i in infos]) for k in ("theta_rad", "phi_rad")}
    for batch in (np.array(infos, dtype=object), infos, as_dict):
        got = env.compute_reward(ag, dg, batch)
        assert got.shape == (60,)
        np.testing.assert_allclose(got, rewards, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(env.compute_terminated(ag, dg, infos), dones)
    assert env.compute_truncated(ag, dg, np.array(infos)).shape == (60,)
    # relabelled: each transition's own achieved goal as its goal -> only the barrier left
    relabelled = env.compute_reward(ag, ag, np.array(infos))
    np.testing.assert_allclose(relabelled[inside], 0.0, atol=1e-6)
    # 2-D batches (steps x envs), as a replay buffer stores them
    two = env.compute_reward(ag.reshape(30, 2, 2), dg.reshape(30, 2, 2),
                             np.array(infos, dtype=object).reshape(30, 2))
    np.testing.assert_allclose(two.ravel(), rewards, rtol=0, atol=1e-12)


def test_heading_wraps_across_180_deg():
    env = IonocraftHeadingEnv(command="step:-179", noise_std=0.0)
    obs, _ = env.reset(seed=0, options={"state": _state(psi_deg=179.0)})
    assert obs["observation"][12] == pytest.approx(math.radians(2.0))  # not -358 deg
    obs, r, *_ = env.step(HOVER)
    assert r == pytest.approx(-math.radians(2.0), abs=1e-6)
    a = np.array([math.cos(math.radians(179)), math.sin(math.radians(179))])
    d = np.array([math.cos(math.radians(-179)), math.sin(math.radians(-179))])
    info = {"theta_rad": 0.0, "phi_rad": 0.0}
    assert env.compute_reward(a, d, info) == pytest.approx(-math.radians(2.0))
    assert env.compute_reward(d, a, info) == pytest.approx(-math.radians(2.0))


def test_a_given_command_is_followed():
    spec = "ramp:19.6"
    env = IonocraftHeadingEnv(command=spec, noise_std=0.0)
    obs, info = env.reset(seed=0)
    assert info["command"] == spec and env.command == HeadingCommand.parse(spec)
    for k in range(1, 80):
        obs, _, _, _, info = env.step(HOVER)
        t = k * PAPER.control_dt_s
        assert info["t_s"] == pytest.approx(t)
        psi_star = math.radians(19.6 * t)
        np.testing.assert_allclose(obs["desired_goal"], [math.cos(psi_star), math.sin(psi_star)],
                                   atol=1e-12)
        psi = float(obs["observation"][PSI])
        assert obs["observation"][12] == pytest.approx(
            (psi_star - psi + math.pi) % (2 * math.pi) - math.pi, abs=1e-12)
    env2 = IonocraftHeadingEnv(command=HeadingCommand("sine", 30.0, 4.0))
    assert env2.reset(seed=0)[1]["command"] == "sine:30/4"


def test_default_command_is_a_random_step_per_episode():
    env = IonocraftHeadingEnv()
    assert env.command is None
    draws = []
    for seed in (0, 0, 1):
        env.reset(seed=seed)
        assert env.command.kind == "step" and -180 <= env.command.amplitude_deg < 180
        draws.append(env.command.amplitude_deg)
    assert draws[0] == draws[1] != draws[2]
    env.reset()
    assert env.command.amplitude_deg != draws[2]  # a new one each episode
    obs, _, _, _, info = env.step(HOVER)
    assert info["psi_star_rad"] == pytest.approx(math.radians(env.command.amplitude_deg))


def test_a_crash_terminates():
    env = IonocraftHeadingEnv(noise_std=0.0, command="hold")
    env.reset(seed=0, options={"state": _state(phi_deg=44.0, omega_x=20.0)})
    for _ in range(20):
        obs, r, terminated, truncated, info = env.step(HOVER)
        if terminated:
            break
    assert terminated and info["crashed"] and not truncated and not info["inside_window"]
    assert r < -PROGRESS_PENALTY


def test_the_env_truncates_at_max_steps():
    env = IonocraftHeadingEnv(max_steps=3, command="hold")
    env.reset(seed=0)
    ends = [env.step(HOVER)[3] for _ in range(3)]
    assert ends == [False, False, True]


def test_bad_arguments_raise_naming_them():
    for bad in ("spin:3", "step", "", 5):
        with pytest.raises(ValueError, match="command"):
            IonocraftHeadingEnv(command=bad)
    for bad in (0, 90, -5, 120, math.nan, "20", True):
        with pytest.raises(ValueError, match="window_deg"):
            IonocraftHeadingEnv(window_deg=bad)
    with pytest.raises(ValueError, match="crash_angle_deg"):
        IonocraftHeadingEnv(crash_angle_deg=95)
    with pytest.raises(TypeError):
        IonocraftHeadingEnv(reward="sliding")  # the reward is the heading task's own


def test_her_replay_buffer_relabels_with_compute_reward():
    """What HER does with the env: store an episode, sample relabelled goals; the sampled
    rewards are compute_reward of the relabelled goals."""
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.vec_env import DummyVecEnv
    from stable_baselines3.her import HerReplayBuffer

    def make():
        return IonocraftHeadingEnv(obs_dtype=np.float32, normalize_actions=True,
                                   max_steps=20)

    def filled(**kwargs):
        venv = DummyVecEnv([make])
        buf = HerReplayBuffer(200, venv.observation_space, venv.action_space, env=venv,
                              n_sampled_goal=4, goal_selection_strategy="future", **kwargs)
        venv.seed(0)
        venv.action_space.seed(0)
        obs = venv.reset()
        for _ in range(40):
            action = np.array([venv.action_space.sample()])
            next_obs, reward, done, infos = venv.step(action)
            buf.add(obs, next_obs, action, reward, done, infos)
            obs = next_obs
        return venv, buf

    venv, buf = filled(copy_info_dict=True)
    batch = buf.sample(64)
    rewards = batch.rewards.numpy().ravel()
    assert rewards.shape == (64,) and np.isfinite(rewards).all() and (rewards <= 0).all()
    env = venv.envs[0].unwrapped
    goals = batch.next_observations["achieved_goal"].numpy()
    wanted = batch.observations["desired_goal"].numpy()
    # any barrier paid in these flights shows as the gap between reward and -|e|
    e = np.arctan2(goals[:, 0] * wanted[:, 1] - goals[:, 1] * wanted[:, 0],
                   (goals * wanted).sum(axis=1))
    assert (rewards <= -np.abs(e) + 1e-5).all()
    level = {"theta_rad": np.zeros(64), "phi_rad": np.zeros(64)}
    assert np.isclose(rewards, env.compute_reward(goals, wanted, level), atol=1e-5).any()
    _, plain = filled()  # SB3's default drops the infos: a clear error, not a wrong reward
    with pytest.raises(ValueError, match="copy_info_dict=True"):
        plain.sample(64)
    assert sb3.__version__
