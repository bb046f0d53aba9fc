"""``IonocraftHeadingEnv``: a goal-conditioned env for commanded-heading tasks.

The goal-environment API of gymnasium-robotics (``GoalEnv``), written by hand on
``gymnasium.Env`` (gymnasium-robotics is not a dependency): a Dict observation with the keys
``observation``, ``achieved_goal`` and ``desired_goal``, and the batched
:meth:`~IonocraftHeadingEnv.compute_reward`, :meth:`~IonocraftHeadingEnv.compute_terminated`
and :meth:`~IonocraftHeadingEnv.compute_truncated` that hindsight relabelling (e.g.
Stable-Baselines3's ``HerReplayBuffer``) calls. The physics is :class:`IonocraftEnv`'s: this
env flies one and reads its state; there is no second copy of the dynamics.

Headings are points on the circle, so relabelling works across the +-180 deg wrap. With psi
the robot's heading and psi* = psi*(t) the command at the step's time t (s, control steps
since the reset x 10 ms; the robot starts at psi = 0):

=================  =====================================================================
``achieved_goal``  Box(-1, 1, (2,)): [cos psi, sin psi]
``desired_goal``   Box(-1, 1, (2,)): [cos psi*, sin psi*]
``observation``    Box(-high, high, (13,)): entries 0-11 the state x, each clipped to its
                   bound: 0-2 X, Y, Z (m, +-1e4), 3 psi (rad, +-1e4), 4-5 theta, phi
                   (rad, +-pi), 6-8 v_x, v_y, v_z (m/s, +-1e3), 9-11 omega_x, omega_y,
                   omega_z (rad/s, +-1e4), noise included; entry 12 the heading error
                   e = wrap(psi* - psi) (rad, [-pi, pi)). All three in ``obs_dtype``
                   (float64 default, or float32). The bounds lie far beyond any flight
                   the crash check lets run; they make the space finite (``sample()``).
action             as :class:`IonocraftEnv` (``normalize_actions=True``: Box(-1, 1, (4,),
                   float32))
reward             r = -|e| - B (rad), e = atan2(a x d, a . d) the signed angle from the
                   achieved goal a to the desired goal d (= wrap(psi* - psi)) and B the
                   window barrier :func:`ionocraft.rewards.window_barrier`: 0 inside the
                   attitude window |theta|, |phi| < eta (``window_deg``, default 20 deg),
                   P (1 + (max(|theta|, |phi|) - eta) / eta) outside, P = 10 rad: the
                   ``heading@DEG`` reward on the goal vectors
terminated         crash: |theta| or |phi| > ``crash_angle_deg`` (45 deg), as IonocraftEnv
truncated          as IonocraftEnv: after ``max_steps``; under ``gym.make`` the
                   ``TimeLimit`` wrapper (``max_episode_steps=1000`` = 10 s)
info               step: ``forces_N`` (4,) N, ``crashed``, ``theta_rad``, ``phi_rad``,
                   ``inside_window`` (bool), ``max_steps_reached`` (bool), ``t_s``,
                   ``psi_star_rad``. reset: ``inertia_kg_m2``, ``command`` (spec string),
                   ``t_s``, ``psi_star_rad``
=================  =====================================================================

The step's reward is ``compute_reward(obs["achieved_goal"], obs["desired_goal"], info)``
on the step's own observation and info, and ``terminated`` / ``truncated`` are
``compute_terminated`` / ``compute_truncated`` of the same. The barrier reads the attitude
from ``info``, so relabelling needs the stored infos: with Stable-Baselines3's
``HerReplayBuffer`` pass ``replay_buffer_kwargs=dict(copy_info_dict=True)`` (without it SB3
passes empty infos and ``compute_reward`` raises ``ValueError`` saying so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, DTypeLike, NDArray

from ionocraft.env.checks import _real
from ionocraft.env.single import IonocraftEnv
from ionocraft.env.task import DEFAULT_PRESET
from ionocraft.params import N_STATES, PHI, PSI, THETA, IonocraftParams
from ionocraft.rewards import window_barrier, wrap_angle

if TYPE_CHECKING:  # loaded when an env is made: importing ionocraft.env stays light
    from ionocraft.heading.commands import HeadingCommand

DEFAULT_WINDOW_DEG = 20.0
"""deg: the attitude window eta of the heading reward."""
RANDOM_STEP_DEG = 180.0
"""``command=None``: a step psi* ~ U[-180, 180) deg per episode, held from t = 0."""
STATE_HIGH = np.array([1e4, 1e4, 1e4, 1e4, math.pi, math.pi,
                       1e3, 1e3, 1e3, 1e4, 1e4, 1e4])
"""Bounds of the 12 states in ``observation`` (m, rad, m/s, rad/s; see the module table)."""
INFO_KEYS = ("forces_N", "crashed", "theta_rad", "phi_rad", "inside_window",
             "max_steps_reached", "t_s", "psi_star_rad")

Obs = dict[str, Any]
"""An observation: ``achieved_goal``, ``desired_goal``, ``observation`` arrays."""


def _command(value: Any) -> HeadingCommand | None:
    if value is None:
        return None
    from ionocraft.heading.commands import HeadingCommand

    try:
        return HeadingCommand.parse(value)
    except ValueError as e:
        raise ValueError(f"command: {e}") from None


def _window_rad(value: Any) -> float:
    deg = _real("window_deg", value)
    if not 0 < deg < 90:  # also rejects NaN
        raise ValueError(f"window_deg must be degrees in (0, 90), got {value!r}")
    return math.radians(deg)


def _info_values(info: Any, key: str, dtype: DTypeLike = np.float64) -> NDArray[Any]:
    """``info[key]`` as an array: ``info`` one dict (of values or of arrays over a batch) or
    a batch of dicts (a list, or an object array as SB3's ``HerReplayBuffer`` passes)."""
    try:
        if isinstance(info, Mapping):
            return np.asarray(info[key], dtype=dtype)
        items = np.asarray(info, dtype=object)
        return np.array([d[key] for d in items.ravel()], dtype=dtype).reshape(items.shape)
    except KeyError:
        raise ValueError(
            f"the heading env's compute_reward and compute_terminated need the step's info "
            f"({key!r} missing): pass the infos the env returned; SB3's HerReplayBuffer "
            f"keeps them only with replay_buffer_kwargs=dict(copy_info_dict=True)") from None


def _out(a: NDArray[Any]) -> Any:
    """A batch stays an array; one value becomes a Python scalar."""
    return a.item() if a.ndim == 0 else a


class IonocraftHeadingEnv(gym.Env[Obs, NDArray[Any]]):
    """Follow a commanded heading psi*(t); see :mod:`ionocraft.env.heading` for the spaces,
    reward and episode ends. A goal env (gymnasium-robotics' ``GoalEnv`` API, by hand).

    Args:
        preset, actuation, variation, noise_std, max_steps, crash_angle_deg, backend,
            obs_dtype, normalize_actions, render_mode, robot: as :class:`IonocraftEnv`.
        command: a :class:`~ionocraft.heading.HeadingCommand` or its spec string
            (``"step:90"``, ``"ramp:19.6"``, ``"sine:30/4"``, ``"staircase:45/2"``,
            ``"hold"``), followed every episode; ``None`` (default): a new step per
            episode, psi* ~ U[-180, 180) deg from the env's ``np_random``, held from t = 0.
        window_deg: the reward's attitude window eta in (0, 90) deg (default 20).

    ``command`` (attribute) is the current episode's command (``None`` before the first
    reset with ``command=None``).
    """

    metadata: dict[str, Any] = IonocraftEnv.metadata

    def __init__(self, preset: str | IonocraftParams = DEFAULT_PRESET, *,
                 command: str | HeadingCommand | None = None,
                 window_deg: float = DEFAULT_WINDOW_DEG, actuation: str = "force",
                 variation: bool = False, noise_std: float | None = None,
                 max_steps: int | None = None, crash_angle_deg: float | None = None,
                 backend: str = "numba", obs_dtype: DTypeLike = np.float64,
                 normalize_actions: bool = False, render_mode: str | None = None,
                 robot: dict[str, Any] | None = None) -> None:
        self._fixed_command = _command(command)
        self.window_rad = _window_rad(window_deg)
        self.flight = IonocraftEnv(
            preset, actuation=actuation, reward="yaw", variation=variation,
            noise_std=noise_std, max_steps=max_steps, crash_angle_deg=crash_angle_deg,
            backend=backend, obs_dtype=obs_dtype, normalize_actions=normalize_actions,
            render_mode=render_mode, robot=robot)
        """The :class:`IonocraftEnv` that flies the robot (its reward is not used)."""
        self.command: HeadingCommand | None = self._fixed_command
        self.metadata = self.flight.metadata
        self.render_mode = self.flight.render_mode
        self.action_space = self.flight.action_space
        dt = self.flight.obs_dtype
        high = np.append(STATE_HIGH, math.pi).astype(dt)
        goal = spaces.Box(-1.0, 1.0, (2,), dt)
        self.observation_space = spaces.Dict({
            "achieved_goal": goal, "desired_goal": goal,
            "observation": spaces.Box(-high, high, (N_STATES + 1,), dt)})

    # ------------------------------------------------------------------ configuration
    @property
    def params(self) -> IonocraftParams:
        return self.flight.params

    @property
    def max_steps(self) -> int | None:
        """Episode length in control steps; ``None``: the env never truncates by itself."""
        return self.flight.max_steps

    @max_steps.setter
    def max_steps(self, value: int | None) -> None:
        self.flight.max_steps = value

    @property
    def t_s(self) -> float:
        """Time since the reset (s): control steps x ``control_dt_s``."""
        steps = self.flight.sim.steps if self.flight.sim is not None else 0
        return steps * self.params.control_dt_s

    # ------------------------------------------------------------------ goal-env API
    def compute_reward(self, achieved_goal: ArrayLike, desired_goal: ArrayLike,
                       info: Any) -> Any:
        """r = -|e| - B (rad) for goals (..., 2) and ``info`` one dict or a batch of them:
        e = atan2(a x d, a . d), B = ``window_barrier(info theta_rad, info phi_rad, eta)``.
        Returns a float for one goal pair, an array (...) for a batch."""
        a = np.asarray(achieved_goal, dtype=np.float64)
        d = np.asarray(desired_goal, dtype=np.float64)
        cross = a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]
        dot = a[..., 0] * d[..., 0] + a[..., 1] * d[..., 1]
        err = np.arctan2(cross, dot)
        barrier = window_barrier(_info_values(info, "theta_rad"),
                                 _info_values(info, "phi_rad"), self.window_rad)
        return _out(np.asarray(-np.abs(err) - barrier))

    def compute_terminated(self, achieved_goal: ArrayLike, desired_goal: ArrayLike,
                           info: Any) -> Any:
        """The crash, ``info["crashed"]`` (bool or bool array): a crash ends the episode
        whatever the goal."""
        return _out(_info_values(info, "crashed", bool))

    def compute_truncated(self, achieved_goal: ArrayLike, desired_goal: ArrayLike,
                          info: Any) -> Any:
        """``info["max_steps_reached"]`` (the env's own ``max_steps``; goal-independent)."""
        return _out(_info_values(info, "max_steps_reached", bool))

    # ------------------------------------------------------------------ episodes
    def _goal_obs(self, x: NDArray[np.float64], psi_star: float) -> Obs:
        dt = self.flight.obs_dtype
        psi = float(x[PSI])
        err = float(wrap_angle(psi_star - psi))
        state = np.clip(x, -STATE_HIGH, STATE_HIGH)
        return {"achieved_goal": np.array([math.cos(psi), math.sin(psi)], dtype=dt),
                "desired_goal": np.array([math.cos(psi_star), math.sin(psi_star)], dtype=dt),
                "observation": np.append(state, err).astype(dt)}

    def _psi_star(self, t_s: float) -> float:
        assert self.command is not None
        return float(self.command.at(t_s))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> (
        tuple[Obs, dict[str, Any]]
    ):
        """Start an episode (a new random step command when ``command=None``);
        ``options={"state": x0}`` starts from the (12,) state ``x0``."""
        super().reset(seed=seed)
        self.flight.np_random = self.np_random  # one generator: the command, robot, noise
        if self._fixed_command is None:
            from ionocraft.heading.commands import HeadingCommand

            amp = float(self.np_random.uniform(-RANDOM_STEP_DEG, RANDOM_STEP_DEG))
            self.command = HeadingCommand("step", amp)
        else:
            self.command = self._fixed_command
        _, info = self.flight.reset(options=options)
        assert self.flight.sim is not None
        psi_star = self._psi_star(0.0)
        obs = self._goal_obs(self.flight.sim.state[0], psi_star)
        return obs, {**info, "command": self.command.spec, "t_s": 0.0,
                     "psi_star_rad": psi_star}

    def step(self, action: NDArray[Any]) -> tuple[Obs, float, bool, bool, dict[str, Any]]:
        """One 10 ms control step (as :meth:`IonocraftEnv.step`) against psi*(t) at the
        step's end."""
        _, _, crash, truncated, inner = self.flight.step(action)
        assert self.flight.sim is not None
        x = self.flight.sim.state[0]
        t = self.t_s
        psi_star = self._psi_star(t)
        obs = self._goal_obs(x, psi_star)
        theta, phi = float(x[THETA]), float(x[PHI])
        info = {**inner, "theta_rad": theta, "phi_rad": phi,
                "inside_window": max(abs(theta), abs(phi)) < self.window_rad,
                "max_steps_reached": bool(truncated), "t_s": t, "psi_star_rad": psi_star}
        ag, dg = obs["achieved_goal"], obs["desired_goal"]
        reward = float(self.compute_reward(ag, dg, info))
        terminated = bool(self.compute_terminated(ag, dg, info))
        return obs, reward, terminated, bool(self.compute_truncated(ag, dg, info)), info

    def render(self) -> NDArray[np.uint8] | None:
        """As :meth:`IonocraftEnv.render`."""
        return self.flight.render()

    def close(self) -> None:
        self.flight.close()
        super().close()


def make_registered_heading_env(**kwargs: Any) -> IonocraftHeadingEnv:
    """Entry point of ``gym.make(HEADING_ENV_ID, ...)``: Gymnasium's ``TimeLimit`` owns the
    episode length (``max_episode_steps``) unless ``max_steps`` is passed explicitly."""
    env = IonocraftHeadingEnv(**kwargs)
    if kwargs.get("max_steps") is None:
        env.max_steps = None
    return env


make_registered_heading_env.metadata = IonocraftHeadingEnv.metadata  # type: ignore[attr-defined]
