"""The MBRL trial loop for any system: a Gymnasium vector env and a reward function.

:func:`run_mbrl` (in :mod:`ionocraft.mbrl.trial`) flies the ionocraft's own simulator. This
module runs the same loop on any Gymnasium vector environment whose observations and actions
are flat boxes: each of its R sub-environments is one agent with its own learned model.

* Trial 0: every agent flies uniform random actions in its action box.
* Trial k >= 1: each agent's model is trained from scratch on all of its transitions so far
  (:func:`ionocraft.models.train_dynamics`: a probabilistic MLP predicting the change of every
  observation, ``x_{t+1} - x_t``), then the agent flies MPC: every step the planner (random
  shooting, CEM or MPPI) scores candidate action sequences by rolling them through the model
  (:class:`ionocraft.models.FunctionDynamics`) with your ``reward(x_next, u)`` and
  ``termination(x)``, and applies the first action of the best.
* An episode of an agent ends when its env terminates or truncates, or after ``max_steps``;
  its transitions (including the last, whose next observation is the env's final one) are
  kept. The next-step and same-step autoreset modes are handled; an env without autoreset
  is refused (its sub-envs cannot end at different steps).

Seeds: every draw of agent r in trial k comes from ``SeedSequence(seed, spawn_key=(r, k,
purpose))`` (:mod:`ionocraft.seeding`): env reset seeds, random actions, planner samples and
model initialisation, as in the ionocraft's own loop.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.mbrl.streams import ACTION_STREAM, INIT_STREAM, MODEL_STREAM
from ionocraft.models import LearnedDynamics, ModelConfig, TrainConfig, Transitions
from ionocraft.rewards import Reward

ENV_PLANNERS = ("random", "cem", "mppi")
"""Planners that work for any system (their sizes come from the model)."""


@dataclass
class EnvTrial:
    """One trial of every agent: env returns (sum of the env's rewards), steps flown, whether
    the episode terminated (not only truncated or cut at ``max_steps``), planning time."""

    trial: int
    returns: NDArray[np.float64]
    steps: NDArray[np.int64]
    terminated: NDArray[np.bool_]
    plan_ms: float
    train_s: float


@dataclass
class EnvMBRLRun:
    """All trials (:class:`EnvTrial`), every agent's transitions and the last models."""

    trials: list[EnvTrial] = field(default_factory=list)
    data: list[Transitions] = field(default_factory=list)
    dynamics: LearnedDynamics | None = None

    def returns(self) -> NDArray[np.float64]:
        """(trials, R) env returns."""
        return np.stack([t.returns for t in self.trials])


class _RandomActions:
    """U(low, high) actions, agent i from its own generator."""

    def __init__(self, low: NDArray[np.float64], high: NDArray[np.float64],
                 rngs: list[np.random.Generator]) -> None:
        self.low, self.high, self.rngs = low, high, rngs

    def __call__(self, x: NDArray[np.float64], idx: NDArray[np.int64]) -> NDArray[np.float64]:
        return np.stack([self.rngs[int(i)].uniform(self.low, self.high) for i in idx])


def _box(space: Any, what: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    import gymnasium as gym

    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"the env's single {what} space must be a 1-D Box, got {space}")
    return (np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64))


def _fly(env: Any, act: Callable[[NDArray[np.float64], NDArray[np.int64]], Any],
         seeds: list[int], max_steps: int, mid: NDArray[np.float64], d: int) -> tuple[
        list[Transitions], NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_], float]:
    """One episode of every sub-env: transitions, returns, steps, terminated, planning ms."""
    r = env.num_envs
    obs, _ = env.reset(seed=seeds)
    obs = np.array(obs, dtype=np.float64)  # copies: the env may reuse its buffers
    active = np.ones(r, dtype=bool)
    rows: list[list[tuple[Any, Any, Any]]] = [[] for _ in range(r)]
    ret = np.zeros(r)
    steps = np.zeros(r, dtype=np.int64)
    term = np.zeros(r, dtype=bool)
    plan_s = 0.0
    for _ in range(max_steps):
        idx = np.flatnonzero(active)
        if not idx.size:
            break
        u = np.repeat(mid[None], r, axis=0)
        t0 = time.perf_counter()
        u[idx] = np.asarray(act(obs[idx], idx), dtype=np.float64).reshape(idx.size, -1)
        plan_s += time.perf_counter() - t0
        nxt, rew, terminated, truncated, info = env.step(u.astype(env.single_action_space.dtype))
        nxt = np.array(nxt, dtype=np.float64)
        done = np.asarray(terminated, bool) | np.asarray(truncated, bool)
        final = nxt.copy()
        if "final_obs" in info:  # the same-step autoreset mode: nxt holds the reset obs
            for i in np.flatnonzero(done & np.asarray(info.get("_final_obs", done), bool)):
                final[i] = np.array(info["final_obs"][i], dtype=np.float64)
        for i in idx:
            rows[i].append((obs[i], u[i], final[i]))
            ret[i] += float(rew[i])
            steps[i] += 1
            if done[i]:
                active[i] = False
                term[i] = bool(terminated[i])
        obs = nxt
    data = [Transitions(*(np.array(col) for col in zip(*rr, strict=True))) if rr else
            Transitions.empty(d, len(mid)) for rr in rows]
    return data, ret, steps, term, 1e3 * plan_s / max(int(steps.max()), 1)


