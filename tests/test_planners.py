"""Sampling planners: toy problems with known optima, batching, determinism, bad settings."""

import numpy as np
import pytest
import torch

from ionocraft.models import ModelConfig, TrainConfig, Transitions, TrueDynamics, train_dynamics
from ionocraft.params import PAPER
from ionocraft.planners import (
    CEM,
    MPPI,
    ConstrainedShooting,
    Planner,
    RandomShooting,
    make_generators,
)
from ionocraft.robots import RobotBatch
from ionocraft.sim import BatchSimulator

LOW, HIGH = 0.0, 1.0


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class ToyModel:
    """x_{t+1}[:4] = x_t[:4] + u (other states constant); robot r's target is targets[r]."""

    def __init__(self, targets):
        self.targets = torch.as_tensor(np.asarray(targets, dtype=np.float32))
        self.n_robots = len(self.targets)

    def returns(self, states, actions, reward, index=None):
        idx = torch.arange(self.n_robots) if index is None else torch.as_tensor(index)
        x = states.float()[:, None, :].expand(-1, actions.shape[1], -1).clone()
        total = torch.zeros(actions.shape[:2])
        for t in range(actions.shape[2]):
            x[..., :4] = x[..., :4] + actions[:, :, t]
            total += reward(x, self.targets[idx])
        return total


def toy_reward(x, target):
    """-|| x[:4] - target ||^2 (the target rides in the 'u' argument, one per robot)."""
    return -((x[..., :4] - target[:, None, :]) ** 2).sum(-1)


TARGETS = [[0.3, 0.7, 0.5, 0.1], [0.9, 0.2, 0.6, 0.4], [0.5, 0.5, 0.5, 0.5]]


def test_random_shooting_finds_one_step_optimum():
    model = ToyModel(TARGETS)
    planner = RandomShooting(model, toy_reward, horizon=1, n_candidates=4000, low=LOW,
                             high=HIGH, rng=0)
    assert isinstance(planner, Planner)
    u = planner.plan(np.zeros((3, 12)))
    np.testing.assert_allclose(u, TARGETS, atol=0.12)


def test_cem_converges_to_optimum():
    model = ToyModel(TARGETS)
    planner = CEM(model, toy_reward, horizon=1, n_candidates=200, iterations=8, n_elites=20,
                  low=LOW, high=HIGH, rng=1)
    u = planner.plan(np.zeros((3, 12)))
    np.testing.assert_allclose(u, TARGETS, atol=0.03)


def test_cem_best_action_and_bounds():
    model = ToyModel([[2.0, -1.0, 0.5, 0.5]])  # optimum outside the box: clipped
    planner = CEM(model, toy_reward, horizon=2, n_candidates=100, iterations=6, n_elites=10,
                  low=LOW, high=HIGH, action="best", rng=2)
    u = planner.plan(np.zeros((1, 12)))
    assert (u >= LOW).all() and (u <= HIGH).all()
    assert u[0, 0] > 0.8 and u[0, 1] < 0.2


def test_mppi_converges_with_warm_start():
    model = ToyModel(TARGETS)
    planner = MPPI(model, toy_reward, horizon=1, n_candidates=300, noise_std=0.2,
                   temperature=0.05, low=LOW, high=HIGH, rng=3, warm_start=False, iterations=6)
    u = planner.plan(np.zeros((3, 12)))
    np.testing.assert_allclose(u, TARGETS, atol=0.05)
    assert (u >= LOW).all() and (u <= HIGH).all()


def test_constrained_exhaustive_picks_best_primitive_sequence():
    prims = np.array([[0.0] * 4, [0.3, 0.7, 0.5, 0.1], [1.0] * 4, [0.15, 0.35, 0.25, 0.05]])
    model = ToyModel([[0.3, 0.7, 0.5, 0.1]])
    planner = ConstrainedShooting(model, toy_reward, primitives=prims, horizon=2,
                                  n_candidates=None)
    u = planner.plan(np.zeros((1, 12)))
    # best 2-step sequence: go to the target at once (1), then stay (0)
    np.testing.assert_allclose(u[0], prims[1])
    assert planner.last_choice.tolist() == [1]
    sampled = ConstrainedShooting(model, toy_reward, primitives={"a": prims[0], "b": prims[1]},
                                  horizon=1, n_candidates=50, rng=0)
    sampled.plan(np.zeros((1, 12)))
    assert sampled.names == ["a", "b"] and sampled.last_choice.tolist() == [1]


