"""Transition datasets with delta-state targets.

A :class:`Transitions` holds n transitions of one robot: states x_t (n, 12), actions u_t
(n, 4) in N, next states x_{t+1} (n, 12). A model learns

    inputs  = [x_t[state_index], u_t]                          (n, len(state_index) + 4)
    targets = x_{t+1}[target_index] - x_t[target_index]        (n, len(target_index))

(delta-state targets, paper Sec. MBRL). ``state_index`` chooses which states the model sees
and ``target_index`` which state changes it predicts (:data:`INPUT_SETS`):

* ``"all"``: all 12 states;
* ``"published"`` (:data:`PUBLISHED_STATES`): [psi, theta, phi, omega_x, omega_y, omega_z],
  the six attitude states the published implementation fed and predicted; position and
  velocity are neither inputs nor targets (a planner holds them fixed);
* ``"attitude"`` (:data:`ATTITUDE_INPUTS`, inputs only): (theta, phi, omega), the smallest
  Markov subset for the attitude and yaw deltas: the equations for psi', theta', phi',
  omega' depend on nothing else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import N_ACTIONS, N_STATES

if TYPE_CHECKING:
    from ionocraft.rollout import Rollout

ALL_INPUTS: tuple[int, ...] = tuple(range(N_STATES))
ATTITUDE_INPUTS: tuple[int, ...] = (4, 5, 9, 10, 11)
PUBLISHED_STATES: tuple[int, ...] = (3, 4, 5, 9, 10, 11)
INPUT_SETS: dict[str, tuple[int, ...]] = {"all": ALL_INPUTS, "attitude": ATTITUDE_INPUTS,
                                          "published": PUBLISHED_STATES}


def input_index(inputs: str | Sequence[int], n_states: int = N_STATES) -> tuple[int, ...]:
    """State indices (of inputs or targets) of a system with ``n_states`` states (default the
    ionocraft's 12): ``"all"``, another name in :data:`INPUT_SETS` (ionocraft states), or
    explicit indices."""
    if isinstance(inputs, str):
        if inputs == "all":
            return tuple(range(n_states))
        try:
            idx = INPUT_SETS[inputs]
        except KeyError:
            raise ValueError(f"unknown input set {inputs!r}; choose from {sorted(INPUT_SETS)}"
                             ) from None
        if n_states != N_STATES:
            raise ValueError(f"input set {inputs!r} names ionocraft states; a system with "
                             f"{n_states} states takes 'all' or explicit indices")
        return idx
    idx = tuple(int(i) for i in inputs)
    if not idx or len(set(idx)) != len(idx) or not all(0 <= i < n_states for i in idx):
        raise ValueError(f"state indices must be distinct values in [0, {n_states}), got {idx}")
    return idx


def _rows(a: ArrayLike, width: int, name: str) -> NDArray[np.float64]:
    """``a`` as (n, width) float64 rows: a 2-D array keeps its width (any system's); other
    shapes are read as rows of ``width`` (the ionocraft's)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 2:
        return arr
    if arr.size % width:
        raise ValueError(f"{name}: expected (n, {width}) rows, got shape {arr.shape}")
    return arr.reshape(-1, width)


@dataclass
class Transitions:
    """n transitions of one robot (float64 NumPy arrays): states (n, D), actions (n, A),
    next states (n, D). 2-D arrays keep their widths, so any system fits (the ionocraft:
    D = 12, A = 4; other shapes are read as rows of those)."""

    states: NDArray[np.float64]
    actions: NDArray[np.float64]
    next_states: NDArray[np.float64]

    def __post_init__(self) -> None:
        self.states = _rows(self.states, N_STATES, "states")
        self.actions = _rows(self.actions, N_ACTIONS, "actions")
        self.next_states = _rows(self.next_states, self.states.shape[1], "next_states")
        n = self.states.shape[0]
        if self.actions.shape[0] != n or self.next_states.shape[0] != n:
            raise ValueError("states, actions and next_states must have the same length")
        if self.next_states.shape[1] != self.states.shape[1]:
            raise ValueError(f"next_states have {self.next_states.shape[1]} columns, states "
                             f"{self.states.shape[1]}")

    @property
    def state_dim(self) -> int:
        return int(self.states.shape[1])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[1])

    @classmethod
    def empty(cls, state_dim: int = N_STATES, action_dim: int = N_ACTIONS) -> Transitions:
        return cls(np.zeros((0, state_dim)), np.zeros((0, action_dim)),
                   np.zeros((0, state_dim)))

    @classmethod
    def from_flight(cls, states: NDArray[np.float64], actions: NDArray[np.float64]) -> (
        Transitions
    ):
        """From one flight: states (T + 1, 12), actions (T, 4)."""
        states = np.asarray(states, dtype=np.float64)
        return cls(states[:-1], actions, states[1:])

    @classmethod
    def from_rollout(cls, flights: Rollout, r: int, drop_final: bool = False) -> Transitions:
        """Robot ``r``'s finite transitions in a :class:`~ionocraft.rollout.Rollout` (its
        valid steps); ``drop_final``: without the flight's last one (the published pipeline
        drops it)."""
        n = int(flights.valid_steps()[r])
        if drop_final and n > 0:
            n -= 1
        return cls.from_flight(flights.states[r, : n + 1], flights.actions[r, :n])

    def __len__(self) -> int:
        return int(self.states.shape[0])

    @staticmethod
    def concat(parts: Sequence[Transitions]) -> Transitions:
        if not parts:
            return Transitions.empty()
        if len({(p.state_dim, p.action_dim) for p in parts}) > 1:
            raise ValueError("transitions of different state / action widths: "
                             f"{sorted({(p.state_dim, p.action_dim) for p in parts})}")
        return Transitions(np.concatenate([p.states for p in parts]),
                           np.concatenate([p.actions for p in parts]),
                           np.concatenate([p.next_states for p in parts]))

    def inputs(self, state_index: Sequence[int] | None = None) -> NDArray[np.float64]:
        """(n, len(state_index) + A): the model's input rows (default: every state)."""
        idx = range(self.state_dim) if state_index is None else state_index
        return make_inputs(self.states, self.actions, idx)

    def targets(self, target_index: Sequence[int] | None = None) -> NDArray[np.float64]:
        """(n, len(target_index)): delta-state targets x_{t+1} - x_t of those states
        (default: every state)."""
        idx = list(range(self.state_dim) if target_index is None else target_index)
        return self.next_states[:, idx] - self.states[:, idx]

    def split_oldest(self, holdout: float) -> tuple[Transitions, Transitions]:
        """(oldest rows, newest rows): the newest ``round(holdout * n)`` rows held out, no
        shuffling (the published train/test split; rows are in the order they were flown)."""
        if not 0.0 <= holdout < 1.0:
            raise ValueError(f"holdout must lie in [0, 1), got {holdout!r}")
        n_test = int(round(holdout * len(self)))
        k = len(self) - n_test
        return (Transitions(self.states[:k], self.actions[:k], self.next_states[:k]),
                Transitions(self.states[k:], self.actions[k:], self.next_states[k:]))

    def to_arrays(self, prefix: str = "") -> dict[str, NDArray[np.float64]]:
        return {f"{prefix}states": self.states, f"{prefix}actions": self.actions,
                f"{prefix}next_states": self.next_states}


def make_inputs(states: NDArray[np.float64], actions: NDArray[np.float64],
                state_index: Sequence[int] = ALL_INPUTS) -> NDArray[np.float64]:
    return np.concatenate([states[..., list(state_index)], actions], axis=-1)
