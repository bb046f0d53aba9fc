"""Electrohydrodynamic (ion-wind) thrust model and actuation-space conversions.

Paper eq. thrust, per thruster k:

    F_k = beta_k * i_k * d / mu          [N] = [1] [A] [m] / [m^2 / (V s)]

with air gap d = 500 um, N2+ ion mobility mu = 2e-4 m^2/(V s), beta in [0.5, 0.7].

Current-voltage law (our choice; the paper only gives the range). Above corona onset V_0 a
wire-to-plane discharge follows Townsend's relation

    i(v) = C v (v - V_0)   for v > V_0,   i = 0 otherwise,

with C fixed so that i(V_max) = i_max. With V_0 = 1650 V, V_max = 2100 V and
i_max = 0.5 mA this puts i in [0, 0.5] mA for v in [1650, 2100] V, as the paper states
(C = 5.29e-10 A/V^2).

The published implementation commanded thrusters with an integer-like value in [0, 3000]:
i = (command / 3000) * 0.5 mA (``current_from_command``).

Thruster dynamics the paper did not model (off by default; ranges in
:mod:`ionocraft.effects`), applied by the simulator to the forces a robot makes:

* dead zone (:func:`dead_zone`): thruster k makes no force when asked for less than its onset
  force d_k (N): ``F_k = 0 if F_k < d_k else F_k`` -- below corona onset no discharge runs;
* first-order lag (:func:`lag_step`) with time constant tau (s): ``tau F' = F_c - F``. Over one
  control step of length dt with the command F_c held, exactly
  ``F(t_n + s) = F_c + (F_n - F_c) exp(-s / tau)``; the simulator holds the step's mean force
  ``F_c + (F_n - F_c) (tau / dt) (1 - exp(-dt / tau))`` (the exact impulse; the shape within
  the step is not kept) and carries
  ``F_{n+1} = F_c + (F_n - F_c) exp(-dt / tau)`` to the next step.

All functions are elementwise over NumPy arrays; ``beta`` broadcasts against the last axis.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import IonocraftParams

ACTUATIONS = ("force", "current", "voltage")


def force_from_current(current_A: ArrayLike, beta: ArrayLike, params: IonocraftParams) -> (
    NDArray[np.float64]
):
    """F = beta i d / mu (N)."""
    return np.asarray(beta) * np.asarray(current_A) * params.gap_m / params.ion_mobility_m2_V_s


def current_from_force(force_N: ArrayLike, beta: ArrayLike, params: IonocraftParams) -> (
    NDArray[np.float64]
):
    """Inverse of :func:`force_from_current`: i = F mu / (beta d) (A)."""
    return np.asarray(force_N) * params.ion_mobility_m2_V_s / (np.asarray(beta) * params.gap_m)


def townsend_coefficient(params: IonocraftParams) -> float:
    """C in i = C v (v - V_0), A/V^2, so that i(V_max) = i_max."""
    v0, vmax = params.corona_onset_V, params.max_voltage_V
    return params.max_current_A / (vmax * (vmax - v0))


def current_from_voltage(voltage_V: ArrayLike, params: IonocraftParams) -> NDArray[np.float64]:
    """Townsend corona law i = C v (v - V_0) above onset, 0 below (A)."""
    v = np.asarray(voltage_V, dtype=float)
    c = townsend_coefficient(params)
    return np.where(v > params.corona_onset_V, c * v * (v - params.corona_onset_V), 0.0)


def voltage_from_current(current_A: ArrayLike, params: IonocraftParams) -> NDArray[np.float64]:
    """Inverse of :func:`current_from_voltage` on v >= V_0 (V)."""
    i = np.maximum(np.asarray(current_A, dtype=float), 0.0)
    c = townsend_coefficient(params)
    v0 = params.corona_onset_V
    return 0.5 * (v0 + np.sqrt(v0 * v0 + 4.0 * i / c))


def current_from_command(command: ArrayLike, params: IonocraftParams) -> NDArray[np.float64]:
    """Published implementation's command scale: i = command / 3000 * i_max (A)."""
    return np.asarray(command, dtype=float) / 3000.0 * params.max_current_A


def action_bounds(actuation: str, params: IonocraftParams) -> tuple[float, float]:
    """(low, high) of one thruster's command in the given actuation space."""
    if actuation == "force":
        return 0.0, params.max_force_N
    if actuation == "current":
        return 0.0, params.max_current_A
    if actuation == "voltage":
        return 0.0, params.max_voltage_V
    raise ValueError(f"unknown actuation {actuation!r}; choose from {ACTUATIONS}")


def to_force(command: ArrayLike, actuation: str, beta: ArrayLike,
             params: IonocraftParams) -> NDArray[np.float64]:
    """Convert commands to the thruster forces each robot actually makes (N).

    ``force`` commands are what the controller asks for assuming nominal beta; a robot whose
    beta_k differs (assembly spread) makes F_k * beta_k / beta_nominal,k.
    """
    beta = np.asarray(beta, dtype=float)
    if actuation == "force":
        return np.asarray(command, dtype=float) * (beta / np.asarray(params.beta))
    if actuation == "current":
        return force_from_current(command, beta, params)
    if actuation == "voltage":
        return force_from_current(current_from_voltage(command, params), beta, params)
    raise ValueError(f"unknown actuation {actuation!r}; choose from {ACTUATIONS}")


def dead_zone(force_N: ArrayLike, onset_N: ArrayLike) -> NDArray[np.float64]:
    """Forces below each thruster's onset ``onset_N`` (broadcast on the last axis) made as 0."""
    f = np.asarray(force_N, dtype=float)
    return np.where(f < np.asarray(onset_N, dtype=float), 0.0, f)


def lag_step(force_N: ArrayLike, command_N: ArrayLike, tau_s: float, dt_s: float) -> (
    tuple[NDArray[np.float64], NDArray[np.float64]]
):
    """One control step of the first-order lag: (mean force over the step, force at its end).

    ``force_N``: the thrusters' forces at the step's start; ``command_N``: the forces asked
    for, held over the step; ``tau_s`` > 0 the time constant, ``dt_s`` the step.
    """
    f = np.asarray(force_N, dtype=float)
    c = np.asarray(command_N, dtype=float)
    decay = np.exp(-dt_s / tau_s)
    mean_weight = tau_s / dt_s * -np.expm1(-dt_s / tau_s)
    return c + (f - c) * mean_weight, c + (f - c) * decay


def apply_thruster_dynamics(made_N: NDArray[np.float64], state_N: NDArray[np.float64] | None,
                            params: IonocraftParams) -> (
    tuple[NDArray[np.float64], NDArray[np.float64] | None]
):
    """The dead zone, then the lag, on the forces ``made_N`` (B, 4) of one control step.

    ``state_N``: the lag's forces at the step's start (ignored without lag). Returns the forces
    the dynamics hold over the step and the lag's forces at its end (``None`` without lag).
    """
    out = made_N
    if any(d > 0 for d in params.thruster_dead_zone_N):
        out = dead_zone(out, params.thruster_dead_zone_N)
    if params.thruster_lag_s <= 0:
        return np.ascontiguousarray(out), None
    start = out if state_N is None else state_N
    mean, end = lag_step(start, out, params.thruster_lag_s, params.control_dt_s)
    return np.ascontiguousarray(mean), end
