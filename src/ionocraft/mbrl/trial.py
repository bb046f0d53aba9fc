"""One MBRL trial for all robots (:func:`run_trial`: train, fly with the re-fly rule,
record) and the whole run (:func:`run_mbrl`), read top to bottom."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ionocraft.mbrl.config import MBRLConfig
from ionocraft.mbrl.controllers import (
    Controller,
    RandomController,
    SubsetController,
    planner_controller,
)
from ionocraft.mbrl.streams import (
    ACTION_STREAM,
    MODEL_STREAM,
    NOISE_STREAM,
    build_robots,
    initial_state_batch,
)
from ionocraft.models import LearnedDynamics, Transitions, evaluate_nll, train_dynamics
from ionocraft.models.oracle import TrueDynamics
from ionocraft.params import IonocraftParams
from ionocraft.records import CRASHED, STEPS, TrialRow
from ionocraft.rewards import angle_jumps
from ionocraft.robots import RobotBatch
from ionocraft.rollout import Rollout, rollout
from ionocraft.seeding import np_rng, torch_generator
from ionocraft.sim import BatchSimulator

Flights = Rollout
"""R flights of one trial (:class:`ionocraft.rollout.Rollout`)."""


def fly_robots(controller: Controller, params: IonocraftParams, robots: RobotBatch,
               x0: NDArray[np.float64], noise_rngs: Sequence[np.random.Generator] | None,
               max_steps: int, noise_std: float | None = None) -> Rollout:
    """Fly R robots together (one batch, one kernel call per step) until each stops.

    Each robot's state noise comes from its own generator (``noise_rngs[r]``), so its flight
    does not depend on the others'; the controller acts on all flying robots at once.
    """
    sigma = params.noise_std if noise_std is None else noise_std
    sim = BatchSimulator(params, robots, noise_std=sigma,
                         rng=None if noise_rngs is None else list(noise_rngs))
    return rollout(controller, sim, x0, max_steps)


# --------------------------------------------------------------------------- one trial
@dataclass
class TrialResult:
    """Outputs of one trial (all robots): records, flights, the flown model (or None)."""

    trial: int
    records: list[TrialRow]
    flights: Flights
    dynamics: LearnedDynamics | None
    train_s: float


def train_models(config: MBRLConfig, trial: int, data: Sequence[Transitions],
                 robots: Sequence[int] | None = None) -> tuple[LearnedDynamics, float,
                                                                NDArray[np.float64]]:
    """Each robot's model for ``trial``, trained from scratch on its data (trials < trial):
    (dynamics, seconds, held-out NLL per robot -- NaN without a holdout)."""
    ids = list(range(config.n_robots) if robots is None else robots)
    gens = [torch_generator(config.seed, r, trial, MODEL_STREAM) for r in ids]
    t0 = time.perf_counter()
    dyn, fit = train_dynamics(data, config.model, config.train, gens, device=config.device,
                              control_dt_s=config.params.control_dt_s)
    import torch

    dyn.dtype = getattr(torch, config.planning_dtype)
    held = fit.holdout_nll if fit.holdout_nll is not None else np.full(len(ids), np.nan)
    return dyn, time.perf_counter() - t0, held


def _trial_controller(config: MBRLConfig, trial: int, ids: Sequence[int], model: Any,
                      attempts: Sequence[int] | NDArray[np.integer[Any]]) -> Controller:
    """Trial 0: random actions; later: the configured planner over ``model`` (robot j of the
    model is run robot ``ids[j]``). Robot j's draws come from its ``attempts[j]`` streams."""
    lo, hi = config.force_range_N
    if trial == 0:
        return RandomController(lo, hi, [np_rng(config.seed, r, 0, ACTION_STREAM, a)
                                         for r, a in zip(ids, attempts, strict=True)])
    gens = [torch_generator(config.seed, r, trial, ACTION_STREAM, a)
            for r, a in zip(ids, attempts, strict=True)]
    return planner_controller(config, model, gens)


