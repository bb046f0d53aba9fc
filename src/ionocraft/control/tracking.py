"""Identify, then track: the yaw-limit pattern flown with attitude feedback, each robot's
torque gains identified from its model.

No sampling. The controller is one periodic pattern (:func:`ionocraft.control.yaw_limit.
yaw_limit` of window ``window_deg``, optimised over the share ``authority`` of the force range,
(lo, lo + authority (hi - lo)), so that the feedback keeps headroom at the top of every
thruster's range; a thruster the pattern holds at lo still cannot go lower) and PD tracking
of the pattern's noise-free attitude trajectory (as
:class:`ionocraft.control.periodic.PeriodicPatternController`). What comes from the model is
how strongly each robot turns: from rest, with one axis excited at a time, the roll/pitch
rates obey exactly

    omega_x' = tau_x / I_xx,     omega_y' = tau_y / I_yy                     (rad/s^2, N m)

so one control step (dt, zero-order hold) from rest changes them by dt tau / I. The model's
one-step prediction from the level, resting state, for actions hover + the minimum-norm
force change of torques tau_x (or tau_y) in {-t, -t/2, 0, t/2, t}, fitted by least squares,
gives each robot's slope b_hat = dt / I_hat per axis and with it the gain ratio
k = I_hat / I_nominal = b_nominal / b_hat (a robot axis whose model shows no positive
response, or a ratio outside [0.5, 2], flies with k = 1). The robot's controller is then

    F(t) = F_pattern(t) + torque_to_forces((k_x - 1) tau_x,pat(t), (k_y - 1) tau_y,pat(t))
           + torque_to_forces(I_hat,x a_x, I_hat,y a_y)
    a_x = -(w_n^2 (phi - phi_ref) + 2 zeta w_n (omega_x - omega_x,ref))   (and theta, omega_y)

clipped to the force range. The first term rescales the pattern's torques so that a robot of
inertia I_hat flies the nominal robot's attitude trajectory (exactly where nothing clips and
I_xx = I_yy; with I_xx != I_yy the gyroscopic term (I_xx - I_yy) omega_x omega_y / I_zz makes
a small omega_z); the second is PD around that trajectory designed on I_hat. The model's error
shows up as loop amplitude (a too-large loop leaves the window). Any rollout model works: the
learned models, or :class:`~ionocraft.models.oracle.TrueDynamics` (the oracle: exact
inertia). The reward and the horizon are not used (the pattern is the objective's optimum
already; the identification looks one step ahead).

Spin trim (``spin_feedback_per_s`` g > 0; off by default). The robot has no yaw torque, so
Euler's equation for yaw is

    I_zz omega_z' = (I_xx - I_yy) omega_x omega_y                              (N m)

and on an asymmetric robot any mean of omega_x omega_y over the loop (a loop flown with
gains a few per cent off makes one) spins omega_z up without bound. The trim shears each
robot's reference loop in the (theta, phi) plane,

    phi_ref + lambda (theta_ref - mean theta_ref),   omega_x,ref + lambda omega_y,ref,
    tau_x + lambda I_hat,x tau_y,pat / I_yy,nominal (its feedforward),

which keeps the loop's area, so its yaw per period, and adds lambda <omega_y,ref^2> to
<omega_x omega_y>. Per robot, from its measured states:

    kappa_hat = least squares of (omega_z(t+1) - omega_z(t)) / dt on the step's mean
                omega_x omega_y and a constant, over the flight so far       (1)
    omega_z_bar = mean measured omega_z over the last period                 (rad/s)
    lambda = clip(-(g omega_z_bar + g^2/4 int omega_z_bar dt) / (kappa_hat <omega_y,ref^2>)
                  - <omega_x omega_y>_ref / <omega_y,ref^2>, +-max_shear)

(the integral only while lambda is inside its clip; lambda = 0 until two periods of samples
and while |kappa_hat| < :data:`KAPPA_MIN` or within :data:`KAPPA_T` standard errors of zero:
a robot that shows no gyroscopic yaw needs no trim). The plant being mean omega_z' = kappa
(e + lambda <omega_y^2>), e the loop's unknown <omega_x omega_y> error, this is PI control,
critically damped (a double pole at -g/2), so omega_z_bar settles at zero (proportional action alone
would leave kappa e / g of spin, yaw that the loop did not make). The step mean of
omega_x omega_y in (1) is the mean of its two ends, coarse on the physical preset's 8-step
loop (kappa_hat 1.1-1.7x the true (I_xx - I_yy) / I_zz, right in sign): it only sets the
trim's loop gain.

Online gains (``online_gains``; off by default). The model's one-step response can name a
robot's inertia tens of per cent wrong (on the ``physical`` preset, where its attitude
dynamics are fast, trained models put some robots' I_yy 30-45 % high), and a loop flown
with wrong gains has an <omega_x omega_y> error larger than the spin trim's clip can cancel.
With the option on, each robot's roll and pitch inertia are also measured in flight from its
own states and the torques actually applied (the forces after clipping):

    1 / I_hat_a = least squares slope of (omega_a(t+1) - omega_a(t)) / dt on tau_a(t)
                  (with a constant), a in {x, y}, over the flight so far    (1 / kg m^2)  (2)

and once a slope has :data:`ONLINE_MIN_PERIODS` periods of samples and is
:data:`ONLINE_T` standard errors above zero, and its ratio to the nominal inertia lies in
:data:`RATIO_BOUNDS`, the robot flies with it in place of the model's (which it flies with
until then, and again after a reset).
"""

