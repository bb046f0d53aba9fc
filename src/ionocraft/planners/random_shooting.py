"""Random shooting (paper eq. mpc): the published MBRL planner.

Per robot and control step: draw N action sequences of H steps, every thruster force
independently U(low, high) (``paper`` preset: N = 500, H = 5, U(0, 0.75 mN) per thruster,
``params.planner_force_range_N``), predict each with the model, and apply the first action of
the sequence with the largest summed predicted reward

    u* = argmax_{u_{t:t+H}} sum_{i=1}^{H} r(x_hat_{t+i}, u_{t+i-1}).

Re-plans from scratch every control step (no warm start).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from numpy.typing import ArrayLike

from ionocraft.planners._base import SamplingPlanner
from ionocraft.rewards import Reward


class RandomShooting(SamplingPlanner):
    """Uniform random shooting; see the module docstring and :class:`SamplingPlanner`."""

    def __init__(self, model: Any, reward: str | Reward = "sliding", *, horizon: int = 5,
                 n_candidates: int = 500, low: ArrayLike = 0.0, high: ArrayLike = 0.75e-3,
                 rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        super().__init__(model, reward, horizon=horizon, n_candidates=n_candidates, low=low,
                         high=high, rng=rng, device=device)

    def sample(self, index: torch.Tensor) -> torch.Tensor:
        """Candidates (R', N, H, 4) in N."""
        u = self._rand(index, (self.n_candidates, self.horizon, self.action_dim))
        return self.low + (self.high - self.low) * u

    def optimise(self, x: torch.Tensor, index: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, None]
    ):
        cand = self.sample(index)
        ret = self._evaluate(x, cand, index)
        best = ret.argmax(dim=1)
        return cand[torch.arange(index.numel()), best, 0], None
