"""Phase between roll and pitch oscillations: is a flight Lie-bracket-like?

A Lie-bracket yaw gait oscillates pitch and roll at the same frequency a quarter period
apart (the cycle +pitch, +roll, -pitch, -roll), so the Euler angles trace a loop and the
enclosed area makes yaw. For a flight's theta(t), phi(t) (rad, sampled every ``dt_s``) we
estimate, with Welch's method (:func:`scipy.signal.csd`, Hann windows):

* ``frequency_hz``: the frequency f* of the largest cross-spectral magnitude |P_theta,phi(f)|
  (above ``f_min_hz``);
* ``phase_deg``: arg P_theta,phi(f*) in (-180, 180], the phase by which phi leads theta --
  +-90 deg is "out of phase by a quarter period" (the bracket; +90 deg goes with positive
  yaw), 0 / 180 deg are in-phase / anti-phase (a line, no loop, no yaw). A uniformly random
  phase falls within 45-135 deg (either sign) half the time;
* ``coherence``: magnitude-squared coherence at f* (1: one clean shared oscillation). Welch
  segments are at most a quarter of the record, so at least 7 half-overlapping segments are
  averaged and unrelated noise reads about 0.2 or less, not 1 (a single segment always
  gives 1);
* ``loop_area_rad2``: mean signed area swept per second by (theta, phi),
  0.5 * mean(phi dtheta/dt - theta dphi/dt) (rad^2/s). To second order in the angles, with
  omega_z = 0, psi' = (sin phi omega_y + cos phi omega_z) / cos theta ~ phi theta', whose mean
  over a long record is this area: the loop area is the yaw rate (rad/s) the gait makes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike


def attitude_phase(theta: ArrayLike, phi: ArrayLike, dt_s: float = 0.01,
                   f_min_hz: float = 0.2, segment_s: float = 2.56) -> dict[str, Any]:
    """Dominant shared frequency, phase, coherence and loop area of a pitch/roll record."""
    from scipy.signal import coherence, csd

    th = np.asarray(theta, dtype=float)
    ph = np.asarray(phi, dtype=float)
    if th.shape != ph.shape or th.ndim != 1:
        raise ValueError(f"theta and phi must be 1-D of equal length, got {th.shape}, "
                         f"{ph.shape}")
    if not (np.isfinite(th).all() and np.isfinite(ph).all()):
        raise ValueError("theta and phi must be finite")
    if not dt_s > 0:
        raise ValueError(f"dt_s must be > 0, got {dt_s}")
    if len(th) < 32:
        raise ValueError(f"need at least 32 samples, got {len(th)}")
    nper = min(len(th) // 4, int(round(segment_s / dt_s)))
    fs = 1.0 / dt_s
    f, pxy = csd(th, ph, fs=fs, nperseg=nper, detrend="linear")
    _, coh = coherence(th, ph, fs=fs, nperseg=nper, detrend="linear")
    band = f >= f_min_hz
    if not band.any():
        raise ValueError(f"record too short to resolve f >= {f_min_hz} Hz")
    k = np.flatnonzero(band)[np.argmax(np.abs(pxy[band]))]
    dth, dph = np.gradient(th, dt_s), np.gradient(ph, dt_s)
    return {"frequency_hz": float(f[k]), "phase_deg": float(np.degrees(np.angle(pxy[k]))),
            "coherence": float(coh[k]),
            "loop_area_rad2": float(0.5 * np.mean(ph * dth - th * dph))}
