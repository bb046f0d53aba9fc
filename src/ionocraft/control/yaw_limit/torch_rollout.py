"""The differentiable model of the yaw-limit optimiser: forces from normalised differentials,
their projection onto the feasible set, and a float64 torch rollout of the simulator.

Parametrisation (forces N, R = hi - lo): u (B, K, 2) in [-1, 1], s = R u with
s_A = F_3 - F_1, s_B = F_2 - F_4; each pair mean m lies in [l, u_] = [lo + |s| / 2,
hi - |s| / 2], and

    free:  m = clip(F_h, l, u_)              (the feasible collective nearest hover)
    hover: m = l + r (u_ - l),  r = (2 F_h n - sum l) / sum (u_ - l)   over the n masked steps

so the mean total thrust 2 (m_A + m_B) over those steps is m g = 4 F_h exactly, provided the
hover budget (3) of :mod:`~ionocraft.control.yaw_limit.theory` holds (projection:
:func:`project_differentials`). The rollout is :func:`ionocraft.dynamics.torch_rhs` stepped
by :func:`ionocraft.integrators.out_of_place_step` with the preset's integrator and
substeps: the simulator's equations and operations (equal to ``BatchSimulator`` to 1e-15),
out of place for autograd. Derivation: ``docs/yaw_limit.md``.
"""

from __future__ import annotations

from typing import Any

from ionocraft.control.yaw_limit.theory import COLLECTIVES, Actuation
from ionocraft.integrators import out_of_place_step
from ionocraft.params import PHI, THETA, IonocraftParams


def rollout_torch(params: IonocraftParams, x0: Any, forces: Any) -> tuple[Any, Any]:
    """Differentiable rollout of B robots (nominal ``params``), float64 torch.

    Args:
        x0: (B, 12) initial states. forces: (B, K, 4) thruster forces (N), one row per
            control step, held over ``params.substeps`` substeps of ``params.integrator``.

    Returns:
        states at the control steps (K + 1, 12, B) and (theta, phi) at every substep
        (K * substeps, 2, B).
    """
    import torch

    from ionocraft.dynamics import pack_params, torch_rhs

    rhs = torch_rhs()
    p = [float(v) for v in pack_params(params)[0]]
    x = [x0[:, i] for i in range(12)]
    ctrl = [torch.stack(x)]
    sub = []
    dt, n_sub, method = params.dynamics_dt_s, params.substeps, params.integrator
    for k in range(forces.shape[1]):
        u = [forces[:, k, i] for i in range(4)]
        for _ in range(n_sub):
            x = out_of_place_step(rhs, x, u, p, dt, method)
            sub.append(torch.stack((x[THETA], x[PHI])))
        ctrl.append(torch.stack(x))
    return torch.stack(ctrl), torch.stack(sub)


def forces_from_differentials(u: Any, mask: Any, collective: str, act: Actuation) -> Any:
    """Thruster forces (B, K, 4) (N) from normalised differentials u (B, K, 2) in [-1, 1].

    s_A = R u_A = F_3 - F_1, s_B = R u_B = F_2 - F_4; pair means m as in the module
    docstring (``free``: nearest hover; ``hover``: one r per row of the batch over the steps
    where ``mask`` (B, K) is 1, so the mean total thrust there is exactly m g; the hover
    budget (3) must hold, see :func:`project_differentials`).
    """
    import torch

    s = act.span * u
    half = 0.5 * s.abs()
    low = act.lo + half
    high = act.hi - half
    if collective == "free":
        m = torch.minimum(torch.maximum(torch.full_like(s, act.hover), low), high)
    elif collective == "hover":
        w = mask[..., None].to(s.dtype)
        target = 2.0 * act.hover * mask.sum(dim=1)
        base = (low * w).sum(dim=(1, 2))
        room = ((high - low) * w).sum(dim=(1, 2))
        r = (target - base) / room
        m = low + r[:, None, None] * (high - low)
    else:
        raise ValueError(f"unknown collective {collective!r}; choose from {COLLECTIVES}")
    ma, mb = m[..., 0], m[..., 1]
    sa, sb = s[..., 0], s[..., 1]
    return torch.stack((ma - 0.5 * sa, mb + 0.5 * sb, ma + 0.5 * sa, mb - 0.5 * sb), dim=-1)


def project_differentials(u: Any, mask: Any, collective: str, act: Actuation) -> None:
    """In place: u <- Euclidean projection onto the box [-1, 1] (and, for ``hover`` with
    gamma < 1, the L1 budget sum |u| <= 2 gamma n over each row's n masked steps); zero
    outside the mask."""
    import torch

    u.clamp_(-1.0, 1.0)
    u.mul_(mask[..., None])
    if collective != "hover" or act.gamma >= 1.0:
        return
    budget = 2.0 * act.gamma * mask.sum(dim=1)
    a = u.abs()
    over = a.sum(dim=(1, 2)) > budget
    if not bool(over.any()):
        return
    lo = torch.zeros_like(budget)
    hi = a.amax(dim=(1, 2))
    for _ in range(60):
        tau = 0.5 * (lo + hi)
        tot = (a - tau[:, None, None]).clamp(0.0, 1.0).sum(dim=(1, 2))
        big = tot > budget
        lo = torch.where(big, tau, lo)
        hi = torch.where(big, hi, tau)
    tau = torch.where(over, hi, torch.zeros_like(hi))
    u.copy_(u.sign() * (a - tau[:, None, None]).clamp(0.0, 1.0))


def states_from_attitude(y: Any) -> Any:
    """(B, 12) states from y (B, 4) = theta, phi, omega_x, omega_y (the rest zero)."""
    import torch

    z = torch.zeros(y.shape[0], dtype=y.dtype)
    return torch.stack((z, z, z, z, y[:, 0], y[:, 1], z, z, z, y[:, 2], y[:, 3], z), dim=1)


__all__ = ["forces_from_differentials", "project_differentials", "rollout_torch",
           "states_from_attitude"]