def small_learned_model(n_robots=3, seed=0):
    rng = np.random.default_rng(seed)
    data = []
    for _ in range(n_robots):
        x = rng.normal(scale=0.05, size=(80, 12))
        u = rng.uniform(0, 7.5e-4, size=(80, 4))
        data.append(Transitions(x, u, x + 0.01 * rng.normal(size=x.shape)))
    dyn, _ = train_dynamics(data, ModelConfig(hidden=16, layers=2), TrainConfig(epochs=1),
                            list(range(n_robots)))
    return dyn


@pytest.mark.parametrize("cls,kw", [
    (RandomShooting, {"n_candidates": 40}),
    (CEM, {"n_candidates": 30, "iterations": 2, "n_elites": 5}),
    (MPPI, {"n_candidates": 30}),
])
def test_batched_planning_equals_per_robot_planning(cls, kw):
    dyn = small_learned_model()
    lo, hi = PAPER.planner_force_range_N
    states = np.random.default_rng(1).normal(scale=0.05, size=(3, 12))
    batched = cls(dyn, "sliding", horizon=3, low=lo, high=hi, rng=make_generators([7, 8, 9]),
                  **kw)
    single = cls(dyn, "sliding", horizon=3, low=lo, high=hi, rng=make_generators([7, 8, 9]),
                 **kw)
    for _ in range(2):  # second step exercises warm starts
        ub = batched.plan(states)
        for r in (2, 0, 1):  # any order: each robot has its own generator
            ur = single.plan(states[r:r + 1], index=[r])
            np.testing.assert_allclose(ur[0], ub[r], rtol=1e-5, atol=1e-12)


def test_planners_are_deterministic():
    dyn = small_learned_model(2)
    lo, hi = PAPER.planner_force_range_N
    x = np.zeros((2, 12))
    a = RandomShooting(dyn, "sliding", n_candidates=50, low=lo, high=hi, rng=11).plan(x)
    b = RandomShooting(dyn, "sliding", n_candidates=50, low=lo, high=hi, rng=11).plan(x)
    c = RandomShooting(dyn, "sliding", n_candidates=50, low=lo, high=hi, rng=12).plan(x)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (2, 4) and (a >= lo).all() and (a <= hi).all()


def test_oracle_rollout_equals_simulator():
    robots = RobotBatch.sample(PAPER, 2, np.random.default_rng(0))
    oracle = TrueDynamics(PAPER, robots)
    rng = np.random.default_rng(1)
    x0 = np.zeros((2, 12))
    x0[:, 4:6] = rng.uniform(-0.1, 0.1, size=(2, 2))
    acts = rng.uniform(0, 7.5e-4, size=(2, 3, 4, 4))
    captured = []
    ret = oracle.returns(torch.as_tensor(x0), torch.as_tensor(acts),
                         lambda x, u: captured.append(x.copy()) or x[..., 3], index=[0, 1])
    assert ret.shape == (2, 3)
    for r in range(2):
        for n in range(3):
            sim = BatchSimulator(PAPER, robots.subset(np.array([r])), noise_std=0.0)
            sim.reset(x0[r])
            for t in range(4):
                xt = sim.step(acts[r, n, t])[0]
                np.testing.assert_allclose(captured[t][r * 3 + n], xt, rtol=1e-12, atol=1e-15)


def test_oracle_mpc_beats_random_on_sliding_reward():
    """With the true model, random shooting keeps the robot inside the attitude window."""
    from ionocraft.mbrl import PlannerController, RandomController, fly_robots
    from ionocraft.rewards import sliding_mode_reward

    robots = RobotBatch.nominal(PAPER, 2)
    x0 = np.zeros((2, 12))
    x0[:, 4] = 0.05
    lo, hi = PAPER.planner_force_range_N
    mpc = PlannerController(RandomShooting(TrueDynamics(PAPER, robots), "sliding",
                                           n_candidates=100, low=lo, high=hi, rng=0))
    rand = RandomController(lo, hi, [np.random.default_rng(i) for i in range(2)])
    kw = {"noise_rngs": None, "max_steps": 60, "noise_std": 0.0}
    f_mpc = fly_robots(mpc, PAPER, robots, x0, **kw)
    f_rand = fly_robots(rand, PAPER, robots, x0, **kw)
    r_mpc = np.nanmean(sliding_mode_reward(f_mpc.states[:, 1:]))
    r_rand = np.nanmean(sliding_mode_reward(f_rand.states[:, 1:]))
    assert not f_mpc.crashed.any()
    assert r_mpc > r_rand


