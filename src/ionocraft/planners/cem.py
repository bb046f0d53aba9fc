"""Cross-entropy method (CEM) MPC, warm-started and bounded.

Per robot and control step, starting from a Gaussian over action sequences with mean mu
(H, 4) and standard deviation sigma (H, 4):

1. draw N sequences u ~ N(mu, sigma^2), clipped to [low, high] per thruster (bounded);
2. evaluate them with the model; keep the K best (elites);
3. mu <- (1 - alpha) mean(elites) + alpha mu,  sigma <- (1 - alpha) std(elites) + alpha sigma;

``iterations`` times, then apply mu[0] (``action="mean"``) or the best sequence seen
(``action="best"``). Warm start: next step's mu is this mu shifted by one step (last step at
the middle of the range); sigma restarts at ``init_std`` times the range each step.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from numpy.typing import ArrayLike

from ionocraft.planners._base import SamplingPlanner
from ionocraft.rewards import Reward


class CEM(SamplingPlanner):
    """See the module docstring; other arguments as :class:`SamplingPlanner`.

    Args:
        iterations: refinement rounds per control step (N candidates each).
        n_elites: K.
        alpha: smoothing of mu and sigma towards their previous values, in [0, 1).
        init_std: initial sigma as a fraction of (high - low).
        action: ``"mean"`` (mu[0]) or ``"best"`` (first action of the best sample).
        warm_start: shift the last mean into the next step.
    """

    def __init__(self, model: Any, reward: str | Reward = "sliding", *, horizon: int = 5,
                 n_candidates: int = 100, iterations: int = 5, n_elites: int = 10,
                 alpha: float = 0.1, init_std: float = 0.5, low: ArrayLike = 0.0,
                 high: ArrayLike = 0.75e-3, action: str = "mean", warm_start: bool = True,
                 rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        super().__init__(model, reward, horizon=horizon, n_candidates=n_candidates, low=low,
                         high=high, rng=rng, device=device)
        if int(iterations) < 1:
            raise ValueError(f"iterations must be >= 1, got {iterations}")
        if not 1 <= int(n_elites) <= self.n_candidates:
            raise ValueError(f"n_elites must be in [1, n_candidates={self.n_candidates}]")
        if not 0 <= alpha < 1:
            raise ValueError(f"alpha must be in [0, 1), got {alpha}")
        if not init_std > 0:
            raise ValueError(f"init_std must be > 0, got {init_std}")
        if action not in ("mean", "best"):
            raise ValueError(f"action must be 'mean' or 'best', got {action!r}")
        self.iterations, self.n_elites = int(iterations), int(n_elites)
        self.alpha, self.init_std, self.action = float(alpha), float(init_std), action
        self.warm_start = bool(warm_start)

    def optimise(self, x: torch.Tensor, idx: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        r = idx.numel()
        mu = init
        sigma = (self.init_std * (self.high - self.low)).expand(
            r, self.horizon, self.action_dim).clone()
        best_ret = torch.full((r,), -torch.inf)
        best_seq = mu.clone()
        rows = torch.arange(r)
        for _ in range(self.iterations):
            eps = self._randn(idx, (self.n_candidates, self.horizon, self.action_dim))
            cand = torch.clamp(mu[:, None] + sigma[:, None] * eps, self.low, self.high)
            ret = self._evaluate(x, cand, idx)
            top = ret.topk(self.n_elites, dim=1).indices
            elites = cand[rows[:, None], top]  # (R', K, H, 4)
            mu = (1 - self.alpha) * elites.mean(dim=1) + self.alpha * mu
            sigma = (1 - self.alpha) * elites.std(dim=1, unbiased=False) + self.alpha * sigma
            improved = ret[rows, top[:, 0]] > best_ret
            best_ret = torch.where(improved, ret[rows, top[:, 0]], best_ret)
            best_seq[improved] = cand[rows, top[:, 0]][improved]
        out = mu[:, 0] if self.action == "mean" else best_seq[:, 0]
        return out, mu
