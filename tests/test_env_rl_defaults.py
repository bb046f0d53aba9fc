"""Issue 31: the registered env's RL defaults (Gymnasium's and SB3's conventions) and the
classes' unchanged SI defaults."""

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ionocraft  # noqa: F401  (registers the env)
from ionocraft.env import (
    ENV_ID,
    OBSERVATION_HIGH,
    REGISTERED_KWARGS,
    SI_KWARGS,
    IonocraftEnv,
    IonocraftVectorEnv,
)
from ionocraft.params import PAPER, PHI, THETA
from ionocraft.rewards import (
    ALIVE_BONUS,
    CRASH_PENALTY,
    get_reward,
    sliding_alive_reward,
    sliding_mode_reward,
)


def _caught(fn, *args, **kwargs):
    """The messages of every warning ``fn(*args, **kwargs)`` raises."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    return [str(w.message) for w in caught]


def test_the_registered_env_has_float32_finite_observations_and_unit_actions():
    env = gym.make(ENV_ID)
    assert gym.spec(ENV_ID).kwargs == REGISTERED_KWARGS
    space = env.observation_space
    assert space.dtype == np.float32 and space.shape == (12,)
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    np.testing.assert_array_equal(space.high, OBSERVATION_HIGH.astype(np.float32))
    space.seed(0)
    for _ in range(20):
        sample = space.sample()
        assert sample.dtype == np.float32 and sample in space
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.action_space.sample() in env.action_space
    assert env.unwrapped.reward_fn.func is sliding_alive_reward


def test_the_float64_option_keeps_the_finite_box():
    env = gym.make(ENV_ID, obs_dtype=np.float64)
    assert env.observation_space.dtype == np.float64
    np.testing.assert_array_equal(env.observation_space.high, OBSERVATION_HIGH)
    assert env.observation_space.sample() in env.observation_space
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float64 and obs in env.observation_space
    check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("preset", ["paper", "physical"])
def test_observations_stay_in_the_space_over_random_episodes(preset):
    env = gym.make(ENV_ID, preset=preset, variation=True)
    env.action_space.seed(3)
    for episode in range(3):
        obs, _ = env.reset(seed=episode)
        assert obs in env.observation_space
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            assert obs in env.observation_space
            done = terminated or truncated


def test_a_state_past_a_bound_is_clipped_in_the_observation_only():
    env = gym.make(ENV_ID, noise_std=0.0)
    x0 = np.zeros(12)
    x0[[0, 6, 9]] = [2e4, -5e3, 3e3]           # X (m), v_x (m/s), omega_x (rad/s) past bounds
    obs, _ = env.reset(seed=0, options={"state": x0})
    assert obs in env.observation_space
    assert obs[0] == np.float32(1e4) and obs[6] == np.float32(-1e3) and obs[9] == 1e3
    assert env.unwrapped.sim.state[0, 0] == 2e4    # the simulator's state is not clipped
    obs, *_ = env.step(np.zeros(4, np.float32))
    assert obs in env.observation_space


def test_the_si_option_and_the_classes_fly_as_before():
    """``normalize_actions=False`` gives thruster forces (N); ``SI_KWARGS`` under gym.make is
    the class's behaviour exactly; the classes' own defaults are unchanged."""
    for cls_env in (IonocraftEnv(), IonocraftVectorEnv(2)):
        obs_space = getattr(cls_env, "single_observation_space", cls_env.observation_space)
        act_space = getattr(cls_env, "single_action_space", cls_env.action_space)
        assert obs_space.dtype == np.float64 and obs_space.high[0] == np.finfo(np.float64).max
        assert act_space == gym.spaces.Box(0.0, PAPER.max_force_N, (4,), np.float64)
        assert cls_env.reward_fn is sliding_mode_reward and not cls_env.bounded_obs
    si = gym.make(ENV_ID, normalize_actions=False)
    assert si.action_space == gym.spaces.Box(0.0, PAPER.max_force_N, (4,), np.float64)
    made, plain = gym.make(ENV_ID, variation=True, **SI_KWARGS), IonocraftEnv(variation=True)
    assert made.observation_space == plain.observation_space
    assert made.action_space == plain.action_space
    for env in (made, plain):
        env.action_space.seed(5)
    a, _ = made.reset(seed=5)
    b, _ = plain.reset(seed=5)
    np.testing.assert_array_equal(a, b)
    for _ in range(30):
        u = made.action_space.sample()
        np.testing.assert_array_equal(u, plain.action_space.sample())
        ra, rb = made.step(u), plain.step(u)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]


def test_the_sliding_alive_law():
    eta, crash = math.radians(10.0), math.radians(45.0)
    x = np.zeros((4, 12))
    x[0, 3] = 0.3                                   # inside the window: B + |psi|
    x[1, THETA] = math.radians(20.0)                # outside: B - (theta^2 + phi^2)
    x[2, PHI] = math.radians(44.9)                  # the worst step before a crash
    x[3, THETA] = math.radians(46.0)                # a crash: -C
    expected = [ALIVE_BONUS + 0.3, ALIVE_BONUS - math.radians(20.0) ** 2,
                ALIVE_BONUS - math.radians(44.9) ** 2, -CRASH_PENALTY]
    np.testing.assert_allclose(sliding_alive_reward(x), expected)
    assert (sliding_alive_reward(x)[:3] > 0).all()  # every step flown earns
    np.testing.assert_allclose(get_reward("sliding_alive")(x), expected)
    assert get_reward("sliding_alive", crash_angle_rad=math.radians(15.0))(x)[1] == -CRASH_PENALTY
    assert get_reward("sliding_alive", crash_angle_rad=math.inf)(x)[3] > 0
    assert get_reward("sliding_alive@25")(x)[1] == pytest.approx(ALIVE_BONUS)
    torch = pytest.importorskip("torch")
    np.testing.assert_allclose(sliding_alive_reward(torch.tensor(x), None, eta, crash).numpy(),
                               expected)


def test_a_crash_step_pays_the_penalty_and_a_shorter_flight_earns_less():
    env = gym.make(ENV_ID, preset="physical", noise_std=0.0)
    x0 = np.zeros(12)
    x0[THETA] = math.radians(40.0)
    env.reset(seed=0, options={"state": x0})
    _, reward, terminated, _, info = env.step(np.array([-1, -1, 1, 1], np.float32))  # pitch up
    assert terminated and info["crashed"] and reward == -CRASH_PENALTY

    def flight(crash_angle_deg):
        env = gym.make(ENV_ID, variation=True, crash_angle_deg=crash_angle_deg)
        env.reset(seed=2)
        rng = np.random.default_rng(2)
        rewards, done = [], False
        while not done:
            _, r, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            rewards.append(r)
            done = terminated or truncated
        return np.array(rewards), terminated

    short, crashed_short = flight(10.0)            # the same flight, a crash at 10 deg
    long, _ = flight(45.0)
    assert crashed_short and short[-1] == -CRASH_PENALTY and len(short) < len(long)
    assert short.sum() < long.sum()
    assert (short[:-1] > 0).all()


def test_the_paper_rewards_stay_selectable():
    assert gym.make(ENV_ID, reward="sliding").unwrapped.reward_fn is sliding_mode_reward
    env = gym.make(ENV_ID, reward="sliding_sq@20")
    env.reset(seed=0)
    env.step(env.action_space.sample())


def test_checkers_give_no_warning_on_the_registered_env():
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    assert _caught(sb3.check_env, gym.make(ENV_ID)) == []
    assert _caught(sb3.check_env, gym.make(ENV_ID).unwrapped) == []
    assert _caught(check_env, gym.make(ENV_ID).unwrapped, skip_render_check=True) == []
    si = _caught(sb3.check_env, gym.make(ENV_ID, **SI_KWARGS).unwrapped)  # what it would say
    assert any("[-1, 1]" in m for m in si) and any("float32" in m for m in si)


@pytest.mark.parametrize("mode", ["vector_entry_point", "sync"])
def test_the_vector_entry_point_has_the_same_spaces(mode):
    single = gym.make(ENV_ID)
    envs = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode=mode, variation=True)
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    if mode == "vector_entry_point":
        assert isinstance(envs, IonocraftVectorEnv)
        assert envs.unwrapped.reward_fn.func is sliding_alive_reward
    obs, _ = envs.reset(seed=0)
    envs.action_space.seed(0)
    for _ in range(50):
        assert obs in envs.observation_space
        obs, reward, *_ = envs.step(envs.action_space.sample())
    si = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode=mode, normalize_actions=False)
    assert si.single_action_space == gym.spaces.Box(0.0, PAPER.max_force_N, (4,), np.float64)


def test_the_sb3_adapter_has_the_registered_spaces():
    pytest.importorskip("stable_baselines3")
    from ionocraft.env.sb3 import IonocraftSB3VecEnv

    venv = IonocraftSB3VecEnv(num_envs=2, max_steps=5)
    single = gym.make(ENV_ID)
    assert venv.observation_space == single.observation_space
    assert venv.action_space == single.action_space
    assert venv.env.reward_fn.func is sliding_alive_reward
    obs = venv.reset()
    for _ in range(6):
        assert all(o in venv.observation_space for o in obs)
        obs, *_ = venv.step(np.zeros((2, 4), np.float32))