from __future__ import annotations

import logging
import weakref
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.control.periodic import attitude_pd, orbit_phase
from ionocraft.control.stabilised import SIGN_X, SIGN_Y, torque_to_forces
from ionocraft.params import N_ACTIONS, N_STATES, OMEGA_X, OMEGA_Y, OMEGA_Z, PHI, THETA, get_preset
from ionocraft.rewards import Reward

log = logging.getLogger("ionocraft")

_UNRESPONSIVE: weakref.WeakKeyDictionary[Any, set[int]] = weakref.WeakKeyDictionary()
"""model -> the robots already reported as showing no torque response: a trial's re-flown
robots get a new planner over the same model, and the warning is not repeated for them."""

RATIO_BOUNDS = (0.5, 2.0)
"""An identified I_hat / I_nominal outside these bounds is not believed: that robot axis flies
with the nominal inertia (a model trained on a few rows can claim anything; the assembly
variation is +-15 %). ``identified_ratio`` keeps the raw value."""

KAPPA_MIN = 0.002
"""Below this |kappa_hat| = |I_xx - I_yy| / I_zz (the robot's measured gyroscopic yaw
coupling) the spin trim stays off for that robot."""

KAPPA_T = 3.0
"""... and while |kappa_hat| is within this many standard errors of zero (noise)."""

ONLINE_MIN_PERIODS = 2
"""Periods of samples (at least 20 steps) before an online inertia estimate, eq. (2), is
used."""

ONLINE_T = 20.0
"""... and its slope must be this many standard errors above zero (about 5 % relative)."""

IDENTIFY_FRACTIONS = (-1.0, -0.5, 0.0, 0.5, 1.0)
"""Torque probes as fractions of the largest torque whose force change keeps every thruster
within (lo, hi) around hover."""


def _robots(mask: NDArray[np.bool_]) -> list[int]:
    """The robots (rows) of an (R, 2) mask with any axis set."""
    return np.nonzero(mask.any(axis=1))[0].tolist()


@lru_cache(maxsize=16)
def tracked_schedule(preset: str, window_deg: float, authority: float, collective: str,
                     force_range: tuple[float, float]) -> Any:
    """The limit pattern (a :class:`~ionocraft.control.periodic.PeriodicPattern`) of
    ``window_deg`` whose differential thrust uses the share ``authority`` of ``force_range``:
    the yaw limit over the range (lo, lo + authority (hi - lo)) (cached per process)."""
    from ionocraft.control.yaw_limit import yaw_limit

    return yaw_limit(preset, window_deg, collective, starts=1, force_range=force_range,
                     authority=authority).pattern


