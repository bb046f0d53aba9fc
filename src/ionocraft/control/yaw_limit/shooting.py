"""The periodic-orbit optimiser of the yaw limit: SLSQP with multiple shooting over the
float64 torch rollout, and the Newton polish that makes an orbit exactly periodic.

For a period of P control steps (P even) the variables are the half pattern u (P/2, 2)
(normalised differentials, :mod:`~ionocraft.control.yaw_limit.torch_rollout`) and the
orbit's initial y = (theta, phi, omega_x, omega_y) (rad, rad/s); the second half is -u, so

    maximise  psi(P/2)   s.t.   y(P/2) = -y(0),   |u| <= 1,   (hover) the L1 budget (3) of theory,
              per step and sign the largest +-theta, +-phi over its samples <= L (1 - 1e-6)

(samples: every substep, ``enforce="substep"``; or the control step plus a +-80 deg guard
over its substeps, ``"control"``). Values and exact Jacobians come from one forward and one
reverse-mode pass (:func:`_jacobian`); the half period is cut into segments of
:data:`SEGMENT_STEPS` steps rolled out side by side with continuity equalities. Polish:
Newton on y for y(P/2) = -y(0) (~1e-15), then the torques scaled by the window's excess
(~1e-6) if a sample still leaves it. Derivation and the whole method: ``docs/yaw_limit.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.yaw_limit.theory import Actuation
from ionocraft.control.yaw_limit.torch_rollout import (
    forces_from_differentials,
    project_differentials,
    rollout_torch,
    states_from_attitude,
)
from ionocraft.params import PHI, PSI, THETA, IonocraftParams

GUARD_RAD = math.radians(80.0)
"""Every substep stays within +-80 deg in both angles (the Euler-angle model is singular at
90 deg); a guard, not the window."""


@dataclass
class _Setup:
    params: IonocraftParams
    act: Actuation
    window: float
    collective: str
    enforce: str

    @property
    def omega(self) -> float:
        """Rate scale sqrt(alpha L) (rad/s) used to normalise initial rates."""
        return math.sqrt(math.sqrt(self.act.alpha_x * self.act.alpha_y) * self.window)


def _jacobian(fn: Any, z: NDArray[np.float64], n_out: int) -> tuple[NDArray[np.float64],
                                                                     NDArray[np.float64]]:
    """fn(zb (B, n)) -> (n_out, B); its values at z and exact Jacobian (n_out, n).

    One batched forward and one backward pass: B = n_out copies of z, copy i
    back-propagating output i only (reverse-mode AD of the torch rollout, batched over
    outputs instead of looping over them).
    """
    import torch

    zb = torch.tensor(z).expand(n_out, len(z)).clone().requires_grad_(True)
    out = fn(zb)
    idx = torch.arange(n_out)
    out[idx, idx].sum().backward()
    assert zb.grad is not None
    return out.detach()[:, 0].numpy().copy(), zb.grad.numpy().copy()


def _values(fn: Any, z: NDArray[np.float64]) -> NDArray[np.float64]:
    import torch

    with torch.no_grad():
        return fn(torch.tensor(z)[None]).numpy()[:, 0].copy()


class _Problem:
    """Caches values / Jacobians of fn at the last points SLSQP asked for."""

    def __init__(self, fn: Any, n_out: int) -> None:
        self.fn, self.n_out = fn, n_out
        self._v: dict[bytes, NDArray[np.float64]] = {}
        self._j: dict[bytes, NDArray[np.float64]] = {}
        self.evaluations = 0
        self.jacobians = 0

    def values(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        key = z.tobytes()
        if key not in self._v:
            if len(self._v) > 8:
                self._v.clear()
            self._v[key] = _values(self.fn, z)
            self.evaluations += 1
        return self._v[key]

    def jac(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        key = z.tobytes()
        if key not in self._j:
            if len(self._j) > 4:
                self._j.clear()
            v, j = _jacobian(self.fn, z, self.n_out)
            self._v[key], self._j[key] = v, j
            self.jacobians += 1
        return self._j[key]


def _slsqp(prob: _Problem, z0: NDArray[np.float64], n_var: int, n_u: int, obj_scale: float,
           eq: slice, ineq: slice, bounds: list[tuple[float | None, float | None]],
           hover_budget: float | None, maxiter: int) -> NDArray[np.float64]:
    """Maximise output 0 / obj_scale s.t. outputs[eq] = 0, outputs[ineq] <= 1, bounds, and
    (hover) sum |u| <= budget through slacks t >= |u| appended to the n_var variables."""
    from scipy.optimize import minimize

    n_t = n_u if hover_budget is not None else 0
    n = n_var + n_t

    def pad(j: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.hstack([j, np.zeros((j.shape[0], n_t))]) if n_t else j

    def fun(x: NDArray[np.float64]) -> float:
        return float(-prob.values(x[:n_var])[0] / obj_scale)

    def grad(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return pad(-prob.jac(x[:n_var])[:1] / obj_scale)[0]

    cons: list[dict[str, Any]] = []
    rows = range(prob.n_out)
    if len(rows[eq]):
        cons.append({"type": "eq", "fun": lambda x: prob.values(x[:n_var])[eq],
                     "jac": lambda x: pad(prob.jac(x[:n_var])[eq])})
    if len(rows[ineq]):
        cons.append({"type": "ineq", "fun": lambda x: 1.0 - prob.values(x[:n_var])[ineq],
                     "jac": lambda x: -pad(prob.jac(x[:n_var])[ineq])})
    x0 = z0.copy()
    bnds = list(bounds)
    if n_t:
        assert hover_budget is not None
        eye = np.eye(n_u)
        lin = np.zeros((2 * n_u + 1, n))
        lin[:n_u, :n_u], lin[:n_u, n_var:] = -eye, eye
        lin[n_u:2 * n_u, :n_u], lin[n_u:2 * n_u, n_var:] = eye, eye
        lin[-1, n_var:] = -1.0
        off = np.zeros(2 * n_u + 1)
        off[-1] = hover_budget
        cons.append({"type": "ineq", "fun": lambda x: lin @ x + off, "jac": lambda x: lin})
        x0 = np.concatenate([x0, np.minimum(1.0, np.abs(x0[:n_u]) + 1e-9)])
        bnds += [(0.0, 1.0)] * n_u
    r = minimize(fun, x0, jac=grad, bounds=bnds, constraints=cons, method="SLSQP",
                 options={"maxiter": int(maxiter), "ftol": 1e-10})
    return np.asarray(r.x[:n_var], dtype=float)


def _budget_project(u: NDArray[np.float64], st: _Setup) -> NDArray[np.float64]:
    """Exact projection of normalised differentials (K, 2) onto the box and hover budget."""
    import torch

    t = torch.tensor(u[None].copy())
    project_differentials(t, torch.ones(t.shape[:2], dtype=torch.float64), st.collective,
                          st.act)
    return t[0].numpy()


WINDOW_MARGIN = 1e-6
"""The optimiser's window is L (1 - 1e-6), so polishing steps cannot push a sample out."""
SEGMENT_STEPS = 4
"""Control steps per multiple-shooting segment: segments are rolled out side by side (one
batch), so each Jacobian costs a rollout of 4 steps whatever the period."""


