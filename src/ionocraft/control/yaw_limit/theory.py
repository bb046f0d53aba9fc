"""Small-angle theory of the yaw limit: the actuation limits, the small-angle ZOH problem and
the scaling law. The derivation is in ``docs/yaw_limit.md`` ("Method", "Theory"); this module
implements (angles rad, rates rad/s, forces N, torque arm a m, inertia I kg m^2):

    Delta psi = oint tan(phi) sec(theta) d theta  ~  oint phi d theta   (rad per loop)  (1)
    |omega_x'| + |omega_y'| <= alpha = 2 a R / I,   R = hi - lo          (rad/s^2)      (2)
    mean(|u_A| + |u_B|) <= 2 gamma,   gamma = 2 min(F_h - lo, hi - F_h) / R             (3)
    rate* = C(gamma) L^(3/2) alpha^(1/2),   T* = tau*(gamma) sqrt(L / alpha)   (s)      (4)

with u = s / R the normalised differentials s_A = F_3 - F_1, s_B = F_2 - F_4 and
F_h = m g / 4. The small-angle ZOH problem (:func:`small_angle_optimum`): theta'' = omega_y',
phi'' = omega_x', psi' = phi theta', u held over steps of h, the second half of the period
minus the first; the orbit's initial state and every sampled angle are linear in u, the yaw
per period is 2 u^T Q u: a non-convex QP, solved by SLSQP from several starts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.params import IonocraftParams

COLLECTIVES = ("free", "hover")
ENFORCE_MODES = ("substep", "control")
FORCE_RANGES = ("planner", "actuator")


# ----------------------------------------------------------------------------- actuation
@dataclass(frozen=True)
class Actuation:
    """Force range and the derived torque limits of one robot model (SI)."""

    lo: float
    hi: float
    hover: float
    """m g / 4 per thruster (N)."""
    arm: float
    """Torque arm a (``params.torque_arm_m``)."""
    ixx: float
    iyy: float

    @property
    def span(self) -> float:
        return self.hi - self.lo

    @property
    def alpha_x(self) -> float:
        """Largest roll-axis angular acceleration 2 a R / I_xx (rad/s^2)."""
        return 2.0 * self.arm * self.span / self.ixx

    @property
    def alpha_y(self) -> float:
        return 2.0 * self.arm * self.span / self.iyy

    @property
    def gamma(self) -> float:
        """Hover budget (3): mean(|u_A| + |u_B|) <= 2 gamma (>= 1: never binds)."""
        return 2.0 * min(self.hover - self.lo, self.hi - self.hover) / self.span


def actuation_for(params: IonocraftParams,
                  force_range: str | tuple[float, float] = "planner") -> Actuation:
    """The force range ``"planner"`` (``planner_force_range_N``), ``"actuator"``
    (0 .. ``max_force_N``) or an explicit (lo, hi) in N."""
    if isinstance(force_range, str):
        if force_range == "planner":
            lo, hi = params.planner_force_range_N
        elif force_range == "actuator":
            lo, hi = 0.0, params.max_force_N
        else:
            raise ValueError(f"unknown force_range {force_range!r}; choose from {FORCE_RANGES} "
                             "or pass (lo, hi) in N")
    else:
        lo, hi = (float(v) for v in force_range)
    if not (0.0 <= lo < hi <= params.max_force_N * (1 + 1e-12)):
        raise ValueError(f"force range ({lo}, {hi}) N must satisfy 0 <= lo < hi <= "
                         f"max_force_N = {params.max_force_N:.3g}")
    hover = params.hover_force_N
    if not lo < hover < hi:
        raise ValueError(f"hover force {hover:.3g} N per thruster is outside the force range "
                         f"({lo}, {hi}) N")
    return Actuation(float(lo), float(hi), hover, params.torque_arm_m,
                     float(params.inertia[0, 0]), float(params.inertia[1, 1]))


# ---------------------------------------------------------------- small-angle ZOH problem
def _axis_maps(acc: NDArray[np.float64], h: float, q: int) -> tuple[NDArray[np.float64], ...]:
    """Linear maps from u of one axis of the antisymmetric orbit (see module docstring).

    ``acc`` (M, n): acceleration of each step as a row over u. Returns (x0, v0, x_k (M+1, n),
    v_k (M+1, n), samples (M q + 1, n)).
    """
    m = acc.shape[0]
    v0 = -0.5 * h * acc.sum(axis=0)
    x0 = -0.5 * (m * h * v0 + h * h * ((m - np.arange(m) - 0.5)[:, None] * acc).sum(axis=0))
    xs = [x0]
    vs = [v0]
    samples = [x0]
    x, v = x0, v0
    for k in range(m):
        for j in range(1, q + 1):
            t = h * j / q
            samples.append(x + v * t + 0.5 * acc[k] * t * t)
        x = x + v * h + 0.5 * acc[k] * h * h
        v = v + acc[k] * h
        xs.append(x)
        vs.append(v)
    return x0, v0, np.array(xs), np.array(vs), np.array(samples)


def _small_angle_model(m: int, h: float, alpha_x: float, alpha_y: float,
                       q: int) -> dict[str, NDArray[np.float64]]:
    """Linear maps over u (2 m,) of the antisymmetric small-angle orbit: ``Q`` with
    yaw per period = 2 u^T Q u, the sampled angles and the orbit's initial state."""
    n = 2 * m
    a_th = np.zeros((m, n))
    a_ph = np.zeros((m, n))
    for k in range(m):
        a_th[k, 2 * k], a_th[k, 2 * k + 1] = 0.5 * alpha_y, -0.5 * alpha_y
        a_ph[k, 2 * k], a_ph[k, 2 * k + 1] = 0.5 * alpha_x, 0.5 * alpha_x
    t0, tv0, _, tv, ts = _axis_maps(a_th, h, q)
    p0, pv0, px, pv, ps = _axis_maps(a_ph, h, q)
    # yaw over the half period: sum_k int_0^h phi(t) theta'(t) dt, exact for the parabolas
    qm = np.zeros((n, n))
    for k in range(m):
        ph0, phv, pha = px[k], pv[k], a_ph[k]
        thv, tha = tv[k], a_th[k]
        qm += (h * np.outer(ph0, thv) + h * h / 2 * (np.outer(ph0, tha) + np.outer(phv, thv))
               + h ** 3 / 3 * (np.outer(phv, tha) + 0.5 * np.outer(pha, thv))
               + h ** 4 / 8 * np.outer(pha, tha))
    return {"Q": 0.5 * (qm + qm.T), "theta_samples": ts, "phi_samples": ps, "theta0": t0,
            "phi0": p0, "omega_y0": tv0, "omega_x0": pv0}


