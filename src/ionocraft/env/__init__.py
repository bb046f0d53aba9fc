"""Gymnasium environments: one robot (``IonocraftEnv``) and a batched vector env.

Both run on :class:`ionocraft.sim.BatchSimulator` (one copy of the physics); the vector env
steps all its robots in one call of the compiled kernel.

Two sets of defaults. ``gym.make(ENV_ID)`` and ``gym.make_vec(ENV_ID, ...)`` (and the SB3
adapter :mod:`ionocraft.env.sb3`) are RL-ready, following Gymnasium's and SB3's conventions:
the registration's ``kwargs`` (:data:`REGISTERED_KWARGS`) are ``normalize_actions=True``,
``obs_dtype="float32"``, ``bounded_obs=True`` and ``reward="sliding_alive"``, so actions lie in
Box(-1, 1, (4,), float32), observations in a finite float32 box (``observation_space.sample()``
works) and a crash costs; SB3's ``check_env`` warns about nothing. The classes
``IonocraftEnv(...)`` / ``IonocraftVectorEnv(...)`` keep the SI defaults the MBRL pipeline,
the reproduction and the committed results fly with: thruster forces in N, float64
observations in Box(-max, max), the paper's ``sliding`` reward. Each keyword overrides its
default either way; ``gym.make(ENV_ID, **SI_KWARGS)`` is the class's behaviour under the
registered id.

=================  =====================================================================
observation        x = [X, Y, Z, psi, theta, phi, v_x, v_y, v_z, omega_x, omega_y, omega_z]
                   (m, rad, m/s, rad/s; psi not wrapped), noise included, as ``obs_dtype``
                   (float64 class default, float32 registered default); always finite (see
                   below). ``bounded_obs=True`` (registered default): Box(-high, high, (12,),
                   ``obs_dtype``), high = [1e4 m (X, Y, Z), 1e3 rad (psi), pi/2 (theta), pi
                   (phi), 1e3 m/s (v), 1e3 rad/s (omega)] (:data:`OBSERVATION_HIGH`), bounds a
                   registered 10 s episode cannot reach; the observation (not the simulated
                   state) is clipped into the box, so it is always inside the space
                   (:mod:`ionocraft.env.observation`). ``bounded_obs=False`` (class
                   default): Box(-max, max) with max the largest finite value of
                   ``obs_dtype``, the state unclipped (``sample()`` is undefined there).
action             ``normalize_actions=False`` (class default): Box(low, high, (4,),
                   float64), per thruster, in the actuation space: ``force`` N in
                   [0, F_max] (F_max = 0.75 mN), ``current`` A in [0, 0.5 mA], ``voltage``
                   V in [0, 2100] (no current below 1650 V).
                   ``normalize_actions=True`` (registered default): Box(-1, 1, (4,),
                   float32), mapped affinely onto the same range, ``-1 -> low``,
                   ``+1 -> high`` (what SB3 expects).
                   Out-of-bounds actions are clipped; see "Bad input" for what raises.
control step       10 ms zero-order hold, ten 1 ms integrator substeps (preset rates)
reward             pluggable pure function of the new state (``rewards.REWARDS``).
                   Class default ``sliding`` (the paper's): |psi| if |phi|, |theta| < 10 deg
                   else -(theta^2 + phi^2). Registered default ``sliding_alive``: the same
                   plus 1.5 per step flown, and -10 on the step that crashes (at the env's
                   ``crash_angle_deg``), so a shorter flight earns less
                   (:func:`ionocraft.rewards.sliding_alive_reward`)
terminated         |theta| > 45 deg or |phi| > 45 deg (crash; ``crash_angle_deg``)
truncated          ``IonocraftEnv(...)``: after ``max_steps`` control steps (1000 = 10 s).
                   ``gym.make(ENV_ID)``: Gymnasium's ``TimeLimit`` owns the episode length
                   (registered ``max_episode_steps=1000``; ``gym.make(ENV_ID,
                   max_episode_steps=N)`` changes it) and the env itself never truncates,
                   unless ``max_steps`` is passed explicitly.
                   ``IonocraftVectorEnv``: after ``max_steps`` (or ``max_episode_steps``,
                   which ``gym.make_vec`` passes from the registration) per robot.
reset              at rest at the origin; with ``variation=True`` a new robot per episode
                   (I_xx, I_yy each x U(0.85, 1.15); beta spread per preset) and initial
                   roll/pitch U(+-a) (a = pi/16 ``paper``, 22.5 deg ``physical``);
                   ``options={"state": x0}`` starts from the (12,) state ``x0`` instead
robot              ``robot={...}``: overrides of the preset's parameters (any
                   ``IonocraftParams`` field but ``name``/``description``, plus
                   ``inertia_set``: a Table I column), e.g. ``robot={"inertia_set":
                   "imu_5mm_x_error", "beta_spread": 0.1}``, the same table (and check) as
                   an MBRL config's ``[robot]`` (:func:`ionocraft.params.robot_params`)
info               reset: ``inertia_kg_m2`` (3, 3). step: ``forces_N`` (4,) the forces the
                   robot made (N), ``crashed`` (bool). The vector env batches these the way
                   ``gymnasium.vector.SyncVectorEnv`` does: each key an array over robots
                   plus a ``_key`` boolean mask of the robots that have it
render             ``render_mode=None`` (default), ``"rgb_array"`` (an (H, W, 3) uint8
                   frame: body-axis triad and roll/pitch/yaw traces) or ``"human"`` (the
                   same in a matplotlib window; headless, a warning and no window)
=================  =====================================================================

The default preset is ``"paper"``, the same as the ``ionocraft`` command line's
``--preset`` default, so an env and a CLI run with no preset model the same robot.

A state that leaves the model's domain (non-finite, e.g. |theta| -> 90 deg with the crash
check disabled) raises :class:`ionocraft.sim.SimulationError`, never a silent NaN; the env
then refuses further steps (``RuntimeError``: call ``reset()``) rather than return garbage.

Bad input raises at once, naming the argument: ``TypeError`` for an action that is not real
numbers (strings, complex, bool, objects) or an unknown keyword argument of the vector env;
``ValueError`` for a NaN/inf action, a wrong action shape ((4,), or (num_envs, 4) for the
vector env), a NaN/negative ``noise_std``, a ``crash_angle_deg`` outside (0, 90), a
``max_steps``/``num_envs`` that is not an integer >= 1, an unknown preset, reward,
actuation, backend, ``obs_dtype``, ``render_mode``, reset option or ``robot`` key (named
``robot.KEY``, as a bad value there is).

``ionocraft/IonocraftHeading-v0`` (:class:`IonocraftHeadingEnv`) is the goal-conditioned
commanded-heading task on the same robot: a Dict observation (``observation``: the 12 states
and the wrapped heading error; ``achieved_goal`` / ``desired_goal``: [cos, sin] of psi and
psi*(t)), reward -|wrap(psi* - psi)| (rad) minus the attitude-window barrier, and the
batched ``compute_reward`` of Gymnasium's goal envs (see :mod:`ionocraft.env.heading`).

Modules: :mod:`~ionocraft.env.single` (``IonocraftEnv``), :mod:`~ionocraft.env.heading`
(``IonocraftHeadingEnv``), :mod:`~ionocraft.env.vector` (``IonocraftVectorEnv``),
:mod:`~ionocraft.env.task` (the configuration the single and vector envs share),
:mod:`~ionocraft.env.observation` (the finite observation box and its clip),
:mod:`~ionocraft.env.checks` (argument and action checks), :mod:`~ionocraft.env.render`
(the matplotlib frame).
"""

from __future__ import annotations

from ionocraft.env.checks import OBS_DTYPES, RESET_OPTIONS
from ionocraft.env.heading import IonocraftHeadingEnv, make_registered_heading_env
from ionocraft.env.observation import OBSERVATION_HIGH
from ionocraft.env.render import RENDER_MODES
from ionocraft.env.single import IonocraftEnv, make_registered_env
from ionocraft.env.task import DEFAULT_PRESET
from ionocraft.env.vector import IonocraftVectorEnv
from ionocraft.registration import (
    ENV_ID,
    HEADING_ENV_ID,
    REGISTERED_KWARGS,
    REGISTERED_MAX_EPISODE_STEPS,
    SI_KWARGS,
    register,
)

__all__ = ["DEFAULT_PRESET", "ENV_ID", "HEADING_ENV_ID", "OBSERVATION_HIGH", "OBS_DTYPES",
           "REGISTERED_KWARGS", "REGISTERED_MAX_EPISODE_STEPS", "RENDER_MODES",
           "RESET_OPTIONS", "SI_KWARGS",
           "IonocraftEnv", "IonocraftHeadingEnv", "IonocraftVectorEnv",
           "make_registered_env", "make_registered_heading_env", "register"]
