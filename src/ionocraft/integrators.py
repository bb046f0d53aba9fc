"""Fixed-step integrators, separate from the dynamics.

Each stepper advances ``x`` in place by ``dt`` under a zero-order-held input ``u``:

    euler:  x <- x + dt f(x, u)                                     (order 1)
    rk4:    k1 = f(x), k2 = f(x + dt/2 k1), k3 = f(x + dt/2 k2), k4 = f(x + dt k3)
            x <- x + dt/6 (k1 + 2 k2 + 2 k3 + k4)                    (order 4)

``f`` is written as ``rhs(out, s, u, p)`` (see :func:`ionocraft.dynamics.rhs_into`). The
steppers index the leading axis only, so the same source runs on struct-of-arrays NumPy
batches (``x`` of shape (12, B)) and, compiled by Numba, on one robot's (12,) vector.
``work`` is scratch space of shape (5, *x.shape).

:func:`out_of_place_step` takes the same stages without writing into its arguments: it
returns the new state as a list of rows, so a torch rollout can be differentiated by autograd
(in-place writes into tensors that autograd still needs would break the backward pass).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

Rhs = Callable[[Any, Any, Any, Any], None]

EULER, RK4 = 0, 1
METHODS = {"euler": EULER, "rk4": RK4}


def euler_step(rhs: Rhs, x: Any, u: Any, p: Any, dt: float, work: Any) -> None:
    """One forward-Euler step of size ``dt`` (s), in place."""
    k1 = work[0]
    rhs(k1, x, u, p)
    for i in range(x.shape[0]):
        x[i] = x[i] + dt * k1[i]


def rk4_step(rhs: Rhs, x: Any, u: Any, p: Any, dt: float, work: Any) -> None:
    """One classical Runge-Kutta step of size ``dt`` (s), in place."""
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    tmp = work[4]
    n = x.shape[0]
    half = 0.5 * dt
    rhs(k1, x, u, p)
    for i in range(n):
        tmp[i] = x[i] + half * k1[i]
    rhs(k2, tmp, u, p)
    for i in range(n):
        tmp[i] = x[i] + half * k2[i]
    rhs(k3, tmp, u, p)
    for i in range(n):
        tmp[i] = x[i] + dt * k3[i]
    rhs(k4, tmp, u, p)
    sixth = dt / 6.0
    for i in range(n):
        x[i] = x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def out_of_place_step(rhs: Rhs, x: Sequence[Any], u: Any, p: Any, dt: float,
                      method: str = "rk4") -> list[Any]:
    """One step of ``method`` (``"euler"`` or ``"rk4"``) of size ``dt`` (s), out of place.

    ``x``: the state as a sequence of rows (e.g. 12 torch tensors of shape (B,)); returns the
    new rows. The same operations, in the same order, as :func:`euler_step` /
    :func:`rk4_step`, so the result is bit-identical to theirs.
    """
    if method not in METHODS:
        raise ValueError(f"unknown integrator {method!r}; choose from {sorted(METHODS)}")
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


def integrate(rhs: Rhs, x: NDArray[np.float64], u: NDArray[np.float64],
              p: NDArray[np.float64], dt: float, steps: int,
              method: str = "rk4") -> NDArray[np.float64]:
    """Advance a batch ``x`` (B, n) by ``steps`` steps of ``dt`` with ``u`` (B, m) held.

    NumPy reference path (struct-of-arrays); returns a new (B, n) array.
    """
    try:
        stepper = {"euler": euler_step, "rk4": rk4_step}[method]
    except KeyError:
        raise ValueError(f"unknown integrator {method!r}; choose from {sorted(METHODS)}") from None
    xs = np.array(np.atleast_2d(x).T, dtype=float, order="C")
    us = np.ascontiguousarray(np.atleast_2d(u).T, dtype=float)
    ps = np.ascontiguousarray(np.atleast_2d(p).T)
    work = np.empty((5, *xs.shape))
    for _ in range(steps):
        stepper(rhs, xs, us, ps, dt, work)
    return xs.T.copy()
