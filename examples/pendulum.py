"""Bring your own system: ionocraft's planners and MBRL loop on Gymnasium's Pendulum-v1.

Two uses, neither touching the ionocraft robot:

1. ``--part planner``: MPC with your own dynamics function. The pendulum's one-step dynamics
   (Gymnasium's equations, written in torch) go into
   :class:`ionocraft.models.FunctionDynamics`; MPPI with a cost (``from_cost``) swings the
   pendulum up in the real env.
2. ``--part mbrl``: the MBRL loop on a Gymnasium vector env: trial 0 random actions, then
   each sub-env's probabilistic model is trained on its data and CEM plans over it
   (:func:`ionocraft.mbrl.envs.run_env_mbrl`). Prints the env return per trial.

    python examples/pendulum.py --part planner
    python examples/pendulum.py --part mbrl --envs 4 --trials 3

The observation is (cos theta, sin theta, theta_dot); theta = 0 is upright. Gymnasium's
reward is -(theta^2 + 0.1 theta_dot^2 + 0.001 u^2), per step of 0.05 s, u in [-2, 2] N m.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch

G, M, L, DT, MAX_SPEED, MAX_TORQUE = 10.0, 1.0, 1.0, 0.05, 8.0, 2.0  # Pendulum-v1's


def pendulum_cost(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Gymnasium's cost theta^2 + 0.1 theta_dot^2 + 0.001 u^2 on observations (..., 3)."""
    theta = torch.atan2(x[..., 1], x[..., 0])
    return theta ** 2 + 0.1 * x[..., 2] ** 2 + 0.001 * u[..., 0] ** 2


def pendulum_step(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Pendulum-v1's one step on observations x (B, 3), torques u (B, 1) -> (B, 3)."""
    theta, thdot = torch.atan2(x[:, 1], x[:, 0]), x[:, 2]
    torque = torch.clamp(u[:, 0], -MAX_TORQUE, MAX_TORQUE)
    thdot = thdot + (3 * G / (2 * L) * torch.sin(theta) + 3.0 / (M * L ** 2) * torque) * DT
    thdot = torch.clamp(thdot, -MAX_SPEED, MAX_SPEED)
    theta = theta + thdot * DT
    return torch.stack([torch.cos(theta), torch.sin(theta), thdot], dim=-1)


def swing_up(steps: int = 100, seed: int = 0, n_candidates: int = 200, horizon: int = 15) -> (
    tuple[float, float]
):
    """(MPPI return, random-action return) over ``steps`` steps of one Pendulum-v1 episode."""
    import gymnasium as gym

    from ionocraft.models import FunctionDynamics
    from ionocraft.planners import MPPI
    from ionocraft.rewards import from_cost

    model = FunctionDynamics(pendulum_step, state_dim=3, action_dim=1)
    mppi = MPPI(model, from_cost(pendulum_cost), horizon=horizon, n_candidates=n_candidates,
                low=-MAX_TORQUE, high=MAX_TORQUE, noise_std=0.5, rng=seed)
    out = []
    for policy in ("mppi", "random"):
        env = gym.make("Pendulum-v1")
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        total = 0.0
        for _ in range(steps):
            u = (mppi.plan(obs[None])[0] if policy == "mppi"
                 else rng.uniform(-MAX_TORQUE, MAX_TORQUE, 1))
            obs, reward, terminated, truncated, _ = env.step(u.astype(np.float32))
            total += float(reward)
            if terminated or truncated:
                break
        env.close()
        out.append(total)
    return out[0], out[1]


def learn(envs: int = 4, trials: int = 3, steps: int = 100, seed: int = 0,
          hidden: int = 64, epochs: int = 30) -> list[list[float]]:
    """Env returns per trial and sub-env of the MBRL loop (trial 0 random)."""
    import gymnasium as gym

    from ionocraft.mbrl.envs import run_env_mbrl
    from ionocraft.models import ModelConfig, TrainConfig
    from ionocraft.rewards import from_cost

    env = gym.make_vec("Pendulum-v1", num_envs=envs, vectorization_mode="sync")
    run = run_env_mbrl(env, from_cost(pendulum_cost), n_trials=trials, max_steps=steps,
                       planner="cem", horizon=15, n_candidates=100,
                       planner_options={"iterations": 3},
                       model=ModelConfig(hidden=hidden, layers=2),
                       train=TrainConfig(epochs=epochs, batch_size=32, lr=1e-3), seed=seed,
                       on_trial=lambda t: print(f"trial {t.trial}: return median "
                                                f"{np.median(t.returns):8.1f} (per env "
                                                f"{np.round(t.returns, 1).tolist()}), "
                                                f"train {t.train_s:.1f} s, plan "
                                                f"{t.plan_ms:.1f} ms/step"))
    env.close()
    return run.returns().tolist()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=["planner", "mbrl"], default="planner")
    ap.add_argument("--steps", type=int, default=100, help="steps per episode (default 100)")
    ap.add_argument("--envs", type=int, default=4, help="sub-envs / agents (mbrl)")
    ap.add_argument("--trials", type=int, default=3, help="MPC trials after trial 0 (mbrl)")
    ap.add_argument("--epochs", type=int, default=30, help="training epochs (mbrl)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.part == "planner":
        mppi, rand = swing_up(args.steps, args.seed)
        print(f"Pendulum-v1, {args.steps} steps: MPPI with the dynamics function {mppi:.1f}, "
              f"random actions {rand:.1f} (return; 0 is the best)")
    else:
        learn(args.envs, args.trials, args.steps, args.seed, epochs=args.epochs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
