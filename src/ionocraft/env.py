"""Gymnasium environments: one robot (``IonocraftEnv``) and a batched vector env.

Both run on :class:`ionocraft.sim.BatchSimulator` (one copy of the physics); the vector env
steps all its robots in one call of the compiled kernel.

=================  =====================================================================
observation        Box(-inf, inf, (12,), float64): x = [X, Y, Z, psi, theta, phi, v_x, v_y,
                   v_z, omega_x, omega_y, omega_z] (m, rad, m/s, rad/s), noise included
action             Box(low, high, (4,), float64), per thruster, in the actuation space:
                   ``force`` N in [0, F_max] (F_max = 0.75 mN), ``current`` A in
                   [0, 0.5 mA], ``voltage`` V in [0, 2100] (no current below 1650 V).
                   Out-of-bounds actions are clipped; NaN/inf or a wrong shape raise
                   ``ValueError``.
control step       10 ms zero-order hold, ten 1 ms integrator substeps (preset rates)
reward             pluggable pure function of the new state (``rewards.REWARDS``);
                   default ``sliding``: |psi| if |phi|, |theta| < 10 deg else
                   -(theta^2 + phi^2)
terminated         |theta| > 45 deg or |phi| > 45 deg (crash)
truncated          ``max_steps`` control steps reached (1000 = 10 s)
reset              at rest at the origin; with ``variation=True`` a new robot per episode
                   (I_xx, I_yy each x U(0.85, 1.15); beta spread per preset) and initial
                   roll/pitch U(+-a) (a = pi/16 ``paper``, 22.5 deg ``physical``)
info               ``forces_N`` the forces the robot made, ``crashed``
=================  =====================================================================

A state that leaves the model's domain (non-finite, e.g. |theta| -> 90 deg with the crash
check disabled) raises :class:`ionocraft.sim.SimulationError`, never a silent NaN.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from numpy.typing import NDArray

from ionocraft.params import N_ACTIONS, N_STATES, IonocraftParams, get_preset
from ionocraft.rewards import Reward, crashed, get_reward
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.sim import BatchSimulator
from ionocraft.thrust import action_bounds

ENV_ID = "ionocraft/Ionocraft-v0"


class _Task:
    """Configuration shared by the single and vector envs."""

    def _configure(self, preset: str | IonocraftParams, actuation: str, reward: str | Reward,
                   variation: bool, noise_std: float | None, max_steps: int | None,
                   crash_angle_deg: float | None, backend: str) -> None:
        self.params = get_preset(preset)
        self.actuation = actuation
        self.reward_fn = get_reward(reward)
        self.variation = bool(variation)
        self.noise_std = self.params.noise_std if noise_std is None else float(noise_std)
        self.max_steps = self.params.max_steps if max_steps is None else int(max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.crash_angle_rad = (
            self.params.max_attitude_rad if crash_angle_deg is None
            else math.radians(crash_angle_deg)
        )
        self.backend = backend
        low, high = action_bounds(actuation, self.params)
        self._single_action_space = spaces.Box(low, high, (N_ACTIONS,), np.float64)
        self._single_observation_space = spaces.Box(-np.inf, np.inf, (N_STATES,), np.float64)

    def _new_robots(self, n: int, rng: np.random.Generator) -> tuple[RobotBatch, NDArray]:
        if self.variation:
            robots = RobotBatch.sample(self.params, n, rng)
        else:
            robots = RobotBatch.nominal(self.params, n)
        x0 = initial_states(self.params, n, rng, random_attitude=self.variation)
        return robots, x0


class IonocraftEnv(_Task, gym.Env[NDArray[np.float64], NDArray[np.float64]]):
    """One ionocraft. See the module docstring for the spaces, reward and episode ends.

    Args:
        preset: ``"physical"``, ``"paper"`` or an ``IonocraftParams``.
        actuation: ``"force"`` (default), ``"current"`` or ``"voltage"``.
        reward: name in ``rewards.REWARDS`` or ``f(x, u) -> r``.
        variation: sample a new robot (inertia, beta) and initial attitude per episode.
        noise_std: state-noise sigma per control step (default: the preset's, 0.01).
        max_steps: episode length in control steps (default 1000).
        crash_angle_deg: termination angle (default 45).
        backend: ``"numba"`` or ``"numpy"``.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, preset: str | IonocraftParams = "physical", *, actuation: str = "force",
                 reward: str | Reward = "sliding", variation: bool = False,
                 noise_std: float | None = None, max_steps: int | None = None,
                 crash_angle_deg: float | None = None, backend: str = "numba") -> None:
        self._configure(preset, actuation, reward, variation, noise_std, max_steps,
                        crash_angle_deg, backend)
        self.action_space = self._single_action_space
        self.observation_space = self._single_observation_space
        self.sim: BatchSimulator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> (
        tuple[NDArray[np.float64], dict[str, Any]]
    ):
        super().reset(seed=seed)
        robots, x0 = self._new_robots(1, self.np_random)
        if options and "state" in options:
            x0 = np.asarray(options["state"], dtype=float).reshape(1, N_STATES)
        self.sim = BatchSimulator(self.params, robots, actuation=self.actuation,
                                  noise_std=self.noise_std, rng=self.np_random,
                                  backend=self.backend)
        self.sim.reset(x0)
        return self.sim.state[0].copy(), {"inertia_kg_m2": robots.inertia[0].copy()}

    def step(self, action: NDArray[np.float64]) -> (
        tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]
    ):
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        x = self.sim.step(action)[0]
        u = self.sim.last_forces[0]
        reward = float(self.reward_fn(x, u))
        crash = bool(crashed(x, self.crash_angle_rad))
        truncated = self.sim.steps >= self.max_steps and not crash
        return x.copy(), reward, crash, truncated, {"forces_N": u, "crashed": crash}