def _ls_terms(p: NDArray[np.float64], d: NDArray[np.float64]) -> NDArray[np.float64]:
    """One sample of a running least-squares fit of d on p (with a constant), as the
    increments (1, p, p^2, d, p d, d^2) of its sums, on a new last axis."""
    return np.stack([np.ones_like(d), p, p * p, d, p * d, d * d], -1)


def _ls_fit(sums: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """Slope, its standard error and the sample count of the running fits whose sums
    (:func:`_ls_terms`) are on the last axis (NaN / inf where a fit is not yet defined)."""
    n, sp, spp, sd, spd, sdd = np.moveaxis(sums, -1, 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        sxx, sxy, syy = spp - sp * sp / n, spd - sp * sd / n, sdd - sd * sd / n
        slope = sxy / sxx
        se = np.sqrt(np.maximum(syy - slope * sxy, 0.0) / (n - 2) / sxx)
    return slope, se, n


def _axis_torques(forces: NDArray[np.float64], arm_m: float) -> NDArray[np.float64]:
    """Roll and pitch torques (..., 2) in N m of thruster forces (..., 4) in N."""
    return np.stack([forces @ SIGN_X * arm_m, forces @ SIGN_Y * arm_m], -1)


class PatternTracking:
    """The tracked limit pattern with per-robot gains identified from ``model``.

    Args:
        model: rollout model with ``returns(states, actions, reward, index)`` and
            ``n_robots`` (learned or true dynamics).
        reward: accepted for the planner interface; unused.
        window_deg: window of the pattern (deg); below the window the flight must keep, by
            the margin the noise needs.
        authority: share of the force range the pattern's differential thrust may use
            (0 < authority <= 1); the rest is left to the feedback.
        natural_frequency_rad_s, damping: the PD loop (w_n, zeta).
        identify: ``False`` uses the nominal inertia for every robot (k = 1), the baseline
            the identification is measured against.
        spin_feedback_per_s: g of the spin trim (1/s; 0: off; see the module docstring).
        online_gains: also measure each robot's roll and pitch inertia in flight, eq. (2) of
            the module docstring, and fly with it once it is reliable.
        max_shear: the trim's largest |lambda| (a round loop's largest |phi| grows by a
            factor up to sqrt(1 + lambda^2): 1.12 at 0.5, so this costs window).
        pattern: a :class:`~ionocraft.control.periodic.PeriodicPattern` to fly instead of
            the limit pattern of ``window_deg`` and ``authority`` (which takes an
            optimisation of about a minute, cached per process).
        phase: ``"clock"`` (default) flies the reference in time, start-up first;
            ``"state"`` flies, at each step, the period's step nearest the robot's state
            (:func:`~ionocraft.control.periodic.orbit_phase`; no start-up): a law of the
            state alone, which a student that sees no clock can learn from (distillation).
        collective, preset: which limit pattern; ``low``/``high``: the force range (N).
            ``preset`` is the nominal robot the controller is designed on (hover force,
            lever arm, nominal inertia, the pattern): in an MBRL run it is the preset by
            name, without the run's ``robot`` table, as a hand-designed controller knows
            only the nominal robot (the identification measures the flown one).
        horizon, rng, device: accepted for the planner interface and ignored (the
            identification is one step; the controller draws nothing).
    """

    def __init__(self, model: Any, reward: str | Reward = "progress@20", *,
                 window_deg: float = 16.0, authority: float = 0.8,
                 natural_frequency_rad_s: float = 20.0, damping: float = 0.7,
                 identify: bool = True, spin_feedback_per_s: float = 0.0,
                 max_shear: float = 0.5, online_gains: bool = False, pattern: Any = None,
                 collective: str = "free", phase: str = "clock",
                 preset: str = "paper",
                 horizon: int = 1, low: ArrayLike = 0.0, high: ArrayLike = 0.75e-3,
                 rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        if not hasattr(model, "returns") or not hasattr(model, "n_robots"):
            raise ValueError("model must provide returns(states, actions, reward, index) "
                             "and n_robots")
        if not 0.0 < float(window_deg) < 90.0:
            raise ValueError(f"window_deg must be in (0, 90), got {window_deg}")
        if not 0.0 < float(authority) <= 1.0:
            raise ValueError(f"authority must be in (0, 1], got {authority}")
        if not (float(natural_frequency_rad_s) >= 0.0 and float(damping) >= 0.0):
            raise ValueError("natural_frequency_rad_s and damping must be >= 0")
        if not (0.0 <= float(spin_feedback_per_s) < np.inf and 0.0 <= float(max_shear) < np.inf):
            raise ValueError("spin_feedback_per_s and max_shear must be finite and >= 0")
        from ionocraft.control.yaw_limit import COLLECTIVES

        if phase not in ("clock", "state"):
            raise ValueError(f"phase must be 'clock' or 'state', got {phase!r}")
        if collective not in COLLECTIVES:
            raise ValueError(f"unknown collective {collective!r}; choose from {COLLECTIVES}")
        lo, hi = float(np.min(low)), float(np.max(high))
        params = get_preset(preset)
        if not lo < params.hover_force_N < hi:
            raise ValueError(f"the hover force {params.hover_force_N:.3g} N must lie inside "
                             f"the force range ({lo}, {hi}) N")
        self.model, self.params, self.preset = model, params, preset
        self.window_deg, self.authority = float(window_deg), float(authority)
        self.wn, self.zeta = float(natural_frequency_rad_s), float(damping)
        self.identify, self.collective = bool(identify), collective
        self.spin_gain, self.max_shear = float(spin_feedback_per_s), float(max_shear)
        self.online_gains = bool(online_gains)
        self.phase = phase
        self._model_ratio: NDArray[np.float64] | None = None
        self.pattern = pattern
        self.low, self.high = lo, hi
        self.horizon = int(horizon)
        self.n_robots = int(model.n_robots)
        self._reset_feedback()
        self.inertia_nominal = np.array([params.inertia[0, 0], params.inertia[1, 1]])
        self.gain_ratio: NDArray[np.float64] | None = None
        """(R, 2) I_hat / I_nominal for roll and pitch that the robots fly with (after the
        first plan): identified, or 1 where the model showed no positive response or one
        outside :data:`RATIO_BOUNDS`."""
        self.identified_ratio: NDArray[np.float64] | None = None
        """(R, 2) the raw identified ratio (NaN where the response was not positive)."""
        self._forces: NDArray[np.float64] | None = None
        self._ref: NDArray[np.float64] | None = None
        self._torques: NDArray[np.float64] | None = None
        self.step_count = 0
        self.orbit_gap: float | None = None
        """max |x(S + P) - x(S)| of roll, pitch and their rates on the reference (closure)."""

    # ------------------------------------------------------------------ identification
    def probe_torque(self) -> float:
        """Largest |tau| (N m) whose minimum-norm force change keeps hover inside (lo, hi)."""
        f_h = self.params.hover_force_N
        margin = min(f_h - self.low, self.high - f_h)
        return float(4.0 * self.params.torque_arm_m * margin)   # each force moves tau / 4a

    def identify_gains(self) -> NDArray[np.float64]:
        """(R, 2) I_hat / I_nominal per robot from the model's one-step response (above),
        as flown (see :attr:`gain_ratio`)."""
        r = self.n_robots
        if not self.identify:
            self.identified_ratio = np.ones((r, 2))
            return np.ones((r, 2))
        fr = np.asarray(IDENTIFY_FRACTIONS) * self.probe_torque()
        zeros = np.zeros_like(fr)
        hover = np.full(N_ACTIONS, self.params.hover_force_N)
        dt = self.params.control_dt_s
        slopes = np.empty((r, 2))
        for axis, (tx, ty, col) in enumerate(((fr, zeros, OMEGA_X), (zeros, fr, OMEGA_Y))):
            acts = hover[None] + torque_to_forces(tx, ty, self.params.torque_arm_m)  # (n, 4)
            cand = torch.as_tensor(np.broadcast_to(acts[None, :, None], (r, len(fr), 1, 4))
                                   .copy())

            def rate(x: Any, u: Any, _col: int = col) -> Any:
                return x[..., _col]

            states = torch.zeros(r, N_STATES, dtype=torch.float64)
            ret = torch.as_tensor(self.model.returns(states, cand, rate, torch.arange(r)))
            w = ret.detach().double().cpu().numpy()
            centred = fr - fr.mean()
            slopes[:, axis] = (w - w.mean(1, keepdims=True)) @ centred / (centred @ centred)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = (dt / self.inertia_nominal)[None] / slopes
        ok = np.isfinite(ratio) & (ratio > 0)
        if not ok.all():
            bad = _robots(~ok)
            try:
                seen = _UNRESPONSIVE.setdefault(self.model, set())
            except TypeError:                      # a model that takes no weak reference
                seen = set()
            log.log(logging.DEBUG if seen.issuperset(bad) else logging.WARNING,
                    "tracking: the model predicts no positive roll/pitch response to "
                    "torque for robot(s) %s; they fly with the nominal inertia", bad)
            seen.update(bad)
        self.identified_ratio = np.where(ok, ratio, np.nan)
        lo, hi = RATIO_BOUNDS
        with np.errstate(invalid="ignore"):
            wild = ok & ((ratio < lo) | (ratio > hi))
        if wild.any():
            log.info("tracking: identified inertia ratio outside %s for robot(s) %s; nominal "
                     "inertia used there", RATIO_BOUNDS, _robots(wild))
        return np.where(ok & ~wild, ratio, 1.0)

    def _prepare(self) -> None:
        from ionocraft.control.yaw_limit import fly_schedule

        if self.pattern is None:
            self.pattern = tracked_schedule(self.preset, self.window_deg, self.authority,
                                            self.collective, (self.low, self.high))
        # the start-up and one period, flown from rest: the reference of every step
        # (a later step folds back into the period, whose orbit closes to ~1e-13)
        forces = self.pattern.schedule(self.pattern.startup_steps + self.pattern.period_steps)
        ref = fly_schedule(self.params, forces)["ctrl"]
        s, p = self.pattern.startup_steps, self.pattern.period_steps
        gap = float(np.abs(ref[s + p, [THETA, PHI, OMEGA_X, OMEGA_Y]]
                           - ref[s, [THETA, PHI, OMEGA_X, OMEGA_Y]]).max())
        if gap > 1e-6:
            log.warning("tracking: the pattern's orbit does not close (roll/pitch or their "
                        "rates differ by %.3g after one period); the reference jumps once "
                        "per period", gap)
        self.orbit_gap = gap
        self._forces, self._ref = forces, ref
        self._torques = _axis_torques(forces, self.params.torque_arm_m)  # (n, 2)
        self._model_ratio = self.identify_gains()
        self.gain_ratio = self._model_ratio.copy()
        loop = ref[s:s + p]
        self._wy2 = float(np.mean(loop[:, OMEGA_Y] ** 2))
        self._c0 = float(np.mean(loop[:, OMEGA_X] * loop[:, OMEGA_Y])) / max(self._wy2, 1e-300)
        self._theta_mean = float(np.mean(loop[:, THETA]))
        self._reset_feedback()

    def _reset_feedback(self) -> None:
        r = self.n_robots
        p = self.pattern.period_steps if self.pattern is not None else 1
        self._wz = np.zeros((r, p))              # measured omega_z over the last period
        self._sums = np.zeros((r, 6))            # eq. (1): n, sums of p, p^2, d, p d, d^2
        self._wz_integral = np.zeros(r)          # integral of omega_z_bar dt (rad)
        self._prev: NDArray[np.float64] = np.full((r, 3), np.nan)  # last omega_x, _y, _z
        self.shear: NDArray[np.float64] = np.zeros(r)
        """(R,) the spin trim's lambda at each robot's last step."""
        self.kappa_hat: NDArray[np.float64] = np.zeros(r)
        """(R,) each robot's measured gyroscopic yaw coupling, eq. (1) (1/1)."""
        self._gain_sums = np.zeros((r, 2, 6))        # eq. (2) per axis: n, sums as eq. (1)
        self._prev_rates = np.full((r, 2), np.nan)   # last omega_x, omega_y
        self._prev_torque = np.full((r, 2), np.nan)  # torque applied since then (N m)
        self.online_ratio: NDArray[np.float64] = np.full((r, 2), np.nan)
        """(R, 2) I_hat / I_nominal measured in flight, eq. (2) (NaN until reliable)."""
        if self._model_ratio is not None:
            self.gain_ratio = self._model_ratio.copy()

    def _spin_trim(self, x: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
        """Update eq. (1), the period's mean omega_z and its integral with states x of robots
        idx; the trim's lambda (len(idx),)."""
        dt = self.params.control_dt_s
        period = self._wz.shape[1]
        w = x[:, [OMEGA_X, OMEGA_Y, OMEGA_Z]]
        prev = self._prev[idx]
        have = np.isfinite(prev).all(axis=1) & np.isfinite(w).all(axis=1)
        prod = 0.5 * (prev[:, 0] * prev[:, 1] + w[:, 0] * w[:, 1])
        d = (w[:, 2] - prev[:, 2]) / dt
        self._sums[idx[have]] += _ls_terms(prod, d)[have]
        self._prev[idx] = w
        self._wz[idx, self.step_count % period] = w[:, 2]
        kappa, se, n = _ls_fit(self._sums[idx])
        fit = np.isfinite(kappa) & np.isfinite(se) & (n >= 3)
        self.kappa_hat[idx] = np.where(fit, kappa, 0.0)
        on = (fit & (n >= 2 * period) & (np.abs(kappa) >= KAPPA_MIN)
              & (np.abs(kappa) > KAPPA_T * se) & (self._wy2 > 0.0))
        wz_bar = self._wz[idx].mean(axis=1)
        integral = self._wz_integral[idx]
        g = self.spin_gain
        with np.errstate(divide="ignore", invalid="ignore"):
            raw = (-(g * wz_bar + 0.25 * g * g * (integral + wz_bar * dt)) / (kappa * self._wy2)
                   - self._c0)
        raw = np.where(on, raw, 0.0)
        lam = np.clip(raw, -self.max_shear, self.max_shear)
        # integrate only while the shear is inside its clip (no wind-up)
        self._wz_integral[idx] = np.where(on & (np.abs(raw) < self.max_shear),
                                          integral + wz_bar * dt, integral)
        self.shear[idx] = lam
        return lam

    def _online_update(self, x: NDArray[np.float64], idx: NDArray[np.int64]) -> None:
        """Add the last step of robots idx to eq. (2); fly with its inertia where reliable."""
        assert self._model_ratio is not None and self.gain_ratio is not None
        dt = self.params.control_dt_s
        w = x[:, [OMEGA_X, OMEGA_Y]]
        t = self._prev_torque[idx]
        have = np.isfinite(t).all(axis=1) & np.isfinite(self._prev_rates[idx]).all(axis=1) & (
            np.isfinite(w).all(axis=1))
        d = (w - self._prev_rates[idx]) / dt
        self._gain_sums[idx[have]] += _ls_terms(t, d)[have]      # (k, 2, 6)
        self._prev_rates[idx] = w
        slope, se, n = _ls_fit(self._gain_sums[idx])
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = 1.0 / (slope * self.inertia_nominal[None])
        lo, hi = RATIO_BOUNDS
        min_n = max(20, ONLINE_MIN_PERIODS * self._wz.shape[1])
        with np.errstate(invalid="ignore"):
            ok = ((n >= min_n) & np.isfinite(slope) & np.isfinite(se) & (slope > ONLINE_T * se)
                  & (ratio >= lo) & (ratio <= hi))
        self.online_ratio[idx] = np.where(ok, ratio, np.nan)
        self.gain_ratio[idx] = np.where(ok, ratio, self._model_ratio[idx])

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        """Per robot (R,), after a flight, for the trial records (ratios to the nominal
        inertia, comparable with the records' true ``inertia_xx_scale``):
        ``inertia_xx_model`` / ``_yy_model`` the model's identified I_hat (NaN where it showed
        no positive response), ``inertia_xx_online`` / ``_yy_online`` the in-flight estimate,
        eq. (2), at the flight's end (NaN where none was reliable or the option is off),
        ``inertia_xx_flown`` / ``_yy_flown`` what the robot flew with at the end,
        ``kappa_hat`` eq. (1) and ``shear`` the trim's lambda at the last step. Empty
        before the first plan."""
        if self.gain_ratio is None or self.identified_ratio is None:
            return {}
        out = {}
        for name, values in (("model", self.identified_ratio), ("online", self.online_ratio),
                             ("flown", self.gain_ratio)):
            out[f"inertia_xx_{name}"] = values[:, 0].copy()
            out[f"inertia_yy_{name}"] = values[:, 1].copy()
        out["kappa_hat"] = self.kappa_hat.copy()
        out["shear"] = self.shear.copy()
        return out

    def _phase_step(self, x: NDArray[np.float64]) -> int | NDArray[np.int64]:
        """The reference step of this control step: the clock's (start-up, then the period
        repeated), or with ``phase="state"`` each robot's nearest step of the period
        (:func:`~ionocraft.control.periodic.orbit_phase`)."""
        assert self.pattern is not None and self._ref is not None
        k, s, p = self.step_count, self.pattern.startup_steps, self.pattern.period_steps
        if self.phase == "state":
            return s + orbit_phase(x, self._ref[s:s + p], p * self.params.control_dt_s)
        return k if k < s + p else s + (k - s) % p

    # ------------------------------------------------------------------ planner API
    def applied(self, forces: ArrayLike, index: ArrayLike) -> None:
        """Tell the in-flight inertia estimate, eq. (2), which forces (k, 4) N robots
        ``index`` were flown with at the last step, where another controller flew them (a
        DAgger mixture); by default it assumes its own."""
        if self.online_gains and self._forces is not None:
            idx = np.asarray(index, dtype=np.int64).reshape(-1)
            self._prev_torque[idx] = _axis_torques(np.asarray(forces, dtype=float),
                                                   self.params.torque_arm_m)

    def reset(self) -> None:
        self.step_count = 0
        if self._forces is not None:
            self._reset_feedback()

    def _inputs(self, states: ArrayLike, index: ArrayLike | None) -> tuple[Any, Any]:
        """A plan's states (k, 12) and robots (k,), checked; prepared on the first plan."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        idx = (np.arange(len(x)) if index is None
               else np.asarray(index, dtype=np.int64).reshape(-1))
        if x.shape != (len(idx), N_STATES):
            raise ValueError(f"states must be ({len(idx)}, {N_STATES}), got shape {x.shape}")
        if self._forces is None:
            self._prepare()
        return x, idx

    def plan(self, states: ArrayLike, index: ArrayLike | None = None) -> NDArray[np.float64]:
        """Forces (k, 4) in N for states (k, 12) of robots ``index``; one control step."""
        x, idx = self._inputs(states, index)
        assert self._forces is not None and self._ref is not None
        assert self._torques is not None and self.gain_ratio is not None
        assert self.pattern is not None
        k: Any = self._phase_step(x)
        if self.online_gains:
            self._online_update(x, idx)
        ratio = self.gain_ratio[idx]
        ref = np.array(np.broadcast_to(self._ref[k], (len(idx), N_STATES)))
        inertia = ratio * self.inertia_nominal[None]
        tau_pat = np.atleast_2d(self._torques[k])
        extra = np.zeros((len(idx), 2))
        if self.spin_gain > 0.0:
            lam = self._spin_trim(x, idx)
            ref[:, PHI] += lam * (ref[:, THETA] - self._theta_mean)
            ref[:, OMEGA_X] += lam * ref[:, OMEGA_Y]
            extra[:, 0] = lam * inertia[:, 0] * tau_pat[:, 1] / self.inertia_nominal[1]
        self.step_count += 1
        acc_x, acc_y = attitude_pd(x, ref, self.wn, self.zeta)
        tau = ((ratio - 1.0) * tau_pat + inertia * np.stack([acc_x, acc_y], -1) + extra)
        out = np.clip(np.atleast_2d(self._forces[k]) + torque_to_forces(tau[:, 0], tau[:, 1],
                                                               self.params.torque_arm_m),
                      self.low, self.high)
        if self.online_gains:
            self._prev_torque[idx] = _axis_torques(out, self.params.torque_arm_m)
        return out