def run_env_mbrl(env: Any, reward: Reward, *, termination: Callable[[Any], Any] | None = None,
                 n_trials: int = 5, max_steps: int = 200, planner: str = "cem",
                 horizon: int = 15, n_candidates: int = 200,
                 planner_options: dict[str, Any] | None = None,
                 model: ModelConfig | None = None, train: TrainConfig | None = None,
                 seed: int = 0, on_trial: Callable[[EnvTrial], None] | None = None,
                 report: bool = True) -> EnvMBRLRun:
    """Trial 0 (random actions) then ``n_trials`` MPC trials on every sub-env of ``env``.

    Args:
        env: a Gymnasium vector env (``gymnasium.make_vec(...)``; R = ``num_envs`` agents),
            or a function that makes one. Observations and actions: 1-D boxes.
        reward: ``r(x_next (..., D), u (..., A))`` on torch tensors, what the planner
            maximises over its model's predictions (``ionocraft.rewards.from_cost`` for a
            cost); the returns reported are the env's own rewards.
        termination: ``done(x (..., D)) -> bool``: predicted rollouts earn nothing after it.
        n_trials, max_steps: MPC trials after trial 0; steps per episode at most.
        planner: one of :data:`ENV_PLANNERS`; horizon, n_candidates, planner_options: its
            settings (e.g. ``{"iterations": 5}`` for CEM).
        model, train: the model (default ``ModelConfig()``: every observation in and out) and
            its training (default ``TrainConfig()``).
        seed: root of every random stream.
        on_trial: called with each finished :class:`EnvTrial` (progress, logging).
        report: print one line per trial to stderr (mean return, terminated episodes,
            planning and training time); ``False`` to stay quiet.
    """
    import gymnasium as gym

    from ionocraft.models import train_dynamics
    from ionocraft.models.function import FunctionDynamics
    from ionocraft.planners import PLANNERS
    from ionocraft.seeding import np_rng, seed_sequence, torch_generator

    if planner not in ENV_PLANNERS:
        raise ValueError(f"unknown planner {planner!r} for a Gymnasium env; choose from "
                         f"{ENV_PLANNERS}")
    if not callable(reward):
        raise TypeError(f"reward must be a function r(x_next, u), got {reward!r}")
    for name, value, lo in (("n_trials", n_trials, 0), ("max_steps", max_steps, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < lo:
            raise ValueError(f"{name} must be an integer >= {lo}, got {value!r}")
    if not isinstance(env, gym.vector.VectorEnv) and callable(env):
        env = env()
    if not isinstance(env, gym.vector.VectorEnv):
        raise TypeError(f"env must be a gymnasium.vector.VectorEnv or a function making one, "
                        f"got {type(env).__name__}")
    mode = getattr(env, "metadata", {}).get("autoreset_mode")
    if getattr(mode, "name", mode) in ("DISABLED", "Disabled"):
        raise ValueError("the vector env's autoreset mode is DISABLED: its sub-envs cannot "
                         "end at different steps; make it with the default (next-step) or "
                         "same-step autoreset mode")
    obs_low, _ = _box(env.single_observation_space, "observation")
    low, high = _box(env.single_action_space, "action")
    if not (np.isfinite(low).all() and np.isfinite(high).all()):
        raise ValueError("the action box must be bounded (random actions and planners sample "
                         "inside it)")
    model = model or ModelConfig()
    train = train or TrainConfig()
    if termination is not None and model.ensemble > 1 and model.propagation != "mean":
        raise ValueError(f"a termination function needs the ensemble's mean prediction; "
                         f"propagation {model.propagation!r} with {model.ensemble} members "
                         "works without one (termination=None)")
    r, d, a_dim = env.num_envs, obs_low.size, low.size
    mid = 0.5 * (low + high)
    run = EnvMBRLRun(data=[Transitions.empty(d, a_dim) for _ in range(r)])
    for trial in range(n_trials + 1):
        seeds = [int(seed_sequence(seed, i, trial, INIT_STREAM).generate_state(1)[0])
                 for i in range(r)]
        train_s = 0.0
        act: Callable[[NDArray[np.float64], NDArray[np.int64]], Any]
        if trial == 0:
            act = _RandomActions(low, high, [np_rng(seed, i, 0, ACTION_STREAM)
                                             for i in range(r)])
        else:
            t0 = time.perf_counter()
            dyn, _ = train_dynamics(run.data, model, train,
                                    [torch_generator(seed, i, trial, MODEL_STREAM)
                                     for i in range(r)])
            train_s = time.perf_counter() - t0
            run.dynamics = dyn
            # without a termination the learned model rolls out itself (its ensemble
            # propagation included); with one, its mean prediction steps FunctionDynamics
            plan_model: Any = dyn if termination is None else FunctionDynamics(
                dyn.predict, d, a_dim, n_robots=r, per_robot=True, termination=termination)
            mpc = PLANNERS[planner](plan_model, reward, horizon=horizon, n_candidates=n_candidates,
                                    low=low, high=high,
                                    rng=[torch_generator(seed, i, trial, ACTION_STREAM)
                                         for i in range(r)], **(planner_options or {}))
            act = mpc.plan
        new, ret, steps, term, plan_ms = _fly(env, act, seeds, max_steps, mid, d)
        run.data = [Transitions.concat([old, nw]) if len(nw) else old
                    for old, nw in zip(run.data, new, strict=True)]
        res = EnvTrial(trial, ret, steps, term, plan_ms, train_s)
        run.trials.append(res)
        if report:
            print(f"trial {res.trial}/{n_trials}: mean return {np.mean(res.returns):.4g}, "
                  f"terminated {int(np.sum(res.terminated))}/{len(res.returns)}, "
                  f"plan {res.plan_ms:.1f} ms/step, train {res.train_s:.1f} s",
                  file=sys.stderr, flush=True)
        if on_trial is not None:
            on_trial(res)
    return run


__all__ = ["ENV_PLANNERS", "EnvMBRLRun", "EnvTrial", "run_env_mbrl"]