class IonocraftVectorEnv(_Task, VectorEnv[NDArray[np.float64], NDArray[np.float64],
                                          NDArray[np.float64]]):
    """``num_envs`` ionocrafts stepped together in one batched kernel call.

    Same arguments as :class:`IonocraftEnv` plus ``num_envs``. Autoreset is Gymnasium's
    next-step mode: the step after an episode ends resets that robot (its action is ignored,
    reward 0).
    """

    metadata: dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, preset: str | IonocraftParams = "physical", *,
                 actuation: str = "force", reward: str | Reward = "sliding",
                 variation: bool = False, noise_std: float | None = None,
                 max_steps: int | None = None, crash_angle_deg: float | None = None,
                 backend: str = "numba", **_: Any) -> None:
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self._configure(preset, actuation, reward, variation, noise_std, max_steps,
                        crash_angle_deg, backend)
        self.num_envs = int(num_envs)
        self.single_action_space = self._single_action_space
        self.single_observation_space = self._single_observation_space
        self.action_space = spaces.Box(
            np.full((num_envs, N_ACTIONS), self.single_action_space.low),
            np.full((num_envs, N_ACTIONS), self.single_action_space.high), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, (num_envs, N_STATES), np.float64)
        self.sim: BatchSimulator | None = None
        self._steps = np.zeros(num_envs, dtype=int)
        self._needs_reset = np.zeros(num_envs, dtype=bool)

    def _reset_robots(self, index: NDArray[np.int_]) -> None:
        assert self.sim is not None
        robots, x0 = self._new_robots(len(index), self.np_random)
        if self.variation:
            inertia = self.sim.robots.inertia.copy()
            beta = self.sim.robots.beta.copy()
            inertia[index] = robots.inertia
            beta[index] = robots.beta
            self.sim.set_robots(RobotBatch(self.params, inertia, self.sim.robots.mass_kg, beta))
        self.sim.state[index] = x0
        self._steps[index] = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> (
        tuple[NDArray[np.float64], dict[str, Any]]
    ):
        if seed is not None:
            self._np_random, self._np_random_seed = gym.utils.seeding.np_random(seed)
        robots, x0 = self._new_robots(self.num_envs, self.np_random)
        self.sim = BatchSimulator(self.params, robots, actuation=self.actuation,
                                  noise_std=self.noise_std, rng=self.np_random,
                                  backend=self.backend)
        self.sim.reset(x0)
        self._steps[:] = 0
        self._needs_reset[:] = False
        return self.sim.state.copy(), {}

    def step(self, actions: NDArray[np.float64]) -> (
        tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_], NDArray[np.bool_],
              dict[str, Any]]
    ):
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        resetting = np.flatnonzero(self._needs_reset)
        if resetting.size:  # next-step autoreset: these robots start over, actions ignored
            self._reset_robots(resetting)
            x0 = self.sim.state[resetting].copy()
        self.sim.step(actions)
        forces = self.sim.last_forces
        x = self.sim.state
        if resetting.size:
            x[resetting] = x0
        reward = np.asarray(self.reward_fn(x, forces), dtype=float)
        self._steps += 1
        term = np.asarray(crashed(x, self.crash_angle_rad))
        trunc = (self._steps >= self.max_steps) & ~term
        if resetting.size:
            self._steps[resetting] = 0
            reward[resetting] = 0.0
            term[resetting] = False
            trunc[resetting] = False
        self._needs_reset = term | trunc
        return x.copy(), reward, term, trunc, {"forces_N": forces}


def register() -> None:
    """Register ``ionocraft/Ionocraft-v0`` (single and vector entry points) with Gymnasium."""
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="ionocraft.env:IonocraftEnv",
        vector_entry_point="ionocraft.env:IonocraftVectorEnv",
        max_episode_steps=None,
    )
