"""Teachers: any controller of the project, built from its MBRL configuration.

* a learned-model teacher (black box, grey box, the ``tracking`` agent's identified inertia):
  its MBRL run (trial 0 random, then ``n_trials`` MPC trials) flies all robots, training
  each robot's own model; the teacher is that run's last trial's agent -- the planner over
  the model it flew with (``models/last``);
* an oracle teacher (``teacher.oracle = true``): the planner over the true simulator, no run.

The teacher at a given trial index plans with that trial's action streams
(:func:`~ionocraft.seeding.torch_generator` of (seed, robot, trial, ``ACTION_STREAM``)), as
an MBRL trial would.
"""

from __future__ import annotations

from typing import Any

from ionocraft.mbrl.config import MBRLConfig
from ionocraft.mbrl.controllers import Controller, planner_controller
from ionocraft.mbrl.streams import ACTION_STREAM, build_robots
from ionocraft.seeding import torch_generator


def teacher_model(config: MBRLConfig) -> Any:
    """The model the teacher plans with, for all ``config.n_robots`` robots: the true
    simulator (oracle), or the last trial's model of the MBRL run of ``config``, run here in
    memory (:func:`ionocraft.mbrl.run_mbrl`). A run folder that keeps the teacher's run
    across interruptions is :func:`ionocraft.experiments.distill.teacher_from_run_folder`'s.
    """
    if config.oracle:
        from ionocraft.models.oracle import TrueDynamics

        return TrueDynamics(config.params, build_robots(config))
    from ionocraft.mbrl import run_mbrl

    return planning_model(config, run_mbrl(config).dynamics)


def planning_model(config: MBRLConfig, model: Any) -> Any:
    """A learned teacher model set to plan in the configured precision."""
    import torch

    if model is None:
        raise ValueError("the teacher's run has no learned model (n_trials must be >= 1)")
    model.dtype = getattr(torch, config.planning_dtype)
    return model


def teacher_controller(config: MBRLConfig, model: Any, trial: int) -> Controller:
    """The configured planner over ``model`` for all of the run's robots, with ``trial``'s
    action streams."""
    gens = [torch_generator(config.seed, r, trial, ACTION_STREAM) for r in range(config.n_robots)]
    return planner_controller(config, model, gens)


def teacher_macs(controller: Controller, model: Any) -> int | None:
    """Multiply-accumulates of the teacher's model per control step and robot: model
    rollouts per step (candidates x iterations) x horizon x the network's matrix products
    per prediction. None for a planner over the true simulator (it integrates the
    equations; no network); 0 for the ``tracking`` law (a few dozen operations per step once
    the inertia is identified, no model in flight)."""
    planner = getattr(controller, "planner", None)
    net = getattr(model, "net", None)
    if planner is None or net is None:
        return None
    if not hasattr(planner, "n_candidates"):
        return 0
    per = sum(int(w.shape[-2]) * int(w.shape[-1]) for w in net.weights)  # (members, in, out)
    rollouts = int(planner.n_candidates) * int(getattr(planner, "iterations", 1))
    return int(rollouts * int(planner.horizon) * per)
