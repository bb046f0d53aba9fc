"""``IonocraftSB3VecEnv``: the batched :class:`~ionocraft.env.IonocraftVectorEnv` as a
Stable-Baselines3 ``VecEnv``, so PPO, SAC and friends train on all robots at once.

SB3's vector API differs from Gymnasium's in three ways, and the adapter does each:

* ``step`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated | truncated``
  and a list of per-robot ``infos`` (``info["TimeLimit.truncated"] = truncated and not
  terminated``, as SB3's ``DummyVecEnv`` sets it);
* autoreset is same-step: a robot whose episode ended is reset within the same ``step``; its
  last observation goes to ``info["terminal_observation"]`` and ``obs`` holds its new start
  (the Gymnasium env's next-step mode would waste a step and feed SB3 a stale state);
* seeding goes through ``venv.seed(s)`` before ``reset()`` (the batched env draws every
  robot from one generator seeded with ``s``).

Defaults are the registered env's (:data:`ionocraft.registration.REGISTERED_KWARGS`, SB3's
conventions): actions in Box(-1, 1) (``normalize_actions=True``), float32 observations in a
finite box (``bounded_obs=True``) and the ``sliding_alive`` reward, whose crash costs; any
:class:`~ionocraft.env.IonocraftVectorEnv` keyword overrides them.
Needs ``stable-baselines3`` (the ``dev`` extra)::

    from stable_baselines3 import PPO
    from ionocraft.env.sb3 import IonocraftSB3VecEnv

    venv = IonocraftSB3VecEnv(num_envs=16, preset="paper", max_steps=500)
    PPO("MlpPolicy", venv, seed=0).learn(10_000)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

try:
    from stable_baselines3.common.vec_env import VecEnv
except ImportError as exc:  # pragma: no cover - the dev extra has it
    raise ImportError("ionocraft.env.sb3 needs stable-baselines3: pip install "
                      "'stable-baselines3>=2.3' (or ionocraft's dev extra)") from exc

from ionocraft.env.vector import IonocraftVectorEnv
from ionocraft.registration import REGISTERED_KWARGS


class IonocraftSB3VecEnv(VecEnv):
    """``num_envs`` ionocrafts for SB3 (module docstring); ``env``: an existing
    :class:`IonocraftVectorEnv` to wrap instead of making one from ``kwargs``."""

    def __init__(self, num_envs: int = 1, env: IonocraftVectorEnv | None = None,
                 **kwargs: Any) -> None:
        if env is None:
            for key, value in REGISTERED_KWARGS.items():
                kwargs.setdefault(key, value)
            env = IonocraftVectorEnv(num_envs, **kwargs)
        elif kwargs:
            raise TypeError("give either env or IonocraftVectorEnv keywords, not both")
        self.env = env
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: NDArray[Any] | None = None

    def reset(self) -> NDArray[Any]:
        seed = self._seeds[0] if self._seeds and self._seeds[0] is not None else None
        obs, _ = self.env.reset(seed=seed)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: NDArray[Any]) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[NDArray[Any], NDArray[np.float32], NDArray[np.bool_],
                                 list[dict[str, Any]]]:
        if self._actions is None:
            raise RuntimeError("step_async() must come before step_wait()")
        obs, reward, term, trunc, _ = self.env.step(self._actions)
        self._actions = None
        done = term | trunc
        infos: list[dict[str, Any]] = [
            {"TimeLimit.truncated": bool(trunc[i] and not term[i])} for i in range(self.num_envs)]
        ended = np.flatnonzero(done)
        if ended.size:                  # same-step autoreset, as SB3 expects
            for i in ended:
                infos[int(i)]["terminal_observation"] = obs[i].copy()
            env = self.env
            env._reset_robots(ended)
            env._needs_reset[ended] = False
            env._steps[ended] = 0
            assert env.sim is not None
            obs = obs.copy()
            obs[ended] = env._observe(env.sim.state[ended])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        self.env.close()

    def _indices(self, indices: Any) -> Sequence[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int | np.integer):
            return [int(indices)]
        return [int(i) for i in indices]

    def get_attr(self, attr_name: str, indices: Any = None) -> list[Any]:
        """The batched env's attribute, once per index (one env holds all robots)."""
        return [getattr(self.env, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Any = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: Any = None,
                   **method_kwargs: Any) -> list[Any]:
        out = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [out for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> list[bool]:
        return [False for _ in self._indices(indices)]
