"""Shooting over one periodic force pattern: every phase, several amplitudes.

The candidates are not random: they are the periodic pattern that attains the yaw limit of a
window (:func:`ionocraft.control.yaw_limit.yaw_limit`, one period of P control steps),
started at each of its P phases and with its differential thrust scaled by each of the
``scales``, H steps long. For thruster pairs A = (1, 3), B = (2, 4) with pair means
m_A = (F_1 + F_3) / 2 (N) at pattern step j, a candidate of phase k and scale s is

    F_i(t) = clip(m_pair(i) + s (F_i[(k + t) mod P] - m_pair(i)), low, high),  t = 0..H-1

so s scales the roll/pitch torques (and, at a fixed period, the loop's amplitude) and leaves
the collective alone. The model (learned, or the true simulator for the oracle) scores the
P x len(scales) candidates with the reward, the best one's first step is applied, and the
search is repeated at the next step: the planner picks the pattern's phase and amplitude
that its model predicts best from the state it is in -- a periodic-pattern prior with model
feedback. Deterministic: no random draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike

from ionocraft.params import N_ACTIONS
from ionocraft.planners._base import SamplingPlanner
from ionocraft.rewards import Reward

DEFAULT_SCALES = (0.25, 0.5, 0.75, 1.0, 1.25)


@lru_cache(maxsize=16)
def limit_pattern(preset: str, window_deg: float, collective: str,
                  force_range: tuple[float, float] | None = None) -> np.ndarray:
    """One period (P, 4) N of the yaw-limit pattern of ``window_deg`` (window at every
    substep, one optimiser start; cached per process)."""
    from ionocraft.control.yaw_limit import yaw_limit

    r = yaw_limit(preset, window_deg, collective, starts=1,
                  force_range=force_range if force_range is not None else "planner")
    return r.pattern.period_N.copy()


class PatternShooting(SamplingPlanner):
    """Shooting over the phases and amplitudes of one periodic pattern.

    Args:
        model, reward, horizon, low, high, rng, device: as :class:`SamplingPlanner`.
        pattern: one period (P, 4) of forces in N; None: the yaw-limit pattern of
            ``window_deg`` and ``collective`` for ``preset`` (:func:`limit_pattern`).
        scales: differential-thrust scales s > 0 tried at every phase.
        window_deg, collective, preset: which limit pattern (with ``pattern=None``),
            found on the preset's nominal robot (an MBRL run's ``robot`` table does not
            reach it).
    """

    def __init__(self, model: Any, reward: str | Reward = "progress@20", *,
                 pattern: ArrayLike | None = None, horizon: int = 10,
                 scales: Sequence[float] = DEFAULT_SCALES, window_deg: float = 20.0,
                 collective: str = "free", preset: str = "paper", low: ArrayLike = 0.0,
                 high: ArrayLike = 0.75e-3, rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        sc = np.asarray(list(scales), dtype=float).reshape(-1)
        if sc.size < 1 or not (np.isfinite(sc).all() and (sc > 0).all()):
            raise ValueError(f"scales must be a non-empty list of positive numbers, got "
                             f"{list(scales)}")
        if pattern is None:
            lo_hi = (float(np.min(low)), float(np.max(high)))
            pattern = limit_pattern(preset, float(window_deg), collective, lo_hi)
        pat = np.asarray(pattern, dtype=float)
        if pat.ndim != 2 or pat.shape[1] != N_ACTIONS or pat.shape[0] < 1:
            raise ValueError(f"pattern must be (P >= 1, 4) forces in N, got shape {pat.shape}")
        if not np.isfinite(pat).all():
            raise ValueError("pattern forces must be finite")
        super().__init__(model, reward, horizon=horizon, n_candidates=len(pat) * sc.size,
                         low=low, high=high, rng=rng, device=device)
        self.pattern = torch.as_tensor(pat, dtype=torch.float32)
        self.scales = torch.as_tensor(sc, dtype=torch.float32)
        self.candidates = self._build()
        self.last_phase = np.zeros(0, np.int64)   # chosen phase k of each planned robot
        self.last_scale = np.zeros(0)              # and its scale s

    def _build(self) -> torch.Tensor:
        """(N = P x S, H, 4): phase-major, scale-minor."""
        p, h = self.pattern.shape[0], self.horizon
        steps = (torch.arange(p)[:, None] + torch.arange(h)[None]) % p   # (P, H)
        f = self.pattern[steps]                                           # (P, H, 4)
        mean = torch.stack([(f[..., 0] + f[..., 2]) / 2, (f[..., 1] + f[..., 3]) / 2,
                            (f[..., 0] + f[..., 2]) / 2, (f[..., 1] + f[..., 3]) / 2], -1)
        s = self.scales[None, :, None, None]
        cand = mean[:, None] + s * (f - mean)[:, None]                     # (P, S, H, 4)
        cand = torch.maximum(torch.minimum(cand, self.high), self.low)
        return cand.reshape(-1, h, N_ACTIONS)

    def _empty(self) -> None:
        self.last_phase, self.last_scale = np.zeros(0, np.int64), np.zeros(0)

    def optimise(self, x: torch.Tensor, index: torch.Tensor, init: torch.Tensor) -> (
        tuple[torch.Tensor, None]
    ):
        cand = self.candidates[None].expand(index.numel(), -1, -1, -1)
        ret = self._evaluate(x, cand, index)
        best = ret.argmax(dim=1)
        n_s = self.scales.numel()
        self.last_phase = (best // n_s).numpy().astype(np.int64)
        self.last_scale = self.scales[best % n_s].double().numpy()
        return self.candidates[best, 0], None
