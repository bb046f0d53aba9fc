import numpy as np
import pytest


@pytest.fixture
def one_torch_thread():
    """torch at one thread for the test (``pytestmark = usefixtures("one_torch_thread")``):
    small tensors are faster so, and nothing spins on the second core."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def tiny_mbrl_config(**changes):
    """An MBRL configuration that runs in seconds: 2 robots, trial 0 and 2 MPC trials of 20
    steps, random shooting H = 2 x 8 candidates, an 8-wide one-layer model, one epoch."""
    from ionocraft.mbrl import MBRLConfig, PlannerConfig
    from ionocraft.models import ModelConfig, TrainConfig

    base = {"n_robots": 2, "n_trials": 2, "max_steps": 20, "random_steps": 20,
            "planner": PlannerConfig("random", horizon=2, n_candidates=8),
            "model": ModelConfig(hidden=8, layers=1), "train": TrainConfig(epochs=1),
            "seed": 1}
    return MBRLConfig(**{**base, **changes})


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
