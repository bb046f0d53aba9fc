"""What the single and vector envs share: their configuration, spaces and resets."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import DTypeLike, NDArray

from ionocraft.env.checks import (
    RESET_OPTIONS,
    _crash_angle_rad,
    _flag,
    _noise_std,
    _obs_dtype,
    _positive_int,
)
from ionocraft.env.observation import observation_box, observe
from ionocraft.params import N_ACTIONS, IonocraftParams, robot_params
from ionocraft.rewards import Reward, get_reward
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.sim import BACKENDS
from ionocraft.thrust import action_bounds

DEFAULT_PRESET = "paper"
"""The env's default preset: the CLI's ``--preset`` default too."""


class _Task:
    """Configuration shared by the single and vector envs."""

    def _configure(self, preset: str | IonocraftParams, actuation: str, reward: str | Reward,
                   variation: bool, noise_std: float | None, max_steps: int | None,
                   crash_angle_deg: float | None, backend: str, obs_dtype: DTypeLike,
                   normalize_actions: bool, robot: dict[str, Any] | None = None,
                   bounded_obs: bool = False) -> None:
        self.params = robot_params(preset, robot, "robot")
        low, high = action_bounds(actuation, self.params)  # validates actuation
        self.actuation = actuation
        self.variation = _flag("variation", variation)
        self.noise_std = self.params.noise_std if noise_std is None else _noise_std(noise_std)
        self.max_steps: int | None = (self.params.max_steps if max_steps is None
                                      else _positive_int("max_steps", max_steps))
        """Episode length in control steps; ``None``: the env never truncates by itself."""
        self.crash_angle_rad = (self.params.max_attitude_rad if crash_angle_deg is None
                                else _crash_angle_rad(crash_angle_deg))
        self.reward_fn = get_reward(reward, crash_angle_rad=self.crash_angle_rad)
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose from {BACKENDS}")
        self.backend = backend
        self.obs_dtype = _obs_dtype(obs_dtype)
        self.normalize_actions = _flag("normalize_actions", normalize_actions)
        self._command_low, self._command_high = float(low), float(high)
        self._single_action_space: spaces.Box = (
            spaces.Box(-1.0, 1.0, (N_ACTIONS,), np.float32) if self.normalize_actions
            else spaces.Box(low, high, (N_ACTIONS,), np.float64))
        self.bounded_obs = _flag("bounded_obs", bounded_obs)
        """A finite observation box, observations clipped into it (:mod:`.observation`)."""
        self._single_observation_space = observation_box(self.obs_dtype, self.bounded_obs)

    def _observe(self, x: NDArray[np.float64]) -> NDArray[Any]:
        """States (..., 12) as observations: ``obs_dtype``, clipped into the box if bounded."""
        return observe(x, self._single_observation_space, self.bounded_obs)

    def _commands(self, a: NDArray[np.float64]) -> NDArray[np.float64]:
        """Validated actions to actuation-space commands (the simulator clips those)."""
        if not self.normalize_actions:
            return a
        half = 0.5 * (self._command_high - self._command_low)
        return self._command_low + (np.clip(a, -1.0, 1.0) + 1.0) * half

    def _new_robots(self, n: int, rng: np.random.Generator) -> tuple[RobotBatch, NDArray]:
        if self.variation:
            robots = RobotBatch.sample(self.params, n, rng)
        else:
            robots = RobotBatch.nominal(self.params, n)
        x0 = initial_states(self.params, n, rng, random_attitude=self.variation)
        return robots, x0

    @staticmethod
    def _reset_state(options: dict[str, Any] | None, shape: tuple[int, ...]) -> (
        NDArray[np.float64] | None
    ):
        """``options["state"]`` checked against ``shape``; unknown option keys raise."""
        if not options:
            return None
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; allowed: {list(RESET_OPTIONS)}")
        if "state" not in options:
            return None
        x0 = np.asarray(options["state"])
        if x0.dtype.kind not in "iuf":
            raise TypeError(f'options["state"] must be real numbers, got dtype {x0.dtype}')
        if x0.shape != shape:
            raise ValueError(f'options["state"] must have shape {shape}, got {x0.shape}')
        if not np.isfinite(x0).all():
            raise ValueError('options["state"] must be finite')
        return x0.astype(np.float64)

