"""The distillation loop: DAgger and behavioural cloning, evaluated on held-out robots.

The loop is written here rather than taken from the ``imitation`` package: its DAgger
trainer drives one Gymnasium ``VecEnv`` step by step with a stateless expert policy
(an SB3 policy), while ours labels many robots at once through the batched rollout engine,
with stateful teachers (a planner's warm start, the tracking pattern's clock, its
in-flight inertia estimate), one seeded stream per robot and trial, and the teacher's
learned model for each robot; fitting that into ``imitation`` would mean wrapping the
teacher as a fake SB3 policy and re-deriving our seeding inside its loop. The loop is a
page (:func:`distill`); the schedule and sizes are :class:`~ionocraft.distill.config.
DistillConfig`'s.

Per method (``dagger``, ``bc``) and student size, iteration i = 0..I-1:

1. fly the ``n_train`` training robots for ``max_steps`` control steps from the start states
   and noise of trial ``100 + i``, under the mixture with beta_i (``bc``: beta = 1), the
   teacher labelling every visited state;
2. aggregate the pairs and train the student from scratch on all of them;
3. fly the student on the ``n_test`` held-out robots from the held-out start states and
   noise streams of ``eval_trial`` (the teacher flew the same, common random numbers).

Teacher-only flights do not depend on the student, so they are flown once per iteration and
shared by ``bc`` and by every size (and are DAgger's iteration 0).

A teacher with a heading command (its MBRL configuration's ``heading``) is distilled in the
command's frame (:class:`~ionocraft.heading.CommandFrame`): every flight -- teacher, mixture,
student -- sees the yaw as the error to the command, the teacher holds 0 there (its
configuration with ``heading = "hold"``), and the student has the heading input
(:mod:`ionocraft.distill.student`): it learns a law of the heading error alone.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ionocraft.distill.config import DistillConfig
from ionocraft.distill.controllers import ActionMemory, MixedController, StudentController
from ionocraft.distill.fit import fit_student
from ionocraft.distill.student import ActionScale, StudentPolicy
from ionocraft.distill.teachers import teacher_controller, teacher_macs, teacher_model
from ionocraft.mbrl.controllers import Controller, SubsetController
from ionocraft.mbrl.streams import (
    MIX_STREAM,
    NOISE_STREAM,
    STUDENT_STREAM,
    build_robots,
    initial_state_batch,
)
from ionocraft.mbrl.trial import fly_robots
from ionocraft.records import CRASHED
from ionocraft.robots import RobotBatch
from ionocraft.rollout import Rollout
from ionocraft.seeding import np_rng, torch_generator

DAGGER_TRIAL0 = 100
"""DAgger iteration i flies with the start states and noise of trial ``DAGGER_TRIAL0 + i``."""
Progress = Callable[[str, dict[str, Any]], None]
Data = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]


def size_name(hidden: tuple[int, ...]) -> str:
    """``2x32`` for (32, 32); ``32-64`` for unequal widths."""
    if len(set(hidden)) == 1:
        return f"{len(hidden)}x{hidden[0]}"
    return "-".join(str(h) for h in hidden)


@dataclass
class Distillation:
    """What :func:`distill` produced: the teacher's held-out flights, per (method, size) the
    learning curve (one row per iteration) and the final student, and the held-out flights of
    the final students (and their int8 variants)."""

    config: DistillConfig
    teacher_eval: Rollout
    curves: list[dict[str, Any]] = field(default_factory=list)
    students: dict[tuple[str, str], StudentPolicy] = field(default_factory=dict)
    evals: dict[tuple[str, str], Rollout] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    teacher_macs: int | None = None
    """The teacher's multiply-accumulates per control step and robot
    (:func:`~ionocraft.distill.teachers.teacher_macs`)."""


class _Setup:
    """The robots, ids, force scale and teacher model shared by every flight."""

    def __init__(self, config: DistillConfig, model: Any) -> None:
        self.config = config
        self.tc = config.teacher_config
        self.params = self.tc.params
        self.batch = build_robots(self.tc)
        self.train = np.arange(config.n_train)
        self.test = np.arange(config.n_train, config.n_robots)
        self.scale = ActionScale(*self.tc.force_range_N)
        self.model = teacher_model(self.tc) if model is None else model
        self.heading = self.tc.heading
        """The teacher's heading command (None: the yaw task)."""

    def teacher(self, trial: int, ids: NDArray[np.int64]) -> Controller:
        tc = self.tc if self.heading is None else self.tc.with_(heading="hold")
        return SubsetController(teacher_controller(tc, self.model, trial), ids)

    def fly(self, ctrl: Controller, ids: NDArray[np.int64], trial: int) -> Rollout:
        if self.heading is not None:
            from ionocraft.heading.controller import CommandFrame

            ctrl = cast(Controller, CommandFrame(ctrl, self.heading, self.params.control_dt_s))
        batch: RobotBatch = self.batch.subset(ids)
        x0 = initial_state_batch(self.tc, trial, [int(r) for r in ids])
        noise = [np_rng(self.tc.seed, int(r), trial, NOISE_STREAM) for r in ids]
        return fly_robots(ctrl, self.params, batch, x0, noise, self.tc.max_steps)

    def hover_action(self) -> NDArray[np.float64]:
        return self.scale.to_actions(np.full(4, self.params.hover_force_N))

    def collect(self, trial: int, student: StudentPolicy | None, beta: float) -> Data:
        """One iteration's labelled flights of the training robots."""
        k = self.config.last_actions
        memory = ActionMemory(len(self.train), k, self.hover_action(), self.heading is not None)
        pupil = (None if student is None else
                 StudentController(student, len(self.train), self.params.hover_force_N))
        rngs = [np_rng(self.tc.seed, int(r), trial, MIX_STREAM) for r in self.train]
        mix = MixedController(self.teacher(trial, self.train), pupil, beta, memory,
                              self.scale, rngs)
        self.fly(mix, self.train, trial)
        return mix.dataset()

    def evaluate(self, policy: StudentPolicy) -> Rollout:
        ctrl = StudentController(policy, len(self.test), self.params.hover_force_N)
        return self.fly(ctrl, self.test, self.config.eval_trial)


