"""Gymnasium conventions of the envs: rendering, time limits, spaces, vector infos, bad input."""

import math
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ionocraft  # noqa: F401  (registers the env)
from ionocraft.env import ENV_ID, IonocraftEnv, IonocraftVectorEnv
from ionocraft.params import PAPER, PHYSICAL
from ionocraft.sim import SimulationError

HOVER = np.full(4, PHYSICAL.hover_force_N)


def _no_warnings(fn, *args, **kwargs):
    """Run ``fn`` and fail listing every warning it raised."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fn(*args, **kwargs)
    assert not caught, [f"{w.category.__name__}: {w.message}" for w in caught]


# ------------------------------------------------------------------------- rendering
def test_render_metadata_and_rgb_frames():
    env = IonocraftEnv("paper", noise_std=0.0, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["human", "rgb_array"]
    assert env.metadata["render_fps"] == 100  # one frame per 10 ms control step
    env.reset(seed=0)
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    for _ in range(5):
        env.step(np.array([0.3e-3, 0.2e-3, 0.2e-3, 0.3e-3]))  # rolls
    later = env.render()
    assert later.shape == first.shape and not np.array_equal(later, first)
    env.close()
    env.close()  # twice is fine
    assert env._view is None


def test_render_before_reset_and_without_mode():
    frame = IonocraftEnv(render_mode="rgb_array").render()
    assert frame.shape[2] == 3
    env = IonocraftEnv()
    env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode=None"):
        assert env.render() is None


def test_unknown_render_mode_names_the_allowed_ones():
    with pytest.raises(ValueError, match=r"render_mode 'video'.*'human', 'rgb_array'"):
        IonocraftEnv(render_mode="video")
    with pytest.raises(ValueError, match="render_mode"):
        IonocraftVectorEnv(2, render_mode="human")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="display check is X11/Wayland")
def test_human_mode_headless_warns_and_keeps_running(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = IonocraftEnv("physical", noise_std=0.0, render_mode="human")
    with pytest.warns(UserWarning, match="cannot open a window.*rgb_array"):
        env.reset(seed=0)
    _no_warnings(env.step, HOVER)  # warned once, not every step
    assert env.render() is None
    env.close()


def test_check_env_with_rendering():
    """Gymnasium's checker, render checks included: only the headless-human notice may warn."""
    env = gym.make(ENV_ID, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    others = [str(w.message) for w in caught if "cannot open a window" not in str(w.message)]
    assert not others


# ---------------------------------------------------------------------- time limits
def test_registration_owns_the_episode_length():
    assert gym.spec(ENV_ID).max_episode_steps == 1000
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == 1000
    assert env.unwrapped.max_steps is None  # the env itself never truncates
    env = gym.make(ENV_ID, preset="physical", noise_std=0.0)
    env.reset(seed=0)
    flags = [env.step(HOVER)[2:4] for _ in range(1000)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_make_with_longer_max_episode_steps_runs_past_1000():
    env = gym.make(ENV_ID, preset="physical", noise_std=0.0, max_episode_steps=2000)
    assert env.spec.max_episode_steps == 2000
    env.reset(seed=0)
    for k in range(1, 1101):
        _, _, term, trunc, _ = env.step(HOVER)
        assert not (term or trunc), f"episode ended at step {k}"


def test_explicit_max_steps_still_truncates():
    env = gym.make(ENV_ID, preset="paper", noise_std=0.0, max_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.full(4, PAPER.hover_force_N))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]
    assert IonocraftEnv().max_steps == 1000  # direct construction: the preset's limit


def test_make_vec_takes_max_episode_steps():
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point")
    assert envs.unwrapped.max_steps == 1000
    envs = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                        max_episode_steps=7)
    assert envs.unwrapped.max_steps == 7
    assert IonocraftVectorEnv(2, max_steps=3, max_episode_steps=1000).max_steps == 3
    assert IonocraftVectorEnv(2, max_episode_steps=-1).max_steps is None


# --------------------------------------------------------------------------- spaces
def test_float32_observations_and_normalised_actions():
    env = IonocraftEnv("physical", noise_std=0.0, obs_dtype=np.float32, normalize_actions=True)
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.observation_space.dtype == np.float32
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.float32 and obs in env.observation_space
    obs, _, _, _, info = env.step(np.array([-1.0, 0.0, 1.0, 2.0], dtype=np.float32))
    assert obs.dtype == np.float32 and obs in env.observation_space
    f_max = PHYSICAL.max_force_N
    np.testing.assert_allclose(info["forces_N"], [0.0, f_max / 2, f_max, f_max])  # clipped
    assert IonocraftEnv().observation_space.dtype == np.float64  # the default


