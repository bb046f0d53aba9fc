"""Rewards and terminations: pure batched functions shared by the env and the planners.

Each reward maps states ``x`` (..., 12) (and actions ``u`` (..., 4), unused by these) to a
reward (...). They run unchanged on NumPy arrays and torch tensors.

* ``sliding_sq`` (the published code's sliding-mode reward, eta = 10 deg; the ``paper``
  default): r = psi^2 if |phi| < eta and |theta| < eta, else -(theta^2 + phi^2)
* ``sliding`` (the paper's text): r = |psi| inside the window, -(theta^2 + phi^2) outside
* ``naive``: r = psi^2 - lambda (theta^2 + phi^2)
* ``yaw``: r = |psi|
* ``progress`` (the yaw-limit studies): r = psi (signed: positive yaw is commanded) inside
  the window, psi - P (1 + (max(|theta|, |phi|) - eta) / eta) outside, P = 10 rad: a barrier
  that any step outside the window pays more than any yaw a horizon can gain. Summed over a
  planning horizon, sum_t psi_t = H psi_0 + sum_t (H - t + 1) (psi_t - psi_(t-1)): the same
  for every candidate but for the (early-weighted) yaw gained.
* ``heading`` (commanded-heading tasks, :mod:`ionocraft.heading`): r = -|wrap(psi - psi*)|
  inside the window, the same minus the ``progress`` barrier outside; wrap() maps to
  [-pi, pi), psi* (rad) is the reward's ``target_rad``, set by the controller at every control
  step (:class:`HeadingReward`; ``get_reward`` gives a new one per call, target 0).

* ``sliding_alive`` (the registered Gymnasium env's default, for model-free RL): the
  ``sliding`` reward plus an alive bonus B = 1.5 per step flown, and -C = -10 on the step
  that crashes (|theta| or |phi| > the crash angle). B > 2 (45 deg)^2 = 1.23 rad^2, the most
  ``sliding`` can cost on a step that does not crash, so every step flown earns > 0 and a
  crash always costs: a shorter flight earns less. The paper's rewards alone are negative
  outside the window and a crash ends the episode at no cost, so there a policy gains by
  crashing early.

A window reward takes its window as ``NAME@DEG`` (``"progress@20"``: eta = 20 deg; ``"sliding_sq"``
alone: the default 10 deg).

Termination (crash): |theta| > 45 deg or |phi| > 45 deg.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from typing import Any

from ionocraft.params import PHI, PSI, THETA

Reward = Callable[[Any, Any], Any]

DEFAULT_ETA_RAD = math.radians(10.0)
DEFAULT_LAMBDA = 1.0
CRASH_ANGLE_RAD = math.radians(45.0)


def _where(cond: Any, a: Any, b: Any) -> Any:
    if hasattr(cond, "new_tensor"):  # torch
        import torch

        return torch.where(cond, a, b)
    import numpy as np

    return np.where(cond, a, b)


def sliding_mode_reward(x: Any, u: Any = None, eta_rad: float = DEFAULT_ETA_RAD) -> Any:
    """|psi| inside the attitude window |phi|, |theta| < eta; -(theta^2 + phi^2) outside."""
    psi, theta, phi = x[..., PSI], x[..., THETA], x[..., PHI]
    inside = (abs(phi) < eta_rad) & (abs(theta) < eta_rad)
    return _where(inside, abs(psi), -(theta * theta + phi * phi))


def sliding_sq_reward(x: Any, u: Any = None, eta_rad: float = DEFAULT_ETA_RAD) -> Any:
    """psi^2 inside the attitude window |phi|, |theta| < eta; -(theta^2 + phi^2) outside (the
    published implementation's reward; the paper's text writes |psi|)."""
    psi, theta, phi = x[..., PSI], x[..., THETA], x[..., PHI]
    inside = (abs(phi) < eta_rad) & (abs(theta) < eta_rad)
    return _where(inside, psi * psi, -(theta * theta + phi * phi))


def naive_reward(x: Any, u: Any = None, lam: float = DEFAULT_LAMBDA) -> Any:
    """psi^2 - lambda (theta^2 + phi^2)."""
    psi, theta, phi = x[..., PSI], x[..., THETA], x[..., PHI]
    return psi * psi - lam * (theta * theta + phi * phi)


PROGRESS_PENALTY = 10.0
"""rad: what a step outside the window costs at least in the ``progress`` reward."""


def progress_reward(x: Any, u: Any = None, eta_rad: float = DEFAULT_ETA_RAD) -> Any:
    """psi inside |phi|, |theta| < eta; psi - P (1 + (max(|theta|, |phi|) - eta) / eta)
    outside (P = :data:`PROGRESS_PENALTY`): signed yaw progress with the window as a barrier."""
    psi, theta, phi = x[..., PSI], x[..., THETA], x[..., PHI]
    big = _where(abs(theta) > abs(phi), abs(theta), abs(phi))
    inside = big < eta_rad
    return _where(inside, psi, psi - PROGRESS_PENALTY * (1.0 + (big - eta_rad) / eta_rad))


ALIVE_BONUS = 1.5
"""``sliding_alive``'s reward per step flown (the ``sliding`` reward's units: rad inside the
window, rad^2 outside); above 2 (pi / 4)^2 = 1.23, the most ``sliding`` costs before a crash."""
CRASH_PENALTY = 10.0
"""``sliding_alive``'s reward on the step that crashes is -CRASH_PENALTY."""