def fly_trial(config: MBRLConfig, trial: int, ids: Sequence[int], batch: RobotBatch,
              model: Any, record: dict[str, NDArray[np.float64]] | None = None,
              ) -> tuple[Flights, NDArray[np.int64]]:
    """Fly one trial of the robots ``ids``, with the re-fly rule (``refly_jump_deg``).

    Returns the kept flights and, per robot, how many times its flight was flown again.
    A re-flown robot gets fresh start-state, noise and action streams (``attempt`` k of
    :func:`seed_sequence`), so whether and how a robot is re-flown does not depend on the
    others. ``record``, if given, is filled with the controller's
    :meth:`~ionocraft.mbrl.controllers.Controller.flight_record` of the kept flights.
    """
    params = config.params
    n = len(ids)
    steps = (config.random_steps or config.max_steps) if trial == 0 else config.max_steps
    attempts = np.zeros(n, dtype=np.int64)
    x0 = initial_state_batch(config, trial, ids)
    noise = [np_rng(config.seed, r, trial, NOISE_STREAM) for r in ids]
    ctrl: Controller = _trial_controller(config, trial, ids, model, attempts)
    flights = fly_robots(ctrl, params, batch, x0, noise, steps)
    kept = {} if record is None else record      # filled in place, re-flights included
    kept.clear()
    kept.update({k: np.array(v, dtype=float) for k, v in ctrl.flight_record().items()})
    if not config.refly_jump_deg:
        return flights, attempts
    limit = np.radians(float(config.refly_jump_deg))
    redo = np.flatnonzero(angle_jumps(flights.states, limit))
    while redo.size:
        redo = redo[attempts[redo] < config.refly_attempts]
        if not redo.size:
            break
        attempts[redo] += 1
        sub_ids = [ids[int(j)] for j in redo]
        ctrl = SubsetController(_trial_controller(config, trial, ids, model, attempts), redo)
        x0 = initial_state_batch(config, trial, sub_ids, attempts[redo])
        noise = [np_rng(config.seed, ids[int(j)], trial, NOISE_STREAM, int(attempts[j]))
                 for j in redo]
        again = fly_robots(ctrl, params, batch.subset(redo), x0, noise, steps)
        flights = flights.with_rows(redo, again)
        for k, v in ctrl.flight_record().items():
            if k in kept:
                kept[k][redo] = v
        redo = redo[angle_jumps(again.states, limit)]
    return flights, attempts


def run_trial(config: MBRLConfig, trial: int, data: Sequence[Transitions],
              robots: Sequence[int] | None = None) -> TrialResult:
    """One trial for the robots ``robots`` (default all): train (trial >= 1), fly, record.

    Args:
        config: the run.
        trial: 0 = random actions; >= 1 = MPC with a model trained on ``data``.
        data: per robot, all its transitions from trials 0..trial-1 (ignored for trial 0 and
            for the oracle).
        robots: robot ids (for units of work over a subset of the run's robots).
    """
    params = config.params
    ids = list(range(config.n_robots) if robots is None else robots)
    batch = build_robots(config, ids)
    dyn: LearnedDynamics | None = None
    train_s = 0.0
    held = np.full(len(ids), np.nan)
    model: Any = None
    if trial > 0:
        if config.oracle:
            model = TrueDynamics(params, batch)
        else:
            dyn, train_s, held = train_models(config, trial, data, ids)
            model = dyn
    extra: dict[str, NDArray[np.float64]] = {}
    flights, reflown = fly_trial(config, trial, ids, batch, model, record=extra)
    metrics = flights.metrics(config.max_steps)
    if config.heading is not None:
        from ionocraft.heading.metrics import record_columns

        metrics.update(record_columns(flights, config.heading))
    dt = params.control_dt_s
    drop = config.train.drop_final_transition
    new = [Transitions.from_rollout(flights, j, drop) for j in range(len(ids))]
    jumped = (angle_jumps(flights.states, np.radians(float(config.refly_jump_deg)))
              if config.refly_jump_deg else np.zeros(len(ids), dtype=bool))
    train_nll = test_nll = np.full(len(ids), np.nan)
    if dyn is not None:
        train_nll = evaluate_nll(dyn, data)
        test_nll = evaluate_nll(dyn, new)
    records: list[TrialRow] = []
    for j, r in enumerate(ids):
        model_s = 0.0 if trial == 0 or config.oracle else len(data[j]) * dt
        prior_s = len(data[j]) * dt if len(data) > j else 0.0
        rec: dict[str, Any] = {
            "condition": config.condition, "seed": config.seed, "trial": trial, "robot": r,
            "controller": "random_actions" if trial == 0 else (
                ("oracle_" if config.oracle else "mbrl_") + config.planner.name),
            "reward": config.reward,
        }
        rec.update({k: float(v[j]) for k, v in metrics.items()})
        rec[CRASHED] = bool(flights.crashed[j])
        rec[STEPS] = int(flights.steps[j])
        rec["model_data_s"] = model_s
        rec["data_s"] = prior_s + len(new[j]) * dt
        rec["train_nll"] = float(train_nll[j])
        rec["test_nll"] = float(test_nll[j])
        rec["holdout_nll"] = float(held[j])
        rec["reflown"] = int(reflown[j])
        rec["angle_jump"] = bool(jumped[j])
        rec["plan_ms"] = flights.plan_ms
        rec["train_s"] = train_s
        rec["inertia_xx_scale"] = float(batch.inertia[j, 0, 0] / params.inertia[0, 0])
        rec["inertia_yy_scale"] = float(batch.inertia[j, 1, 1] / params.inertia[1, 1])
        rec["preset"] = config.preset
        rec.update({k: float(v[j]) for k, v in extra.items()})  # the controller's own
        records.append(cast(TrialRow, rec))
    return TrialResult(trial, records, flights, dyn, train_s)