def test_gymnasium_check_env_has_no_warnings():
    env = gym.make(ENV_ID, obs_dtype=np.float32, normalize_actions=True).unwrapped
    _no_warnings(check_env, env, skip_render_check=True)


def test_sb3_check_env_has_no_warnings():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    _no_warnings(sb3_checker.check_env,
                 IonocraftEnv(obs_dtype=np.float32, normalize_actions=True))


def test_bad_space_options():
    with pytest.raises(ValueError, match="obs_dtype"):
        IonocraftEnv(obs_dtype=np.int32)
    with pytest.raises(ValueError, match="obs_dtype"):
        IonocraftEnv(obs_dtype="half-float")
    with pytest.raises(ValueError, match="normalize_actions"):
        IonocraftEnv(normalize_actions=1)


# ----------------------------------------------------------------------- defaults
def test_default_preset_matches_the_cli():
    from ionocraft.cli import build_parser

    cli_default = build_parser().parse_args(["demo"]).preset
    assert IonocraftEnv().params.name == cli_default == "paper"
    assert IonocraftVectorEnv(2).params.name == cli_default


# ----------------------------------------------------------------------- vector env
def test_vector_env_rejects_unknown_keywords():
    with pytest.raises(TypeError, match=r"'presett' \(did you mean 'preset'\?\).*allowed"):
        IonocraftVectorEnv(2, presett="paper")
    with pytest.raises(TypeError, match="presett"):
        gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="vector_entry_point",
                     presett="paper")
    with pytest.raises(ValueError, match="num_envs"):
        IonocraftVectorEnv(2.5)


def _assert_same_infos(ours, theirs):
    """Same keys with the same ``_key`` masks and the same values where the mask is set."""
    keys = {k for k in (*ours, *theirs) if not k.startswith("_")}
    for key in keys:
        mask = ours.get(f"_{key}", np.zeros(2, bool))
        np.testing.assert_array_equal(mask, theirs.get(f"_{key}", np.zeros(2, bool)), key)
        if mask.any():
            assert ours[key].dtype == theirs[key].dtype, key
            np.testing.assert_allclose(ours[key][mask], theirs[key][mask], err_msg=key)


def test_vector_env_matches_sync_vector_env():
    """Obs, rewards, flags and the infos with their masks equal SyncVectorEnv's, across a
    crash and a time limit with their next-step autoresets."""
    kwargs = {"preset": "physical", "noise_std": 0.0, "max_steps": 25}
    ours = IonocraftVectorEnv(2, **kwargs)
    theirs = gym.vector.SyncVectorEnv([lambda: IonocraftEnv(**kwargs)] * 2)
    actions = np.array([HOVER, [0.7e-3, 0.0, 0.0, 0.7e-3]])  # robot 1 rolls over and crashes
    a, info_a = ours.reset(seed=0)
    b, info_b = theirs.reset(seed=0)
    np.testing.assert_array_equal(a, b)
    _assert_same_infos(info_a, info_b)
    crashes = 0
    for _ in range(60):
        out_a = ours.step(actions)
        out_b = theirs.step(actions)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-15)
        _assert_same_infos(out_a[4], out_b[4])
        crashes += int(out_a[4]["crashed"][1])
    assert crashes >= 2 and "_crashed" in out_a[4]


# ------------------------------------------------------------------------ bad input
@pytest.mark.parametrize("kwargs, name", [
    ({"noise_std": math.nan}, "noise_std"),
    ({"noise_std": -0.01}, "noise_std"),
    ({"noise_std": math.inf}, "noise_std"),
    ({"noise_std": "0.01"}, "noise_std"),
    ({"crash_angle_deg": 0}, "crash_angle_deg"),
    ({"crash_angle_deg": -10}, "crash_angle_deg"),
    ({"crash_angle_deg": 90}, "crash_angle_deg"),
    ({"crash_angle_deg": 180}, "crash_angle_deg"),
    ({"crash_angle_deg": math.nan}, "crash_angle_deg"),
    ({"max_steps": 2.7}, "max_steps"),
    ({"max_steps": 5.0}, "max_steps"),
    ({"max_steps": True}, "max_steps"),
    ({"max_steps": 0}, "max_steps"),
    ({"max_steps": "100"}, "max_steps"),
    ({"variation": "yes"}, "variation"),
    ({"backend": "cuda"}, "backend"),
])
def test_bad_constructor_arguments_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        IonocraftEnv(**kwargs)
    with pytest.raises(ValueError, match=name):
        IonocraftVectorEnv(2, **kwargs)


