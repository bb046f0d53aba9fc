"""The student as a controller, and the DAgger mixture that collects teacher labels.

Both follow the :class:`ionocraft.rollout.Policy` protocol (``act(states (k, 12), index (k,))
-> forces (k, 4)`` for the robots still flying), so they fly through the one rollout engine.

The student's memory of its last k applied actions (:class:`ActionMemory`) holds what was
*applied*: under the mixture that is the teacher's action on the steps the teacher flew.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.distill.student import StudentPolicy, observe
from ionocraft.mbrl.controllers import Controller
from ionocraft.params import N_ACTIONS


class ActionMemory:
    """Per robot, the last k applied actions in the normalised scale, newest first
    ((R, k, 4)); the hover action before the first step. ``heading``: observations carry the
    heading error (:func:`~ionocraft.distill.student.observe`)."""

    def __init__(self, n_robots: int, k: int, hover_action: NDArray[np.float64],
                 heading: bool = False) -> None:
        self.k = int(k)
        self.heading = bool(heading)
        self.hover = np.asarray(hover_action, dtype=float).reshape(N_ACTIONS)
        self.past = np.repeat(np.repeat(self.hover[None, None], max(self.k, 0), 1),
                              int(n_robots), 0)

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        rows = slice(None) if index is None else np.asarray(index, dtype=np.int64)
        self.past[rows] = self.hover

    def observe(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return observe(states, self.past[index] if self.k else None, self.heading)

    def push(self, index: NDArray[np.int64], actions: NDArray[np.float64]) -> None:
        if self.k:
            self.past[index, 1:] = self.past[index, :-1]
            self.past[index, 0] = actions


class StudentController(Controller):
    """A :class:`~ionocraft.distill.student.StudentPolicy` flying R robots.

    Per step and robot: observation (module :mod:`~ionocraft.distill.student`) -> forces;
    the applied action goes into the robot's memory.
    """

    def __init__(self, policy: StudentPolicy, n_robots: int, hover_force_N: float,
                 name: str = "student") -> None:
        self.policy = policy
        self.memory = ActionMemory(n_robots, policy.last_actions,
                                   policy.hover_action(hover_force_N), policy.heading_input)
        self.name = name

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.memory.reset(index)

    def propose(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        """The student's forces (k, 4) N, without remembering them."""
        return self.policy.forces(self.memory.observe(states, index))

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        forces = self.propose(states, index)
        self.memory.push(index, self.policy.scale.to_actions(forces))
        return forces


class MixedController(Controller):
    r"""DAgger's mixture pi_i = beta_i pi* + (1 - beta_i) pi_hat_i (Ross et al. 2011):

    every step the teacher pi* labels the state the robot is in; the teacher's action is
    applied with probability beta (one uniform draw per robot and step from the robot's own
    generator), else the student's. ``student=None`` (or beta = 1): the teacher flies alone
    (behavioural cloning's data).

    After a flight :meth:`dataset` gives the (observation, normalised teacher action) pairs
    of every step flown, with the robot each came from. The teacher learns what was applied
    where it needs it (a controller with ``applied(forces, index)``, e.g. the tracking
    planner's in-flight inertia estimate).
    """

    def __init__(self, teacher: Controller, student: StudentController | None, beta: float,
                 memory: ActionMemory, scale: Any,
                 rngs: Sequence[np.random.Generator]) -> None:
        if not 0.0 <= float(beta) <= 1.0:
            raise ValueError(f"beta must be in [0, 1], got {beta}")
        self.teacher, self.student, self.beta = teacher, student, float(beta)
        self.memory, self.scale, self.rngs = memory, scale, list(rngs)
        self.name = "dagger_mixture"
        self._obs: list[NDArray[np.float64]] = []
        self._labels: list[NDArray[np.float64]] = []
        self._robots: list[NDArray[np.int64]] = []
        self.teacher_steps = 0
        self.steps = 0

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.teacher.reset(index)
        self.memory.reset(index)
        if self.student is not None:
            self.student.memory = self.memory

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        obs = self.memory.observe(states, index)
        label = np.asarray(self.teacher.act(states, index), dtype=float)
        applied = label
        if self.student is not None and self.beta < 1.0:
            draws = np.array([self.rngs[int(r)].random() for r in index])
            use_teacher = draws < self.beta
            applied = np.where(use_teacher[:, None], label,
                               self.student.policy.forces(obs))
            self.teacher_steps += int(use_teacher.sum())
        else:
            self.teacher_steps += len(index)
        self.steps += len(index)
        hook = _applied_hook(self.teacher)
        if hook is not None:
            hook(applied, index)
        self.memory.push(index, self.scale.to_actions(applied))
        self._obs.append(obs)
        self._labels.append(self.scale.to_actions(label))
        self._robots.append(np.asarray(index, dtype=np.int64).copy())
        return applied

    def dataset(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """(observations (n, n_obs), teacher actions (n, 4) in [-1, 1], robot (n,))."""
        if not self._obs:
            n = 5 + int(self.memory.heading) + N_ACTIONS * self.memory.k
            return np.zeros((0, n)), np.zeros((0, N_ACTIONS)), np.zeros(0, dtype=np.int64)
        return (np.concatenate(self._obs), np.concatenate(self._labels),
                np.concatenate(self._robots))

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        return self.teacher.flight_record()


def _applied_hook(ctrl: Any) -> Any:
    """The ``applied(forces, index)`` of a controller or of the planner or controller it
    wraps (``PlannerController.planner``, ``SubsetController.ctrl``), else None; a subset's
    local indices are mapped to its members."""
    hook = getattr(ctrl, "applied", None)
    if callable(hook):
        return hook
    inner = getattr(ctrl, "planner", None)
    if inner is not None and callable(getattr(inner, "applied", None)):
        return inner.applied
    sub = getattr(ctrl, "ctrl", None)
    members = getattr(ctrl, "members", None)
    if sub is not None and members is not None:
        h = _applied_hook(sub)
        if h is not None:
            return lambda forces, index: h(forces, members[np.asarray(index, dtype=np.int64)])
    return None
