"""Batches of robots: per-robot physical parameters, assembly variation, initial states.

A :class:`RobotBatch` holds what differs between B physical robots built to one
:class:`~ionocraft.params.IonocraftParams`: inertia tensor (B, 3, 3), mass (B,) and
per-thruster beta (B, 4). Randomness comes only from an explicit ``numpy.random.Generator``.

Variation (paper Sec. "Data-driven Control: MBRL", published implementation):

* I_xx and I_yy each multiplied by its own U(1 - v, 1 + v), v = ``inertia_variation`` (0.15);
* beta_k multiplied by its own U(1 - s, 1 + s), s = ``beta_spread`` (0 in both presets);
* where the preset has drag, each of the six drag coefficients multiplied by its own
  U(1 - s, 1 + s), s = ``drag_variation`` (drawn after beta, and only then, so a preset without
  drag draws exactly the numbers it drew before drag existed);
* initial roll and pitch U(-a, a), a = ``initial_attitude_rad``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ionocraft.dynamics import pack_params
from ionocraft.params import N_STATES, PHI, THETA, IonocraftParams


@dataclass(frozen=True, eq=False)
class RobotBatch:
    """B robots: ``inertia`` (B, 3, 3) kg m^2, ``mass_kg`` (B,), ``beta`` (B, 4), ``drag``
    (B, 6): [c_v (N s/m), c_w (N m s/rad)] per body axis (default: the preset's)."""

    params: IonocraftParams
    inertia: NDArray[np.float64]
    mass_kg: NDArray[np.float64]
    beta: NDArray[np.float64]
    drag: NDArray[np.float64] = None  # type: ignore[assignment]  # filled in __post_init__

    def __post_init__(self) -> None:
        b = self.inertia.shape[0]
        if self.drag is None:
            nominal = [*self.params.drag_translation_N_s_m, *self.params.drag_rotation_N_m_s]
            object.__setattr__(self, "drag", np.tile(np.asarray(nominal, dtype=float), (b, 1)))
        if self.inertia.shape != (b, 3, 3) or self.mass_kg.shape != (b,) or (
            self.beta.shape != (b, 4)
        ) or self.drag.shape != (b, 6):
            raise ValueError("RobotBatch arrays must have shapes (B,3,3), (B,), (B,4) and "
                             "(B,6)")

    def __len__(self) -> int:
        return int(self.inertia.shape[0])

    @cached_property
    def packed(self) -> NDArray[np.float64]:
        """Packed dynamics parameters, (B, N_PACKED), see :mod:`ionocraft.dynamics`."""
        return pack_params(self.params, self.inertia, self.mass_kg, self.drag)

    @classmethod
    def nominal(cls, params: IonocraftParams, n: int = 1) -> RobotBatch:
        """n identical robots with the preset's nominal parameters."""
        return cls(
            params,
            np.repeat(params.inertia[None], n, axis=0),
            np.full(n, params.mass_kg),
            np.tile(np.asarray(params.beta, dtype=float), (n, 1)),
        )

    @classmethod
    def sample(cls, params: IonocraftParams, n: int, rng: np.random.Generator, *,
               inertia: bool = True, beta: bool = True) -> RobotBatch:
        """n robots with assembly variation drawn from ``rng``."""
        batch = cls.nominal(params, n)
        inert = batch.inertia.copy()
        if inertia and params.inertia_variation > 0:
            v = params.inertia_variation
            scale = rng.uniform(1 - v, 1 + v, size=(n, 2))
            # Scale rows and columns of x and y so the tensor stays symmetric: I' = S I S,
            # S = diag(sqrt(s_x), sqrt(s_y), 1) scales I_xx by s_x and I_yy by s_y exactly.
            s = np.ones((n, 3))
            s[:, :2] = np.sqrt(scale)
            inert = inert * s[:, :, None] * s[:, None, :]
        b = batch.beta.copy()
        if beta and params.beta_spread > 0:
            b = b * rng.uniform(1 - params.beta_spread, 1 + params.beta_spread, size=(n, 4))
        drag = batch.drag.copy()
        if params.drag_variation > 0 and drag.any():
            s_d = params.drag_variation
            drag = drag * rng.uniform(1 - s_d, 1 + s_d, size=(n, 6))
        return cls(params, inert, batch.mass_kg, b, drag)

    def subset(self, index: NDArray[np.int_] | slice) -> RobotBatch:
        return RobotBatch(self.params, self.inertia[index], self.mass_kg[index], self.beta[index],
                          self.drag[index])


def initial_states(params: IonocraftParams, n: int, rng: np.random.Generator | None = None,
                   *, random_attitude: bool = False) -> NDArray[np.float64]:
    """(n, 12) initial states: at rest at the origin, or (``random_attitude``) with roll and
    pitch U(+-a), a = ``initial_attitude_rad``, and, if ``initial_rate_rad_s`` w > 0, body
    rates omega_x, omega_y, omega_z each U(+-w) rad/s (drawn after the angles)."""
    x = np.zeros((n, N_STATES))
    if random_attitude:
        if rng is None:
            raise ValueError("random_attitude=True needs an explicit rng")
        a = params.initial_attitude_rad
        x[:, THETA] = rng.uniform(-a, a, size=n)
        x[:, PHI] = rng.uniform(-a, a, size=n)
        w = params.initial_rate_rad_s
        if w > 0:
            x[:, 9:12] = rng.uniform(-w, w, size=(n, 3))
    return x
