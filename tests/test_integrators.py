"""Integrators: convergence order, kernel equivalence, zero-order hold."""

import numpy as np
import pytest

from conftest import random_states
from ionocraft import reference_dynamics as reference
from ionocraft.dynamics import pack_params, rhs_into
from ionocraft.integrators import integrate
from ionocraft.kernels import LANES
from ionocraft.params import PAPER, PHYSICAL
from ionocraft.robots import RobotBatch
from ionocraft.sim import PARALLEL_MIN_BATCH, advance


def _error(method, dt, x0, u, packed, t_end=0.08):
    exact = integrate(rhs_into, x0, u, packed, 1e-5, int(round(t_end / 1e-5)), "rk4")
    approx = integrate(rhs_into, x0, u, packed, dt, int(round(t_end / dt)), method)
    return np.max(np.abs(approx - exact))


@pytest.mark.parametrize("method, order", [("rk4", 4), ("euler", 1)])
def test_convergence_order(method, order, rng):
    x0 = random_states(rng, 1, angle=0.3, rate=5.0)
    u = np.array([[0.2e-3, 0.1e-3, 0.15e-3, 0.12e-3]])
    packed = pack_params(PHYSICAL)
    dts = [4e-3, 2e-3, 1e-3]
    errs = [_error(method, dt, x0, u, packed) for dt in dts]
    slopes = np.diff(np.log(errs)) / np.diff(np.log(dts))
    assert np.all(np.abs(slopes - order) < 0.3), (errs, slopes)


@pytest.mark.parametrize("params", [PHYSICAL, PAPER], ids=lambda p: p.name)
@pytest.mark.parametrize("n", [1, 5, LANES - 1, LANES + 1, PARALLEL_MIN_BATCH + 3])
def test_numba_kernel_equals_numpy_and_reference(params, n, rng):
    """Compiled kernel (serial and threaded, at chunk boundaries) == NumPy == matrix form."""
    robots = RobotBatch.sample(params, n, rng)
    x0 = random_states(rng, n, angle=0.4, rate=2.0)
    u = rng.uniform(0, 0.4e-3, size=(n, 4))
    a = x0.copy()
    advance(a, u, robots.packed, params.dynamics_dt_s, 10, params.integrator, "numba")
    b = x0.copy()
    advance(b, u, robots.packed, params.dynamics_dt_s, 10, params.integrator, "numpy")
    step = {"rk4": reference.rk4_control_step, "euler": reference.euler_control_step}
    c = step[params.integrator](x0, u, params, 10, robots.inertia)
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(a, c, rtol=1e-9, atol=1e-9)


def test_unknown_integrator_raises():
    with pytest.raises(ValueError, match="unknown integrator"):
        integrate(rhs_into, np.zeros((1, 12)), np.zeros((1, 4)), pack_params(PHYSICAL),
                  1e-3, 1, "leapfrog")


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_out_of_place_step_is_the_in_place_stepper(method, rng):
    """The out-of-place stepper (the torch rollout's) takes the same operations as
    euler_step / rk4_step: bit-identical on NumPy rows, and its input is left untouched."""
    from ionocraft.integrators import euler_step, out_of_place_step, rk4_step

    x0 = random_states(rng, 7, angle=0.4, rate=3.0).T.copy()  # (12, B) rows
    u = rng.uniform(0, 0.4e-3, size=(4, 7))
    p = pack_params(PHYSICAL).T
    rows = [r.copy() for r in x0]
    new = out_of_place_step(rhs_into, rows, u, p, 1e-3, method)
    np.testing.assert_array_equal(np.array(rows), x0)
    x = x0.copy()
    {"euler": euler_step, "rk4": rk4_step}[method](rhs_into, x, u, p, 1e-3,
                                                   np.empty((5, *x.shape)))
    np.testing.assert_array_equal(np.array(new), x)
    with pytest.raises(ValueError, match="unknown integrator"):
        out_of_place_step(rhs_into, rows, u, p, 1e-3, "leapfrog")
