"""The generated SIMD kernels: trig accuracy, chunk boundaries, equality with NumPy path."""

import numpy as np
import pytest

from conftest import random_states
from ionocraft import kernels
from ionocraft.params import PHYSICAL
from ionocraft.robots import RobotBatch
from ionocraft.sim import advance


def test_sincos_matches_numpy(rng):
    @kernels.nb.njit
    def both(x):
        s = np.empty_like(x)
        c = np.empty_like(x)
        for i in range(x.size):
            s[i], c[i] = kernels.sincos(x[i])
        return s, c

    for scale, tol in ((4.0, 2.3e-16), (100.0, 4.5e-16), (kernels.TRIG_MAX_ARG, 1e-11)):
        x = rng.uniform(-scale, scale, 200_000)
        s, c = both(x)
        assert np.max(np.abs(s - np.sin(x))) <= tol
        assert np.max(np.abs(c - np.cos(x))) <= tol
    special = np.array([0.0, -0.0, np.pi / 4, np.pi / 2, np.pi, 1e-300])
    s, c = both(special)
    np.testing.assert_allclose(s, np.sin(special), atol=2.3e-16)
    np.testing.assert_allclose(c, np.cos(special), atol=2.3e-16)


def test_generated_source_comes_from_rhs_into():
    src = kernels.lane_rhs_source()
    assert src.startswith("def rhs_lane(out, s, u, p, i):")
    assert "s[4 * W + i]" in src and "out[11 * W + i]" in src and "p[20 * W + i]" in src
    assert "s[4]" not in src


def test_shared_parameters_broadcast(rng):
    x0 = random_states(rng, 5)
    u = rng.uniform(0, 0.5e-3, size=(5, 4))
    shared = RobotBatch.nominal(PHYSICAL, 1).packed
    per_robot = RobotBatch.nominal(PHYSICAL, 5).packed
    a, b = x0.copy(), x0.copy()
    advance(a, u, shared, 1e-3, 10, "rk4")
    advance(b, u, per_robot, 1e-3, 10, "rk4")
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("method", ["rk4", "euler"])
def test_torch_backend_equals_numpy(method, rng):
    """The torch path (what runs on a CUDA device) on CPU tensors equals the NumPy path."""
    import torch

    from ionocraft.sim import advance_torch

    robots = RobotBatch.sample(PHYSICAL, 7, rng)
    x0 = random_states(rng, 7)
    u = rng.uniform(0, 0.5e-3, size=(7, 4))
    a = x0.copy()
    advance(a, u, robots.packed, 1e-3, 10, method, "numpy")
    b = advance_torch(torch.from_numpy(x0), torch.from_numpy(u),
                      torch.from_numpy(robots.packed), 1e-3, 10, method).numpy()
    np.testing.assert_allclose(b, a, rtol=1e-12, atol=1e-12)
    c = x0.copy()
    advance(c, u, RobotBatch.nominal(PHYSICAL, 1).packed, 1e-3, 10, method, "torch")
    d = x0.copy()
    advance(d, u, RobotBatch.nominal(PHYSICAL, 7).packed, 1e-3, 10, method, "numpy")
    np.testing.assert_allclose(c, d, rtol=1e-12, atol=1e-12)
