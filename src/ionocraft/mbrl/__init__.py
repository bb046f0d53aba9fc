"""Model-based RL trials on many robots (paper Sec. "Data-driven Control: MBRL").

R independent agents -- one robot and one learned model each -- are simulated and planned
together in one process. Trial 0 flies random actions; every later trial first retrains each
robot's model from scratch on all of that robot's data so far, then flies an MPC flight of up
to ``max_steps`` control steps (1000 = 10 s), stopping a robot at a crash
(|theta| or |phi| > 45 deg).

Unit of work. :func:`run_trial` is one trial for all robots: its inputs are the configuration,
the trial index and each robot's data so far (plain arrays); its outputs are the flights (plain
arrays), the per-robot records and the model it trained. Every random draw of trial k of robot
r comes from a ``numpy.random.SeedSequence(seed, spawn_key=(r, k, purpose))`` stream, never
from state carried between trials, so

* a run killed after trial k resumes from the saved flights of trials 0..k alone (data arrays;
  the weights are saved too, but can be re-derived);
* robot r's numbers do not depend on which other robots share its process (per-robot
  generators everywhere, and batched training/planning equal per-robot training/planning), so
  units of work ``robot x condition x seed`` can run anywhere (e.g. on Ray) and be merged.
  :class:`RobotPool` does this inside one run: ``run_mbrl(config, workers=N)`` (CLI
  ``--robot-workers N``) trains and flies each trial's robots as min(N, R) groups, one
  process each, and joins them (:func:`merge_trials`), with the one-process records and flights.

Conditions: ``nominal`` (symmetric nominal inertia, start at rest), ``variation`` (I_xx, I_yy
each x U(0.85, 1.15) per robot, kept for all its trials; initial roll/pitch U(+-a) each
trial), ``attitude`` (nominal inertia, random initial roll/pitch; the paper's mimic run).

Per robot and trial we record (definitions in ``docs/definitions.md``): ``yaw_rate_deg_s``
= |psi_end - psi_start| / flight time; ``published_metric_deg_s`` = max|psi| over the flight / 10 s;
``flight_time_s``; ``crashed``; ``model_data_s`` (seconds of data the flown model was trained
on) and ``data_s`` (after this trial); ``train_nll`` (flown model on its training data) and
``test_nll`` (on this trial's new data, which it never saw).

Modules: :mod:`~ionocraft.mbrl.config` (:class:`MBRLConfig`, :class:`PlannerConfig`),
:mod:`~ionocraft.mbrl.streams` (robots, start states, seed-stream purposes),
:mod:`~ionocraft.mbrl.controllers`, :mod:`~ionocraft.mbrl.trial` (:func:`run_trial`,
:func:`run_mbrl`), :mod:`~ionocraft.mbrl.references` and :mod:`~ionocraft.mbrl.stats`. Every
public name is importable from ``ionocraft.mbrl`` itself. Files, resume and the analyses of
finished runs are :mod:`ionocraft.experiments.mbrl`, :mod:`ionocraft.runs` and
:mod:`ionocraft.runs.analyses`.
"""


from __future__ import annotations

from ionocraft.mbrl.config import (
    CONDITIONS,
    DEFAULT_CANDIDATES,
    PLANNER_NAMES,
    MBRLConfig,
    PlannerConfig,
    paper_config,
)
from ionocraft.mbrl.controllers import (
    ConstantController,
    Controller,
    OpenLoopController,
    PlannerController,
    RandomController,
    SubsetController,
    make_planner,
    primitive_set,
)
from ionocraft.mbrl.references import (
    REFERENCES,
    is_reference,
    level_reward,
    reference_controller,
    run_reference,
)
from ionocraft.mbrl.stats import summarize
from ionocraft.mbrl.streams import build_robots, initial_state_batch
from ionocraft.mbrl.trial import (
    Flights,
    MBRLRun,
    RobotPool,
    TrialResult,
    fly_robots,
    fly_trial,
    merge_trials,
    robot_shards,
    run_mbrl,
    run_trial,
    train_models,
)

# names of other modules, importable from here as before the split (documented there)
from ionocraft.models import LearnedDynamics as LearnedDynamics
from ionocraft.models import ModelConfig as ModelConfig
from ionocraft.models import TrainConfig as TrainConfig
from ionocraft.models import Transitions as Transitions
from ionocraft.seeding import np_rng as np_rng
from ionocraft.seeding import seed_sequence as seed_sequence
from ionocraft.seeding import torch_generator as torch_generator

__all__ = [
    "CONDITIONS", "DEFAULT_CANDIDATES", "PLANNER_NAMES", "REFERENCES", "ConstantController",
    "Controller", "Flights", "MBRLConfig", "MBRLRun", "OpenLoopController", "PlannerConfig",
    "PlannerController", "RandomController", "RobotPool", "SubsetController", "TrialResult",
    "build_robots", "fly_robots", "fly_trial", "initial_state_batch", "is_reference",
    "level_reward", "make_planner", "merge_trials", "paper_config", "primitive_set",
    "reference_controller", "robot_shards", "run_mbrl", "run_reference", "run_trial", "summarize",
    "train_models",
]
