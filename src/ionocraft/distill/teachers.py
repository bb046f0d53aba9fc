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

from collections.abc import Callable
from pathlib import Path
from typing import Any

from ionocraft.mbrl.config import MBRLConfig
from ionocraft.mbrl.controllers import Controller, PlannerController, make_planner
from ionocraft.mbrl.streams import ACTION_STREAM, build_robots
from ionocraft.seeding import torch_generator


def teacher_model(config: MBRLConfig, workdir: str | Path | None = None,
                  progress: Callable[[str, dict[str, Any]], None] | None = None) -> Any:
    """The model the teacher plans with, for all ``config.n_robots`` robots.

    Oracle: the true simulator. Otherwise the MBRL run of ``config`` -- in
    ``workdir / "teacher"`` (a run folder, resumed if interrupted; its model ``models/last``
    is loaded), or in memory without a workdir -- and its last trial's model.
    """
    import torch

    if config.oracle:
        from ionocraft.models.oracle import TrueDynamics

        return TrueDynamics(config.params, build_robots(config))
    if workdir is None:
        from ionocraft.mbrl import run_mbrl

        run = run_mbrl(config)
        model = run.dynamics
    else:
        from ionocraft.experiments.mbrl import run_experiment
        from ionocraft.models.io import load_dynamics
        from ionocraft.runs import RunLayout

        folder = Path(workdir) / "teacher"
        run_experiment(config, folder, references=(), resume=True, keep_models="last",
                       progress=progress)
        model = load_dynamics(RunLayout(folder).model("last"))
    if model is None:
        raise ValueError("the teacher's run has no learned model (n_trials must be >= 1)")
    model.dtype = getattr(torch, config.planning_dtype)
    return model


def teacher_controller(config: MBRLConfig, model: Any, trial: int) -> Controller:
    """The configured planner over ``model`` for all of the run's robots, with ``trial``'s
    action streams."""
    gens = [torch_generator(config.seed, r, trial, ACTION_STREAM) for r in range(config.n_robots)]
    return PlannerController(make_planner(config, model, gens))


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
