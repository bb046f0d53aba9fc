"""Per-feature affine scaling, batched over a leading model (member) axis.

``z = (x - mean) / std`` with one (mean, std) pair per model and feature: ``mean`` and ``std``
have shape (M, D). Data passed through has shape (M, ..., D). Two ways to fit a feature
(:data:`SCALINGS`), chosen per feature:

* ``standard``: mean and standard deviation of the data (z has mean 0, std 1);
* ``minmax``: centre (max + min) / 2 and half-range (max - min) / 2, so the data's range maps
  onto [-1, 1] (scikit-learn's ``MinMaxScaler(feature_range=(-1, 1))``).

A feature with (near) zero spread gets ``std = 1`` so that it passes through shifted but
unscaled. Both are the same affine map, so planners fold either into the network's weights.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike


class Normalizer:
    """Affine standardisation ``z = (x - mean) / std``; ``mean``, ``std``: (M, D) tensors."""

    MIN_STD = 1e-8
    SCALINGS = ("standard", "minmax")

    def __init__(self, mean: ArrayLike | torch.Tensor, std: ArrayLike | torch.Tensor) -> None:
        mean_t = torch.as_tensor(np.asarray(mean, dtype=np.float64)
                                 if not isinstance(mean, torch.Tensor) else mean)
        std_t = torch.as_tensor(np.asarray(std, dtype=np.float64)
                                if not isinstance(std, torch.Tensor) else std)
        if mean_t.ndim == 1:
            mean_t = mean_t[None]
        if std_t.ndim == 1:
            std_t = std_t[None]
        if mean_t.shape != std_t.shape or mean_t.ndim != 2:
            raise ValueError(f"mean and std must both be (M, D); got {tuple(mean_t.shape)} "
                             f"and {tuple(std_t.shape)}")
        if not (torch.isfinite(mean_t).all() and torch.isfinite(std_t).all()):
            raise ValueError("normaliser statistics must be finite")
        if (std_t <= 0).any():
            raise ValueError("normaliser std must be positive")
        self.mean = mean_t.double()
        self.std = std_t.double()
        # keyed by (dtype, device, model index or None)
        self._cache: dict[tuple[torch.dtype, torch.device, tuple[Any, ...] | None],
                          tuple[torch.Tensor, torch.Tensor]] = {}

    @classmethod
    def fit(cls, data: Sequence[ArrayLike],
            scaling: str | Sequence[str] = "standard") -> Normalizer:
        """Statistics of each model's own data: ``data[m]`` has shape (n_m, D), n_m >= 1.

        ``scaling``: ``"standard"`` or ``"minmax"`` for every feature, or one name per feature.
        """
        means, stds = [], []
        kinds: list[str] | None = None
        for m, d in enumerate(data):
            a = np.asarray(d, dtype=np.float64)
            if a.ndim != 2 or a.shape[0] < 1:
                raise ValueError(f"data[{m}] must be (n >= 1, D), got shape {a.shape}")
            if kinds is None:
                kinds = ([scaling] * a.shape[1] if isinstance(scaling, str)
                         else list(scaling))
                bad = sorted(set(kinds) - set(cls.SCALINGS))
                if len(kinds) != a.shape[1] or bad:
                    raise ValueError(f"scaling must be one of {cls.SCALINGS} or one per feature "
                                     f"({a.shape[1]}), got {scaling!r}")
            minmax = np.array([k == "minmax" for k in kinds])
            hi, lo = a.max(axis=0), a.min(axis=0)
            centre = np.where(minmax, 0.5 * (hi + lo), a.mean(axis=0))
            s = np.where(minmax, 0.5 * (hi - lo), a.std(axis=0))
            means.append(centre)
            stds.append(np.where(s > cls.MIN_STD, s, 1.0))
        return cls(np.stack(means), np.stack(stds))

    @property
    def n_models(self) -> int:
        return int(self.mean.shape[0])

    @property
    def dim(self) -> int:
        return int(self.mean.shape[1])

    def _stats(self, like: torch.Tensor, index: torch.Tensor | None) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        key = (like.dtype, like.device, None if index is None else tuple(index.tolist()))
        if key not in self._cache:
            mean, std = self.mean, self.std
            if index is not None:
                mean, std = mean[index.cpu()], std[index.cpu()]
            self._cache[key] = (mean.to(like.device, like.dtype), std.to(like.device, like.dtype))
            if len(self._cache) > 64:
                self._cache.pop(next(iter(self._cache)))
        return self._cache[key]

    @staticmethod
    def _view(t: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return t.reshape(t.shape[0], *([1] * (x.ndim - 2)), t.shape[1])

    def normalize(self, x: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """(M, ..., D) -> standardised; ``index`` selects M of the stored models."""
        mean, std = self._stats(x, index)
        return (x - self._view(mean, x)) / self._view(std, x)

    def denormalize(self, z: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        mean, std = self._stats(z, index)
        return z * self._view(std, z) + self._view(mean, z)

    def scale(self, z: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """Multiply by std only (for standard deviations / noise)."""
        _, std = self._stats(z, index)
        return z * self._view(std, z)

    def repeat_interleave(self, k: int) -> Normalizer:
        """Each model's statistics repeated k times (R robots -> R*k ensemble members)."""
        return Normalizer(self.mean.repeat_interleave(k, 0), self.std.repeat_interleave(k, 0))

    def to_dict(self) -> dict[str, Any]:
        return {"mean": self.mean.tolist(), "std": self.std.tolist()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalizer:
        try:
            return cls(d["mean"], d["std"])
        except KeyError as exc:
            raise ValueError(f"normaliser record lacks {exc}") from None