# --------------------------------------------------------------------------- the run
@dataclass
class MBRLRun:
    """All trials of a run: records (one dict per robot and trial) and flights per trial."""

    config: MBRLConfig
    records: list[TrialRow] = field(default_factory=list)
    flights: list[Flights] = field(default_factory=list)
    data: list[Transitions] = field(default_factory=list)
    dynamics: LearnedDynamics | None = None
    worker_peak_rss_mib: list[float] = field(default_factory=list)
    """Peak resident memory (MiB) of each robot worker process of the last
    :func:`run_mbrl` call (empty without robot workers): how it ran, not a result."""


def robot_shards(n_robots: int, workers: int) -> list[list[int]]:
    """The run's robots split into ``min(workers, n_robots)`` contiguous groups of nearly
    equal size (robot order kept), one per worker process."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"robot workers must be a positive integer, got {workers!r}")
    return [part.tolist() for part in np.array_split(np.arange(n_robots), min(workers,
                                                                               n_robots))]


def merge_trials(parts: Sequence[TrialResult]) -> TrialResult:
    """One trial's results from disjoint robot groups (in robot order) as one result:
    records and flights concatenated, the models joined (:meth:`LearnedDynamics.concat`),
    train_s the slowest group's."""
    dyn = [p.dynamics for p in parts]
    return TrialResult(parts[0].trial, [r for p in parts for r in p.records],
                       Flights.concat([p.flights for p in parts]),
                       None if any(d is None for d in dyn) else LearnedDynamics.concat(
                           [d for d in dyn if d is not None]),
                       max(p.train_s for p in parts))


def _init_robot_worker(threads: int, gemm_path: str) -> None:
    """A robot worker's start: its threads (:func:`~ionocraft.runtime.executor.init_worker`),
    the parent's planning GEMM path (so every group plans on the kernels one process would),
    and Ctrl-C left to the parent, which stops the workers itself (one line, no traceback
    per worker)."""
    import signal

    from ionocraft.models import gemm_path as gemm
    from ionocraft.runtime.executor import init_worker

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    init_worker(threads)
    gemm.follow(gemm_path)


def _run_group(config: MBRLConfig, trial: int, data: Sequence[Transitions],
               robots: list[int]) -> tuple[TrialResult, int, float]:
    """A robot worker's task: :func:`run_trial` for ``robots``, with this process's id and
    peak memory (MiB)."""
    import os

    from ionocraft.runtime.executor import peak_rss_mib

    return run_trial(config, trial, data, robots), os.getpid(), peak_rss_mib()


