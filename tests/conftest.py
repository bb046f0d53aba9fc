import numpy as np
import pytest


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def random_states(rng, n, angle=0.6, rate=3.0):
    """States away from the singularity: |angles| < angle rad, body rates < rate rad/s."""
    x = np.zeros((n, 12))
    x[:, 0:3] = rng.normal(size=(n, 3))
    x[:, 3:6] = rng.uniform(-angle, angle, size=(n, 3))
    x[:, 6:9] = rng.normal(size=(n, 3))
    x[:, 9:12] = rng.uniform(-rate, rate, size=(n, 3))
    return x
