"""The model-free baseline: PPO and SAC (Stable-Baselines3) on the yaw task, evaluated
against the seconds of flight data they have used.

The question it answers: how much flight data does model-free learning need for what MBRL
reaches with some 100 s (the report's "Model-free baseline" section,
:mod:`ionocraft.report.model_free_section`)?

Task. The ``paper`` preset (or the configured one), the condition's assembly variation
(``variation``: per-robot inertia and random start attitude, as the MBRL runs), 10 s
episodes (1000 control steps of dt = 0.01 s), the env's RL defaults
(:data:`ionocraft.registration.REGISTERED_KWARGS`: Box(-1, 1) actions mapped onto the
thrusters' range, float32 observations of the 12 states in a finite box). The training
reward is ``sliding_alive`` (:func:`ionocraft.rewards.sliding_alive_reward`): the paper's
sliding reward (|psi| inside the 10 deg window, -(theta^2 + phi^2) outside) plus an alive
bonus B = 1.5 per step and a crash penalty. Why not the paper's reward alone: its
outside-the-window term is negative, so a model-free learner that ends the episode early
(crashes) is paid for it; MBRL never sees that incentive, as its planner only looks a few
steps ahead. The alive bonus makes every step flown worth more than the most the window can
cost, so crashing never pays. The reward is only the training signal: the evaluation metric
is the paper's yaw metric, |psi_end - psi_0| / T (deg/s, T the flight time), and the crash
fraction, both defined once in :mod:`ionocraft.rollout`.

Data. Seconds of flight data = env steps x dt (all robots together: 16 robots stepped 100
times are 16 s of data), the quantity MBRL's ``model_data_s`` counts per robot.

Checkpoints. At each of ``checkpoints_s`` (and at the budget) the current policy is flown
deterministically (the mean action) on ``eval_robots`` held-out robots for ``eval_s``: their
own inertia (variation), start states and state noise, drawn from a stream of their own
(:func:`ionocraft.seeding.model_free_seeds`), the same robots at every checkpoint. A
checkpoint is taken inside training, at the first env step at or past its data time (PPO:
possibly between two updates; the policy is then the last update's).

Hyperparameters: SB3's defaults with ``MlpPolicy`` (PPO: n_steps = 2048 per env, batch 64,
10 epochs; SAC: buffer 1e6, batch 256, one gradient step per env step, 100 random steps
first), ``hyperparameters`` overriding any of them. PPO learns from the batched env
(:class:`~ionocraft.env.sb3.IonocraftSB3VecEnv`, ``n_envs`` robots a kernel call), SAC from
one or a few robots. Everything random comes from the seed (SB3's ``seed``, the env's
``venv.seed``, the evaluation stream): a run is deterministic given its seed and the
process's thread count.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.runtime.config import ConfigError, check_number

log = logging.getLogger("ionocraft.model_free")

ALGOS = ("ppo", "sac")
"""The model-free learners (Stable-Baselines3 classes ``PPO``, ``SAC``)."""
CONDITIONS = ("nominal", "variation")
DEFAULT_CHECKPOINTS_S = (100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0, 100000.0)
"""Seconds of flight data at which the policy is evaluated (those up to the budget)."""
STEPS_PER_S = {"ppo": 2500.0, "sac": 75.0}
"""Training env steps per second on one core (SB3 defaults; PPO on 16 robots), for the
units' cost estimates (``ionocraft bench model_free`` measures them)."""
SB3_MISSING = ("the model-free baseline (model_free units, ionocraft.experiments.model_free) "
               "needs stable-baselines3, which is not installed: pip install "
               "'stable-baselines3>=2.3' (it is in ionocraft's dev extra)")


def require_sb3() -> Any:
    """The ``stable_baselines3`` module, or ImportError saying how to install it."""
    try:
        import stable_baselines3
    except ImportError as exc:
        raise ImportError(SB3_MISSING) from exc
    return stable_baselines3


def checkpoint_steps(budget_s: float, checkpoints_s: Sequence[float], dt_s: float) -> (
    list[int]
):
    """The env-step counts of the checkpoints: each of ``checkpoints_s`` below the budget,
    then the budget itself (seconds / dt, rounded)."""
    budget = round(budget_s / dt_s)
    steps = sorted({round(c / dt_s) for c in checkpoints_s if 0 < c < budget_s})
    return [s for s in steps if s < budget] + [budget]


class SB3Policy:
    """An SB3 model as a :class:`~ionocraft.rollout.Policy`: the env's observation of the
    states, the model's deterministic action, the env's map onto thruster forces (N)."""

    def __init__(self, model: Any, env: Any) -> None:
        self.model, self.env = model, env

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        pass

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        action, _ = self.model.predict(self.env._observe(states), deterministic=True)
        return self.env._commands(np.asarray(action, dtype=np.float64))


