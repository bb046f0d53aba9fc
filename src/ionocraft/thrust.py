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
