"""The observation box of the envs: finite physical bounds, and the clip that keeps every
observation inside them.

``bounded_obs=True`` (the registered env's default) gives the observation space
Box(-high, high, (12,), ``obs_dtype``) with ``high`` = :data:`OBSERVATION_HIGH`:

=====================  ========  ==============================================================
state (unit)           bound     why it holds in a registered episode (10 s from the reset)
=====================  ========  ==============================================================
X, Y, Z (m)            1e4       the presets' thrust, 4 F_max / m = 3 mN / 50 mg = 60 m/s^2,
                                 and gravity give |a| <= 69.8 m/s^2: |position| <= a T^2 / 2
                                 = 3.5 km after T = 10 s
psi (rad)              1e3       yaw is not wrapped (the paper's rewards pay abs(psi), so the
                                 observation carries the unwrapped angle); flights turn a few
                                 rad in 10 s
theta (rad)            pi / 2    the Euler-angle model's domain (the simulator raises past
                                 89.94 deg); the crash check ends an episode at 45 deg
phi (rad)              pi        one half turn; the crash check ends an episode at 45 deg
v_x, v_y, v_z (m/s)    1e3       abs(v) <= a T = 698 m/s after 10 s (in the body frame only F / m
                                 changes abs(v); omega x v turns it)
omega_x, _y, _z        1e3       a crash at 45 deg comes at some 100 rad/s on ``physical``
(rad/s)                          (7.6e3 rad/s^2 of pitch at full differential thrust), at
                                 under 1 rad/s on ``paper``
=====================  ========  ==============================================================

The observation is the state cast to ``obs_dtype`` and then clipped into the box
(``clip(float32(x), -high, high)``), so it is always inside the space, float32 rounding
included. Only the observation is clipped: the simulator's state, the reward and the crash
check use the unclipped state. A state passes a bound only in flights a registered episode
does not make: full thrust for longer than ~14 s (``max_episode_steps`` > 1400), the crash
check disabled (``crash_angle_deg=math.inf``: roll past 180 deg, rates past 1e3 rad/s), or a
custom robot lighter or stronger than the presets; there the observation saturates at the
bound.

``bounded_obs=False`` (the classes' default, what the MBRL pipeline and the committed results
use): Box(-max, max) with max the largest finite value of ``obs_dtype`` and the state
returned unclipped, as before (``observation_space.sample()`` is not defined on that box).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from ionocraft.params import N_STATES

POSITION_BOUND_M = 1e4
YAW_BOUND_RAD = 1e3
PITCH_BOUND_RAD = math.pi / 2
ROLL_BOUND_RAD = math.pi
VELOCITY_BOUND_M_S = 1e3
RATE_BOUND_RAD_S = 1e3

OBSERVATION_HIGH = np.array(
    [POSITION_BOUND_M] * 3 + [YAW_BOUND_RAD, PITCH_BOUND_RAD, ROLL_BOUND_RAD]
    + [VELOCITY_BOUND_M_S] * 3 + [RATE_BOUND_RAD_S] * 3)
"""(12,) bound per state (m, rad, m/s, rad/s): the box is [-high, high] (module docstring)."""
OBSERVATION_HIGH.setflags(write=False)


def observation_box(dtype: np.dtype[Any], bounded: bool) -> spaces.Box:
    """The (12,) observation space: the finite box of :data:`OBSERVATION_HIGH` if
    ``bounded``, else Box(-max, max) with max the largest finite value of ``dtype``."""
    if bounded:
        high = OBSERVATION_HIGH.astype(dtype)  # cast first: Box warns when it lowers precision
        return spaces.Box(-high, high, (N_STATES,), dtype)
    big = float(np.finfo(dtype).max)
    return spaces.Box(-big, big, (N_STATES,), dtype)


def observe(x: NDArray[np.float64], box: spaces.Box, bounded: bool) -> NDArray[Any]:
    """States ``x`` (..., 12) as observations: cast to ``box.dtype`` and, if ``bounded``,
    clipped into ``box`` (in that dtype, so float32 rounding cannot leave it)."""
    obs = x.astype(box.dtype)
    if bounded:
        np.clip(obs, box.low, box.high, out=obs)
    return obs
