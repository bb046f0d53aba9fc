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
learned models, or :class:`~ionocraft.planners.oracle.TrueDynamics` (the oracle: exact
inertia). The reward and the horizon are not used (the pattern is the objective's optimum
already; the identification looks one step ahead).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.control.periodic import attitude_pd
from ionocraft.control.stabilised import SIGN_X, SIGN_Y, torque_to_forces
from ionocraft.params import N_ACTIONS, N_STATES, OMEGA_X, OMEGA_Y, PHI, THETA, get_preset
from ionocraft.rewards import Reward

log = logging.getLogger("ionocraft")

RATIO_BOUNDS = (0.5, 2.0)
"""An identified I_hat / I_nominal outside these bounds is not believed: that robot axis flies
with the nominal inertia (a model trained on a few rows can claim anything; the assembly
variation is +-15 %). ``identified_ratio`` keeps the raw value."""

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
        pattern: a :class:`~ionocraft.control.periodic.PeriodicPattern` to fly instead of
            the limit pattern of ``window_deg`` and ``authority`` (which takes an
            optimisation of about a minute, cached per process).
        collective, preset: which limit pattern; ``low``/``high``: the force range (N).
        horizon, rng, device: accepted for the planner interface and ignored (the
            identification is one step; the controller draws nothing).
    """

    def __init__(self, model: Any, reward: str | Reward = "progress@20", *,
                 window_deg: float = 16.0, authority: float = 0.8,
                 natural_frequency_rad_s: float = 20.0, damping: float = 0.7,
                 identify: bool = True, pattern: Any = None, collective: str = "free",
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
        from ionocraft.control.yaw_limit import COLLECTIVES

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
        self.pattern = pattern
        self.low, self.high = lo, hi
        self.horizon = int(horizon)
        self.n_robots = int(model.n_robots)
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
            log.warning("tracking: the model predicts no positive roll/pitch response to "
                        "torque for robot(s) %s; they fly with the nominal inertia",
                        _robots(~ok))
        self.identified_ratio = np.where(ok, ratio, np.nan)
        lo, hi = RATIO_BOUNDS
        with np.errstate(invalid="ignore"):
            wild = ok & ((ratio < lo) | (ratio > hi))
        if wild.any():
            log.info("tracking: identified inertia ratio outside %s for robot(s) %s; nominal "
                     "inertia used there", RATIO_BOUNDS, _robots(wild))
        return np.where(ok & ~wild, ratio, 1.0)

    def _prepare(self) -> None:
        from ionocraft.control.yaw_limit import fly

        if self.pattern is None:
            self.pattern = tracked_schedule(self.preset, self.window_deg, self.authority,
                                            self.collective, (self.low, self.high))
        # the start-up and one period, flown from rest: the reference of every step
        # (a later step folds back into the period, whose orbit closes to ~1e-13)
        forces = self.pattern.schedule(self.pattern.startup_steps + self.pattern.period_steps)
        ref = fly(self.params, forces)["ctrl"]
        s, p = self.pattern.startup_steps, self.pattern.period_steps
        gap = float(np.abs(ref[s + p, [THETA, PHI, OMEGA_X, OMEGA_Y]]
                           - ref[s, [THETA, PHI, OMEGA_X, OMEGA_Y]]).max())
        if gap > 1e-6:
            log.warning("tracking: the pattern's orbit does not close (roll/pitch or their "
                        "rates differ by %.3g after one period); the reference jumps once "
                        "per period", gap)
        self.orbit_gap = gap
        self._forces, self._ref = forces, ref
        a = self.params.torque_arm_m
        self._torques = np.stack([forces @ SIGN_X * a, forces @ SIGN_Y * a], -1)  # (n, 2)
        self.gain_ratio = self.identify_gains()

    # ------------------------------------------------------------------ planner API
    def reset(self) -> None:
        self.step_count = 0

    def plan(self, states: ArrayLike, index: ArrayLike | None = None) -> NDArray[np.float64]:
        """Forces (k, 4) in N for states (k, 12) of robots ``index``; one control step."""
        x = np.atleast_2d(np.asarray(states, dtype=float))
        idx = (np.arange(len(x)) if index is None
               else np.asarray(index, dtype=np.int64).reshape(-1))
        if x.shape != (len(idx), N_STATES):
            raise ValueError(f"states must be ({len(idx)}, {N_STATES}), got shape {x.shape}")
        if self._forces is None:
            self._prepare()
        assert self._forces is not None and self._ref is not None
        assert self._torques is not None and self.gain_ratio is not None
        assert self.pattern is not None
        k, s, p = self.step_count, self.pattern.startup_steps, self.pattern.period_steps
        if k >= s + p:
            k = s + (k - s) % p
        self.step_count += 1
        ref, ratio = self._ref[k], self.gain_ratio[idx]
        inertia = ratio * self.inertia_nominal[None]
        acc_x, acc_y = attitude_pd(x, ref, self.wn, self.zeta)
        tau = (ratio - 1.0) * self._torques[k][None] + inertia * np.stack([acc_x, acc_y], -1)
        out = self._forces[k][None] + torque_to_forces(tau[:, 0], tau[:, 1],
                                                       self.params.torque_arm_m)
        return np.clip(out, self.low, self.high)
