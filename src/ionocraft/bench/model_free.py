"""The model-free baseline's training speed, beside SB3's ``DummyVecEnv`` in the same process.

* PPO (``MlpPolicy``, SB3's defaults but ``n_steps`` = ``steps_per_env``) on ``n_envs``
  robots through :class:`~ionocraft.env.sb3.IonocraftSB3VecEnv` (one batched kernel call
  per step) and, as the reference, through ``DummyVecEnv`` of ``n_envs`` single envs
  (``ionocraft/Ionocraft-v0``, the same RL defaults, a Python loop over robots). Two
  figures: env steps per second of rollout collection (PPO's update switched off: the
  policy's forward pass and the env's step, what the adapter changes) and, for the first
  robot count, of the whole ``learn`` (with PPO's gradient updates, the same in both);
* SAC (``MlpPolicy``, SB3's defaults: one gradient step per env step) on one robot through
  the adapter: env steps per second of ``learn``.

Target: the adapter collects >= 5x the env steps per second of ``DummyVecEnv``. The policy's
forward pass (the same in both) is a fixed cost per vector step, so the ratio grows with the
robots per step: it is measured at 16 (the baseline's PPO) and 64.
"""

from __future__ import annotations

import time
from typing import Any

TARGETS = {"ppo_collect_ratio": 5.0}


def _ppo(venv: Any, steps_per_env: int) -> Any:
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", venv, n_steps=steps_per_env, batch_size=64, seed=0, device="cpu",
               verbose=0)


def _collect_rate(venv: Any, steps_per_env: int, rollouts: int) -> float:
    """Env steps/s of PPO's rollout collection alone (its update switched off; after one
    warm-up rollout)."""
    model = _ppo(venv, steps_per_env)
    model.train = lambda: None  # type: ignore[method-assign]
    steps = steps_per_env * venv.num_envs
    model.learn(steps)
    t0 = time.perf_counter()
    model.learn(steps * rollouts, reset_num_timesteps=False)
    return steps * rollouts / (time.perf_counter() - t0)


def _learn_rate(venv: Any, steps_per_env: int, rollouts: int) -> float:
    """Env steps/s of PPO's whole learn (collection and updates; after one warm-up)."""
    model = _ppo(venv, steps_per_env)
    steps = steps_per_env * venv.num_envs
    model.learn(steps)
    t0 = time.perf_counter()
    model.learn(steps * rollouts, reset_num_timesteps=False)
    return steps * rollouts / (time.perf_counter() - t0)


def bench_model_free(n_envs: tuple[int, ...] = (16, 64), steps_per_env: int = 256,
                     rollouts: int = 3, sac_steps: int = 1000) -> dict[str, Any]:
    """PPO's collection through the adapter and through DummyVecEnv for each of
    ``n_envs``, PPO's whole learn for the first, SAC through the adapter (module
    docstring)."""
    import gymnasium as gym
    from stable_baselines3 import SAC
    from stable_baselines3.common.vec_env import DummyVecEnv

    import ionocraft  # noqa: F401  (registers the env)
    from ionocraft.env.sb3 import IonocraftSB3VecEnv
    from ionocraft.registration import ENV_ID

    def adapter(n: int) -> Any:
        return IonocraftSB3VecEnv(num_envs=n, max_steps=1000)

    def dummy(n: int) -> Any:
        return DummyVecEnv([lambda: gym.make(ENV_ID)] * n)

    rows = []
    for n in n_envs:
        ours, ref = (_collect_rate(make(n), steps_per_env, rollouts)
                     for make in (adapter, dummy))
        rows.append({"n_envs": n, "collect_steps_per_s": ours,
                     "reference_collect_steps_per_s": ref, "collect_ratio": ours / ref})
    n = n_envs[0]
    learn = {"n_envs": n, "learn_steps_per_s": _learn_rate(adapter(n), steps_per_env, rollouts),
             "reference_learn_steps_per_s": _learn_rate(dummy(n), steps_per_env, rollouts)}
    learn["learn_ratio"] = learn["learn_steps_per_s"] / learn["reference_learn_steps_per_s"]
    sac = SAC("MlpPolicy", adapter(1), seed=0, device="cpu", verbose=0)
    sac.learn(200)  # warm-up (its first 100 steps are random, no gradient step)
    t0 = time.perf_counter()
    sac.learn(sac_steps, reset_num_timesteps=False)
    return {"steps_per_env": steps_per_env, "rollouts": rollouts, "collect": rows,
            "learn": learn, "sac_steps_per_s": sac_steps / (time.perf_counter() - t0),
            "targets": dict(TARGETS)}


__all__ = ["TARGETS", "bench_model_free"]