def test_crash_check_can_be_disabled():
    assert IonocraftEnv(crash_angle_deg=math.inf).crash_angle_rad == math.inf
    assert IonocraftEnv(max_steps=np.int64(7)).max_steps == 7


@pytest.mark.parametrize("bad, error, message", [
    ("0.1", TypeError, "real numbers"),
    (["0.1"] * 4, TypeError, "real numbers"),
    (np.full(4, 1e-4 + 1e-5j), TypeError, "complex"),
    (np.ones(4, dtype=bool), TypeError, "bool"),
    ([None] * 4, TypeError, "object"),
    ([1e-4, [1e-4, 1e-4], 0.0, 0.0], ValueError, "ragged"),
    (np.full(3, 1e-4), ValueError, r"shape \(4,\), got \(3,\)"),
    (np.full((1, 4), 1e-4), ValueError, r"shape \(4,\), got \(1, 4\)"),
])
def test_bad_actions_raise_clearly(bad, error, message):
    env = IonocraftEnv()
    env.reset(seed=0)
    with pytest.raises(error, match=message):
        env.step(bad)
    env.step(np.full(4, PAPER.hover_force_N))  # the env is still usable
    assert env.step([1, 0, 0, 1])[4]["forces_N"][0] == pytest.approx(PAPER.max_force_N)


def test_vector_actions_wrong_shape_and_nan_message_is_short():
    envs = IonocraftVectorEnv(4096, noise_std=0.0)
    envs.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(num_envs, 4\) = \(4096, 4\), got \(4,\)"):
        envs.step(np.full(4, PAPER.hover_force_N))
    actions = np.full((4096, 4), PAPER.hover_force_N)
    actions[7::4, 2] = np.nan
    with pytest.raises(ValueError) as info:
        envs.step(actions)
    text = str(info.value)
    assert "NaN" in text and "1023 of 4096 rows" in text and "[7, 11, 15, 19, 23, ...]" in text
    assert len(text) < 200
    with pytest.raises(TypeError, match="bool"):
        envs.step(np.ones((4096, 4), dtype=bool))


def _singular_start():
    start = np.zeros(12)
    start[4] = math.radians(89.9)  # inside the domain (|pitch| < 89.94 deg), pitching up
    start[10] = 1.0
    return start


def test_step_after_simulation_error_asks_for_reset():
    env = IonocraftEnv("physical", noise_std=0.0, crash_angle_deg=math.inf)
    env.reset(seed=0, options={"state": _singular_start()})
    with pytest.raises(SimulationError):
        for _ in range(100):
            env.step(HOVER)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        env.step(HOVER)
    env.reset(seed=0)
    obs, *_ = env.step(HOVER)
    assert np.isfinite(obs).all()


def test_vector_step_after_simulation_error_asks_for_reset():
    envs = IonocraftVectorEnv(3, "physical", noise_std=0.0, crash_angle_deg=math.inf)
    states = np.zeros((3, 12))
    states[1] = _singular_start()
    envs.reset(seed=0, options={"state": states})
    hover = np.tile(HOVER, (3, 1))
    with pytest.raises(SimulationError, match=r"robot\(s\) \[1\]"):
        for _ in range(100):
            envs.step(hover)
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        envs.step(hover)
    envs.reset(seed=0)
    assert np.isfinite(envs.step(hover)[0]).all()


def test_step_after_termination_warns():
    env = IonocraftEnv("physical", noise_std=0.0)
    env.reset(seed=0)
    term = False
    while not term:
        _, _, term, _, _ = env.step(np.array([0.7e-3, 0.0, 0.0, 0.7e-3]))
    with pytest.warns(UserWarning, match=r"after the episode terminated.*reset\(\)"):
        env.step(HOVER)
    _no_warnings(env.step, HOVER)  # once per episode


def test_bad_reset_options():
    env = IonocraftEnv()
    with pytest.raises(ValueError, match=r"unknown reset option\(s\) \['start'\]"):
        env.reset(seed=0, options={"start": np.zeros(12)})
    with pytest.raises(ValueError, match=r"shape \(12,\)"):
        env.reset(seed=0, options={"state": np.zeros(11)})
    with pytest.raises(ValueError, match="finite"):
        env.reset(seed=0, options={"state": np.full(12, np.nan)})
    with pytest.raises(ValueError, match=r"shape \(2, 12\)"):
        IonocraftVectorEnv(2).reset(seed=0, options={"state": np.zeros(12)})
