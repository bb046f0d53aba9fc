"""Your own system's dynamics as a planning model: :class:`FunctionDynamics`.

The planners need only a :class:`~ionocraft.planners.RolloutModel` -- ``returns(states,
actions, reward, index)`` -- so any system can be planned for: give its one-step dynamics as a
function, as pytorch_mppi users do. For candidates a_{t..t+H-1} of a robot at state x_t

    x_{t+i+1} = f(x_{t+i}, a_{t+i}),
    return = sum_{i=0}^{H-1} alive_i * r(x_{t+i+1}, a_{t+i}),

where ``alive_i`` is 0 after the first step at which ``termination(x)`` held (the step that
terminates still counts, as in mbrl-lib's ``ModelEnv``), else 1. A cost to minimise goes in as
``reward=ionocraft.rewards.from_cost(cost)``. Rollouts run in torch, float64 by default, all
candidates of all robots in one batch.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch


class FunctionDynamics:
    """A dynamics function ``f`` as a rollout model for ``n_robots`` robots.

    Args:
        dynamics: ``f(x (B, D), u (B, A)) -> x_next (B, D)`` on torch tensors, the same for
            every robot; or, with ``per_robot=True``, ``f(x (R', K, D), u (R', K, A), index
            (R',)) -> (R', K, D)``, where row j is robot ``index[j]`` (e.g. one learned model
            per robot).
        state_dim, action_dim: D and A.
        n_robots: R, how many robots the planner plans for.
        termination: ``done(x (..., D)) -> bool (...)``: a rollout earns nothing after the
            first state where it holds. None: never.
        per_robot: see ``dynamics``.
        dtype: precision of the rollout (default float64).
    """

    def __init__(self, dynamics: Callable[..., Any], state_dim: int, action_dim: int, *,
                 n_robots: int = 1, termination: Callable[[Any], Any] | None = None,
                 per_robot: bool = False, dtype: torch.dtype = torch.float64) -> None:
        if not callable(dynamics):
            raise TypeError(f"dynamics must be a function f(x, u) -> x_next, got {dynamics!r}")
        if termination is not None and not callable(termination):
            raise TypeError(f"termination must be a function done(x) or None, got "
                            f"{termination!r}")
        for name, value in (("state_dim", state_dim), ("action_dim", action_dim),
                            ("n_robots", n_robots)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.dynamics = dynamics
        self.state_dim, self.action_dim, self.n_robots = state_dim, action_dim, n_robots
        self.termination = termination
        self.per_robot = bool(per_robot)
        self.dtype = dtype

    def _step(self, x: torch.Tensor, u: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        rp, n, d = x.shape
        if self.per_robot:
            out = torch.as_tensor(self.dynamics(x, u, index), dtype=self.dtype, device=x.device)
        else:
            out = torch.as_tensor(self.dynamics(x.reshape(rp * n, d),
                                                u.reshape(rp * n, self.action_dim)),
                                  dtype=self.dtype, device=x.device)
        if out.numel() != rp * n * d:
            want = f"({rp}, {n}, {d})" if self.per_robot else f"({rp * n}, {d})"
            raise ValueError(f"dynamics returned shape {tuple(out.shape)}, expected {want} "
                             "(one next state per row)")
        return out.reshape(rp, n, d)

    @torch.inference_mode()
    def returns(self, states: torch.Tensor, actions: torch.Tensor,
                reward: Callable[[Any, Any], Any],
                index: torch.Tensor | Sequence[int] | None = None) -> torch.Tensor:
        """states (R', D), actions (R', N, H, A) -> summed reward (R', N) (see the module
        docstring)."""
        a = torch.as_tensor(actions, dtype=self.dtype)
        x0 = torch.as_tensor(states, dtype=self.dtype, device=a.device)
        if a.ndim != 4 or a.shape[-1] != self.action_dim:
            raise ValueError(f"actions must be (R', N, H, {self.action_dim}), got shape "
                             f"{tuple(a.shape)}")
        rp, n, h, _ = a.shape
        if x0.shape != (rp, self.state_dim):
            raise ValueError(f"states must be ({rp}, {self.state_dim}), got shape "
                             f"{tuple(x0.shape)}")
        idx = (torch.arange(self.n_robots) if index is None
               else torch.as_tensor(index, dtype=torch.long).reshape(-1))
        if idx.numel() != rp:
            raise ValueError(f"index names {idx.numel()} robots, states have {rp}")
        x = x0[:, None, :].expand(rp, n, self.state_dim).contiguous()
        total = torch.zeros(rp, n, dtype=self.dtype, device=a.device)
        alive = torch.ones(rp, n, dtype=torch.bool, device=a.device)
        for t in range(h):
            u = a[:, :, t]
            x = self._step(x, u, idx)
            r = torch.as_tensor(reward(x, u), dtype=self.dtype, device=x.device).reshape(rp, n)
            total += torch.where(alive, r, torch.zeros_like(r))
            if self.termination is not None:
                done = torch.as_tensor(self.termination(x), dtype=torch.bool,
                                       device=x.device).reshape(rp, n)
                alive = alive & ~done
        return total


__all__ = ["FunctionDynamics"]
