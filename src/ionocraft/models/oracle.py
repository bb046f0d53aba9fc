"""The true simulator as a rollout model: the "oracle" MPC's ceiling.

:class:`TrueDynamics` evaluates candidate sequences with the simulator's own compiled kernel
(:func:`ionocraft.sim.advance`, the one dynamics implementation) on R' x N copies of the
robots, noise off: a planner using it plans with perfect knowledge of each robot's dynamics,
so it bounds what that planner could reach with a perfect learned model.

The robots' unmodelled effects (:mod:`ionocraft.effects`) are part of that knowledge: drag,
centre-of-mass offset and tether are in the packed parameters, the thrusters' dead zone and lag
are applied as the simulator applies them. It does not know the tether's random torque (noise,
off here), and it takes the thrusters' lagged forces at the start of a plan to be the plan's
first command: a handicap (a controller could rebuild them from its own past commands).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch

from ionocraft.params import N_ACTIONS, N_STATES, IonocraftParams
from ionocraft.robots import RobotBatch
from ionocraft.sim import advance
from ionocraft.thrust import action_bounds, apply_thruster_dynamics, to_force


class TrueDynamics:
    """Noise-free true-dynamics rollouts for the robots of ``robots`` (force actuation).

    Args:
        params: the preset (integrator, rates).
        robots: the R robots (per-robot inertia, mass, beta), as simulated.
        backend: ``"numba"`` (default) or ``"numpy"``.
    """

    def __init__(self, params: IonocraftParams, robots: RobotBatch, *,
                 backend: str = "numba") -> None:
        self.params = params
        self.robots = robots
        self.n_robots = len(robots)
        self.state_dim, self.action_dim = N_STATES, N_ACTIONS
        self.backend = backend
        self.low, self.high = action_bounds("force", params)

    def returns(self, states: torch.Tensor, actions: torch.Tensor,
                reward: Callable[[Any, Any], Any],
                index: torch.Tensor | Sequence[int] | None = None) -> torch.Tensor:
        """states (R', 12), actions (R', N, H, 4) -> summed reward of the true next states."""
        a = actions.detach().cpu().double().numpy()
        rp, n, h, _ = a.shape
        idx = (np.arange(self.n_robots) if index is None
               else np.asarray(torch.as_tensor(index).cpu(), dtype=np.int64).reshape(-1))
        if idx.size != rp:
            raise ValueError(f"index names {idx.size} robots, actions have {rp}")
        x0 = np.asarray(states.detach().cpu().double().numpy()).reshape(rp, N_STATES)
        x = np.ascontiguousarray(np.repeat(x0, n, axis=0))
        p = np.ascontiguousarray(np.repeat(self.robots.packed[idx], n, axis=0))
        beta = np.repeat(self.robots.beta[idx], n, axis=0)
        total = np.zeros(rp * n)
        prm = self.params
        lagged = None
        with np.errstate(invalid="ignore", over="ignore"):
            for t in range(h):
                cmd = np.clip(a[:, :, t].reshape(rp * n, 4), self.low, self.high)
                u = np.ascontiguousarray(to_force(cmd, "force", beta, prm))
                if prm.has_thruster_dynamics:
                    u, lagged = apply_thruster_dynamics(u, lagged, prm)
                advance(x, u, p, prm.dynamics_dt_s, prm.substeps, prm.integrator, self.backend)
                total += np.asarray(reward(x, u), dtype=float)
        total = np.where(np.isfinite(total), total, -np.inf)
        return torch.as_tensor(total.reshape(rp, n))