class RobotPool:
    """``workers`` processes (spawned once, each with its share of the thread budget) that
    run the trials of disjoint robot groups side by side (:meth:`run_trial`).

    A robot's trial depends only on its own data and seeded streams, and its kernels give it
    the same bits whichever robots share a call and on 1 or 2 threads (training on
    :data:`~ionocraft.models.train.FIT_THREADS`, lane-invariant activations, planning one
    member per call on the parent's GEMM path), so the merged result is the one-process
    result to the bit, on any CPU (``tests/test_kernel_paths.py`` and ``tests/test_mbrl.py``,
    run by ``make test-cpus`` under each kernel path of the host). The processes stop at
    :meth:`close` (or at the end of a ``with`` block), and at once when a group fails or on
    Ctrl-C. Fewer threads than workers is allowed (each gets one) but then the workers share
    cores, with a warning.
    """

    def __init__(self, workers: int, threads: int | None = None) -> None:
        import logging
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from ionocraft.models.gemm_path import chosen_path
        from ionocraft.runtime.threads import requested_threads, share

        self.workers = int(workers)
        self.threads = share(self.workers, threads)
        budget = requested_threads(threads)
        if budget < self.workers:
            logging.getLogger(__name__).warning(
                "%d robot workers on a budget of %d thread(s): they will share cores",
                self.workers, budget)
        self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                         mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_init_robot_worker,
                                         initargs=(self.threads, chosen_path()))
        self._peaks: dict[int, float] = {}

    @property
    def peak_rss_mib(self) -> list[float]:
        """Peak resident memory (MiB) of each worker process that has run a group so far."""
        return [self._peaks[pid] for pid in sorted(self._peaks)]

    def run_trial(self, config: MBRLConfig, trial: int, data: Sequence[Transitions]
                  ) -> TrialResult:
        """:func:`run_trial` for all robots, one robot group per process, merged."""
        from concurrent.futures import FIRST_EXCEPTION, wait
        from concurrent.futures.process import BrokenProcessPool

        from ionocraft.runtime.executor import worker_lost

        shards = robot_shards(config.n_robots, self.workers)
        try:
            futures = [self._pool.submit(_run_group, config, trial, [data[j] for j in ids],
                                         ids) for ids in shards]
            wait(futures, return_when=FIRST_EXCEPTION)  # a failed group stops the trial now
            done = [f.result() for f in futures]
        except BrokenProcessPool:
            self.terminate()
            raise worker_lost(f"robots of trial {trial}") from None
        except BaseException:
            self.terminate()
            raise
        for _, pid, peak in done:
            self._peaks[pid] = max(peak, self._peaks.get(pid, 0.0))
        return merge_trials([part for part, _, _ in done])

    def terminate(self) -> None:
        """Stop the processes now (the run resumes from its last finished trial)."""
        from ionocraft.runtime.executor import terminate_pool

        terminate_pool(self._pool)

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def __enter__(self) -> RobotPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def trial_line(res: TrialResult, n_trials: int, wall_s: float) -> str:
    """``trial k/n: median yaw X deg/s (max Y), crashed Z/R, W s``, yaw rate |psi_end -
    psi_0| / T over the trial's robots."""
    yaw = np.array([float(r["yaw_rate_deg_s"]) for r in res.records])
    crashed = sum(bool(r["crashed"]) for r in res.records)
    what = "random actions" if res.trial == 0 else "MPC"
    return (f"trial {res.trial}/{n_trials} ({what}): median yaw {np.median(yaw):.1f} deg/s "
            f"(max {yaw.max():.1f}), crashed {crashed}/{len(yaw)}, {wall_s:.1f} s")


def run_mbrl(config: MBRLConfig, *, on_trial: Callable[[TrialResult, MBRLRun], None] | None
             = None, start: MBRLRun | None = None, workers: int = 1,
             threads: int | None = None, report: bool = True) -> MBRLRun:
    """Trial 0 (random) then ``n_trials`` MPC trials, retraining after every trial.

    Args:
        config: the run.
        on_trial: called after each trial (write files, show progress).
        start: a partial run to continue (its flights give the data; trials already in it are
            not re-run).
        workers: processes that share each trial's robots (:class:`RobotPool`; default 1:
            all robots in this process, one batch); min(workers, n_robots) processes start,
            CPU only. An execution choice, not part of the experiment: the records are the
            same. The processes are spawned, so a script that calls this with
            ``workers > 1`` needs the usual ``if __name__ == "__main__":`` guard.
        threads: the thread budget the workers share (default: the process's,
            :func:`~ionocraft.runtime.threads.requested_threads`).
        report: print one line per trial to stderr (its median yaw rate, crashes and wall
            time; :func:`trial_line`); ``False`` for callers with their own progress.
    """
    n_groups = len(robot_shards(config.n_robots, workers))  # checked before anything runs
    if n_groups > 1 and str(config.device) != "cpu":
        raise ValueError(f"robot workers run on the CPU; device {config.device!r} takes all "
                         "robots in one process (workers = 1)")
    run = start if start is not None else MBRLRun(config)
    if not run.data:
        run.data = [Transitions.empty() for _ in range(config.n_robots)]
    done = len(run.flights)
    if done > config.n_trials:
        return run
    pool = RobotPool(n_groups, threads) if n_groups > 1 else None
    try:
        for trial in range(done, config.n_trials + 1):
            t0 = time.perf_counter()
            res = (run_trial(config, trial, run.data) if pool is None
                   else pool.run_trial(config, trial, run.data))
            if report:
                print(trial_line(res, config.n_trials, time.perf_counter() - t0),
                      file=sys.stderr, flush=True)
            run.records.extend(res.records)
            run.flights.append(res.flights)
            drop = config.train.drop_final_transition
            run.data = [Transitions.concat([run.data[j],
                                            Transitions.from_rollout(res.flights, j, drop)])
                        for j in range(config.n_robots)]
            run.dynamics = res.dynamics
            if on_trial is not None:
                on_trial(res, run)
    finally:
        if pool is not None:
            pool.close()
            run.worker_peak_rss_mib = pool.peak_rss_mib
            from ionocraft.runtime.executor import note_child_peak

            note_child_peak(sum(run.worker_peak_rss_mib))
    return run
