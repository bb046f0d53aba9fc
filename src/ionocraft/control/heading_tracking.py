"""Tracking to a commanded heading: the limit pattern's direction and amplitude set by the
heading error, braking included.

:class:`HeadingTracking` is :class:`~ionocraft.control.tracking.PatternTracking` (the
yaw-limit pattern flown with PD attitude feedback, each robot's torque gains identified from
its model, the state's own phase on the loop) with the loop scaled and mirrored at every step.
Per robot, with psi* the reward's target (:class:`~ionocraft.rewards.HeadingReward`, set by
:class:`~ionocraft.heading.HeadingController`) and e = wrap(psi* - psi) (rad):

    r_cmd = clip(K e + d psi*/dt - r_drift, -r_max, r_max)                      (rad/s)
    r_drift = omega_z cos(phi) / cos(theta)

(d psi*/dt: the command's own rate, fed forward, so that a ramp is followed without the lag
(d psi*/dt) / K of proportional action alone; r_drift: the yaw rate that the spin omega_z
makes by itself, which the loop must cancel to
hold a heading; r_max: the loop's own yaw rate, yaw per period / period of the noise-free
reference). The heading gain is a share g (``heading_gain``, default 0.25) of the loop's
angular frequency, K = g 2 pi / T (1/s; T the loop's period): the loop's amplitude follows
a change of s within about a period, so a faster heading loop overshoots. With g = 0.25,
K = 2.7 /s on ``paper``'s 16 deg loop and 20 /s on ``physical``'s 17 deg loop; on
exact-model flights of a 90 deg step (10 robots, nominal) g = 0.25 settled to 2.9-3.2 deg
RMS on ``paper`` (K = 1 /s: 4.6, 5 /s: 2.9 with 3.7 deg overshoot) and 1.2 deg on
``physical`` (K = 3 /s: 2.4). The yaw of a small loop grows with its area, as the
square of its amplitude, so the loop flown is the reference scaled by

    s = sqrt(|r_cmd| / r_max)  in [0, 1]

and mirrored where sign(r_cmd) differs from the pattern's own direction (with |e| beyond
170 deg, where either way round is about as short, e is taken the pattern's own way: the
noise on psi would otherwise flip the loop at the start of a half turn). Mirroring negates
roll: phi, omega_x and tau_x change sign, pitch stays, which swaps thrusters 1 <-> 2 and
3 <-> 4 (tau_x ~ -F1 + F2 + F3 - F4 flips, tau_y ~ -F1 - F2 + F3 + F4 and the collective
stay). The scaled loop's forces are the pattern's pair means plus s times its differential
thrust (as :mod:`ionocraft.planners.pattern`), its reference s times the loop's roll, pitch
and rates, and the phase the step of the scaled loop nearest the (mirrored) state
(:func:`~ionocraft.control.periodic.orbit_phase`). Braking is the same law: as e -> 0 the
loop shrinks to the level, resting attitude, which the PD loop holds; the spin is cancelled
by a small loop turning against it. The spin trim and the online gains of
:class:`PatternTracking` are not used.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.control.periodic import attitude_pd, orbit_phase
from ionocraft.control.stabilised import torque_to_forces
from ionocraft.control.tracking import PatternTracking
from ionocraft.params import N_STATES, OMEGA_X, OMEGA_Y, OMEGA_Z, PHI, PSI, THETA
from ionocraft.rewards import HeadingReward, get_reward, wrap_angle

HALF_TURN_RAD = np.radians(170.0)
"""Beyond this heading error (rad) the loop turns its own way (module docstring)."""
MIRROR = np.array([1, 0, 3, 2])
"""Thruster permutation that negates the roll torque and keeps pitch torque and collective."""


class HeadingTracking(PatternTracking):
    """See the module docstring. ``reward``: ``heading@DEG`` (its target is read at every
    step); ``heading_gain``: g. Other arguments as :class:`PatternTracking`
    (``phase`` is always ``"state"``; no spin trim, no online gains)."""

    def __init__(self, model: Any, reward: Any = "heading@20", *,
                 heading_gain: float = 0.25, window_deg: float = 16.0,
                 authority: float = 0.8, natural_frequency_rad_s: float = 20.0,
                 damping: float = 0.7, identify: bool = True, pattern: Any = None,
                 collective: str = "free", preset: str = "paper", horizon: int = 1,
                 low: ArrayLike = 0.0, high: ArrayLike = 0.75e-3,
                 rng: int | Sequence[torch.Generator] = 0,
                 device: str | torch.device = "cpu") -> None:
        super().__init__(model, "progress@20", window_deg=window_deg, authority=authority,
                         natural_frequency_rad_s=natural_frequency_rad_s, damping=damping,
                         identify=identify, pattern=pattern, collective=collective,
                         phase="state", preset=preset, horizon=horizon, low=low, high=high,
                         rng=rng, device=device)
        heading = get_reward(reward)
        if not isinstance(heading, HeadingReward):
            raise ValueError(f"heading tracking needs the heading reward ('heading@DEG'), got "
                             f"{reward!r}")
        self.reward: HeadingReward = heading
        if not 0.0 < float(heading_gain) < np.inf:
            raise ValueError(f"heading_gain must be > 0, got {heading_gain}")
        self.heading_gain = float(heading_gain)
        self.last_scale: NDArray[np.float64] = np.zeros(0)
        """(k,) the loop scale s of the robots planned at the last step (signed: < 0
        mirrored)."""

    def _prepare(self) -> None:
        super()._prepare()
        assert self.pattern is not None and self._ref is not None and self._forces is not None
        s, p = self.pattern.startup_steps, self.pattern.period_steps
        loop = self._ref[s:s + p + 1]
        yaw = float(loop[-1, PSI] - loop[0, PSI])
        self.loop_rate = abs(yaw) / (p * self.params.control_dt_s)
        """r_max (rad/s): the reference loop's yaw rate."""
        self.loop_sign = 1.0 if yaw >= 0 else -1.0
        self.gain_per_s = self.heading_gain * 2 * np.pi / (p * self.params.control_dt_s)
        """K (1/s)."""
        f = self._forces[s:s + p]
        m_a, m_b = (f[:, 0] + f[:, 2]) / 2, (f[:, 1] + f[:, 3]) / 2   # pair means (N)
        mean = np.stack([m_a, m_b, m_a, m_b], -1)
        self._loop_mean, self._loop_diff = mean, f - mean
        self._loop_ref = self._ref[s:s + p]
        assert self._torques is not None
        self._loop_tau = self._torques[s:s + p]

    def scale(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed loop scale (k,) for states x (k, 12): s, negative where mirrored."""
        e = wrap_angle(self.reward.target_rad - x[:, PSI])
        # about half a turn away either way round is as short: turn the pattern's own way
        # (the noise would otherwise flip the loop's direction from step to step)
        e = np.where(np.abs(e) > HALF_TURN_RAD, self.loop_sign * np.abs(e), e)
        drift = x[:, OMEGA_Z] * np.cos(x[:, PHI]) / np.cos(x[:, THETA])
        r_cmd = np.clip(self.gain_per_s * e + self.reward.target_rate_rad_s - drift,
                        -self.loop_rate, self.loop_rate)
        s = np.sqrt(np.abs(r_cmd) / max(self.loop_rate, 1e-300))
        return np.where(np.sign(r_cmd) == -self.loop_sign, -s, s)

    def plan(self, states: ArrayLike, index: ArrayLike | None = None) -> NDArray[np.float64]:
        """Forces (k, 4) in N for states (k, 12) of robots ``index``; one control step."""
        x, idx = self._inputs(states, index)
        assert self.gain_ratio is not None
        signed = self.scale(x)
        s, mirrored = np.abs(signed), signed < 0
        flip = np.where(mirrored, -1.0, 1.0)
        xm = x.copy()                                   # the state in the pattern's frame
        xm[:, PHI] *= flip
        xm[:, OMEGA_X] *= flip
        cols = [THETA, PHI, OMEGA_X, OMEGA_Y]
        period_s = len(self._loop_ref) * self.params.control_dt_s
        k = np.empty(len(x), dtype=np.int64)
        for i in range(len(x)):                         # the phase on each robot's loop
            loop = np.zeros_like(self._loop_ref)
            loop[:, cols] = s[i] * self._loop_ref[:, cols]
            k[i] = orbit_phase(xm[i:i + 1], loop, period_s)[0]
        ref = np.zeros((len(x), N_STATES))
        ref[:, cols] = s[:, None] * self._loop_ref[k][:, cols]
        ref[:, PHI] *= flip
        ref[:, OMEGA_X] *= flip
        forces = self._loop_mean[k] + s[:, None] * self._loop_diff[k]
        forces[mirrored] = forces[mirrored][:, MIRROR]
        tau_pat = s[:, None] * self._loop_tau[k]
        tau_pat[:, 0] *= flip
        ratio = self.gain_ratio[idx]
        inertia = ratio * self.inertia_nominal[None]
        acc_x, acc_y = attitude_pd(x, ref, self.wn, self.zeta)
        tau = (ratio - 1.0) * tau_pat + inertia * np.stack([acc_x, acc_y], -1)
        self.step_count += 1
        self.last_scale = signed
        return np.clip(forces + torque_to_forces(tau[:, 0], tau[:, 1], self.params.torque_arm_m),
                       self.low, self.high)


__all__ = ["HALF_TURN_RAD", "MIRROR", "HeadingTracking"]
