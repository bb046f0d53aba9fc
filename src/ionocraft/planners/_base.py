"""Shared machinery of the sampling planners: robot indices, per-robot draws, bounds, warm
start.

:class:`SamplingPlanner` owns everything a sampling planner shares: argument validation, the
robots' generators, the :meth:`~SamplingPlanner.plan` preamble (states, indices, the empty
batch), and the warm-start buffer: a nominal sequence (R, H, 4) per robot that starts at the
middle of the force range, is handed to the optimiser, and after each step is shifted by one
step (the new last step at the middle of the range). A planner implements only
:meth:`~SamplingPlanner.optimise`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import N_ACTIONS, N_STATES
from ionocraft.rewards import Reward, get_reward
from ionocraft.seeding import robot_generators

_generators = robot_generators
"""The robots' generators from ``rng`` (:func:`ionocraft.seeding.robot_generators`)."""


class SamplingPlanner:
    """Base of the sampling planners (not a planner itself).

    Args:
        model: a :class:`~ionocraft.planners.RolloutModel` for ``n_robots`` robots. Its
            ``state_dim`` and ``action_dim`` (D, A), where it has them, size the states and
            actions (any system, e.g. :class:`~ionocraft.models.FunctionDynamics`); without
            them, the ionocraft's 12 and 4.
        reward: name in :data:`ionocraft.rewards.REWARDS` or ``r(x, u)`` on torch tensors (a
            cost to minimise: :func:`ionocraft.rewards.from_cost`).
        horizon: H control steps.
        n_candidates: N sequences evaluated per robot and planning step (per iteration).
        low, high: per-action bounds (scalars or A values; the ionocraft: forces in N).
        rng: an int seed, or one ``torch.Generator`` per robot.
        device: where sampled candidates live.
    """

    def __init__(self, model: Any, reward: str | Reward, *, horizon: int, n_candidates: int,
                 low: ArrayLike, high: ArrayLike, rng: int | Sequence[torch.Generator],
                 device: str | torch.device = "cpu") -> None:
        if not hasattr(model, "returns") or not hasattr(model, "n_robots"):
            raise ValueError("model must provide returns(states, actions, reward, index) "
                             "and n_robots")
        if int(horizon) < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if int(n_candidates) < 1:
            raise ValueError(f"n_candidates must be >= 1, got {n_candidates}")
        self.action_dim = int(getattr(model, "action_dim", N_ACTIONS))
        self.state_dim = int(getattr(model, "state_dim", N_STATES))
        try:
            lo = np.broadcast_to(np.asarray(low, dtype=float), (self.action_dim,)).copy()
            hi = np.broadcast_to(np.asarray(high, dtype=float), (self.action_dim,)).copy()
        except ValueError:
            raise ValueError(f"low and high must be scalars or {self.action_dim} values (the "
                             f"model's actions), got shapes {np.shape(low)}, {np.shape(high)}"
                             ) from None
        if not (np.isfinite(lo).all() and np.isfinite(hi).all() and (hi > lo).all()):
            raise ValueError(f"need finite bounds with high > low, got {low!r}, {high!r}")
        self.model = model
        self.reward: Callable[[Any, Any], Any] = get_reward(reward)
        self.horizon = int(horizon)
        self.n_candidates = int(n_candidates)
        self.n_robots = int(model.n_robots)
        self.device = torch.device(device)
        self.low = torch.as_tensor(lo, dtype=torch.float32)
        self.high = torch.as_tensor(hi, dtype=torch.float32)
        self.generators = _generators(rng, self.n_robots)
        self.last_returns: torch.Tensor | None = None
        self.mid = 0.5 * (self.low + self.high)
        self.warm_start = False
        self.nominal = self.mid.expand(self.n_robots, self.horizon, self.action_dim).clone()

    def _index(self, index: Sequence[int] | None, n: int) -> torch.Tensor:
        if index is None:
            if n != self.n_robots:
                raise ValueError(f"{n} states for {self.n_robots} robots; pass index")
            return torch.arange(self.n_robots)
        idx = torch.as_tensor(np.asarray(index, dtype=np.int64)).reshape(-1)
        if idx.numel() != n:
            raise ValueError(f"index names {idx.numel()} robots but {n} states were given")
        if idx.numel() and (idx.min() < 0 or idx.max() >= self.n_robots):
            raise ValueError(f"robot index out of range [0, {self.n_robots})")
        return idx

    def _states(self, states: ArrayLike) -> torch.Tensor:
        arr = np.asarray(states, dtype=np.float64)
        d = self.state_dim
        if arr.ndim == 1 and arr.size == d:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != d:
            raise ValueError(f"states must be (R', {d}) (one row per robot planned), got shape "
                             f"{arr.shape}")
        x = torch.as_tensor(arr)
        if not torch.isfinite(x).all():
            raise ValueError("states must be finite")
        return x

    def _rand(self, index: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
        """U(0, 1) draws (R', *shape), robot i from its own generator (CPU, float32)."""
        return torch.stack([torch.rand(shape, generator=self.generators[int(i)])
                            for i in index])

    def _randn(self, index: torch.Tensor, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.stack([torch.randn(shape, generator=self.generators[int(i)])
                            for i in index])

    def _randint(self, index: torch.Tensor, high: int, shape: tuple[int, ...]) -> torch.Tensor:
        return torch.stack([torch.randint(high, shape, generator=self.generators[int(i)])
                            for i in index])

    def _evaluate(self, x: torch.Tensor, actions: torch.Tensor, index: torch.Tensor) -> (
        torch.Tensor
    ):
        ret = self.model.returns(x, actions.to(self.device), self.reward, index).float().cpu()
        ret = torch.nan_to_num(ret, nan=-torch.inf)
        self.last_returns = ret
        return ret

    def reset(self, index: Sequence[int] | None = None) -> None:
        """Forget warm starts (all robots, or those in ``index``)."""
        idx = slice(None) if index is None else torch.as_tensor(np.asarray(index, np.int64))
        self.nominal[idx] = self.mid

    def optimise(self, x: torch.Tensor, index: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, torch.Tensor | None]
    ):
        """The planner's optimiser: states x (R', 12), robots ``index`` (R',), the starting
        nominal sequences ``init`` (R', H, 4) -> (actions to apply (R', 4), the sequences to
        shift into the next warm start (R', H, 4), or None)."""
        raise NotImplementedError

    def plan(self, states: ArrayLike, index: Sequence[int] | None = None) -> (
        NDArray[np.float64]
    ):
        """Actions (R', A) for states (R', D) of the robots ``index`` (default all); the
        ionocraft: forces (R', 4) in N for states (R', 12)."""
        x = self._states(states)
        idx = self._index(index, x.shape[0])
        r = idx.numel()
        if r == 0:
            self._empty()
            return np.zeros((0, self.action_dim))
        init = (self.nominal[idx] if self.warm_start
                else self.mid.expand(r, self.horizon, self.action_dim).clone())
        action, seq = self.optimise(x, idx, init)
        if self.warm_start and seq is not None:
            self.nominal[idx] = torch.cat([seq[:, 1:], self.mid.expand(r, 1, self.action_dim)],
                                          1)
        return action.double().numpy()

    def _empty(self) -> None:
        """Hook for planners that record something per plan (called for an empty batch)."""