def sliding_alive_reward(x: Any, u: Any = None, eta_rad: float = DEFAULT_ETA_RAD,
                         crash_angle_rad: float = CRASH_ANGLE_RAD) -> Any:
    """The ``sliding`` reward plus an alive bonus, and a crash penalty (units of ``sliding``)::

        r = B + |psi|                  if |phi|, |theta| < eta           (rad)
        r = B - (theta^2 + phi^2)      if eta <= max(|theta|, |phi|) <= a (rad^2)
        r = -C                         if |theta| > a or |phi| > a (the crash step)

    with B = :data:`ALIVE_BONUS` = 1.5, C = :data:`CRASH_PENALTY` = 10, eta the window
    (default 10 deg) and a the crash angle (default 45 deg; an env passes its own
    ``crash_angle_deg``). Every step flown earns at least B - 2 a^2 = 0.27 (a = 45 deg)."""
    alive = sliding_mode_reward(x, u, eta_rad) + ALIVE_BONUS
    return _where(crashed(x, crash_angle_rad), 0.0 * alive - CRASH_PENALTY, alive)


def wrap_angle(a: Any) -> Any:
    """Angles (rad) wrapped to [-pi, pi): (a + pi) mod 2 pi - pi (NumPy, torch, floats)."""
    if hasattr(a, "new_tensor"):  # torch
        import torch

        return torch.remainder(a + math.pi, 2 * math.pi) - math.pi
    import numpy as np

    return np.mod(np.asarray(a) + math.pi, 2 * math.pi) - math.pi


def window_barrier(theta: Any, phi: Any, eta_rad: float = DEFAULT_ETA_RAD) -> Any:
    """The ``progress`` / ``heading`` window barrier (rad): 0 inside |phi|, |theta| < eta,
    P (1 + (max(|theta|, |phi|) - eta) / eta) outside (P = :data:`PROGRESS_PENALTY`)."""
    big = _where(abs(theta) > abs(phi), abs(theta), abs(phi))
    return _where(big < eta_rad, 0.0 * big,
                  PROGRESS_PENALTY * (1.0 + (big - eta_rad) / eta_rad))


def heading_reward(x: Any, u: Any = None, eta_rad: float = DEFAULT_ETA_RAD,
                   target_rad: float = 0.0) -> Any:
    """-|wrap(psi - psi*)| inside |phi|, |theta| < eta; the same minus the ``progress``
    barrier P (1 + (max(|theta|, |phi|) - eta) / eta) outside (rad): -|wrap(psi - psi*)| -
    :func:`window_barrier`."""
    psi, theta, phi = x[..., PSI], x[..., THETA], x[..., PHI]
    err = -abs(wrap_angle(psi - target_rad))
    return err - window_barrier(theta, phi, eta_rad)


class HeadingReward:
    """:func:`heading_reward` with a settable target: ``target_rad`` (rad, one value for
    every robot a plan covers: the robots of a flight share one command and one clock) is
    what a heading controller sets before each plan."""

    def __init__(self, eta_rad: float = DEFAULT_ETA_RAD, target_rad: float = 0.0) -> None:
        self.eta_rad = float(eta_rad)
        self.target_rad = float(target_rad)
        self.target_rate_rad_s = 0.0
        """d psi* / dt (rad/s) at the target, for controllers that feed it forward (the
        reward itself does not use it)."""
        self.__name__ = "heading"

    def __call__(self, x: Any, u: Any = None) -> Any:
        return heading_reward(x, u, self.eta_rad, self.target_rad)

    def __repr__(self) -> str:
        return (f"HeadingReward(eta {math.degrees(self.eta_rad):g} deg, target "
                f"{math.degrees(self.target_rad):g} deg)")


def yaw_reward(x: Any, u: Any = None) -> Any:
    """|psi|."""
    return abs(x[..., PSI])


REWARDS: dict[str, Reward] = {"sliding_sq": sliding_sq_reward, "sliding": sliding_mode_reward,
                              "naive": naive_reward, "yaw": yaw_reward,
                              "progress": progress_reward, "heading": heading_reward,
                              "sliding_alive": sliding_alive_reward}
