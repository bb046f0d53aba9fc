"""Controllers that the MBRL flights use: ``act(states (k, 12), index (k,)) -> forces
(k, 4)`` for the k robots still flying (the :class:`ionocraft.rollout.Policy` protocol)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import torch
from numpy.typing import NDArray

from ionocraft.mbrl.config import SAMPLE_FREE, MBRLConfig
from ionocraft.params import N_ACTIONS, N_STATES
from ionocraft.planners import CEM, MPPI, ConstrainedShooting, RandomShooting


class Controller:
    """``act(states (k, 12), index (k,)) -> forces (k, 4)`` for the k robots still flying."""

    name = "controller"

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        pass

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        raise NotImplementedError

    def choices(self) -> NDArray[np.int64] | None:
        """Index of the primitive chosen at the last step (constrained planner), else None."""
        return None

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        """Per robot, what the controller measured or flew with in the flight just flown,
        for the trial records (name -> (R,) values); empty for most controllers."""
        return {}


class RandomController(Controller):
    """Each thruster U(low, high) every step, from each robot's own generator."""

    name = "random"

    def __init__(self, low: float, high: float, rngs: Sequence[np.random.Generator]) -> None:
        self.low, self.high, self.rngs = low, high, list(rngs)

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.stack([self.rngs[int(r)].uniform(self.low, self.high, N_ACTIONS)
                         for r in index]) if len(index) else np.zeros((0, N_ACTIONS))


class ConstantController(Controller):
    """The same forces for every robot and step (hover: m g / 4 per thruster)."""

    def __init__(self, forces: Sequence[float], name: str = "hover") -> None:
        self.forces = np.asarray(forces, dtype=float).reshape(N_ACTIONS)
        self.name = name

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.repeat(self.forces[None], len(index), axis=0)


class SubsetController(Controller):
    """Flies some of a controller's robots: local robot i is robot ``members[i]`` of ``ctrl``
    (re-flown flights plan with the full run's model and generators)."""

    def __init__(self, ctrl: Controller,
                 members: Sequence[int] | NDArray[np.integer[Any]]) -> None:
        self.ctrl = ctrl
        self.members = np.asarray(members, dtype=np.int64)
        self.name = ctrl.name

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.ctrl.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return self.ctrl.act(states, self.members[np.asarray(index, dtype=np.int64)])

    def choices(self) -> NDArray[np.int64] | None:
        return self.ctrl.choices()

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        return {k: np.asarray(v)[self.members] for k, v in self.ctrl.flight_record().items()}


class PlannerController(Controller):
    """A planner of :mod:`ionocraft.planners` as a controller."""

    name = "mpc"

    def __init__(self, planner: Any) -> None:
        self.planner = planner

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.planner.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.asarray(self.planner.plan(states, index), dtype=float)

    def choices(self) -> NDArray[np.int64] | None:
        return getattr(self.planner, "last_choice", None)

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        record = getattr(self.planner, "flight_record", None)
        return dict(record()) if callable(record) else {}


class SteppedFeedbackController(Controller):
    """A controller with ``reset()`` and ``act(states (B, 12)) -> (B, 4)`` that advances one
    control step per call for all robots together (e.g.
    :class:`~ionocraft.control.stabilised.StabilisedLieBracketController`): it is called
    once per step on every robot's last state (a robot that stopped keeps its last one)."""

    def __init__(self, ctrl: Any, n_robots: int, name: str = "stabilised") -> None:
        self.ctrl, self.n_robots, self.name = ctrl, n_robots, name
        self._states = np.zeros((n_robots, N_STATES))

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.ctrl.reset()
        self._states[:] = 0.0

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        idx = np.asarray(index, dtype=np.int64)
        self._states[idx] = states
        return np.asarray(self.ctrl.act(self._states), dtype=float)[idx]


class OpenLoopController(SteppedFeedbackController):
    """An open-loop controller stepped for all robots together (e.g.
    ``LieBracketController``, which ignores the states it is handed)."""

    def __init__(self, ctrl: Any, n_robots: int, name: str = "lie_bracket") -> None:
        super().__init__(ctrl, n_robots, name)


def primitive_set(name: str = "published") -> dict[str, Sequence[float]]:
    """The Lie-bracket primitive set (``ionocraft.control.lie_bracket.PRIMITIVE_SETS``)."""
    from ionocraft.control.lie_bracket import PRIMITIVE_SETS

    try:
        return dict(PRIMITIVE_SETS[name])
    except KeyError:
        raise ValueError(f"unknown primitive set {name!r}; choose from "
                         f"{sorted(PRIMITIVE_SETS)}") from None


def planner_controller(config: MBRLConfig, model: Any,
                       generators: Sequence[torch.Generator]) -> Controller:
    """The configured planner as a controller: a :class:`PlannerController`, or for a
    heading task (``config.heading``) a :class:`~ionocraft.heading.HeadingController`."""
    planner = make_planner(config, model, generators)
    if config.heading is None:
        return PlannerController(planner)
    from ionocraft.heading.controller import HeadingController

    return cast(Controller, HeadingController(planner, config.heading,
                                              config.params.control_dt_s))


def make_planner(config: MBRLConfig, model: Any, generators: Sequence[torch.Generator]) -> Any:
    """The configured planner over ``model`` (learned or true dynamics). The sample-free
    planners (``pattern``, ``tracking``, ``heading_tracking``) get the preset by name: they
    are designed on the nominal robot, not on the ``robot`` table's."""
    pc = config.planner
    lo, hi = config.force_range_N
    common: dict[str, Any] = {"horizon": pc.horizon, "rng": list(generators),
                              "device": config.device if not config.oracle else "cpu"}
    opts = dict(pc.options)
    if pc.name == "random":
        return RandomShooting(model, config.reward, n_candidates=pc.n_candidates, low=lo,
                              high=hi, **common, **opts)
    if pc.name == "constrained":
        return ConstrainedShooting(model, config.reward, primitives=primitive_set(pc.primitives),
                                   n_candidates=pc.n_candidates or None, **common, **opts)
    if pc.name in SAMPLE_FREE:  # pattern, tracking
        return pc.planner_class(pc.name)(model, config.reward, preset=config.preset, low=lo,
                                         high=hi, **common, **opts)
    cls = CEM if pc.name == "cem" else MPPI
    return cls(model, config.reward, n_candidates=pc.n_candidates, low=lo, high=hi, **common,
               **opts)
