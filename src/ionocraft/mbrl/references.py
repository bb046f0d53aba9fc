"""Reference controllers flown on a run's robots with its start states and noise streams
(common random numbers): hover, level, random, Lie bracket, stabilised Lie bracket, oracle
MPC."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

from ionocraft.mbrl.config import MBRLConfig
from ionocraft.mbrl.controllers import (
    ConstantController,
    Controller,
    OpenLoopController,
    PlannerController,
    RandomController,
    SteppedFeedbackController,
    planner_controller,
)
from ionocraft.mbrl.streams import ACTION_STREAM, NOISE_STREAM, build_robots, initial_state_batch
from ionocraft.mbrl.trial import Flights, fly_robots
from ionocraft.models.oracle import TrueDynamics
from ionocraft.params import PHI, THETA
from ionocraft.planners import RandomShooting
from ionocraft.records import CRASHED, STEPS, ReferenceRow
from ionocraft.robots import RobotBatch
from ionocraft.seeding import np_rng, torch_generator


def level_reward(x: Any, u: Any = None) -> Any:
    """-(theta^2 + phi^2): keep level, no interest in yaw (the ``level`` null baseline)."""
    return -(x[..., THETA] * x[..., THETA] + x[..., PHI] * x[..., PHI])


def reference_controller(kind: str, config: MBRLConfig, trial: int,
                         batch: RobotBatch) -> Controller:
    """``hover`` (m g / 4 each thruster), ``level`` (random shooting over the true simulator
    with the yaw-blind reward -(theta^2 + phi^2): the yaw that noise alone produces on a robot
    that is kept level and does not crash), ``random``, ``lie_bracket`` (eps 0.08 s, published
    primitives), ``stabilised`` (the bracket with PD attitude feedback designed on the
    preset's nominal parameters, whatever the robot table changes: :data:`STABILISED`),
    ``oracle`` (the configured planner and reward over the true simulator).
    ``student=PATH`` (a distilled policy file) is made by the caller's ``make``
    (:func:`run_reference`; :mod:`ionocraft.experiments.mbrl` passes
    :func:`ionocraft.distill.agent.reference_or_student`)."""
    params = config.params
    ids = range(len(batch))
    lo, hi = config.force_range_N
    if kind == "hover":
        return ConstantController([params.hover_force_N] * 4, "hover")
    if kind == "random":
        return RandomController(lo, hi, [np_rng(config.seed, r, trial, ACTION_STREAM) for r in ids])
    if kind == "lie_bracket":
        from ionocraft.control.lie_bracket import LieBracketController

        lb = LieBracketController(eps_s=0.08, primitive_set="published",
                                  control_dt_s=params.control_dt_s)
        return OpenLoopController(lb, len(batch), "lie_bracket")
    if kind == "stabilised":
        return stabilised_reference(config, len(batch))
    if kind == "oracle":
        gens = [torch_generator(config.seed, r, trial, ACTION_STREAM) for r in ids]
        return planner_controller(config.with_(oracle=True), TrueDynamics(params, batch),
                                  gens)
    if kind == "level":
        gens = [torch_generator(config.seed, r, trial, ACTION_STREAM) for r in ids]
        return PlannerController(RandomShooting(
            TrueDynamics(params, batch), level_reward, horizon=config.planner.horizon,
            n_candidates=500, low=lo, high=hi, rng=gens))
    raise ValueError(f"unknown reference {kind!r}; choose from {REFERENCES} or "
                     f"{STUDENT_PREFIX}PATH")


STABILISED: dict[str, dict[str, Any]] = {
    "paper": {"eps_s": 0.2, "primitive_set": "published", "natural_frequency_rad_s": 4.0},
    "physical": {"eps_s": 0.04, "primitive_set": "text", "natural_frequency_rad_s": 40.0},
}
"""The ``stabilised`` reference per preset: the bracket's hold time, primitives and the
attitude loop's w_n (damping 0.7). ``paper``: the largest hold time of the stabilised study
(15 deg/s, no crash on nominal and varied robots); ``physical``: the largest hold time its
w_n = 40 rad/s loop holds without a crash (:mod:`ionocraft.control.stabilised`)."""


def stabilised_reference(config: MBRLConfig, n_robots: int) -> Controller:
    """The stabilised Lie bracket of :data:`STABILISED`, designed on the nominal preset (the
    robot table's changes are unknown to it, as to a hand-designed controller)."""
    from ionocraft.control.stabilised import StabilisedLieBracketController
    from ionocraft.params import get_preset

    settings = STABILISED.get(config.preset, STABILISED["paper"])
    ctrl = StabilisedLieBracketController(**settings, params=get_preset(config.preset))
    return SteppedFeedbackController(ctrl, n_robots, "stabilised")


REFERENCES = ("hover", "level", "random", "lie_bracket", "stabilised", "oracle")
STUDENT_PREFIX = "student="
"""``student=PATH``: a distilled onboard policy file (:mod:`ionocraft.distill`) as a
reference controller."""


def is_student(kind: str) -> bool:
    """``student=PATH`` with a non-empty PATH."""
    return isinstance(kind, str) and kind.startswith(STUDENT_PREFIX) and bool(
        kind[len(STUDENT_PREFIX):].strip())


def is_reference(kind: str) -> bool:
    """A name in :data:`REFERENCES`, or ``student=PATH``."""
    return kind in REFERENCES or is_student(kind)


def run_reference(kind: str, config: MBRLConfig, trials: Sequence[int] = (1,), *,
                  noise: bool = True, make: Any = None) -> tuple[list[ReferenceRow],
                                                                list[Flights]]:
    """Fly a reference controller on the run's robots, with the start states and noise streams
    of the given MPC trials (common random numbers). ``noise=False``: noise-free flights.
    ``make(kind, config, trial, batch) -> Controller`` builds it (default
    :func:`reference_controller`)."""
    make = reference_controller if make is None else make
    params = config.params
    batch = build_robots(config)
    records: list[ReferenceRow] = []
    all_flights = []
    for trial in trials:
        x0 = initial_state_batch(config, trial)
        rngs = [np_rng(config.seed, r, trial, NOISE_STREAM) for r in range(config.n_robots)]
        ctrl = make(kind, config, trial, batch)
        fl = fly_robots(ctrl, params, batch, x0, rngs if noise else None, config.max_steps,
                 noise_std=None if noise else 0.0)
        m = fl.metrics(config.max_steps)
        if config.heading is not None:
            from ionocraft.heading.metrics import record_columns

            m.update(record_columns(fl, config.heading))
        for j in range(config.n_robots):
            rec: dict[str, Any] = {"condition": config.condition, "seed": config.seed,
                                   "trial": trial, "robot": j,
                                   "controller": kind if noise else kind + "_noise_free",
                                   "reward": config.reward}
            rec.update({k: float(v[j]) for k, v in m.items()})
            rec[CRASHED] = bool(fl.crashed[j])
            rec[STEPS] = int(fl.steps[j])
            rec["plan_ms"] = fl.plan_ms
            records.append(cast(ReferenceRow, rec))
        all_flights.append(fl)
    return records, all_flights
