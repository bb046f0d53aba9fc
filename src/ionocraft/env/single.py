"""``IonocraftEnv``: one ionocraft as a Gymnasium env (see :mod:`ionocraft.env`)."""

from __future__ import annotations

import time
import warnings
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import DTypeLike, NDArray

from ionocraft.env.checks import _render_mode, _validated_actions
from ionocraft.env.render import (
    _NON_INTERACTIVE_BACKENDS,
    RENDER_MODES,
    _AttitudeView,
    _display_available,
)
from ionocraft.env.task import DEFAULT_PRESET, _Task
from ionocraft.params import N_ACTIONS, N_STATES, PHI, PSI, THETA, IonocraftParams
from ionocraft.rewards import Reward, crashed
from ionocraft.sim import BatchSimulator, SimulationError


class IonocraftEnv(_Task, gym.Env[NDArray[Any], NDArray[Any]]):
    """One ionocraft. See :mod:`ionocraft.env` for the spaces, reward and episode ends.

    The defaults here are SI (forces in N, float64 observations in an unbounded box, the
    paper's ``sliding`` reward), what the MBRL pipeline and the committed results use;
    ``gym.make("ionocraft/Ionocraft-v0")`` passes the RL defaults instead
    (:data:`ionocraft.registration.REGISTERED_KWARGS`: ``normalize_actions=True``,
    ``obs_dtype="float32"``, ``bounded_obs=True``, ``reward="sliding_alive"``).

    Args:
        preset: ``"paper"`` (default, as the CLI), ``"physical"`` or an ``IonocraftParams``.
        actuation: ``"force"`` (default), ``"current"`` or ``"voltage"``.
        reward: name in ``rewards.REWARDS`` (default ``"sliding"``, the paper's;
            ``"sliding_alive"`` adds an alive bonus and a crash penalty at this env's
            ``crash_angle_deg``) or ``f(x, u) -> r``.
        variation: sample a new robot (inertia, beta) and initial attitude per episode.
        noise_std: state-noise sigma per control step, finite and >= 0 (default: the
            preset's, 0.01).
        max_steps: episode length in control steps, an int >= 1 (default: the preset's,
            1000 = 10 s). Under ``gym.make`` leave it out and use ``max_episode_steps``:
            the ``TimeLimit`` wrapper then owns the episode length.
        crash_angle_deg: termination angle in (0, 90) deg (default 45), or ``math.inf`` for
            no crash check.
        backend: ``"numba"`` (default), ``"numpy"`` or ``"torch"``.
        obs_dtype: ``np.float64`` (default) or ``np.float32`` observations (or their names;
            the state is simulated in float64 either way).
        normalize_actions: ``True``: actions in Box(-1, 1, (4,), float32), mapped affinely
            onto the actuation range (``-1 -> low``, ``+1 -> high``); ``False`` (default):
            actions in actuation units.
        render_mode: ``None``, ``"rgb_array"`` or ``"human"`` (see :meth:`render`).
        robot: overrides of the preset's parameters, the robot table of an MBRL config
            (:func:`ionocraft.params.robot_params`), e.g. ``{"inertia_set":
            "imu_5mm_x_error"}`` or ``{"mass_kg": 6e-5, "beta_spread": 0.1}``; an unknown
            key or a bad value is a ``ValueError`` naming ``robot.KEY``. Default: none.
        bounded_obs: ``True``: observations in the finite box of
            :data:`ionocraft.env.observation.OBSERVATION_HIGH` (physical bounds a 10 s episode
            cannot reach), the observation clipped into it; ``False`` (default):
            Box(-max, max) of ``obs_dtype``, the state unclipped.

    ``metadata["render_fps"]`` is the control rate, 1 / ``control_dt_s`` (100 for the
    presets' 10 ms step): one frame per step, so a video written at that rate (e.g. by
    ``gymnasium.wrappers.RecordVideo``) plays in real time.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 100}

    def __init__(self, preset: str | IonocraftParams = DEFAULT_PRESET, *,
                 actuation: str = "force", reward: str | Reward = "sliding",
                 variation: bool = False, noise_std: float | None = None,
                 max_steps: int | None = None, crash_angle_deg: float | None = None,
                 backend: str = "numba", obs_dtype: DTypeLike = np.float64,
                 normalize_actions: bool = False, render_mode: str | None = None,
                 robot: dict[str, Any] | None = None, bounded_obs: bool = False) -> None:
        self._configure(preset, actuation, reward, variation, noise_std, max_steps,
                        crash_angle_deg, backend, obs_dtype, normalize_actions, robot,
                        bounded_obs)
        self.render_mode = _render_mode(render_mode, RENDER_MODES)
        fps = 1.0 / self.params.control_dt_s
        self.metadata = {**type(self).metadata,
                         "render_fps": round(fps) if abs(fps - round(fps)) < 1e-9 else fps}
        self.action_space = self._single_action_space
        self.observation_space = self._single_observation_space
        self.sim: BatchSimulator | None = None
        self._episode_over: str | None = None  # "terminated" / "truncated" once it ended
        self._warned_over = False
        self._broken: str | None = None  # the SimulationError that spoiled the state
        self._trace: deque[tuple[float, float, float, float]] = deque(
            maxlen=max(2, round(10.0 / self.params.control_dt_s)))
        self._view: _AttitudeView | None = None
        self._human_unavailable = False
        self._last_frame_s: float | None = None  # time.perf_counter() of the last window frame

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> (
        tuple[NDArray[np.float64], dict[str, Any]]
    ):
        """Start an episode; ``options={"state": x0}`` starts from the (12,) state ``x0``."""
        super().reset(seed=seed)
        start = self._reset_state(options, (N_STATES,))
        robots, x0 = self._new_robots(1, self.np_random)
        if start is not None:
            x0 = start.reshape(1, N_STATES)
        self.sim = BatchSimulator(self.params, robots, actuation=self.actuation,
                                  noise_std=self.noise_std, rng=self.np_random,
                                  backend=self.backend)
        self.sim.reset(x0)
        self._episode_over = None
        self._warned_over = False
        self._broken = None
        self._trace.clear()
        if self.render_mode is not None:
            self._record()
            if self.render_mode == "human":
                self.render()
        return (self._observe(self.sim.state[0]),
                {"inertia_kg_m2": robots.inertia[0].copy()})

    def step(self, action: NDArray[np.float64]) -> (
        tuple[NDArray[np.float64], float, bool, bool, dict[str, Any]]
    ):
        """One 10 ms control step with ``action`` (4,) held; see :mod:`ionocraft.env`."""
        if self.sim is None:
            raise RuntimeError("call reset() before step()")
        if self._broken is not None:
            raise RuntimeError(f"the simulation failed in the last step ({self._broken}); "
                               "its state is invalid: call reset() before step()")
        a = self._commands(_validated_actions(action, (N_ACTIONS,), "action"))
        if self._episode_over is not None and not self._warned_over:
            self._warned_over = True  # once per episode
            warnings.warn(f"step() called after the episode {self._episode_over}; the "
                          "robot flies on, but call reset() to start a new episode",
                          UserWarning, stacklevel=2)
        try:
            x = self.sim.step(a)[0]
        except SimulationError as e:
            self._broken = str(e)
            raise
        u = self.sim.last_forces[0]
        reward = float(self.reward_fn(x, u))
        crash = bool(crashed(x, self.crash_angle_rad))
        truncated = (self.max_steps is not None and self.sim.steps >= self.max_steps
                     and not crash)
        if self._episode_over is None and (crash or truncated):
            self._episode_over = "terminated" if crash else "truncated"
        if self.render_mode is not None:
            self._record()
            if self.render_mode == "human":
                self.render()
        return self._observe(x), reward, crash, truncated, {"forces_N": u.copy(),
                                                            "crashed": crash}

    # -------------------------------------------------------------------- rendering
    def _record(self) -> None:
        assert self.sim is not None
        x = self.sim.state[0]
        self._trace.append((self.sim.steps * self.params.control_dt_s,
                            float(x[PSI]), float(x[THETA]), float(x[PHI])))

    def _frame_view(self, human: bool) -> _AttitudeView:
        if self._view is None:
            self._view = _AttitudeView(self.crash_angle_rad, 10.0, human)
        return self._view

    def _update_view(self, view: _AttitudeView) -> None:
        state = self.sim.state[0] if self.sim is not None else np.zeros(N_STATES)
        steps = self.sim.steps if self.sim is not None else 0
        trace = (np.array(self._trace, dtype=float) if self._trace
                 else np.zeros((0, 4)))
        view.update(steps * self.params.control_dt_s, state, trace)

    def _human_possible(self) -> bool:
        """Whether a window can be shown; warns once (and returns False) when headless."""
        if self._human_unavailable:
            return False
        reason = None
        if not _display_available():
            reason = "no display (DISPLAY and WAYLAND_DISPLAY are unset)"
        else:
            try:
                import matplotlib.pyplot as plt

                backend = str(plt.get_backend()).lower()
            except Exception as e:  # a broken GUI toolkit
                backend, reason = "", f"matplotlib.pyplot failed to load ({e})"
            if reason is None and backend in _NON_INTERACTIVE_BACKENDS:
                reason = f"matplotlib's backend {backend!r} is not interactive"
        if reason is not None:
            self._human_unavailable = True
            warnings.warn(f"render_mode='human' cannot open a window: {reason}; frames are "
                          "not shown. Use render_mode='rgb_array' (e.g. with "
                          "gymnasium.wrappers.RecordVideo) to get frames headless.",
                          UserWarning, stacklevel=3)
            return False
        return True

    def render(self) -> NDArray[np.uint8] | None:
        """Draw the robot: body-axis triad plus roll/pitch/yaw traces (deg, +-crash lines).

        ``"rgb_array"``: returns the frame, an (H, W, 3) uint8 array (320 x 640). ``"human"``:
        shows it in a matplotlib window (called by ``reset`` and ``step``; returns
        ``None``); without a display or an interactive backend it warns once and draws
        nothing. ``None``: warns and returns ``None`` (Gymnasium's convention).
        """
        if self.render_mode is None:
            gym.logger.warn("render() called with render_mode=None; pass "
                            f"render_mode= one of {list(RENDER_MODES)} to the constructor")
            return None
        if self.render_mode == "rgb_array":
            view = self._frame_view(human=False)
            self._update_view(view)
            return view.rgb()
        if not self._human_possible():
            return None
        try:
            view = self._frame_view(human=True)
        except Exception as e:  # the toolkit loaded but cannot open a window
            self._human_unavailable = True
            warnings.warn(f"render_mode='human' cannot open a window ({e}); frames are not "
                          "shown. Use render_mode='rgb_array' to get frames headless.",
                          UserWarning, stacklevel=2)
            return None
        self._update_view(view)
        view.show()
        dt = 1.0 / float(self.metadata["render_fps"])
        now = time.perf_counter()
        if self._last_frame_s is not None and now - self._last_frame_s < dt:
            time.sleep(dt - (now - self._last_frame_s))  # at most real time
        self._last_frame_s = time.perf_counter()
        return None

    def close(self) -> None:
        """Release the figure (safe to call more than once)."""
        if self._view is not None:
            self._view.close()
            self._view = None
        super().close()


def make_registered_env(**kwargs: Any) -> IonocraftEnv:
    """Entry point of ``gym.make(ENV_ID, ...)``: an :class:`IonocraftEnv` that leaves the
    episode length to Gymnasium's ``TimeLimit`` (``max_episode_steps``), unless ``max_steps``
    is passed explicitly. ``gym.make`` passes the registration's RL defaults
    (:data:`ionocraft.registration.REGISTERED_KWARGS`) with the caller's keywords over them;
    called directly, this takes the class's defaults."""
    env = IonocraftEnv(**kwargs)
    if kwargs.get("max_steps") is None:
        env.max_steps = None
    return env


make_registered_env.metadata = IonocraftEnv.metadata  # type: ignore[attr-defined]