@dataclass
class _Shooting:
    """Multiple shooting over ``m`` steps from rest (start-up, to ``target``) or from a free
    initial state (orbit, antiperiodic: x(m) = -x(0)), in segments of ``seg`` steps.

    Variables (normalised): u (m, 2) flattened, then the (theta, phi, omega_x, omega_y) that
    start each segment (the first one only for the orbit), in units of (L, L, Omega, Omega).
    Outputs: psi gained; 4 terminal defects; 4 (K - 1) continuity defects; window rows
    (per step the largest +theta, -theta, +phi, -phi over its samples, in units of L; with
    ``enforce="control"`` also the 80 deg guard over substeps).
    """

    st: _Setup
    m: int
    seg: int
    orbit: bool
    target: NDArray[np.float64] | None = None

    @property
    def k(self) -> int:
        return -(-self.m // self.seg)

    @property
    def n_states(self) -> int:
        return 4 * (self.k if self.orbit else self.k - 1)

    @property
    def n_var(self) -> int:
        return 2 * self.m + self.n_states

    @property
    def eq(self) -> slice:
        return slice(1, 5 + 4 * (self.k - 1))

    @property
    def ineq(self) -> slice:
        return slice(5 + 4 * (self.k - 1), None)

    @property
    def n_rows(self) -> int:
        return 5 + 4 * (self.k - 1) + 4 * self.m * (2 if self.st.enforce == "control" else 1)

    def scale(self) -> Any:
        import torch

        st = self.st
        return torch.tensor([st.window, st.window, st.omega, st.omega], dtype=torch.float64)

    def bounds(self) -> list[tuple[float | None, float | None]]:
        b: list[tuple[float | None, float | None]] = [(-1.0, 1.0)] * (2 * self.m)
        for _ in range(self.n_states // 4):
            b += [(-1.0, 1.0), (-1.0, 1.0), (None, None), (None, None)]
        return b

    def initial(self, u: NDArray[np.float64], y0: NDArray[np.float64] | None) -> (
        NDArray[np.float64]
    ):
        """z from a single-shooting trajectory of u (from y0, or from rest)."""
        import torch

        st = self.st
        start = np.zeros(4) if y0 is None else np.asarray(y0, dtype=float)
        ut = torch.tensor(u[None])
        with torch.no_grad():
            f = forces_from_differentials(ut, torch.ones(ut.shape[:2], dtype=torch.float64),
                                          st.collective, st.act)
            ctrl, _ = rollout_torch(st.params, states_from_attitude(torch.tensor(start[None])), f)
        c = ctrl.numpy()[..., 0]
        first = 0 if self.orbit else 1
        states = [c[j * self.seg, [THETA, PHI, 9, 10]] for j in range(first, self.k)]
        sy = self.scale().numpy()
        parts = [u.reshape(-1)] + [s / sy for s in states]
        return np.concatenate(parts)

    def fn(self, zb: Any) -> Any:
        import torch

        st, m, seg, k = self.st, self.m, self.seg, self.k
        b = zb.shape[0]
        sy = self.scale()
        u = zb[:, :2 * m].reshape(b, m, 2)
        forces = forces_from_differentials(u, torch.ones(b, m, dtype=zb.dtype), st.collective,
                                           st.act)
        pad = k * seg - m
        if pad:
            fill = forces_from_differentials(torch.zeros(b, pad, 2, dtype=zb.dtype),
                                             torch.ones(b, pad, dtype=zb.dtype), "free", st.act)
            forces = torch.cat((forces, fill), dim=1)
        fseg = forces.reshape(b * k, seg, 4)
        states = zb[:, 2 * m:].reshape(b, -1, 4) * sy
        if not self.orbit:
            states = torch.cat((torch.zeros(b, 1, 4, dtype=zb.dtype), states), dim=1)
        ctrl, sub = rollout_torch(st.params, states_from_attitude(states.reshape(b * k, 4)), fseg)
        ctrl = ctrl.reshape(seg + 1, 12, b, k)
        n_sub = st.params.substeps
        sub = sub.reshape(seg, n_sub, 2, b, k)
        ends = ctrl[seg]  # (12, b, k)
        last = ctrl[seg - pad, :, :, k - 1]  # (12, b)
        psi = ends[PSI, :, :k - 1].sum(dim=1) + last[PSI]
        comps = (THETA, PHI, 9, 10)
        if self.orbit:
            term = [(last[i] + states[:, 0, j]) / sy[j] for j, i in enumerate(comps)]
        else:
            assert self.target is not None
            term = [(last[i] - float(self.target[j])) / sy[j] for j, i in enumerate(comps)]
        rows = [psi[None], torch.stack(term)]
        if k > 1:
            cont = [((ends[i, :, :k - 1] - states[:, 1:, j]) / sy[j]).T
                    for j, i in enumerate(comps)]
            rows.append(torch.cat(cont))

        def steps(a: Any) -> Any:  # (seg, 2, b, k) -> (m, 2, b) in step order
            return a.permute(3, 0, 1, 2).reshape(k * seg, 2, b)[:m]

        hi_s, lo_s = steps(sub.amax(dim=1)), steps(sub.amin(dim=1))
        limit = st.window * (1.0 - WINDOW_MARGIN)
        if st.enforce == "substep":
            rows.append(torch.cat((hi_s, -lo_s), dim=1).reshape(4 * m, b) / limit)
        else:
            a = steps(ctrl[1:, 4:6])
            rows.append(torch.cat((a, -a), dim=1).reshape(4 * m, b) / limit)
            rows.append(torch.cat((hi_s, -lo_s), dim=1).reshape(4 * m, b) / GUARD_RAD)
        return torch.cat(rows)


def _newton_orbit(st: _Setup, u: NDArray[np.float64], y: NDArray[np.float64],
                  steps: int = 8) -> NDArray[np.float64]:
    """Newton on the orbit's initial state (forces fixed) for x(P/2) = -x(0)."""
    import torch

    m = len(u)
    single = _Shooting(st, m, m, True)
    uu = torch.tensor(u.reshape(-1))
    sy = single.scale().numpy()

    def fn(yb: Any) -> Any:
        zb = torch.cat((uu.expand(yb.shape[0], -1), yb), dim=1)
        return single.fn(zb)[1:5]

    yn = prev = y / sy
    last = math.inf
    for _ in range(steps):
        v, j = _jacobian(fn, yn, 4)
        err = float(np.abs(v).max())
        if err < 1e-13 or err > 0.1 * last:  # converged, or stalled at rounding level
            if err > last:
                yn = prev
            break
        prev, last = yn, err
        yn = yn - np.linalg.solve(j, v)
    return yn * sy


def _orbit_flight(st: _Setup, u: NDArray[np.float64], y: NDArray[np.float64]) -> dict[str, Any]:
    """One full period [u, -u] from y (torch, no grad): states, substeps, stats."""
    import torch

    full = np.concatenate([u, -u])[None]
    with torch.no_grad():
        ut = torch.tensor(full)
        forces = forces_from_differentials(ut, torch.ones(ut.shape[:2], dtype=torch.float64),
                                           st.collective, st.act)
        ctrl, sub = rollout_torch(st.params, states_from_attitude(torch.tensor(y[None])), forces)
    ctrl_np, sub_np = ctrl.numpy()[..., 0], sub.numpy()[..., 0]
    p = full.shape[1]
    idx = [THETA, PHI, 9, 10, 11]
    max_c = float(np.abs(ctrl_np[:, 4:6]).max())
    return {"forces": forces.numpy()[0], "ctrl": ctrl_np, "sub": sub_np,
            "rate_rad_s": float(ctrl_np[-1, PSI] / (p * st.params.control_dt_s)),
            "defect": float(np.abs(ctrl_np[-1, idx] - ctrl_np[0, idx]).max()),
            "max_control_rad": max_c, "max_substep_rad": max(max_c, float(np.abs(sub_np).max()))}


def _finish_orbit(st: _Setup, u: NDArray[np.float64], y: NDArray[np.float64]) -> dict[str, Any]:
    """Exact budget, Newton-periodic, then scaled into the window (and guard) if a sample
    still leaves it; returns the orbit with its one-period flight."""
    u = _budget_project(u, st)
    y = _newton_orbit(st, u, y)
    fl = _orbit_flight(st, u, y)
    scale = 1.0
    for _ in range(10):
        worst = fl["max_control_rad"] if st.enforce == "control" else fl["max_substep_rad"]
        excess = max(worst / st.window, float(np.abs(fl["sub"]).max()) / GUARD_RAD)
        if excess <= 1.0:
            break
        f = min(1.0 - 1e-6, (1.0 - WINDOW_MARGIN) / excess)
        scale *= f
        u = u * f
        y = _newton_orbit(st, u, y * f)
        fl = _orbit_flight(st, u, y)
    worst = fl["max_control_rad"] if st.enforce == "control" else fl["max_substep_rad"]
    ok = fl["defect"] < 1e-9 and worst <= st.window
    return {"u": u, "y0": y, "scale": scale, "rate_rad_s": fl["rate_rad_s"],
            "defect": fl["defect"], "ok": bool(ok), "flight": fl}


def _solve_orbit(st: _Setup, warm: dict[str, Any], maxiter: int, perturb: float,
                 rng: np.random.Generator) -> dict[str, Any]:
    """SLSQP (multiple shooting) on one period from the small-angle optimum (perturbed for
    restarts), then made exactly periodic and checked by single shooting."""
    m = warm["u"].shape[0]
    u0 = warm["u"].copy()
    y0 = np.array([warm["theta0"], warm["phi0"], warm["omega_x0"], warm["omega_y0"]])
    if perturb > 0:
        amp = rng.uniform(0.7, 1.0)
        u0 = np.clip(amp * u0 + perturb * rng.normal(size=u0.shape), -1, 1)
        y0 = amp * y0
    start = _finish_orbit(st, u0, y0)  # periodic in the full physics, inside the window
    ms = _Shooting(st, m, min(m, SEGMENT_STEPS), True)
    z0 = ms.initial(start["u"], start["y0"])
    prob = _Problem(ms.fn, ms.n_rows)
    budget = (2.0 * st.act.gamma * m if st.collective == "hover" and st.act.gamma < 1
              else None)
    ref = max(abs(start["rate_rad_s"]), 1e-6) * m * st.params.control_dt_s
    z = _slsqp(prob, z0, ms.n_var, 2 * m, ref, ms.eq, ms.ineq, ms.bounds(), budget, maxiter)
    sy = ms.scale().numpy()
    out = _finish_orbit(st, z[:2 * m].reshape(m, 2), z[2 * m:2 * m + 4] * sy)
    if not out["ok"] or out["rate_rad_s"] < start["rate_rad_s"]:
        out = start if start["ok"] or not out["ok"] else out
    out.update(period_steps=2 * m, warm_rate_rad_s=warm["rate_rad_s"],
               start_rate_rad_s=start["rate_rad_s"], jacobians=prob.jacobians,
               evaluations=prob.evaluations)
    return out
