"""Constrained shooting over a discrete set of action primitives (paper Sec. "Learning to
Mimic the Lie bracket").

The action space is a finite set of P primitives, e.g. the Lie-bracket actions and
equilibrium ``[u+pitch, u+roll, u-pitch, u-roll, u_equil]`` (take them from
``ionocraft.control.lie_bracket.PRIMITIVE_SETS``). Per robot and step: N sequences of H
primitive indices, each index uniform over the P primitives (or, with ``n_candidates=None``,
all P^H sequences), argmax of the summed predicted reward, first primitive applied.
``last_choice`` holds the chosen primitive index of each planned robot.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import N_ACTIONS
from ionocraft.planners._base import SamplingPlanner
from ionocraft.rewards import Reward

MAX_EXHAUSTIVE = 200_000


class ConstrainedShooting(SamplingPlanner):
    """Shooting over primitive sequences.

    Args:
        model, reward, horizon, rng, device: as :class:`SamplingPlanner`.
        primitives: (P, 4) forces in N, P >= 1; or a dict name -> 4 forces (its order kept,
            names in ``names``).
        n_candidates: N sampled sequences, or None for every one of the P^H sequences.
    """

    def __init__(self, model: Any, reward: str | Reward = "sliding", *,
                 primitives: ArrayLike | dict[str, Sequence[float]], horizon: int = 5,
                 n_candidates: int | None = 500, rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        if isinstance(primitives, dict):
            self.names: list[str] = list(primitives)
            prim = np.asarray([primitives[k] for k in self.names], dtype=float)
        else:
            prim = np.asarray(primitives, dtype=float)
            self.names = [str(i) for i in range(len(prim))]
        if prim.ndim != 2 or prim.shape[1] != N_ACTIONS or prim.shape[0] < 1:
            raise ValueError(f"primitives must be (P >= 1, 4) forces, got shape {prim.shape}")
        if not np.isfinite(prim).all() or (prim < 0).any():
            raise ValueError("primitive forces must be finite and >= 0")
        self.exhaustive = n_candidates is None
        p = prim.shape[0]
        if n_candidates is None:  # self.exhaustive, spelled so that mypy narrows
            if p ** horizon > MAX_EXHAUSTIVE:
                raise ValueError(f"{p}^{horizon} sequences is too many to enumerate; "
                                 "give n_candidates")
            n_candidates = p ** horizon
        super().__init__(model, reward, horizon=horizon, n_candidates=int(n_candidates),
                         low=prim.min(0), high=prim.max(0) + 1e-12, rng=rng, device=device)
        self.primitives = torch.as_tensor(prim, dtype=torch.float32)
        self._all = (torch.tensor(list(itertools.product(range(p), repeat=horizon)))
                     if self.exhaustive else None)
        self.last_choice: NDArray[np.int64] = np.zeros(0, dtype=np.int64)

    def _empty(self) -> None:
        self.last_choice = np.zeros(0, dtype=np.int64)

    def optimise(self, x: torch.Tensor, index: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, None]
    ):
        if self._all is not None:
            seq = self._all[None].expand(index.numel(), -1, -1)
        else:
            seq = self._randint(index, self.primitives.shape[0],
                                (self.n_candidates, self.horizon))
        cand = self.primitives[seq]  # (R', N, H, 4)
        ret = self._evaluate(x, cand, index)
        best = ret.argmax(dim=1)
        choice = seq[torch.arange(index.numel()), best, 0]
        self.last_choice = choice.numpy().astype(np.int64)
        return self.primitives[choice], None
