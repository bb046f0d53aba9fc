"""Bring your own system: planners, models and the MBRL loop on a non-ionocraft system."""

from __future__ import annotations

import runpy
from pathlib import Path

import numpy as np
import pytest
import torch

from ionocraft.models import FunctionDynamics, ModelConfig, TrainConfig, Transitions, train_dynamics
from ionocraft.planners import CEM, MPPI, RandomShooting
from ionocraft.rewards import from_cost

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def integrator(x, u):
    """x_{t+1} = x_t + u_t on a 2-D point, 2 actions."""
    return x + u


def to_target(x, u):
    """Reward: minus the squared distance to (1, -1)."""
    return -((x[..., 0] - 1.0) ** 2 + (x[..., 1] + 1.0) ** 2)


@pytest.mark.parametrize("cls", [RandomShooting, CEM, MPPI])
def test_planners_take_their_sizes_from_the_model(cls):
    model = FunctionDynamics(integrator, state_dim=2, action_dim=2, n_robots=3)
    planner = cls(model, to_target, horizon=3, n_candidates=64, low=-0.5, high=0.5, rng=0)
    x = np.zeros((3, 2))
    u = planner.plan(x)
    assert u.shape == (3, 2)
    # every robot heads for (1, -1): first action positive in x, negative in y
    assert (u[:, 0] > 0.1).all() and (u[:, 1] < -0.1).all()
    assert planner.plan(x[:1], [2]).shape == (1, 2)
    with pytest.raises(ValueError, match=r"states must be \(R', 2\)"):
        planner.plan(np.zeros((3, 12)))


def test_bounds_must_match_the_models_actions():
    model = FunctionDynamics(integrator, state_dim=2, action_dim=2)
    with pytest.raises(ValueError, match="scalars or 2 values"):
        RandomShooting(model, to_target, low=[0, 0, 0], high=1.0)


def test_returns_sum_the_rollout_and_stop_at_termination():
    model = FunctionDynamics(integrator, state_dim=1, action_dim=1,
                             termination=lambda x: x[..., 0] >= 2.0)
    x0 = torch.zeros(1, 1)
    acts = torch.ones(1, 2, 4, 1)  # candidate 0: +1 per step
    acts[0, 1] = 0.5               # candidate 1: +0.5 per step
    ret = model.returns(x0, acts, lambda x, u: x[..., 0])
    # candidate 0: x = 1, 2 (terminates: counted), then nothing -> 3
    # candidate 1: x = 0.5, 1, 1.5, 2 (the last step terminates, still counted) -> 5
    assert ret.tolist() == [[3.0, 5.0]]
    never = FunctionDynamics(integrator, state_dim=1, action_dim=1)
    assert never.returns(x0, acts, lambda x, u: x[..., 0]).tolist() == [[10.0, 5.0]]


def test_cost_is_a_negated_reward():
    def cost(x, u):
        return x[..., 0] ** 2

    r = from_cost(cost)
    assert r(torch.tensor([[3.0]]), None).item() == -9.0
    with pytest.raises(TypeError, match="cost must be a function"):
        from_cost(3.0)


@pytest.mark.parametrize("kwargs, message", [
    ({"dynamics": lambda x, u: x[:, :1]},
     r"dynamics returned shape \(4, 1\), expected \(4, 2\)"),
    ({"state_dim": 0}, "state_dim must be a positive integer"),
])
def test_function_dynamics_errors_name_the_shape(kwargs, message):
    args = {"dynamics": integrator, "state_dim": 2, "action_dim": 2, **kwargs}
    with pytest.raises(ValueError, match=message):
        model = FunctionDynamics(args.pop("dynamics"), **args)
        model.returns(torch.zeros(1, 2), torch.zeros(1, 4, 3, 2), to_target)


