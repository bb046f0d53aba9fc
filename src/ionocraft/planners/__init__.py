"""Sampling MPC planners behind one small interface, batched over robots.

Every planner implements :class:`Planner`: ``plan(states (R', 12), index) -> actions (R', 4)``
(thruster forces in N) for R' of its R robots at once (``index`` says which; default all), and
``reset()`` between flights. Candidates for all R' robots are evaluated together by a
:class:`RolloutModel` -- a learned model (:class:`ionocraft.models.LearnedDynamics`) or the
true simulator (:class:`~ionocraft.models.oracle.TrueDynamics`) -- in one batched rollout.

Randomness: one ``torch.Generator`` per robot, so robot r's plans do not depend on which other
robots are planned with it (batched planning == per-robot planning).

Modules: :mod:`~.random_shooting` (paper), :mod:`~.constrained` (discrete primitives, paper's
mimic experiment), :mod:`~.cem`, :mod:`~.mppi`, :mod:`~.pattern` (the yaw-limit pattern at
every phase and amplitude). :data:`PLANNERS` also names the controller
:class:`~ionocraft.control.tracking.PatternTracking` (no sampling: the limit pattern tracked by
PD, each robot's torque gains identified from its model) and its heading variant
:class:`~ionocraft.control.heading_tracking.HeadingTracking` (the loop's direction and size
set by the heading error), which plan through the same interface. The rollout models live
in :mod:`ionocraft.models`: the learned ones,
:mod:`~ionocraft.models.oracle` (true-dynamics rollouts) and :mod:`~ionocraft.models.function`
(your own system's dynamics function as a model: random shooting, CEM and MPPI take their
state and action sizes from the model, so they plan for any system).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.seeding import make_generators


@runtime_checkable
class RolloutModel(Protocol):
    """Evaluates candidate action sequences for some of R robots."""

    n_robots: int

    def returns(self, states: torch.Tensor, actions: torch.Tensor,
                reward: Callable[[Any, Any], Any],
                index: torch.Tensor | Sequence[int] | None = None) -> torch.Tensor:
        """states (R', 12), actions (R', N, H, 4) N -> summed predicted reward (R', N)."""
        ...


@runtime_checkable
class Planner(Protocol):
    """``plan(states (R', 12), index) -> forces (R', 4)``; ``reset()`` before a flight."""

    n_robots: int

    def reset(self, index: Sequence[int] | None = None) -> None: ...

    def plan(self, states: ArrayLike, index: Sequence[int] | None = None) -> (
        NDArray[np.float64]
    ): ...


from ionocraft.control.heading_tracking import HeadingTracking  # noqa: E402
from ionocraft.control.tracking import PatternTracking  # noqa: E402
from ionocraft.planners.cem import CEM  # noqa: E402
from ionocraft.planners.constrained import ConstrainedShooting  # noqa: E402
from ionocraft.planners.mppi import MPPI  # noqa: E402
from ionocraft.planners.pattern import PatternShooting  # noqa: E402
from ionocraft.planners.random_shooting import RandomShooting  # noqa: E402

PLANNERS: dict[str, type] = {"random": RandomShooting, "constrained": ConstrainedShooting,
                             "cem": CEM, "mppi": MPPI, "pattern": PatternShooting,
                             "tracking": PatternTracking,
                             "heading_tracking": HeadingTracking}

__all__ = ["CEM", "MPPI", "PLANNERS", "ConstrainedShooting", "HeadingTracking",
           "PatternShooting",
           "PatternTracking", "Planner", "RandomShooting", "RolloutModel", "make_generators"]
