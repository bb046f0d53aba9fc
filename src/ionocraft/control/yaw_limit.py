"""The yaw limit: the highest yaw rate the robot sustains inside an attitude window.

Problem
-------
Thrust-only robot, forces F_1..F_4 (N) zero-order held for a control step (``control_dt_s``),
each in the preset's force range [lo, hi] (``params.planner_force_range_N`` by default), the
simulator's own integrator and substeps. Find the force schedule that, flown from rest for
T = 10 s, maximises |psi_end - psi_0| / T subject to |theta|, |phi| <= L at every sample
(every 1 ms substep, ``enforce="substep"``, or every control step, ``enforce="control"``).
``collective="hover"`` also holds the average total thrust over every period (and over the
start-up) at m g exactly; ``"free"`` leaves it free.

Reduction (exact for the simulator's equations). The thrusters make no yaw torque and, with
I_xx = I_yy (both presets), omega x (I omega) has no z component when omega_z = 0, so
omega_z stays 0 from rest. Then W^-1 (:mod:`ionocraft.dynamics`) gives

    psi'   = (sin(phi) omega_y + cos(phi) omega_z) / cos(theta) = sin(phi) omega_y / cos(theta)
    theta' = cos(phi) omega_y - sin(phi) omega_z               = cos(phi) omega_y

so psi' = tan(phi) sec(theta) theta' and, over one closed loop of (theta, phi) (rad),

    Delta psi = oint tan(phi) sec(theta) d theta   (rad)                                   (1)

exactly, whatever the timing. By Green's theorem (1) is the area enclosed by the loop,
weighted by sec^2(phi) sec(theta) >= 1, counted positive when phi leads theta (clockwise
with theta on the horizontal axis). To second order in the angles Delta psi = oint phi
d theta: yaw per period = signed loop area (rad^2 = rad), the quantity
:func:`ionocraft.analysis.oscillation.attitude_phase` calls ``loop_area``. For theta =
A sin(w t), phi = B sin(w t + delta): Delta psi = pi A B sin(delta). Translation never feeds
back into attitude, so the collective thrust matters only through the force range.

Torques and their limits. With s_A = F_3 - F_1, s_B = F_2 - F_4 (N) the mixing gives
tau_x = a (s_A + s_B), tau_y = a (s_A - s_B) (a = torque arm, m), |s_A|, |s_B| <= R = hi - lo:
the angular accelerations omega_x' = tau_x / I_xx, omega_y' = tau_y / I_yy fill the L1 ball

    |omega_x'| + |omega_y'| <= alpha = 2 a R / I      (rad/s^2),                          (2)

whose vertices are the Lie-bracket primitives. The pair means m_A = (F_1 + F_3)/2,
m_B = (F_2 + F_4)/2 set the collective 2 (m_A + m_B) and must lie in
[lo + |s|/2, hi - |s|/2]. Holding the mean total thrust at m g = 4 F_h is possible exactly
when the period's mean of |s_A| + |s_B| = max(|tau_x|, |tau_y|) / a is at most
4 min(F_h - lo, hi - F_h), i.e. in units of R,

    mean(|u_A| + |u_B|) <= 2 gamma,   gamma = 2 min(F_h - lo, hi - F_h) / R,              (3)

(paper: gamma = 0.327, physical: 0.8175; gamma >= 1 would never bind). Both are enforced by
parametrisation: the optimiser moves u = s / R inside the box and (hover) the L1 budget (3)
by projected steps, and the pair means are m = l + r (u_ - l) with l, u_ the bounds above and
one r per segment solving the hover sum in closed form (free: m = clip(F_h, l, u_), the
feasible collective nearest hover, a choice that does not affect attitude).

Scaling law (small angles, continuous time). theta'' ~ omega_y', phi'' ~ omega_x': a point
(theta, phi) with acceleration in the L1 ball of radius alpha, confined to the square
[-L, L]^2, maximising (1/T) oint phi d theta. If (theta(t), phi(t)) is feasible for
(L, alpha), then (lambda theta(t / mu), lambda phi(t / mu)) is feasible for
(lambda L, alpha lambda / mu^2), with area x lambda^2 and period x mu. Taking
mu = sqrt(lambda / k) maps the normalised problem (L = 1, alpha = 1) onto (lambda, k alpha):

    rate* = C(gamma) L^(3/2) alpha^(1/2),    T* = tau*(gamma) sqrt(L / alpha)             (4)

(area ~ L^2; period ~ sqrt(L / alpha), the time to swing across the window at bounded
angular acceleration; C, tau* pure numbers). The bang-bang loop that attains it in free mode
is the Lie-bracket cycle: the acceleration at the four vertices of (2) in turn, eps each
(T = 4 eps), theta'' = alpha [+1, 0, -1, 0], phi'' the same a quarter period earlier. The
periodic, zero-mean solution is piecewise parabolic: omega_y runs -alpha eps / 2 ->
+alpha eps / 2, holds, returns, holds; theta spans +-(3/8) alpha eps^2; quarter by quarter
oint phi d theta = (1/24 + 1/6 + 1/24 + 1/6) alpha^2 eps^4, so

    Delta psi = (5/12) alpha^2 eps^4 per cycle,   rate = (5/48) alpha^2 eps^3             (5)

(the bracket's eps^3 law; the published primitives, alpha = 2 a (0.25 mN) / I = 18 rad/s^2,
give 0.99 deg/s at eps = 0.08 s and 15.4 deg/s at 0.2 s, as the stabilised bracket
measures). Growing eps fills the window at (3/8) alpha eps^2 = L:

    eps* = sqrt(8 L / (3 alpha)),  tau* = 4 sqrt(8/3) = 6.53,
    C = (5/48) (8/3)^(3/2) = 0.4536.                                                     (6)

:func:`continuous_constant` solves the normalised problem numerically (a non-convex QP,
below): C(inf) = 0.454, tau* = 6.57 -- the bracket cycle at full differential thrust, tuned
to fill the window, is the optimum to 0.1 %. With the hover budget (3) the vertices can be
held only part of the time: C(0.327) = 0.37 (paper), C(0.8175) = 0.448 (physical).
Corrections to (4): large angles (the sec^2 weights of (1) add yaw, the kinematics' cross
terms change the swing) and the zero-order hold: eps* = 1.2 control steps for the
``physical`` preset at L = 10 deg (alpha = 3050 rad/s^2), so the loop cannot be shaped and,
between control steps, the attitude overshoots the sampled window.

Small-angle ZOH problem (:func:`small_angle_optimum`). With piecewise-constant u over steps
of h and a half-period-antisymmetric pattern (second half = minus the first, which the exact
equations respect when omega_z = 0), the linear kinematics give the periodic orbit's initial
state, every sampled angle and the yaw per period (oint phi d theta of the piecewise
parabolas, integrated exactly) as linear / quadratic functions of u: a non-convex QP solved by
SLSQP from several starts. It is the prediction at the preset's own control rate.

Full-physics optimiser (:func:`yaw_limit`)
------------------------------------------
1. Orbit, one period P (even) at a time: SLSQP on the half pattern u (P/2, 2) (box; hover:
   the L1 budget (3) through slacks) and the orbit's initial attitude and rates, maximising
   psi(P/2) subject to x(P/2) = -x(0) (theta, phi, omega_x, omega_y; the second half is then
   the mirror image and torques sum to zero) and per-step window rows (the largest +-theta,
   +-phi over every substep, or at the control step plus an 80 deg guard over its substeps;
   the Euler angles are singular at 90 deg), window L (1 - 1e-6). Every value and its exact
   Jacobian come from one forward and one reverse-mode pass of a float64 torch rollout of
   :func:`ionocraft.dynamics.torch_rhs` with the preset's integrator and substeps (the
   operations of :mod:`ionocraft.integrators`; equal to ``BatchSimulator`` to 1e-15): the
   decision vector is replicated across the batch and copy i back-propagates output i.
   Multiple shooting: the half period is cut into segments of 4 control steps rolled out
   side by side with continuity equalities, so a Jacobian costs a 4-step rollout whatever P.
   Warm start: the small-angle optimum at that P made periodic in the full physics by
   Newton. Periods: around the small-angle ZOH optimum, extended while the best is at an
   edge of the searched set; restarts (perturbed warm starts) at the best period.
2. Polish: Newton on the initial state (single shooting) makes the orbit periodic to
   ~1e-15; if a sample still leaves the window the torques are scaled by the excess (~1e-6)
   and the orbit re-solved.
3. Start-up from rest onto the orbit, S = max(4, P/2) steps, entering at the phase whose
   small-angle steering is cheapest (3 tried): SLSQP (multiple shooting, maximising the yaw
   gained on the way) inside the window, then Gauss-Newton to ~1e-13.
4. Verification: the schedule (start-up, then the period repeated, 1000 steps) is flown in
   :class:`ionocraft.sim.BatchSimulator` with zero noise; every reported yaw rate is
   |psi_end - psi_0| / T of that flight. The window is checked at every control step (the
   simulator's states) and at every substep (the same Numba kernel one substep at a time).

Robustness (:func:`robustness`): the verified schedule under the preset's state noise with
:class:`ionocraft.control.periodic.PeriodicPatternController` (PD on roll/pitch around the
nominal trajectory): crash rate (|theta| or |phi| > ``max_attitude_rad``) and yaw kept, with
the noise-only null (same loop, hover forces, zero reference).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.control.periodic import PeriodicPattern, PeriodicPatternController
from ionocraft.params import PHI, PSI, THETA, IonocraftParams, get_preset

COLLECTIVES = ("free", "hover")
ENFORCE_MODES = ("substep", "control")
FORCE_RANGES = ("planner", "actuator")
DEFAULT_WINDOWS_DEG = (10.0, 20.0, 30.0, 45.0)
GUARD_RAD = math.radians(80.0)
"""Every substep stays within +-80 deg in both angles (the Euler-angle model is singular at
90 deg); a guard, not the window."""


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


# ---------------------------------------------------------------------- torch machinery
_RHS: dict[str, Any] = {}


def _torch_rhs() -> Any:
    if "f" not in _RHS:
        from ionocraft.dynamics import torch_rhs

        _RHS["f"] = torch_rhs()
    return _RHS["f"]


def _substep(x: list[Any], u: list[Any], p: list[float], dt: float, method: str) -> list[Any]:
    """One integrator substep on a list-of-rows state: the operations of
    :func:`ionocraft.integrators.euler_step` / ``rk4_step``, out of place (autograd)."""
    rhs = _torch_rhs()
    n = len(x)
    k1: list[Any] = [None] * n
    rhs(k1, x, u, p)
    if method == "euler":
        return [x[i] + dt * k1[i] for i in range(n)]
    half = 0.5 * dt
    k2: list[Any] = [None] * n
    rhs(k2, [x[i] + half * k1[i] for i in range(n)], u, p)
    k3: list[Any] = [None] * n
    rhs(k3, [x[i] + half * k2[i] for i in range(n)], u, p)
    k4: list[Any] = [None] * n
    rhs(k4, [x[i] + dt * k3[i] for i in range(n)], u, p)
    sixth = dt / 6.0
    return [x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(n)]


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

    from ionocraft.dynamics import pack_params

    p = [float(v) for v in pack_params(params)[0]]
    x = [x0[:, i] for i in range(12)]
    ctrl = [torch.stack(x)]
    sub = []
    dt, n_sub, method = params.dynamics_dt_s, params.substeps, params.integrator
    for k in range(forces.shape[1]):
        u = [forces[:, k, i] for i in range(4)]
        for _ in range(n_sub):
            x = _substep(x, u, p, dt, method)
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


# ------------------------------------------------------------------------ the optimiser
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


def _x0(y: Any) -> Any:
    """(B, 12) states from y (B, 4) = theta, phi, omega_x, omega_y (the rest zero)."""
    import torch

    z = torch.zeros(y.shape[0], dtype=y.dtype)
    return torch.stack((z, z, z, z, y[:, 0], y[:, 1], z, z, z, y[:, 2], y[:, 3], z), dim=1)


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
            ctrl, _ = rollout_torch(st.params, _x0(torch.tensor(start[None])), f)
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
        ctrl, sub = rollout_torch(st.params, _x0(states.reshape(b * k, 4)), fseg)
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
        ctrl, sub = rollout_torch(st.params, _x0(torch.tensor(y[None])), forces)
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


# ------------------------------------------------------------------------ verification
def fly(params: IonocraftParams, forces: NDArray[np.float64]) -> dict[str, Any]:
    """Fly a force schedule (N, 4) from rest in ``BatchSimulator`` (noise 0, one robot).

    Also integrates the same schedule one substep at a time with the simulator's kernel
    (:func:`ionocraft.sim.advance` with one substep) to see the attitude between control
    steps. Returns control-step states (N + 1, 12), substep (theta, phi) (N * substeps, 2)
    and the largest gap between the two at control steps (should be ~0).
    """
    from ionocraft.robots import RobotBatch
    from ionocraft.sim import BatchSimulator, advance

    forces = np.asarray(forces, dtype=float)
    sim = BatchSimulator(params, noise_std=0.0)
    sim.reset(np.zeros((1, 12)))
    states = [sim.state[0].copy()]
    for f in forces:
        states.append(sim.step(f[None])[0].copy())
    ctrl = np.array(states)
    packed = np.ascontiguousarray(RobotBatch.nominal(params, 1).packed)
    x = np.zeros((1, 12))
    sub = np.empty((len(forces) * params.substeps, 2))
    gap = 0.0
    lo, hi = sim.low, sim.high
    for k, f in enumerate(forces):
        u = np.ascontiguousarray(np.clip(f, lo, hi)[None])
        for j in range(params.substeps):
            advance(x, u, packed, params.dynamics_dt_s, 1, params.integrator)
            sub[k * params.substeps + j] = x[0, [THETA, PHI]]
        gap = max(gap, float(np.abs(x[0] - ctrl[k + 1]).max()))
    return {"ctrl": ctrl, "sub": sub, "substep_gap": gap}


def loop_stats(ctrl: NDArray[np.float64], sub: NDArray[np.float64], period_steps: int,
               n_sub: int, control_dt_s: float) -> dict[str, float]:
    """One period of a flight: amplitudes, phase (phi relative to theta, fundamental), yaw per
    period and the loop integrals oint phi d theta and oint tan(phi) sec(theta) d theta."""
    p = int(period_steps)
    th_c, ph_c = ctrl[:p, THETA], ctrl[:p, PHI]
    k = np.arange(p)
    e = np.exp(-2j * np.pi * k / p)
    th1, ph1 = (th_c * e).sum() * 2 / p, (ph_c * e).sum() * 2 / p
    seg = np.concatenate([ctrl[:1, [THETA, PHI]], sub[:p * n_sub]])
    th, ph = seg[:, 0], seg[:, 1]
    dth = np.diff(th)
    mid_ph = 0.5 * (ph[1:] + ph[:-1])
    mid_th = 0.5 * (th[1:] + th[:-1])
    return {"theta_amp_deg": float(np.degrees(np.abs(th).max())),
            "phi_amp_deg": float(np.degrees(np.abs(ph).max())),
            "theta_fundamental_deg": float(np.degrees(abs(th1))),
            "phi_fundamental_deg": float(np.degrees(abs(ph1))),
            "phase_deg": float(np.degrees(np.angle(ph1 / th1))) if abs(th1) > 0 else float("nan"),
            "yaw_per_period_rad": float(ctrl[p, PSI] - ctrl[0, PSI]),
            "loop_area_rad": float(np.sum(mid_ph * dth)),
            "loop_weighted_rad": float(np.sum(np.tan(mid_ph) / np.cos(mid_th) * dth)),
            "period_s": p * control_dt_s}


# -------------------------------------------------------------------------- robustness
def robustness(params: IonocraftParams, pattern: PeriodicPattern, n_flights: int = 20,
               seed: int = 0, *, horizon_steps: int | None = None,
               natural_frequency_rad_s: float | None = None, damping: float = 0.7,
               force_range: tuple[float, float] | None = None) -> dict[str, Any]:
    """The pattern under ``params.noise_std`` with PD tracking of its nominal trajectory.

    ``n_flights`` robots from rest (nominal model), noise from ``default_rng(seed)``; a robot
    crashes when |theta| or |phi| exceeds ``params.max_attitude_rad`` at a control step and is
    then taken out (its yaw counts until the crash). Returns the crash rate, the mean
    |psi_end - psi_0| / T over survivors and over all robots (deg/s), its signed mean over all
    robots (positive: the nominal pattern's direction; ~0 for the null), the median over robots
    of the largest |theta| or |phi| at a control step (deg), the nominal rate, and the same
    statistics for the noise-only null (hover forces, zero reference).
    """
    from ionocraft.robots import RobotBatch
    from ionocraft.sim import BatchSimulator

    n = int(horizon_steps or params.max_steps)
    if n_flights < 1:
        raise ValueError(f"n_flights must be >= 1, got {n_flights}")
    wn = natural_frequency_rad_s
    if wn is None:
        wn = 4.0 if params.lever_arm_applied_twice else 40.0
    forces = pattern.schedule(n)
    nominal = fly(params, forces)["ctrl"]
    t = n * params.control_dt_s
    out: dict[str, Any] = {"n_flights": int(n_flights), "natural_frequency_rad_s": wn,
                           "damping": damping, "noise_std": params.noise_std,
                           "nominal_deg_s": float(np.degrees(abs(nominal[-1, PSI]) / t))}
    hover = np.full((1, 4), params.hover_force_N)
    for name, ff, ref in (("tracked", forces, nominal), ("null", hover, None)):
        rng = np.random.default_rng(seed)
        sim = BatchSimulator(params, RobotBatch.nominal(params, n_flights), noise_std=None,
                             rng=rng)
        sim.reset(np.zeros((n_flights, 12)))
        ctl = PeriodicPatternController(ff, ref, params, natural_frequency_rad_s=wn,
                                        damping=damping, force_range=force_range)
        alive = np.ones(n_flights, dtype=bool)
        psi_end = np.zeros(n_flights)
        max_att = np.zeros(n_flights)
        crash_step = np.full(n_flights, -1)
        for k in range(n):
            u = ctl.act(sim.state)
            u[~alive] = params.hover_force_N
            st_ = sim.step(u)
            bad = alive & ((np.abs(st_[:, THETA]) > params.max_attitude_rad)
                           | (np.abs(st_[:, PHI]) > params.max_attitude_rad))
            psi_end[alive] = st_[alive, PSI]
            max_att[alive] = np.maximum(max_att[alive], np.abs(st_[alive][:, [THETA, PHI]]).max(1))
            crash_step[bad] = k + 1
            alive &= ~bad
            sim.state[~alive] = 0.0  # taken out: parked at rest so it cannot go singular
        rates = np.degrees(np.abs(psi_end)) / t
        sign = 1.0 if nominal[-1, PSI] >= 0 else -1.0  # the pattern's direction
        signed = np.degrees(sign * psi_end) / t
        out[name] = {"crash_rate": float(1 - alive.mean()),
                     "yaw_deg_s_survivors": float(rates[alive].mean()) if alive.any()
                     else float("nan"),
                     "yaw_deg_s_all": float(rates.mean()),
                     "signed_yaw_deg_s_all": float(signed.mean()),
                     "max_attitude_deg_median": float(np.degrees(np.median(max_att))),
                     "first_crash_s": (float(crash_step[crash_step > 0].min()
                                             * params.control_dt_s)
                                       if (crash_step > 0).any() else None)}
    out["kept_fraction"] = (out["tracked"]["yaw_deg_s_survivors"] / out["nominal_deg_s"]
                            if out["nominal_deg_s"] > 0 else float("nan"))
    return out


# --------------------------------------------------------------------------- front end
@dataclass
class YawLimitResult:
    """A verified yaw limit. Rates in deg/s, angles in deg, from the BatchSimulator flight."""

    preset: str
    window_deg: float
    collective: str
    enforce: str
    force_range_N: tuple[float, float]
    yaw_rate_deg_s: float
    """|psi_end - psi_0| / T of the verified 10 s flight from rest."""
    orbit_yaw_rate_deg_s: float
    """Yaw per period / period of the periodic orbit (the sustained rate)."""
    period_steps: int
    period_s: float
    startup_steps: int
    theta_amp_deg: float
    phi_amp_deg: float
    phase_deg: float
    respected_control: bool
    respected_substep: bool
    max_attitude_control_deg: float
    max_attitude_substep_deg: float
    altitude_change_m: float
    mean_thrust_over_weight: float
    predicted_deg_s: float
    """Scaling law (4), small angles, continuous time."""
    predicted_zoh_deg_s: float
    """Small-angle optimum at the preset's control rate and sampling."""
    loop_area_rad: float
    loop_weighted_rad: float
    yaw_per_period_rad: float
    periods_searched: list[int]
    rates_by_period_deg_s: dict[int, float]
    best_period_at_edge: bool
    torque_scale: float
    startup_residual: float
    substep_gap: float
    horizon_s: float
    wall_s: float
    pattern: PeriodicPattern = field(repr=False)
    robustness: dict[str, Any] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def claimed_respected(self) -> bool:
        """Window respected at the samples it was optimised for (``enforce``)."""
        return self.respected_substep if self.enforce == "substep" else self.respected_control

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["pattern"] = self.pattern.to_dict()
        d["rates_by_period_deg_s"] = {str(k): v for k, v in self.rates_by_period_deg_s.items()}
        d["force_range_N"] = list(self.force_range_N)
        d["claimed_respected"] = self.claimed_respected
        return d

    def row(self) -> dict[str, Any]:
        """The table's fields (plain values)."""
        d = self.to_dict()
        d.pop("pattern")
        return d


MIN_WINDOW_DEG = 0.01
"""The smallest attitude window (deg): 0.17 mrad, finer than an IMU on this robot resolves;
far below it the optimiser's scaling underflows (a window of 1e-300 deg divided by zero)."""


def _check_inputs(window_deg: Any, collective: str, enforce: str) -> None:
    try:
        w = float(window_deg)
    except (TypeError, ValueError):
        w = float("nan")
    if isinstance(window_deg, bool) or not (math.isfinite(w) and MIN_WINDOW_DEG <= w < 90):
        raise ValueError(f"window_deg must be in [{MIN_WINDOW_DEG:g}, 90) degrees, got "
                         f"{window_deg!r}")
    if collective not in COLLECTIVES:
        raise ValueError(f"unknown collective {collective!r}; choose from {COLLECTIVES}")
    if enforce not in ENFORCE_MODES:
        raise ValueError(f"unknown enforce mode {enforce!r}; choose from {ENFORCE_MODES}")


def _samples_for(q: int, period_steps: int) -> int:
    """Window samples per step in the small-angle problem: all substeps for short periods,
    fewer for long ones (the QP's size; the full-physics optimiser checks every sample)."""
    return max(1, min(q, 40 // max(1, period_steps)))


def candidate_periods(params: IonocraftParams, act: Actuation, window_rad: float,
                      collective: str, enforce: str, n_periods: int = 4,
                      seed: int = 0) -> tuple[list[int], dict[int, dict[str, Any]]]:
    """Even periods around the small-angle ZOH optimum, and that optimum per period."""
    pred = predicted_rate(act, window_rad, collective)
    dt = params.control_dt_s
    gamma = act.gamma if collective == "hover" else math.inf
    q = params.substeps if enforce == "substep" else 1
    p_c = max(2.0, pred["period_s"] / dt)
    cache: dict[int, dict[str, Any]] = {}

    def solve(pp: int) -> dict[str, Any]:
        if pp not in cache:
            cache[pp] = small_angle_optimum(pp, dt, act.alpha_x, act.alpha_y, window_rad,
                                            gamma, _samples_for(q, pp), starts=1, seed=seed)
        return cache[pp]

    if p_c >= 16:  # ZOH barely matters: the continuous-time T* is a good centre
        grid = sorted({max(2, 2 * int(round(p_c * f / 2))) for f in (0.8, 1.0, 1.25)})
    else:  # a few control steps per loop: scan every even period
        grid = list(range(2, max(8, 2 * math.ceil(1.25 * p_c)) + 1, 2))
    rates = {pp: solve(pp)["rate_rad_s"] for pp in grid}
    best = max(rates, key=lambda k: rates[k])
    # refine around the best with the requested number of periods
    step = max(2, 2 * int(round(0.1 * best / 2)))
    picks = [best]
    k = 1
    while len(picks) < n_periods:
        for cand in (best + k * step, best - k * step):
            if cand >= 2 and cand not in picks and len(picks) < n_periods:
                picks.append(cand)
        k += 1
    for pp in picks:
        solve(pp)
    return sorted(picks), cache


def yaw_limit(preset: str | IonocraftParams = "paper", window_deg: float = 20.0,
              collective: str = "free", *, enforce: str = "substep",
              periods: list[int] | None = None, n_periods: int = 3, starts: int = 2,
              maxiter: int = 60, startup_fraction: float = 0.5, seed: int = 0,
              horizon_s: float = 10.0, force_range: str | tuple[float, float] = "planner",
              noise_flights: int = 0, extend: int = 4, authority: float = 1.0,
              feedback_rad_s: float | None = None) -> YawLimitResult:
    """The highest yaw rate sustained inside the window, verified in ``BatchSimulator``.

    Args:
        preset: ``"paper"``, ``"physical"`` or parameters (nominal robot).
        window_deg: L in degrees, 0 < L < 90.
        collective: ``"free"`` or ``"hover"`` (mean thrust over each period = m g, exactly).
        enforce: window at every ``"substep"`` (1 ms) or every ``"control"`` step.
        periods: periods P (even numbers of control steps) to search; default ``n_periods``
            around the small-angle ZOH optimum, extended (at most ``extend`` times) while the
            best is at the edge of the set, then refined once halfway to the best's better
            neighbour.
        starts: SLSQP starts at the best period: the small-angle optimum, then perturbed
            copies of it (every other period gets the small-angle start only).
        maxiter: SLSQP iterations per start (orbit and start-up).
        startup_fraction: start-up length S = max(4, ceil(fraction * P)) control steps
            (doubled once if the orbit cannot be reached in the window).
        seed: seeds the perturbed starts (same seed, same result).
        horizon_s: flight length T of the verified rate (10 s).
        force_range: ``"planner"`` (``params.planner_force_range_N``), ``"actuator"``
            (0 .. ``max_force_N``) or (lo, hi) in N.
        noise_flights: if > 0, also run :func:`robustness` with this many noisy flights.
        authority: share of the force range the pattern may use: it is optimised over
            (lo, lo + authority (hi - lo)), while the feedback of :func:`robustness` keeps the
            whole range (lo, hi) -- headroom for tracking under noise.
        feedback_rad_s: w_n of that feedback (default: 4 rad/s for ``paper``, 40 for
            ``physical``).
    """
    t_start = time.perf_counter()
    _check_inputs(window_deg, collective, enforce)
    params = get_preset(preset)
    full = actuation_for(params, force_range)
    if not 0.0 < authority <= 1.0:
        raise ValueError(f"authority must be in (0, 1], got {authority}")
    act = full if authority == 1.0 else actuation_for(
        params, (full.lo, full.lo + authority * full.span))
    if starts < 1 or maxiter < 1 or n_periods < 1:
        raise ValueError("starts, maxiter and n_periods must be >= 1")
    if isinstance(noise_flights, bool) or not isinstance(noise_flights, int | np.integer) or (
            noise_flights < 0):
        raise ValueError(f"noise_flights must be an integer >= 0, got {noise_flights!r}")
    n_steps = horizon_s / params.control_dt_s
    if not (horizon_s > 0 and abs(n_steps - round(n_steps)) < 1e-9):
        raise ValueError(f"horizon_s must be a positive multiple of {params.control_dt_s} s")
    n_steps = int(round(n_steps))
    big_l = math.radians(window_deg)
    st = _Setup(params, act, big_l, collective, enforce)
    notes: list[str] = []
    auto = periods is None
    if periods is not None:
        periods = sorted({int(p) for p in periods})
        if not periods or any(p < 2 or p % 2 for p in periods):
            raise ValueError(f"periods must be even numbers >= 2, got {periods}")
        warm: dict[int, dict[str, Any]] = {}
    else:
        periods, warm = candidate_periods(params, act, big_l, collective, enforce, n_periods,
                                          seed)
    gamma = act.gamma if collective == "hover" else math.inf
    q = params.substeps if enforce == "substep" else 1
    rng = np.random.default_rng(seed)
    orbits: dict[int, dict[str, Any]] = {}

    def run(pp: int, perturb: float = 0.0) -> None:
        if pp not in warm:
            warm[pp] = small_angle_optimum(pp, params.control_dt_s, act.alpha_x, act.alpha_y,
                                           big_l, gamma, _samples_for(q, pp), 1, seed)
        r = _solve_orbit(st, warm[pp], maxiter, perturb, rng)
        r["starts"] = orbits[pp]["starts"] + 1 if pp in orbits else 1
        if pp not in orbits or (r["ok"], r["rate_rad_s"]) > (orbits[pp]["ok"],
                                                            orbits[pp]["rate_rad_s"]):
            orbits[pp] = r
        else:
            orbits[pp]["starts"] = r["starts"]

    for pp in periods:
        run(pp)
    for _ in range(extend if auto else 0):
        good = [pp for pp in orbits if orbits[pp]["ok"]]
        if not good:
            break
        bp = max(good, key=lambda k: orbits[k]["rate_rad_s"])
        have = sorted(orbits)
        step = max(2, 2 * int(round(0.1 * bp / 2)))
        if bp == have[-1]:
            run(bp + step)
        elif bp == have[0] and bp - step >= 2:
            run(bp - step)
        else:
            break
    def best_period() -> int:
        good = [pp for pp in orbits if orbits[pp]["ok"]] or list(orbits)
        return max(good, key=lambda k: orbits[k]["rate_rad_s"])

    if auto:  # one refinement: halfway to the better neighbour of the best period
        bp, have = best_period(), sorted(orbits)
        i = have.index(bp)
        nbrs = [have[j] for j in (i - 1, i + 1) if 0 <= j < len(have)]
        if nbrs:
            nb = max(nbrs, key=lambda k: orbits[k]["rate_rad_s"] if orbits[k]["ok"] else -1e300)
            mid = 2 * int(round((bp + nb) / 4))
            if mid not in orbits:
                run(mid)
    # restarts (perturbed small-angle optima) where it matters: at the best period
    bp = best_period()
    for _ in range(starts - 1):
        run(bp, 0.3)
    good_orbits = [o for o in orbits.values() if o["ok"]]
    if not good_orbits:
        notes.append("no orbit met periodicity and the window; the best is reported")
    orbit = max(good_orbits or list(orbits.values()), key=lambda o: o["rate_rad_s"])
    p = orbit["period_steps"]
    searched = sorted(orbits)
    edge = len(searched) > 1 and p in (searched[0], searched[-1])
    if edge:
        notes.append(f"best period {p} is at the edge of the searched set {searched}")
    s_steps = max(4, math.ceil(startup_fraction * p))
    su = _solve_startup(st, orbit, s_steps, maxiter)
    if su["residual"] > 1e-9 or not su["in_window"]:
        su2 = _solve_startup(st, orbit, 2 * s_steps, maxiter)
        if (su2["in_window"], -su2["residual"]) > (su["in_window"], -su["residual"]):
            su = su2
    if su["residual"] > 1e-9 or not su["in_window"]:
        notes.append(f"start-up not exact (residual {su['residual']:.1e}, in window: "
                     f"{su['in_window']})")
    period_forces = np.roll(orbit["flight"]["forces"], -su["phase"], axis=0)
    pattern = PeriodicPattern(su["forces"], period_forces, params.control_dt_s)
    schedule = pattern.schedule(n_steps)
    flight = fly(params, schedule)
    ctrl, sub = flight["ctrl"], flight["sub"]
    t_flight = n_steps * params.control_dt_s
    max_c = float(np.abs(ctrl[:, [THETA, PHI]]).max())
    max_s = float(max(np.abs(sub).max(), max_c))
    tail = ctrl[pattern.startup_steps:]
    sub_tail = sub[pattern.startup_steps * params.substeps:]
    stats = loop_stats(tail, sub_tail, p, params.substeps, params.control_dt_s)
    pred = predicted_rate(act, big_l, collective)
    zoh = max(v["rate_rad_s"] for v in warm.values())
    by_period = {pp: math.degrees(o["rate_rad_s"]) for pp, o in sorted(orbits.items())
                 if o["ok"]}
    if flight["substep_gap"] > 1e-9:
        notes.append(f"substep replay differs from BatchSimulator by {flight['substep_gap']:.2e}")
    result = YawLimitResult(
        preset=params.name, window_deg=float(window_deg), collective=collective,
        enforce=enforce, force_range_N=(act.lo, act.hi),
        yaw_rate_deg_s=float(np.degrees(abs(ctrl[-1, PSI] - ctrl[0, PSI])) / t_flight),
        orbit_yaw_rate_deg_s=float(np.degrees(stats["yaw_per_period_rad"]) / stats["period_s"]),
        period_steps=p, period_s=p * params.control_dt_s, startup_steps=pattern.startup_steps,
        theta_amp_deg=stats["theta_amp_deg"], phi_amp_deg=stats["phi_amp_deg"],
        phase_deg=stats["phase_deg"],
        respected_control=max_c <= big_l, respected_substep=max_s <= big_l,
        max_attitude_control_deg=math.degrees(max_c), max_attitude_substep_deg=math.degrees(max_s),
        altitude_change_m=float(ctrl[-1, 2] - ctrl[0, 2]),
        mean_thrust_over_weight=float(schedule.sum(axis=1).mean() / params.weight_N),
        predicted_deg_s=math.degrees(pred["rate_rad_s"]), predicted_zoh_deg_s=math.degrees(zoh),
        loop_area_rad=stats["loop_area_rad"], loop_weighted_rad=stats["loop_weighted_rad"],
        yaw_per_period_rad=stats["yaw_per_period_rad"], periods_searched=searched,
        rates_by_period_deg_s=by_period, best_period_at_edge=edge,
        torque_scale=float(orbit["scale"]), startup_residual=float(su["residual"]),
        substep_gap=float(flight["substep_gap"]), horizon_s=t_flight, wall_s=0.0,
        pattern=pattern, notes=notes)
    if noise_flights > 0:
        result.robustness = robustness(params, pattern, noise_flights, seed,
                                       horizon_steps=n_steps, force_range=(full.lo, full.hi),
                                       natural_frequency_rad_s=feedback_rad_s)
    result.wall_s = time.perf_counter() - t_start
    return result


def yaw_limit_rows(preset: str = "paper", windows: tuple[float, ...] = DEFAULT_WINDOWS_DEG,
                   collectives: tuple[str, ...] = COLLECTIVES, seed: int = 0, *,
                   enforce: tuple[str, ...] = ("substep",), noise_flights: int = 0,
                   **kwargs: Any) -> list[dict[str, Any]]:
    """One plain dict per (window, collective, enforce): :meth:`YawLimitResult.row` plus the
    pattern's forces; deterministic for a given seed. ``kwargs`` go to :func:`yaw_limit`."""
    rows = []
    for e in enforce:
        for c in collectives:
            for w in windows:
                r = yaw_limit(preset, w, c, enforce=e, seed=seed, noise_flights=noise_flights,
                              **kwargs)
                d = r.row()
                d["pattern"] = r.pattern.to_dict()
                rows.append(d)
    return rows


__all__ = ["COLLECTIVES", "DEFAULT_WINDOWS_DEG", "ENFORCE_MODES", "FORCE_RANGES", "Actuation",
           "YawLimitResult", "actuation_for", "candidate_periods", "continuous_constant", "fly",
           "forces_from_differentials", "loop_stats", "predicted_rate", "project_differentials",
           "robustness", "rollout_torch", "small_angle_optimum", "small_angle_rate",
           "yaw_limit", "yaw_limit_rows"]
