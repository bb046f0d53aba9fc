"""Train Stable-Baselines3 PPO on the registered ionocraft env, with its RL defaults.

    python examples/sb3_ppo.py                        # 20k steps, ~20 s on one core
    python examples/sb3_ppo.py --timesteps 200000 --preset physical

The env is plain ``gym.make("ionocraft/Ionocraft-v0")``, whose registered defaults are
SB3's conventions: actions in [-1, 1]^4 mapped onto the thrusters' 0 to 0.75 mN, float32
observations in a finite box, the ``sliding_alive`` reward (the paper's ``sliding``, |yaw|
while roll and pitch stay within 10 deg and -(theta^2 + phi^2) outside, plus 1.5 per step
flown and -10 for a crash) and Gymnasium's ``TimeLimit`` of 1000 control steps (10 s).

Before and after training it prints, over ``--episodes`` evaluation episodes with the
policy's deterministic actions: the mean episode length (control steps of 10 ms; a crash,
|roll| or |pitch| > 45 deg, ends an episode early), the mean yaw rate |psi_end - psi_0| / T
(deg/s) and the mean return. Needs ``pip install stable-baselines3``; without it the script
says so and exits 0.

Every step flown earns at least 0.27 and a crash costs 10, so a short run raises the return
by flying longer (with the paper's ``sliding`` alone, ``reward="sliding"``, it would learn to
crash sooner: that reward is negative outside the window and a crash ends the episode at no
cost). Spinning in the window takes far longer training.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import gymnasium as gym
import numpy as np

import ionocraft  # noqa: F401  (registers the env)
from ionocraft.env import ENV_ID
from ionocraft.params import PSI


def make_env(preset: str, variation: bool) -> gym.Env:
    return gym.make(ENV_ID, preset=preset, variation=variation)


def evaluate(model, preset: str, variation: bool, episodes: int, seed: int) -> dict[str, float]:
    """Mean episode length (steps), yaw rate (deg/s) and return of ``model``'s policy."""
    env = make_env(preset, variation)
    dt = env.unwrapped.params.control_dt_s
    lengths, rates, returns = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        psi0, total, steps, done = float(obs[PSI]), 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = terminated or truncated
        lengths.append(steps)
        rates.append(math.degrees(abs(float(obs[PSI]) - psi0)) / (steps * dt))
        returns.append(total)
    env.close()
    return {"length": float(np.mean(lengths)), "yaw_rate": float(np.mean(rates)),
            "return": float(np.mean(returns))}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--timesteps", type=int, default=20_000, help="PPO training steps")
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--variation", action="store_true",
                   help="new robot (inertia, beta) and initial attitude per episode")
    p.add_argument("--episodes", type=int, default=5, help="evaluation episodes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    args = p.parse_args(argv)
    try:
        import torch
        from stable_baselines3 import PPO
    except ImportError:
        print("stable-baselines3 is not installed; install it with\n"
              "    pip install stable-baselines3\n"
              "(it needs torch; keep the installed one with: pip install stable-baselines3 "
              "torch==<installed version>)")
        return 0
    torch.set_num_threads(args.threads)

    model = PPO("MlpPolicy", make_env(args.preset, args.variation), seed=args.seed,
                device="cpu", verbose=0)
    header = f"{'':8s} {'length (steps)':>15s} {'yaw rate (deg/s)':>17s} {'return':>9s}"
    print(f"PPO on {ENV_ID}, preset {args.preset}, {args.timesteps} timesteps, "
          f"{args.episodes} evaluation episodes")
    print(header)
    before = evaluate(model, args.preset, args.variation, args.episodes, 10_000 + args.seed)
    print(f"{'before':8s} {before['length']:15.1f} {before['yaw_rate']:17.2f} "
          f"{before['return']:9.2f}")
    start = time.perf_counter()
    model.learn(total_timesteps=args.timesteps)
    train_s = time.perf_counter() - start
    after = evaluate(model, args.preset, args.variation, args.episodes, 10_000 + args.seed)
    print(f"{'after':8s} {after['length']:15.1f} {after['yaw_rate']:17.2f} "
          f"{after['return']:9.2f}")
    print(f"training: {train_s:.1f} s ({args.timesteps / train_s:.0f} steps/s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
