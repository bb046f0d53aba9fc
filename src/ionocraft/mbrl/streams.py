"""The run's robots, start states and random streams: every draw of robot r in trial k
comes from ``SeedSequence(seed, spawn_key=(r, k, purpose[, attempt]))``
(:mod:`ionocraft.seeding`), never from state carried between trials."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.mbrl.config import CONDITIONS, MBRLConfig
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.seeding import np_rng

ROBOT_STREAM, INIT_STREAM, NOISE_STREAM, ACTION_STREAM, MODEL_STREAM = range(5)
"""Purposes of the seed streams: inertia draw, start state, state noise, actions/planner,
model initialisation and minibatches."""
MIX_STREAM, STUDENT_STREAM = 5, 6
"""Purposes of the distillation's streams (:mod:`ionocraft.distill`): DAgger's choice of
teacher or student at each step, the student's initialisation and minibatches."""


def build_robots(config: MBRLConfig, robots: Sequence[int] | None = None) -> RobotBatch:
    """The run's robots (one per agent); with inertia variation each robot's own draw."""
    params = config.params
    ids = range(config.n_robots) if robots is None else robots
    inertia_var, _ = CONDITIONS[config.condition]
    if not inertia_var:
        return RobotBatch.nominal(params, len(list(ids)))
    parts = [RobotBatch.sample(params, 1, np_rng(config.seed, r, 0, ROBOT_STREAM)) for r in ids]
    return RobotBatch(params, np.concatenate([p.inertia for p in parts]),
                      np.concatenate([p.mass_kg for p in parts]),
                      np.concatenate([p.beta for p in parts]),
                      np.concatenate([p.drag for p in parts]))


def initial_state_batch(config: MBRLConfig, trial: int,
                        robots: Sequence[int] | None = None,
                        attempts: Sequence[int] | NDArray[np.integer[Any]] | None = None,
                        ) -> NDArray[np.float64]:
    """(R, 12) start states of ``trial``: at rest, or with random roll/pitch (condition)."""
    params = config.params
    ids = list(range(config.n_robots) if robots is None else robots)
    att = [0] * len(ids) if attempts is None else list(attempts)
    _, random_att = CONDITIONS[config.condition]
    if not random_att:
        return initial_states(params, len(ids))
    return np.concatenate([initial_states(params, 1, np_rng(config.seed, r, trial, INIT_STREAM, a),
                                          random_attitude=True)
                           for r, a in zip(ids, att, strict=True)])