def evaluate(model: Any, env_kwargs: dict[str, Any], n_robots: int, steps: int,
             seed: int) -> dict[str, Any]:
    """Fly ``model`` deterministically on ``n_robots`` robots drawn with ``seed`` (the env's
    reset draws their inertia, start states and noise stream) for ``steps`` control steps:
    per robot :meth:`~ionocraft.rollout.Rollout.metrics`' yaw rate and crash, their median
    and crash fraction."""
    from ionocraft.env.vector import IonocraftVectorEnv
    from ionocraft.records import CRASHED, YAW_RATE
    from ionocraft.rollout import rollout

    env = IonocraftVectorEnv(n_robots, **env_kwargs)
    env.reset(seed=seed)
    assert env.sim is not None
    x0 = env.sim.state.copy()
    m = rollout(SB3Policy(model, env), env.sim, x0, steps,
                crash_angle_rad=env.crash_angle_rad).metrics()
    yaw = [round(float(v), 6) for v in m[YAW_RATE]]
    crashed = [bool(v) for v in m[CRASHED]]
    return {"yaw_rate_deg_s_median": float(np.median(yaw)),
            "crash_fraction": float(np.mean(crashed)),
            "yaw_rate_deg_s": yaw, "crashed": crashed,
            "flight_time_s": [round(float(v), 6) for v in m["flight_time_s"]]}


def make_model(algo: str, venv: Any, seed: int, hyperparameters: dict[str, Any]) -> Any:
    """SB3's ``PPO`` or ``SAC`` with ``MlpPolicy`` on ``venv`` (CPU, seeded)."""
    sb3 = require_sb3()
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose from {ALGOS}")
    cls = sb3.PPO if algo == "ppo" else sb3.SAC
    return cls("MlpPolicy", venv, seed=seed, device="cpu", verbose=0,
               **dict(hyperparameters))


Progress = Callable[[float, str], None]


def model_free_run(algo: str, condition: str, seed: int, *, budget_s: float,
                   checkpoints_s: Sequence[float] = DEFAULT_CHECKPOINTS_S, n_envs: int = 1,
                   preset: str = "paper", reward: str = "sliding_alive",
                   episode_s: float = 10.0, eval_robots: int = 10, eval_s: float = 10.0,
                   hyperparameters: dict[str, Any] | None = None,
                   progress: Progress | None = None) -> dict[str, Any]:
    """Train ``algo`` for ``budget_s`` seconds of flight data; evaluate at each checkpoint
    (module docstring), logging each (``ionocraft.model_free``, or through ``progress``:
    (fraction done, note)). Returns the settings and ``checkpoints``: per checkpoint
    ``env_steps``, ``data_s``, the median yaw rate (deg/s) and crash fraction of the
    held-out robots, and their per-robot values."""
    require_sb3()
    from stable_baselines3.common.callbacks import BaseCallback

    from ionocraft.env.sb3 import IonocraftSB3VecEnv
    from ionocraft.params import get_preset
    from ionocraft.registration import REGISTERED_KWARGS
    from ionocraft.seeding import model_free_seeds

    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {CONDITIONS}")
    dt = get_preset(preset).control_dt_s
    task: dict[str, Any] = {**REGISTERED_KWARGS, "preset": preset, "reward": reward,
            "variation": condition == "variation"}
    marks = checkpoint_steps(budget_s, checkpoints_s, dt)
    train_seed, eval_seed = model_free_seeds(seed)
    venv = IonocraftSB3VecEnv(num_envs=n_envs, max_steps=round(episode_s / dt), **task)
    model = make_model(algo, venv, train_seed, hyperparameters or {})
    eval_steps = round(eval_s / dt)
    rows: list[dict[str, Any]] = []

    def checkpoint(env_steps: int) -> None:
        r = evaluate(model, task, eval_robots, eval_steps, eval_seed)
        rows.append({"env_steps": env_steps, "data_s": round(env_steps * dt, 6), **r})
        note = (f"{algo} {condition} seed {seed}: {env_steps * dt:.0f} s of data, median yaw "
                f"{r['yaw_rate_deg_s_median']:.2f} deg/s, crashed "
                f"{100 * r['crash_fraction']:.0f} %")
        if progress is None:
            log.info(note)
        else:  # unit_progress: the bar and the "ionocraft" log
            progress(env_steps / marks[-1], note)

    class Checkpoints(BaseCallback):
        def _on_step(self) -> bool:
            while len(rows) < len(marks) and self.num_timesteps >= marks[len(rows)]:
                checkpoint(self.num_timesteps)
            return len(rows) < len(marks)

    model.learn(total_timesteps=marks[-1], callback=Checkpoints())
    while len(rows) < len(marks):  # learn() ended on the budget before the callback saw it
        checkpoint(int(model.num_timesteps))
    venv.close()
    return {"algo": algo, "condition": condition, "seed": seed, "preset": preset,
            "reward": reward, "n_envs": n_envs, "episode_s": episode_s,
            "eval_robots": eval_robots, "eval_s": eval_s, "budget_s": budget_s,
            "hyperparameters": dict(hyperparameters or {}),
            "stable_baselines3": require_sb3().__version__, "checkpoints": rows}


