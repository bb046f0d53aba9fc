"""The start-up from rest onto a periodic orbit of the yaw limit (:func:`start_up`).

S = max(4, ceil(fraction P)) control steps from rest, entering the orbit at the phase whose
small-angle steering is cheapest: SLSQP (multiple shooting, maximising the yaw gained on the
way) inside the window, then Gauss-Newton on the terminal defects (to about 1e-13); twice as
many steps if that start-up is not exact or leaves the window. Method: ``docs/yaw_limit.md``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.yaw_limit.shooting import (
    SEGMENT_STEPS,
    WINDOW_MARGIN,
    _budget_project,
    _Problem,
    _Setup,
    _Shooting,
    _slsqp,
    _values,
)
from ionocraft.control.yaw_limit.torch_rollout import forces_from_differentials
from ionocraft.params import PHI, THETA


def _steering_warm(st: _Setup, steps: int, target: NDArray[np.float64]) -> NDArray[np.float64]:
    """Minimum-norm small-angle steering from rest to target (theta, phi, omega_x, omega_y)."""
    h, a = st.params.control_dt_s, st.act
    g = np.zeros((4, 2 * steps))
    for i in range(steps):
        wpos = h * h * (steps - i - 0.5)
        g[0, 2 * i:2 * i + 2] = 0.5 * a.alpha_y * wpos * np.array([1.0, -1.0])
        g[1, 2 * i:2 * i + 2] = 0.5 * a.alpha_x * wpos
        g[2, 2 * i:2 * i + 2] = 0.5 * a.alpha_x * h
        g[3, 2 * i:2 * i + 2] = 0.5 * a.alpha_y * h * np.array([1.0, -1.0])
    return np.asarray(np.linalg.lstsq(g, target, rcond=None)[0], dtype=np.float64)


def _gauss_newton(prob: _Problem, z: NDArray[np.float64], rows: slice, st: _Setup,
                  iters: int = 8) -> tuple[NDArray[np.float64], float]:
    """Min-norm Gauss-Newton on the unsaturated variables (all of z are differentials u) to
    zero outputs[rows], keeping an active hover budget."""
    best = float(np.abs(prob.values(z)[rows]).max())
    n_steps = len(z) // 2
    for _ in range(iters):
        if best < 1e-13:
            break
        v = prob.values(z)[rows]
        j = prob.jac(z)[rows]
        free = np.abs(z) < 1 - 1e-12
        a_rows, rhs = [j[:, free]], [-v]
        if (st.collective == "hover" and st.act.gamma < 1
                and np.abs(z).sum() >= 2 * st.act.gamma * n_steps * (1 - 1e-9)):
            a_rows.append(np.sign(z[free])[None])
            rhs.append(np.zeros(1))
        step = np.linalg.lstsq(np.vstack(a_rows), np.concatenate(rhs), rcond=None)[0]
        delta = np.zeros_like(z)
        delta[free] = step
        t = 1.0
        for _ in range(10):
            trial = _budget_project((z + t * delta).reshape(-1, 2), st).reshape(-1)
            rt = float(np.abs(prob.values(trial)[rows]).max())
            if rt < best:
                z, best = trial, rt
                break
            t *= 0.5
        else:
            break
    return z, best


def _solve_startup(st: _Setup, orbit: dict[str, Any], steps: int, maxiter: int,
                   tries: int = 3) -> dict[str, Any]:
    """Start-up from rest onto the orbit, entering at the phase whose small-angle steering is
    cheapest (up to ``tries`` phases): SLSQP (multiple shooting, maximising the yaw gained on
    the way), then single-shooting Gauss-Newton to ~1e-13."""
    import torch

    ctrl = orbit["flight"]["ctrl"]
    p = ctrl.shape[0] - 1
    targets = ctrl[:p][:, [THETA, PHI, 9, 10]]
    warm = [_steering_warm(st, steps, t) for t in targets]
    cost = [float(np.abs(w).max()) for w in warm]
    order = np.argsort(cost, kind="stable")[:tries]
    best: dict[str, Any] | None = None
    budget = (2.0 * st.act.gamma * steps if st.collective == "hover" and st.act.gamma < 1
              else None)
    ref = max(abs(orbit["rate_rad_s"]), 1e-6) * steps * st.params.control_dt_s
    for j in order:
        ms = _Shooting(st, steps, min(steps, SEGMENT_STEPS), False, targets[j])
        u0 = _budget_project(np.clip(warm[j], -1, 1).reshape(steps, 2), st)
        prob = _Problem(ms.fn, ms.n_rows)
        z = _slsqp(prob, ms.initial(u0, None), ms.n_var, 2 * steps, ref, ms.eq, ms.ineq,
                   ms.bounds(), budget, maxiter)
        single = _Shooting(st, steps, steps, False, targets[j])
        eq = single.eq
        tprob = _Problem(lambda zb, f=single.fn, e=eq: f(zb)[e], 4)  # terminal rows only
        u = _budget_project(z[:2 * steps].reshape(steps, 2), st).reshape(-1)
        u, res = _gauss_newton(tprob, u, slice(0, 4), st)
        v = _values(single.fn, u)
        in_window = bool(v[single.ineq].max() <= 1.0 / (1.0 - WINDOW_MARGIN))  # true L
        rec = {"phase": int(j), "u": u.reshape(steps, 2), "residual": res,
               "in_window": in_window, "steps": steps, "psi_rad": float(v[0])}
        key = (not in_window, res > 1e-9, res)
        if best is None or key < best["_key"]:
            best = {**rec, "_key": key}
        if in_window and res < 1e-11:
            break
    assert best is not None
    best.pop("_key")
    ut = torch.tensor(best["u"][None])
    with torch.no_grad():
        best["forces"] = forces_from_differentials(
            ut, torch.ones(ut.shape[:2], dtype=torch.float64), st.collective, st.act).numpy()[0]
    return best


def start_up(st: _Setup, orbit: dict[str, Any], s_steps: int, maxiter: int,
              notes: list[str]) -> dict[str, Any]:
    """The start-up from rest onto ``orbit`` in ``s_steps`` control steps, or twice that if
    it is not exact or leaves the window (the better of the two); a note if neither is."""
    su = _solve_startup(st, orbit, s_steps, maxiter)
    if su["residual"] > 1e-9 or not su["in_window"]:
        su2 = _solve_startup(st, orbit, 2 * s_steps, maxiter)
        if (su2["in_window"], -su2["residual"]) > (su["in_window"], -su["residual"]):
            su = su2
    if su["residual"] > 1e-9 or not su["in_window"]:
        notes.append(f"start-up not exact (residual {su['residual']:.1e}, in window: "
                     f"{su['in_window']})")
    return su


__all__ = ["start_up"]