@pytest.mark.parametrize("bad", [
    lambda m: RandomShooting(m, "sliding", horizon=0),
    lambda m: RandomShooting(m, "sliding", n_candidates=0),
    lambda m: RandomShooting(m, "sliding", low=1e-3, high=0.0),
    lambda m: RandomShooting(m, "nope"),
    lambda m: RandomShooting(m, "sliding", rng=make_generators([1])),  # 3 robots
    lambda m: RandomShooting(object(), "sliding"),
    lambda m: CEM(m, "sliding", n_candidates=10, n_elites=11),
    lambda m: CEM(m, "sliding", alpha=1.0),
    lambda m: CEM(m, "sliding", action="median"),
    lambda m: MPPI(m, "sliding", temperature=0.0),
    lambda m: ConstrainedShooting(m, "sliding", primitives=np.ones((3, 3))),
    lambda m: ConstrainedShooting(m, "sliding", primitives=np.ones((9, 4)), horizon=9,
                                  n_candidates=None),
    lambda m: RandomShooting(m, "sliding").plan(np.zeros((2, 12))),  # 2 states, 3 robots
    lambda m: RandomShooting(m, "sliding").plan(np.zeros((1, 12)), index=[5]),
])
def test_bad_configuration_raises(bad):
    with pytest.raises(ValueError):
        bad(ToyModel(TARGETS))


def test_joined_models_predict_what_each_part_predicts():
    """LearnedDynamics.concat (robot groups trained in worker processes, joined): robot j of
    the joined model is robot j of its part; parts that differ in more than robots fail."""
    from ionocraft.models import LearnedDynamics

    a, b = small_learned_model(2, seed=0), small_learned_model(3, seed=1)
    both = LearnedDynamics.concat([a, b])
    assert both.n_robots == 5
    x = torch.randn(5, 7, 12) * 0.05
    u = torch.rand(5, 7, 4) * 7.5e-4
    want = torch.cat([a.predict(x[:2], u[:2]), b.predict(x[2:], u[2:])])
    torch.testing.assert_close(both.predict(x, u), want, rtol=1e-6, atol=1e-7)
    rng = np.random.default_rng(2)
    xs = rng.normal(scale=0.05, size=(40, 12))
    other, _ = train_dynamics([Transitions(xs, rng.uniform(0, 7.5e-4, (40, 4)), xs)],
                              ModelConfig(hidden=8, layers=2), TrainConfig(epochs=1), [0])
    with pytest.raises(ValueError, match="differ in more than their robots"):
        LearnedDynamics.concat([a, other])
    assert not any(p.requires_grad for p in both.net.parameters())  # like a trained net
    # ensembles: robot r's E members stay together (member r * E + e)
    def ens(r, seed):
        g = np.random.default_rng(seed)
        data = []
        for _ in range(r):
            xs = g.normal(scale=0.05, size=(40, 12))
            data.append(Transitions(xs, g.uniform(0, 7.5e-4, (40, 4)), xs * 1.01))
        dyn, _ = train_dynamics(data, ModelConfig(hidden=8, layers=2, ensemble=2),
                                TrainConfig(epochs=1), list(range(r)))
        return dyn
    e1, e2 = ens(1, 3), ens(2, 4)
    joined = LearnedDynamics.concat([e1, e2])
    assert joined.n_robots == 3 and joined.n_ensemble == 2
    x3, u3 = x[:3], u[:3]
    torch.testing.assert_close(joined.predict(x3, u3), torch.cat(
        [e1.predict(x3[:1], u3[:1]), e2.predict(x3[1:], u3[1:])]), rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="at least one"):
        LearnedDynamics.concat([])