def small_angle_rate(u: NDArray[np.float64], step_s: float, alpha_x: float,
                     alpha_y: float) -> float:
    """Yaw rate (rad/s) of the small-angle antisymmetric orbit of half pattern u (M, 2)."""
    u = np.asarray(u, dtype=float)
    mod = _small_angle_model(len(u), float(step_s), alpha_x, alpha_y, 1)
    z = u.reshape(-1)
    return float(2.0 * z @ mod["Q"] @ z / (2 * len(u) * step_s))


def small_angle_optimum(period_steps: int, step_s: float, alpha_x: float, alpha_y: float,
                        window_rad: float, gamma: float = math.inf, samples_per_step: int = 1,
                        starts: int = 4, seed: int = 0) -> dict[str, Any]:
    """Best antisymmetric loop of the small-angle model (theta'' = omega_y', phi'' = omega_x',
    psi' = phi theta') with ZOH accelerations in the L1 ball (2), the window sampled
    ``samples_per_step`` times per step and (``gamma < 1``) the hover budget (3).

    Returns ``rate_rad_s`` (yaw per period / period), ``u`` (P/2, 2) normalised differentials,
    the orbit's initial ``theta0, phi0, omega_x0, omega_y0`` and ``max_angle_rad``.
    """
    from scipy.optimize import minimize

    p = int(period_steps)
    if p < 2 or p % 2:
        raise ValueError(f"period_steps must be an even number >= 2, got {period_steps!r}")
    m, h, q, big_l = p // 2, float(step_s), int(samples_per_step), float(window_rad)
    n = 2 * m
    mod = _small_angle_model(m, h, alpha_x, alpha_y, q)
    qm, ts, ps = mod["Q"], mod["theta_samples"], mod["phi_samples"]
    t0, p0, tv0, pv0 = mod["theta0"], mod["phi0"], mod["omega_y0"], mod["omega_x0"]
    period = p * h
    scale = big_l ** 1.5 * math.sqrt(max(alpha_x, alpha_y))  # rate units, for conditioning
    a_win = np.vstack([ts, ps]) / big_l
    hover = gamma < 1.0
    nz = 2 * n if hover else n

    def rate(z: NDArray[np.float64]) -> float:
        u = z[:n]
        return float(2.0 * u @ qm @ u / period)

    def fun(z: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        g = np.zeros(nz)
        g[:n] = -4.0 * qm @ z[:n] / period / scale
        return -rate(z) / scale, g

    cons: list[dict[str, Any]] = [
        {"type": "ineq", "fun": lambda z: np.concatenate([1 - a_win @ z[:n], 1 + a_win @ z[:n]]),
         "jac": lambda z: np.hstack([np.vstack([-a_win, a_win]),
                                     np.zeros((2 * len(a_win), nz - n))])}]
    bounds = [(-1.0, 1.0)] * n
    if hover:
        eye = np.eye(n)
        jac_t = np.vstack([np.hstack([-eye, eye]), np.hstack([eye, eye]),
                           np.concatenate([np.zeros(n), -np.ones(n)])[None]])
        cons.append({"type": "ineq",
                     "fun": lambda z: np.concatenate([z[n:] - z[:n], z[n:] + z[:n],
                                                      [2 * gamma * m - z[n:].sum()]]),
                     "jac": lambda z: jac_t})
        bounds += [(0.0, 1.0)] * n
    rng = np.random.default_rng(seed)
    mid = (np.arange(m) + 0.5) * h
    w = math.pi / (m * h)
    best: dict[str, Any] | None = None
    for s in range(max(1, starts)):
        rho = big_l * (0.9 if s == 0 else rng.uniform(0.4, 1.0))
        uth = -w * w * rho * np.sin(w * mid) / alpha_y
        uph = -w * w * rho * np.cos(w * mid) / alpha_x
        u0 = np.empty(n)
        u0[0::2], u0[1::2] = uph + uth, uph - uth
        u0 /= max(1.0, np.abs(u0).max())
        if hover:
            u0 *= min(1.0, 2 * gamma * m / max(np.abs(u0).sum(), 1e-300))
        if s:
            u0 = np.clip(u0 + 0.3 * rng.normal(size=n), -1, 1)
            if hover:
                u0 *= min(1.0, 2 * gamma * m / max(np.abs(u0).sum(), 1e-300))
        z0 = np.concatenate([u0, np.abs(u0)]) if hover else u0
        # start feasible in the window
        worst = np.abs(a_win @ u0).max()
        if worst > 1:
            z0 = z0 / worst
        r = minimize(fun, z0, jac=True, bounds=bounds, constraints=cons, method="SLSQP",
                     options={"maxiter": 300, "ftol": 1e-12})
        z = np.clip(r.x, [b[0] for b in bounds], [b[1] for b in bounds])
        viol = float(np.abs(a_win @ z[:n]).max())
        if viol > 1 + 1e-6:
            z = z / viol  # scaling keeps the box and the budget
        val = rate(z)
        if best is None or val > best["rate_rad_s"]:
            u = z[:n]
            best = {"rate_rad_s": val, "u": u.reshape(m, 2).copy(),
                    "theta0": float(t0 @ u), "phi0": float(p0 @ u),
                    "omega_y0": float(tv0 @ u), "omega_x0": float(pv0 @ u),
                    "max_angle_rad": float(np.abs(np.vstack([ts, ps]) @ u).max()),
                    "period_steps": p, "period_s": period}
    assert best is not None
    return best


@lru_cache(maxsize=16)
def continuous_constant(gamma: float = math.inf, half_steps: int = 12,
                        samples_per_step: int = 2) -> tuple[float, float]:
    """(C, tau*) of (4): the normalised (L = 1, alpha = 1) small-angle problem's best yaw
    rate and its period, by golden-section search over the period (``half_steps`` ZOH steps
    per half period, fine enough to stand for continuous time)."""
    p = 2 * int(half_steps)

    def f(t: float) -> float:
        return small_angle_optimum(p, t / p, 1.0, 1.0, 1.0, gamma, samples_per_step,
                                   starts=2)["rate_rad_s"]

    lo, hi = 3.0, 30.0
    g = (math.sqrt(5) - 1) / 2
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = f(a), f(b)
    for _ in range(14):
        if fa < fb:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = f(b)
        else:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = f(a)
    t = 0.5 * (lo + hi)
    return f(t), t


def predicted_rate(act: Actuation, window_rad: float, collective: str) -> dict[str, float]:
    """Scaling law (4): C(gamma) L^1.5 alpha^0.5 (rad/s) and T* (s), small angles, no ZOH."""
    gamma = act.gamma if collective == "hover" else math.inf
    gamma = math.inf if gamma >= 1 else gamma
    c, tau = continuous_constant(round(gamma, 6) if math.isfinite(gamma) else math.inf)
    alpha = math.sqrt(act.alpha_x * act.alpha_y)
    return {"C": c, "tau_star": tau, "alpha_rad_s2": alpha, "gamma": gamma,
            "rate_rad_s": c * window_rad ** 1.5 * math.sqrt(alpha),
            "period_s": tau * math.sqrt(window_rad / alpha)}




__all__ = ["COLLECTIVES", "ENFORCE_MODES", "FORCE_RANGES", "Actuation", "actuation_for",
           "continuous_constant", "predicted_rate", "small_angle_optimum", "small_angle_rate"]