@dataclass(frozen=True)
class ModelFreeAlgoSpec:
    """One learner of the model-free baseline: ``budget_s`` seconds of flight data (env
    steps x dt), ``n_envs`` robots stepped together, SB3 keyword ``hyperparameters`` on top
    of its defaults."""

    budget_s: float = 1000.0
    n_envs: int = 1
    hyperparameters: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ModelFreeConfig:
    """The model-free baseline (beyond = true only;
    :mod:`ionocraft.experiments.model_free`): one unit ``model_free/<algo>/<condition>/
    seed<k>`` per learner of ``algos`` (``ppo``, ``sac``), condition and seed, evaluated at
    ``checkpoints_s`` seconds of flight data (those below its budget, and the budget) on
    ``eval_robots`` held-out robots for ``eval_s``."""

    preset: str = "paper"
    conditions: list[str] = field(default_factory=lambda: ["nominal", "variation"])
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2])
    reward: str = "sliding_alive"
    episode_s: float = 10.0
    eval_robots: int = 10
    eval_s: float = 10.0
    checkpoints_s: list[float] = field(default_factory=lambda: list(DEFAULT_CHECKPOINTS_S))
    algos: dict[str, ModelFreeAlgoSpec] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from ionocraft.params import PRESETS
        from ionocraft.rewards import get_reward

        if self.preset not in PRESETS:
            raise ConfigError(f"model_free.preset: unknown preset {self.preset!r}; choose "
                              f"from {sorted(PRESETS)}")
        bad = sorted(set(self.algos) - set(ALGOS))
        if bad:
            raise ConfigError(f"model_free.algos: unknown {bad}; choose from {list(ALGOS)}")
        if not self.conditions or set(self.conditions) - set(CONDITIONS) or len(
                set(self.conditions)) != len(self.conditions):
            raise ConfigError(f"model_free.conditions must be distinct names from "
                              f"{list(CONDITIONS)}, got {self.conditions}")
        if not self.seeds or len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"model_free.seeds must be non-empty without repeats, got "
                              f"{self.seeds}")
        try:
            get_reward(self.reward)
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"model_free.reward: {exc}") from None
        for key in ("episode_s", "eval_s"):
            check_number(f"model_free.{key}", getattr(self, key), 0.01, 1e4)
        check_number("model_free.eval_robots", self.eval_robots, 1, 100_000, integer=True)
        if not self.checkpoints_s or any(not 0 < c < 1e9 for c in self.checkpoints_s):
            raise ConfigError(f"model_free.checkpoints_s must be positive seconds, got "
                              f"{self.checkpoints_s}")
        for name, a in self.algos.items():
            check_number(f"model_free.algos.{name}.budget_s", a.budget_s, 0.01, 1e9)
            check_number(f"model_free.algos.{name}.n_envs", a.n_envs, 1, 100_000, integer=True)

    def units(self) -> list[Any]:
        """``model_free/<algo>/<condition>/seed<k>`` units; cost: the estimated wall time
        (s) / 10 (:data:`STEPS_PER_S` env steps a second on one core), the MBRL units'
        scale."""
        from ionocraft.runtime.executor import Unit

        return [Unit(f"model_free/{name}/{cond}/seed{seed}",
                     "ionocraft.experiments.units:model_free_unit",
                     {"algo": name, "condition": cond, "seed": seed, "budget_s": a.budget_s,
                      "checkpoints_s": [float(c) for c in self.checkpoints_s],
                      "n_envs": a.n_envs, "preset": self.preset, "reward": self.reward,
                      "episode_s": self.episode_s, "eval_robots": self.eval_robots,
                      "eval_s": self.eval_s, "hyperparameters": dict(a.hyperparameters)},
                     cost=1.0 + a.budget_s / 0.01 / STEPS_PER_S[name] / 10)
                for name, a in self.algos.items() for cond in self.conditions
                for seed in self.seeds]


__all__ = ["ALGOS", "CONDITIONS", "DEFAULT_CHECKPOINTS_S", "ModelFreeAlgoSpec",
           "ModelFreeConfig", "SB3Policy", "SB3_MISSING", "STEPS_PER_S",
           "checkpoint_steps", "evaluate", "make_model", "model_free_run",
           "require_sb3"]