WINDOW_REWARDS = ("sliding_sq", "sliding", "progress", "heading", "sliding_alive")
"""Rewards with an attitude window eta, set by ``NAME@DEG``."""
_WINDOWED: dict[str, Callable[..., Any]] = {k: REWARDS[k] for k in WINDOW_REWARDS}
_CRASHING: dict[str, Callable[..., Any]] = {"sliding_alive": sliding_alive_reward}
CRASH_REWARDS = tuple(_CRASHING)
"""Rewards that read the crash angle (an env passes its own to :func:`get_reward`)."""


def parse_reward(reward: str) -> tuple[str, float | None]:
    """``NAME`` or ``NAME@DEG`` -> (NAME, DEG or None), checked: NAME a key of
    :data:`REWARDS`, ``@DEG`` only for :data:`WINDOW_REWARDS`, 0 < DEG < 90."""
    if not isinstance(reward, str):
        raise ValueError(f"reward must be a name or a callable, got {reward!r}")
    name, at, arg = reward.partition("@")
    if name not in REWARDS:
        raise ValueError(f"unknown reward {reward!r}; choose from {sorted(REWARDS)} (window "
                         f"rewards {list(WINDOW_REWARDS)} also as NAME@DEG)")
    if not at:
        return name, None
    if name not in WINDOW_REWARDS:
        raise ValueError(f"reward {name!r} has no attitude window: NAME@DEG works for "
                         f"{list(WINDOW_REWARDS)}")
    try:
        deg = float(arg)
    except ValueError:
        deg = math.nan
    if not (math.isfinite(deg) and 0 < deg < 90):
        raise ValueError(f"reward {reward!r}: the window must be degrees in (0, 90), got {arg!r}")
    return name, deg


def reward_window_deg(reward: str) -> float | None:
    """The attitude window (deg) of a window reward name (``progress@20`` -> 20, a window
    reward without ``@`` -> the default 10 deg); None for the other rewards."""
    name, deg = parse_reward(reward)
    if name not in WINDOW_REWARDS:
        return None
    return deg if deg is not None else math.degrees(DEFAULT_ETA_RAD)


def get_reward(reward: str | Reward, crash_angle_rad: float | None = None) -> Reward:
    """A reward function by name (a key of :data:`REWARDS`, or ``NAME@DEG`` for a window
    reward of :data:`WINDOW_REWARDS` with window DEG degrees) or the callable itself;
    ``heading`` gives a new :class:`HeadingReward` (target 0) per call. ``crash_angle_rad``
    (rad, ``math.inf``: never crashes) sets the crash angle of :data:`CRASH_REWARDS`
    (default 45 deg); the other rewards ignore it."""
    if callable(reward):
        return reward
    name, deg = parse_reward(reward)
    if name == "heading":  # stateful: a new one per call
        return HeadingReward(DEFAULT_ETA_RAD if deg is None else math.radians(deg))
    if name in CRASH_REWARDS and crash_angle_rad is not None:
        eta = DEFAULT_ETA_RAD if deg is None else math.radians(deg)
        return functools.partial(_CRASHING[name], eta_rad=eta,
                                 crash_angle_rad=float(crash_angle_rad))
    if deg is None:
        return REWARDS[name]
    return functools.partial(_WINDOWED[name], eta_rad=math.radians(deg))


def from_cost(cost: Reward) -> Reward:
    """The reward -c(x, u) of a cost ``cost(x, u)`` to minimise (pytorch_mppi's
    ``running_cost``): the planners maximise rewards, so a cost goes in as
    ``reward=from_cost(cost)``."""
    if not callable(cost):
        raise TypeError(f"cost must be a function c(x, u), got {cost!r}")

    def reward(x: Any, u: Any = None) -> Any:
        return -cost(x, u)

    reward.__name__ = f"minus_{getattr(cost, '__name__', 'cost')}"
    return reward


def angle_jumps(states: Any, limit_rad: float) -> Any:
    """True per flight where any Euler angle changes by more than ``limit_rad`` in one control
    step; ``states`` (R, T + 1, 12) NumPy, NaN after a flight's end (ignored)."""
    import numpy as np

    step = np.abs(np.diff(np.asarray(states)[..., 3:6], axis=-2))
    return np.nan_to_num(step, nan=0.0).max(axis=(-2, -1), initial=0.0) > limit_rad


def crashed(x: Any, limit_rad: float = CRASH_ANGLE_RAD) -> Any:
    """True where |theta| > limit or |phi| > limit (default 45 deg), shape (...)."""
    return (abs(x[..., THETA]) > limit_rad) | (abs(x[..., PHI]) > limit_rad)
