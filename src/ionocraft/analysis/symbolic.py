"""The simulator's own dynamics, evaluated on SymPy symbols.

:func:`ionocraft.dynamics.rhs_into` is written so that one source runs on NumPy batches, in
Numba kernels and on torch tensors. Here the same code object runs with SymPy's ``sin`` and
``cos`` bound, on lists of symbols, so every symbolic result of :mod:`ionocraft.analysis`
(Euler-rate vector fields, Jacobian linearisation, brackets of the 12-state model) is derived
from the physics the simulator integrates -- not from a second, hand-typed copy of the
equations.

State x = [X, Y, Z, psi, theta, phi, v_x, v_y, v_z, omega_x, omega_y, omega_z]
(m, rad, m/s, rad/s), input u = [F_1, F_2, F_3, F_4] (N); see :mod:`ionocraft.dynamics`.
"""

from __future__ import annotations

import types
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp

from ionocraft.dynamics import N_PACKED, rhs_into
from ionocraft.params import N_ACTIONS, N_STATES, STATE_NAMES, IonocraftParams

_SYMPY_RHS = None


def _rebind(fn: Any, **names: Any) -> Any:
    globs = dict(fn.__globals__)
    globs.update(names)
    return types.FunctionType(fn.__code__, globs, fn.__name__, fn.__defaults__)


def sympy_rhs() -> Any:
    """``rhs_into`` with SymPy's ``sin``/``cos`` bound: the same equations on SymPy objects.

    Every function of :mod:`ionocraft.dynamics` that ``rhs_into`` calls (its ``rhs`` core,
    where present) is re-bound the same way, so no NumPy trig function is left in the chain.
    """
    global _SYMPY_RHS
    if _SYMPY_RHS is None:
        trig = {"sin": sp.sin, "cos": sp.cos}
        inner = {}
        for name in rhs_into.__code__.co_names:
            obj = rhs_into.__globals__.get(name)
            if isinstance(obj, types.FunctionType) and obj.__module__ == rhs_into.__module__:
                inner[name] = _rebind(obj, **trig)
        _SYMPY_RHS = _rebind(rhs_into, **trig, **inner)
    return _SYMPY_RHS


def state_symbols() -> tuple[sp.Symbol, ...]:
    """The 12 state symbols, named as :data:`ionocraft.params.STATE_NAMES` (real)."""
    return tuple(sp.Symbol(name, real=True) for name in STATE_NAMES)


def input_symbols() -> tuple[sp.Symbol, ...]:
    """Thruster-force symbols F_1 .. F_4 (N)."""
    return tuple(sp.Symbol(f"F_{k + 1}", real=True) for k in range(N_ACTIONS))


def exact(value: float) -> sp.Rational:
    """The float as the exact rational it stores (no rounding; keeps ranks exact)."""
    return sp.Rational(float(value))


def packed_symbolic(params: IonocraftParams | None = None,
                    inertia: Any = None, mass_kg: float | None = None) -> list[Any]:
    """Packed parameter list ``[m, g, a, I (9), J (9), c_v (3), c_w (3), r (3), k_t, c_t,
    tau_r]`` as SymPy objects (see :mod:`ionocraft.dynamics`).

    With ``params=None``: symbols ``m, g, a`` and a diagonal inertia ``I_xx, I_yy, I_zz``
    (positive), J = I^-1. With ``params``: the preset's numbers as exact rationals
    (``inertia``/``mass_kg`` override the preset's, e.g. one robot of a ``RobotBatch``), and
    J = I^-1 computed exactly; the effects (drag, centre-of-mass offset, tether) are the
    preset's, exactly (zero without ``params``), and the tether's random torque tau_r is 0
    (the noise-free model, as the state noise is absent here too).
    """
    if params is None:
        m, g, a = sp.symbols("m g a", positive=True)
        ixx, iyy, izz = sp.symbols("I_xx I_yy I_zz", positive=True)
        inertia_m = sp.diag(ixx, iyy, izz)
    else:
        m = exact(params.mass_kg if mass_kg is None else mass_kg)
        g = exact(params.gravity_m_s2)
        a = exact(params.torque_arm_m)
        i_num = params.inertia if inertia is None else np.asarray(inertia, dtype=float)
        inertia_m = sp.Matrix(3, 3, [exact(v) for v in i_num.reshape(9)])
    j = inertia_m.inv()
    if params is None:
        effects: list[Any] = [sp.Integer(0)] * 11
    else:
        effects = [exact(v) for v in (*params.drag_translation_N_s_m, *params.drag_rotation_N_m_s,
                                      *params.com_offset_m, params.tether_stiffness_N_m_rad,
                                      params.tether_damping_N_m_s_rad)]
    p = [m, g, a, *list(inertia_m), *list(j), *effects, sp.Integer(0)]
    assert len(p) == N_PACKED
    return p


@dataclass(frozen=True)
class SymbolicModel:
    """dx/dt = rhs(x, u) as SymPy objects.

    Attributes:
        x: 12 state symbols; u: 4 force symbols (N); p: packed parameters (symbols or exact
        numbers); rhs: (12, 1) ``sympy.Matrix``, the simulator's state derivative.
    """

    x: tuple[sp.Symbol, ...]
    u: tuple[sp.Symbol, ...]
    p: list[Any]
    rhs: sp.Matrix

    def drift_and_inputs(self, u0: Any = None) -> tuple[sp.Matrix, list[sp.Matrix]]:
        """Control-affine split rhs(x, u) = f_0(x) + sum_k g_k(x) (u_k - u0_k).

        The model is affine in the thruster forces, so g_k = d rhs / d u_k exactly;
        f_0 = rhs(x, u0) (``u0`` default 0; pass the hover forces for a hover-trimmed drift).
        """
        u0 = [0] * N_ACTIONS if u0 is None else list(u0)
        drift = self.rhs.subs(dict(zip(self.u, u0, strict=True)))
        inputs = [self.rhs.diff(uk) for uk in self.u]
        return drift, inputs


def symbolic_model(params: IonocraftParams | None = None, *, inertia: Any = None,
                   mass_kg: float | None = None) -> SymbolicModel:
    """The 12-state model from :func:`ionocraft.dynamics.rhs_into` on SymPy symbols."""
    x = state_symbols()
    u = input_symbols()
    p = packed_symbolic(params, inertia, mass_kg)
    out: list[Any] = [0] * N_STATES
    sympy_rhs()(out, list(x), list(u), p)
    return SymbolicModel(x, u, p, sp.Matrix(out))
