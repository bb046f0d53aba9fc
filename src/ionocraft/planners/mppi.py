"""Model-predictive path integral control (MPPI), warm-started and bounded.

Per robot and control step, around a nominal sequence U (H, 4):

1. draw N perturbations eps ~ N(0, sigma^2) (sigma = ``noise_std`` x range), candidates
   u = clip(U + eps, low, high) (bounded);
2. returns R_n from the model; weights w_n = softmax(R_n / lambda'), where
   lambda' = ``temperature`` x (max R - min R) when ``normalize`` (scale-free), else
   ``temperature``;
3. U <- sum_n w_n u_n (a convex combination of bounded sequences, so bounded too);

``iterations`` times; apply U[0] and shift U by one step for the next control step (warm
start, last step at the middle of the range).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from numpy.typing import ArrayLike

from ionocraft.planners._base import SamplingPlanner
from ionocraft.rewards import Reward


class MPPI(SamplingPlanner):
    """See the module docstring; other arguments as :class:`SamplingPlanner`."""

    def __init__(self, model: Any, reward: str | Reward = "sliding", *, horizon: int = 5,
                 n_candidates: int = 500, iterations: int = 1, noise_std: float = 0.3,
                 temperature: float = 0.1, normalize: bool = True, low: ArrayLike = 0.0,
                 high: ArrayLike = 0.75e-3, warm_start: bool = True,
                 rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        super().__init__(model, reward, horizon=horizon, n_candidates=n_candidates, low=low,
                         high=high, rng=rng, device=device)
        if int(iterations) < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        if not noise_std > 0 or not temperature > 0:
            raise ValueError("noise_std and temperature must be > 0")
        self.iterations = int(iterations)
        self.noise_std, self.temperature = float(noise_std), float(temperature)
        self.normalize, self.warm_start = bool(normalize), bool(warm_start)

    def optimise(self, x: torch.Tensor, idx: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        u_nom = init
        sigma = self.noise_std * (self.high - self.low)
        for _ in range(self.iterations):
            eps = self._randn(idx, (self.n_candidates, self.horizon, self.action_dim))
            cand = torch.clamp(u_nom[:, None] + sigma * eps, self.low, self.high)
            ret = self._evaluate(x, cand, idx)
            finite = torch.isfinite(ret)
            floor = torch.where(finite, ret, torch.full_like(ret, torch.inf)).min(1, True).values
            ret = torch.where(finite, ret, torch.nan_to_num(floor, posinf=0.0) - 1.0)
            top = ret.max(dim=1, keepdim=True).values
            lam = torch.full_like(top, self.temperature)
            if self.normalize:
                spread = top - ret.min(dim=1, keepdim=True).values
                lam = self.temperature * torch.clamp(spread, min=1e-12)
            w = torch.softmax((ret - top) / lam, dim=1)
            u_nom = (w[:, :, None, None] * cand).sum(dim=1)
        return u_nom[:, 0], u_nom