def summary(fl: Rollout, heading: str | None = None) -> dict[str, float]:
    """Median / mean yaw rate (deg/s, both metrics), crash rate, largest angle (deg); with a
    ``heading`` command also the median time to 5 deg (s) and settled RMS error (deg) and
    the share of flights that held it (:mod:`ionocraft.heading.metrics`)."""
    m = fl.metrics(fl.max_steps)
    att = np.degrees(fl.max_attitude_rad)
    extra: dict[str, float] = {}
    if heading is not None:
        from ionocraft.heading.metrics import flight_metrics

        h = flight_metrics(fl, heading)
        for key in ("time_to_tol_s", "settled_rms_deg"):
            v = h[key][np.isfinite(h[key])]
            extra[f"median_{key}"] = float(np.median(v)) if v.size else float("nan")
        extra["held_fraction"] = float(np.mean(h["held"]))
    return {**extra, "median_yaw_deg_s": float(np.median(m["yaw_rate_deg_s"])),
            "mean_yaw_deg_s": float(np.mean(m["yaw_rate_deg_s"])),
            "median_published_deg_s": float(np.median(m["published_metric_deg_s"])),
            "crash_rate": float(np.mean(m[CRASHED])),
            "max_angle_deg": float(np.max(att)),
            "median_max_angle_deg": float(np.median(att))}


def distill(config: DistillConfig, *, model: Any = None,
            progress: Progress | None = None) -> Distillation:
    """Run the teacher, then DAgger and/or BC for every student size (module docstring).

    ``model``: the teacher's model for all n_train + n_test robots (default:
    :func:`~ionocraft.distill.teachers.teacher_model`, the teacher's MBRL run in memory).
    ``progress(event, info)``: ``teacher`` (the teacher's held-out flights are done) and
    ``iteration`` (method, size, iteration, labels, the student's held-out summary).
    """
    t0 = time.perf_counter()
    s = _Setup(config, model)
    t_setup = time.perf_counter()
    teacher_eval = s.fly(s.teacher(config.eval_trial, s.test), s.test, config.eval_trial)
    out = Distillation(config, teacher_eval,
                       teacher_macs=teacher_macs(
                           teacher_controller(s.tc, s.model, config.eval_trial), s.model))
    out.timing["setup_s"] = t_setup - t0          # the teacher's model (its MBRL run)
    out.timing["teacher_eval_s"] = time.perf_counter() - t_setup
    if progress is not None:
        progress("teacher", {"summary": summary(teacher_eval, s.heading)})
    solo: dict[int, Data] = {}          # teacher-only flights per iteration (shared)

    def teacher_only(i: int) -> Data:
        if i not in solo:
            solo[i] = s.collect(DAGGER_TRIAL0 + i, None, 1.0)
        return solo[i]

    fit_s = 0.0
    for method in config.methods:
        for j, hidden in enumerate(config.hidden):
            name = size_name(hidden)
            parts: list[Data] = []
            student: StudentPolicy | None = None
            for i in range(config.iterations):
                beta = 1.0 if method == "bc" else float(config.beta[i])
                parts.append(teacher_only(i) if beta == 1.0 or student is None
                             else s.collect(DAGGER_TRIAL0 + i, student, beta))
                obs = np.concatenate([p[0] for p in parts])
                act = np.concatenate([p[1] for p in parts])
                tf = time.perf_counter()
                # the same stream for both methods: they differ only by their data
                gen = torch_generator(config.teacher.seed, j, DAGGER_TRIAL0 + i,
                                      STUDENT_STREAM)
                net, loss = fit_student(obs, act, hidden, gen, epochs=config.epochs,
                                        batch_size=config.batch_size, lr=config.lr,
                                        weight_decay=config.weight_decay)
                fit_s += time.perf_counter() - tf
                student = StudentPolicy.from_net(
                    net, last_actions=config.last_actions, scale=s.scale,
                    control_dt_s=s.params.control_dt_s, heading_input=s.heading is not None,
                    provenance={"method": method, "iteration": i, "labels": len(obs),
                                "preset": s.tc.preset, "condition": s.tc.condition,
                                "seed": s.tc.seed, "teacher_planner": s.tc.planner.name,
                                "teacher_oracle": s.tc.oracle,
                                **({"robot": dict(s.tc.robot)} if s.tc.robot else {})})
                fl = s.evaluate(student)
                row = {"method": method, "size": name, "iteration": i, "beta": beta,
                       "labels": int(len(obs)), "train_loss": loss,
                       **summary(fl, s.heading)}
                out.curves.append(row)
                if progress is not None:
                    progress("iteration", row)
            assert student is not None
            out.students[(method, name)] = student
            out.evals[(method, name)] = fl
            q = student.quantized()
            out.students[(method + "_int8", name)] = q
            out.evals[(method + "_int8", name)] = s.evaluate(q)
    out.timing["fit_s"] = fit_s
    out.timing["total_s"] = time.perf_counter() - t0
    return out