def test_learned_model_of_another_system_round_trips(tmp_path):
    from ionocraft.models.io import load_dynamics, save_dynamics

    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 3))
    u = rng.uniform(-1, 1, size=(300, 1))
    data = [Transitions(x, u, x + 0.1 * u)]
    assert (data[0].state_dim, data[0].action_dim) == (3, 1)
    dyn, _ = train_dynamics(data, ModelConfig(hidden=16, layers=1), TrainConfig(epochs=40), [0])
    assert (dyn.state_dim, dyn.action_dim) == (3, 1)
    pred = dyn.predict(torch.zeros(1, 2, 3), torch.tensor([[[1.0], [-1.0]]]))
    assert pred.shape == (1, 2, 3)
    assert abs(float(pred[0, 0, 0] - pred[0, 1, 0]) - 0.2) < 0.1  # learned x' = x + 0.1 u
    save_dynamics(dyn, tmp_path / "m")
    back = load_dynamics(tmp_path / "m")
    assert back.state_dim == 3
    assert torch.equal(back.predict(torch.zeros(1, 2, 3), torch.ones(1, 2, 1)),
                       dyn.predict(torch.zeros(1, 2, 3), torch.ones(1, 2, 1)))
    with pytest.raises(ValueError, match="names ionocraft states"):
        train_dynamics(data, ModelConfig(inputs="published"), TrainConfig(epochs=1), [0])


def test_transitions_of_different_widths_do_not_mix():
    a = Transitions(np.zeros((2, 3)), np.zeros((2, 1)), np.zeros((2, 3)))
    with pytest.raises(ValueError, match="different state / action widths"):
        Transitions.concat([a, Transitions.empty()])
    with pytest.raises(ValueError, match="next_states have 2 columns, states 3"):
        Transitions(np.zeros((2, 3)), np.zeros((2, 1)), np.zeros((2, 2)))


def test_env_loop_rejects_what_it_cannot_plan_for():
    import gymnasium as gym

    from ionocraft.mbrl.envs import run_env_mbrl

    env = gym.make_vec("CartPole-v1", num_envs=1, vectorization_mode="sync")
    with pytest.raises(ValueError, match="action space must be a 1-D Box"):
        run_env_mbrl(env, to_target, n_trials=0)
    with pytest.raises(ValueError, match="unknown planner 'pattern'"):
        run_env_mbrl(env, to_target, planner="pattern")
    with pytest.raises(TypeError, match="gymnasium.vector.VectorEnv"):
        run_env_mbrl(gym.make("Pendulum-v1"), to_target)
    env.close()


def test_pendulum_example_planner_and_mbrl_loop(capsys):
    """The example's two parts: MPPI over the pendulum's dynamics function swings it up
    (random actions do not), and the MBRL loop on a Gymnasium vector env learns: its MPC
    trials return more than its random trial 0."""
    ex = runpy.run_path(str(ROOT / "examples" / "pendulum.py"))
    mppi, rand = ex["swing_up"](steps=100, seed=0)
    assert mppi > -250 and mppi > rand + 200, (mppi, rand)
    returns = np.array(ex["learn"](envs=3, trials=2, steps=100, seed=0))
    assert returns.shape == (3, 3)
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("trial ")]
    assert [ln.split(":")[0] for ln in lines] == ["trial 0/2", "trial 1/2", "trial 2/2"]
    assert all("mean return" in ln for ln in lines)   # issue 31: a line per trial by default
    random_median, best_mpc = np.median(returns[0]), np.median(returns[1:], axis=1).max()
    assert best_mpc > random_median + 100, returns


def test_env_loop_refuses_an_env_without_autoreset():
    import gymnasium as gym

    from ionocraft.mbrl.envs import run_env_mbrl

    env = gym.make_vec("Pendulum-v1", num_envs=2, vectorization_mode="sync",
                       vector_kwargs={"autoreset_mode": gym.vector.AutoresetMode.DISABLED})
    with pytest.raises(ValueError, match="autoreset mode is DISABLED"):
        run_env_mbrl(env, to_target, n_trials=0)
    env.close()


def test_models_of_wider_systems_take_explicit_indices_past_twelve():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 14))
    u = rng.uniform(-1, 1, size=(50, 2))
    cfg = ModelConfig(hidden=8, layers=1, inputs=(0, 13), targets=(1, 12, 13))
    dyn, _ = train_dynamics([Transitions(x, u, x + 0.01)], cfg, TrainConfig(epochs=1), [0])
    assert (dyn.state_dim, dyn.action_dim) == (14, 2)
    assert dyn.state_index.tolist() == [0, 13] and dyn.target_index.tolist() == [1, 12, 13]
    with pytest.raises(ValueError, match=r"distinct values in \[0, 12\)"):
        train_dynamics([Transitions(x[:, :12], u, x[:, :12])], cfg, TrainConfig(epochs=1), [0])
