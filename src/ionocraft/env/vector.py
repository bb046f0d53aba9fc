"""``IonocraftVectorEnv``: ``num_envs`` ionocrafts stepped together (see :mod:`ionocraft.env`)."""

from __future__ import annotations

import difflib
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import DTypeLike, NDArray

from ionocraft.env.checks import _positive_int, _render_mode, _validated_actions
from ionocraft.env.task import DEFAULT_PRESET, _Task
from ionocraft.params import N_ACTIONS, N_STATES, IonocraftParams
from ionocraft.rewards import Reward, crashed
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator, SimulationError


class IonocraftVectorEnv(_Task, VectorEnv[NDArray[Any], NDArray[Any], NDArray[Any]]):
    """``num_envs`` ionocrafts stepped together in one batched kernel call.

    Same arguments as :class:`IonocraftEnv` plus ``num_envs`` (an int >= 1) and
    ``max_episode_steps`` (``gym.make_vec`` passes the registration's 1000; used when
    ``max_steps`` is not given; -1: no time limit). ``render_mode`` must be ``None``: render
    one robot with :class:`IonocraftEnv`. An unknown keyword argument raises ``TypeError``
    naming it and the allowed ones. Its defaults are the class's (SI, as
    :class:`IonocraftEnv`); ``gym.make_vec("ionocraft/Ionocraft-v0", ...)`` passes the
    registration's RL defaults (:data:`ionocraft.registration.REGISTERED_KWARGS`), so the
    registered single and vector envs have the same spaces and reward.

    Autoreset is Gymnasium's next-step mode: the step after an episode ends resets that
    robot (its action is ignored, reward 0). ``info`` is batched as by
    ``gymnasium.vector.SyncVectorEnv``: reset gives ``inertia_kg_m2`` (num_envs, 3, 3); a
    step gives ``forces_N`` (num_envs, 4) and ``crashed`` (num_envs,) for the robots that
    stepped and ``inertia_kg_m2`` for those that were reset, each key with its ``_key``
    boolean mask (num_envs,) of the robots it holds values for.
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}
    KEYWORDS = ("num_envs", "preset", "actuation", "reward", "variation", "noise_std",
                "max_steps", "max_episode_steps", "crash_angle_deg", "backend", "obs_dtype",
                "normalize_actions", "render_mode", "robot", "bounded_obs")

    def __init__(self, num_envs: int = 1, preset: str | IonocraftParams = DEFAULT_PRESET, *,
                 actuation: str = "force", reward: str | Reward = "sliding",
                 variation: bool = False, noise_std: float | None = None,
                 max_steps: int | None = None, max_episode_steps: int | None = None,
                 crash_angle_deg: float | None = None, backend: str = "numba",
                 obs_dtype: DTypeLike = np.float64, normalize_actions: bool = False,
                 render_mode: str | None = None, robot: dict[str, Any] | None = None,
                 bounded_obs: bool = False, **unknown: Any) -> None:
        if unknown:
            hints = [f"{k!r} (did you mean {close[0]!r}?)" if close else repr(k)
                     for k in sorted(unknown)
                     for close in [difflib.get_close_matches(k, self.KEYWORDS, n=1)]]
            raise TypeError(f"IonocraftVectorEnv got unknown keyword argument(s) "
                            f"{', '.join(hints)}; allowed: {list(self.KEYWORDS)}")
        self.num_envs = _positive_int("num_envs", num_envs)
        if max_steps is None and max_episode_steps is not None and max_episode_steps != -1:
            max_steps = _positive_int("max_episode_steps", max_episode_steps)
        self._configure(preset, actuation, reward, variation, noise_std, max_steps,
                        crash_angle_deg, backend, obs_dtype, normalize_actions, robot,
                        bounded_obs)
        if max_steps is None and max_episode_steps == -1:
            self.max_steps = None
        self.render_mode = _render_mode(render_mode, ())
        n = self.num_envs
        self.single_action_space = self._single_action_space
        self.single_observation_space = self._single_observation_space
        sa, so = self.single_action_space, self.single_observation_space
        self.action_space = spaces.Box(np.full((n, N_ACTIONS), sa.low),
                                       np.full((n, N_ACTIONS), sa.high), dtype=sa.dtype)
        self.observation_space = spaces.Box(np.full((n, N_STATES), so.low),
                                            np.full((n, N_STATES), so.high),
                                            dtype=so.dtype)
        self.sim: BatchSimulator | None = None
        self._broken: str | None = None
        self._steps = np.zeros(n, dtype=int)
        self._needs_reset = np.zeros(n, dtype=bool)

    def _reset_robots(self, index: NDArray[np.int_]) -> None:
        assert self.sim is not None
        robots, x0 = self._new_robots(len(index), self.np_random)
        if self.variation:
            inertia = self.sim.robots.inertia.copy()
            beta = self.sim.robots.beta.copy()
            drag = self.sim.robots.drag.copy()
            inertia[index] = robots.inertia
            beta[index] = robots.beta
            drag[index] = robots.drag
            self.sim.set_robots(RobotBatch(self.params, inertia, self.sim.robots.mass_kg, beta,
                                           drag))
        self.sim.restart(index, x0)
        self._steps[index] = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> (
        tuple[NDArray[np.float64], dict[str, Any]]
    ):
        """Reset all robots; ``options={"state": x0}`` starts them from x0 (num_envs, 12)."""
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        start = self._reset_state(options, (self.num_envs, N_STATES))
        robots, x0 = self._new_robots(self.num_envs, self.np_random)
        if start is not None:
            x0 = start
        self.sim = BatchSimulator(self.params, robots, actuation=self.actuation,
                                  noise_std=self.noise_std, rng=self.np_random,
                                  backend=self.backend)
        self.sim.reset(x0)
        self._broken = None
        self._steps[:] = 0
        self._needs_reset[:] = False
        info = {"inertia_kg_m2": robots.inertia.copy(),
                "_inertia_kg_m2": np.ones(self.num_envs, dtype=bool)}
        return self._observe(self.sim.state), info

    def step(self, actions: NDArray[np.float64]) -> (
        tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_],
              dict[str, Any]]
    ):
        """One control step of every robot with ``actions`` (num_envs, 4)."""
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        if self._broken is not None:
            raise RuntimeError(f"the simulation failed in the last step ({self._broken}); "
                               "the states are invalid: call reset() before step()")
        commands = self._commands(_validated_actions(actions, (self.num_envs, N_ACTIONS),
                                                     "actions"))
        resetting = np.flatnonzero(self._needs_reset)
        if resetting.size:  # next-step autoreset: these robots start over, actions ignored
            self._reset_robots(resetting)
            x0 = self.sim.state[resetting].copy()
        try:
            self.sim.step(commands)
        except SimulationError as e:
            self._broken = str(e)
            raise
        forces = self.sim.last_forces.copy()
        x = self.sim.state
        if resetting.size:  # the ignored step moved neither their state nor their thrusters
            self.sim.restart(resetting, x0)
        reward = np.asarray(self.reward_fn(x, forces), dtype=float)
        self._steps += 1
        term = np.asarray(crashed(x, self.crash_angle_rad))
        if self.max_steps is None:
            trunc = np.zeros(self.num_envs, dtype=bool)
        else:
            trunc = (self._steps >= self.max_steps) & ~term
        stepped = np.ones(self.num_envs, dtype=bool)
        if resetting.size:
            self._steps[resetting] = 0
            reward[resetting] = 0.0
            term[resetting] = False
            trunc[resetting] = False
            forces[resetting] = 0.0
            stepped[resetting] = False
        self._needs_reset = term | trunc
        info: dict[str, Any] = {"forces_N": forces, "_forces_N": stepped,
                                "crashed": term.copy(), "_crashed": stepped.copy()}
        if resetting.size:
            inertia = np.zeros((self.num_envs, 3, 3))
            inertia[resetting] = self.sim.robots.inertia[resetting]
            info["inertia_kg_m2"] = inertia
            info["_inertia_kg_m2"] = ~stepped
        return self._observe(x), reward, term, trunc, info


