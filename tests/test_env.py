"""Gymnasium environments, the simulator wrapper and bad input."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ionocraft  # noqa: F401  (registers the env)
from ionocraft.env import ENV_ID, IonocraftEnv, IonocraftVectorEnv
from ionocraft.params import PAPER, PHYSICAL
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator, SimulationError

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.mark.parametrize("actuation", ["force", "current", "voltage"])
def test_check_env_passes(actuation):
    check_env(gym.make(ENV_ID, preset="paper", actuation=actuation).unwrapped,
              skip_render_check=True)


def test_make_vec_uses_batched_entry_point():
    envs = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point",
                        preset="paper")
    assert isinstance(envs, IonocraftVectorEnv)
    obs, _ = envs.reset(seed=0)
    assert obs.shape == (4, 12)


def _rollout(env, seed, steps=50):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(env.action_space.sample())
        out.append(obs)
    return np.array(out)


def test_same_seed_same_rollout():
    a = _rollout(IonocraftEnv("paper", variation=True), 7)
    b = _rollout(IonocraftEnv("paper", variation=True), 7)
    c = _rollout(IonocraftEnv("paper", variation=True), 8)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_vector_env_equals_single_env_loop():
    """A batch of robots steps exactly like each robot alone (noise off, same robots)."""
    rng = np.random.default_rng(3)
    robots = RobotBatch.sample(PAPER, 6, rng)
    x0 = rng.uniform(-0.1, 0.1, size=(6, 12))
    actions = rng.uniform(0, 0.75e-3, size=(30, 6, 4))
    batch = BatchSimulator(PAPER, robots, noise_std=0.0)
    batch.reset(x0)
    for a in actions:
        batch.step(a)
    for i in range(6):
        one = BatchSimulator(PAPER, robots.subset(slice(i, i + 1)), noise_std=0.0)
        one.reset(x0[i:i + 1])
        for a in actions:
            one.step(a[i])
        np.testing.assert_allclose(one.state[0], batch.state[i], rtol=1e-13, atol=1e-15)


def test_noise_has_requested_sigma():
    sim = BatchSimulator(PAPER, RobotBatch.nominal(PAPER, 2000), noise_std=0.01,
                         rng=np.random.default_rng(0))
    sim.reset(np.zeros((2000, 12)))
    x = sim.step(np.full((2000, 4), PAPER.hover_force_N)).copy()
    assert x.std(axis=0) == pytest.approx(np.full(12, 0.01), rel=0.08)
    with pytest.raises(ValueError, match="explicit rng"):
        BatchSimulator(PAPER, noise_std=0.01)


@pytest.mark.parametrize("bad, message", [
    ([np.nan, 0, 0, 0], "NaN"),
    ([np.inf, 0, 0, 0], "infinite"),
    ([0.0, 0.0, 0.0], "shape"),
    ([[0.0] * 4] * 2, "shape"),
])
def test_bad_actions_raise(bad, message):
    env = IonocraftEnv("paper")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(np.array(bad))


def test_out_of_bounds_actions_are_clipped():
    env = IonocraftEnv("physical", noise_std=0.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0, -1.0, 0.5e-3, 0.5e-3]))
    np.testing.assert_allclose(info["forces_N"], [PHYSICAL.max_force_N, 0, 0.5e-3, 0.5e-3])


def test_crash_terminates_and_step_limit_truncates():
    env = IonocraftEnv("physical", noise_std=0.0)
    env.reset(seed=0)
    steps = 0
    for steps in range(1, 1001):  # noqa: B007
        _, _, term, trunc, _ = env.step(np.array([0.7e-3, 0.0, 0.0, 0.7e-3]))
        if term:
            break
    assert term and not trunc and steps < 20
    env = IonocraftEnv("paper", noise_std=0.0, max_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.full(4, PAPER.hover_force_N))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_vector_env_autoresets_next_step():
    envs = IonocraftVectorEnv(2, "paper", noise_std=0.0, max_steps=3)
    envs.reset(seed=0)
    hover = np.full((2, 4), PAPER.hover_force_N * 1.5)
    for _ in range(3):
        obs, rew, term, trunc, _ = envs.step(hover)
    assert trunc.all() and obs[0, 8] > 0
    obs, rew, term, trunc, _ = envs.step(hover)
    np.testing.assert_array_equal(obs, 0.0)
    np.testing.assert_array_equal(rew, 0.0)


def test_singular_state_raises_instead_of_nan():
    env = IonocraftEnv("physical", noise_std=0.0, crash_angle_deg=math.inf)
    start = np.zeros(12)
    start[4] = math.radians(89.9)  # inside the domain, |pitch| < 89.94 deg ...
    start[10] = 1.0  # ... pitching up into the singularity (theta' = cos(phi) w_y)
    env.reset(seed=0, options={"state": start})
    with pytest.raises(SimulationError, match="valid domain"):
        for _ in range(100):
            env.step(np.full(4, PHYSICAL.hover_force_N))
    start[4] = math.radians(89.99)  # a start outside the domain: refused at once
    with pytest.raises(ValueError, match="outside the model's domain"):
        env.reset(seed=0, options={"state": start})


def test_unknown_options_raise():
    with pytest.raises(ValueError, match="unknown preset"):
        IonocraftEnv("fast")
    with pytest.raises(ValueError, match="unknown reward"):
        IonocraftEnv("paper", reward="speed")
    with pytest.raises(ValueError, match="unknown actuation"):
        IonocraftEnv("paper", actuation="pwm")


def test_sliding_reward_in_env():
    env = IonocraftEnv("paper", noise_std=0.0)
    start = np.zeros(12)
    start[3] = 0.3
    env.reset(seed=0, options={"state": start})
    _, r, *_ = env.step(np.full(4, PAPER.hover_force_N))
    assert r == pytest.approx(0.3)


def test_native_and_sync_vector_envs_draw_differently_from_one_seed_as_documented():
    """docs/simulator.md: one generator for all robots (native) against one per sub-env
    seeded s + i (Gymnasium's SyncVectorEnv): reproducible each, different from each other."""
    import gymnasium as gym

    def first(mode):
        envs = gym.make_vec("ionocraft/Ionocraft-v0", num_envs=3, vectorization_mode=mode,
                            variation=True)
        obs, _ = envs.reset(seed=7)
        envs.close()
        return np.asarray(obs)

    native, sync = first("vector_entry_point"), first("sync")
    np.testing.assert_array_equal(native, first("vector_entry_point"))
    np.testing.assert_array_equal(sync, first("sync"))
    assert not np.allclose(native, sync)
    single = gym.make("ionocraft/Ionocraft-v0", variation=True)
    np.testing.assert_array_equal(single.reset(seed=8)[0], sync[1])   # sub-env 1: seed 7 + 1


def test_sb3_vec_env_adapter_resets_in_the_same_step_and_trains_ppo():
    """Issue 31: the batched env as an SB3 VecEnv (same-step autoreset, terminal_observation,
    TimeLimit.truncated), with SB3's conventions by default; PPO trains on it."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from ionocraft.env.sb3 import IonocraftSB3VecEnv

    venv = IonocraftSB3VecEnv(num_envs=3, max_steps=5)
    assert venv.action_space.dtype == np.float32 and venv.action_space.high.max() == 1.0
    venv.seed(4)
    obs = venv.reset()
    assert obs.shape == (3, 12) and obs.dtype == np.float32
    venv.seed(4)
    np.testing.assert_array_equal(venv.reset(), obs)                  # seeded through seed()
    for _ in range(5):
        obs, rewards, dones, infos = venv.step(np.zeros((3, 4), np.float32))
    assert dones.all() and rewards.dtype == np.float32
    assert all(info["TimeLimit.truncated"] for info in infos)
    for i, info in enumerate(infos):
        assert info["terminal_observation"].shape == (12,)
        assert not np.allclose(info["terminal_observation"], obs[i])   # obs: the new start
    np.testing.assert_array_equal(venv.env._steps, 0)
    obs, _, dones, _ = venv.step(np.zeros((3, 4), np.float32))         # a real step, not a reset
    assert not dones.any() and np.all(venv.env._steps == 1)
    PPO("MlpPolicy", IonocraftSB3VecEnv(num_envs=4, max_steps=20), n_steps=16, batch_size=32,
        n_epochs=1, seed=0, device="cpu").learn(64)
