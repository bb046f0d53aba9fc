"""Units of work and the executors that run them: in this process, in a pool of local
processes, or on a Ray cluster.

A :class:`Unit` names a function by import path (``"package.module:function"``) and holds
its JSON-serialisable keyword arguments, so it can be shipped to another process or machine
and run there with exactly the same inputs: results do not depend on the executor. The
function receives ``workdir`` (a folder for its own checkpoints) and returns a JSON-ready dict.
How it may use the machine travels beside the arguments, in the unit's execution field
:attr:`Unit.resources` (a :class:`~ionocraft.runtime.resources.Resources`, handed to
functions that take ``resources``), outside its fingerprint, never through ``os.environ``.

Every executor records each unit's wall time and the peak memory (resident set) of the
process that ran it in ``timings`` (key -> :class:`UnitTiming`). Parallel workers get their
share of the thread budget (:func:`ionocraft.runtime.threads.share`), never all cores each:
``workers x threads`` adds up to the CPUs this process may use.
"""

from __future__ import annotations

import dataclasses
import importlib
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ionocraft.runtime.resources import Resources

@dataclass(frozen=True)
class Unit:
    """One unit of work: ``fn(**kwargs, workdir=...) -> dict``; ``key`` is unique in a run."""

    key: str
    fn: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    cost: float = 1.0
    """Relative expected run time, for the progress estimate."""
    resources: Resources | None = None
    """The execution field: how the unit may use the machine (threads, robot workers,
    memory, devices), handed to ``fn`` as ``resources=`` where ``fn`` takes that argument.
    Not part of the unit's fingerprint (:func:`~ionocraft.runtime.runner.unit_fingerprint`
    reads ``fn`` and ``kwargs`` only): how a unit runs does not change its result. A process
    pool's worker gets its share of the threads (:meth:`ProcessExecutor.prepare`), a Ray
    worker its own machine's facts (:func:`run_unit_measured`)."""


def resolve(path: str) -> Callable[..., dict[str, Any]]:
    module, _, name = path.partition(":")
    if not name:
        raise ValueError(f"unit function must be 'module:function', got {path!r}")
    return getattr(importlib.import_module(module), name)  # type: ignore[no-any-return]


class ExecutorUnavailable(ValueError):
    """The chosen executor cannot run here (e.g. Ray is not installed)."""


@dataclass(frozen=True)
class UnitTiming:
    """How long a unit ran (s) and the peak resident memory of its process (MiB; for units
    run in this process, the peak so far of the whole run)."""

    wall_s: float
    peak_rss_mib: float
    executor: str


def peak_rss_mib() -> float:
    """This process's peak resident set size in MiB (0 where unknown)."""
    try:
        import resource
        import sys

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return float(peak) / (2**20 if sys.platform == "darwin" else 2**10)
    except (ImportError, OSError, ValueError):  # pragma: no cover - not on Linux
        return 0.0


def run_unit(unit: Unit, workdir: str) -> dict[str, Any]:
    """Execute one unit (in whatever process this is called), holding the advisory lock of
    its ``workdir``: a second process that runs the same unit at the same time is refused
    (:class:`~ionocraft.runtime.folders.FolderLocked`, naming the holder)."""
    from ionocraft.runtime.folders import FolderLock

    fn = resolve(unit.fn)
    execution = {}
    if unit.resources is not None and _takes_resources(fn):
        execution["resources"] = unit.resources
    with FolderLock(workdir, f"folder of unit {unit.key}"):
        return fn(**unit.kwargs, **execution, workdir=Path(workdir))


def _takes_resources(fn: Callable[..., Any]) -> bool:
    import inspect

    return "resources" in inspect.signature(fn).parameters


_CHILD_PEAKS_MIB: list[float] = []
"""Peaks of the helper processes (robot workers) of the unit running in this process."""


def note_child_peak(mib: float) -> None:
    """Count a helper process's peak memory (MiB; robot workers) in the unit running in
    this process (:func:`timed_run_unit`)."""
    _CHILD_PEAKS_MIB.append(float(mib))


def timed_run_unit(unit: Unit, workdir: str, executor: str) -> tuple[dict[str, Any],
                                                                     UnitTiming]:
    """:func:`run_unit` and its :class:`UnitTiming`. Its peak memory is this process's
    plus that of each helper process the unit started (:func:`note_child_peak`): an upper
    bound of their peak together, which need not have coincided."""
    _CHILD_PEAKS_MIB.clear()
    t0 = time.perf_counter()
    result = run_unit(unit, workdir)
    return result, UnitTiming(time.perf_counter() - t0,
                              peak_rss_mib() + sum(_CHILD_PEAKS_MIB), executor)


class LocalExecutor:
    """Runs units one after another in this process."""

    name = "local"

    def __init__(self) -> None:
        self.timings: dict[str, UnitTiming] = {}

    def map(self, jobs: Iterable[tuple[Unit, str]]) -> Iterator[tuple[Unit, dict[str, Any]]]:
        for unit, workdir in jobs:
            result, self.timings[unit.key] = timed_run_unit(unit, workdir, self.name)
            yield unit, result

    def close(self) -> None:
        pass


def init_worker(threads: int) -> None:
    """A pool worker's start (units here, robot groups in
    :class:`~ionocraft.mbrl.trial.RobotPool`): its share of threads, set before torch or
    Numba load."""
    import os

    from ionocraft.runtime import threads as policy

    os.environ.update(policy.worker_env(threads))
    policy.apply(threads, force=True)


class WorkerLost(RuntimeError):
    """A worker process died (killed, or out of memory) while it ran a unit or a robot
    group; what finished before is saved, so the same command resumes."""


def worker_lost(what: str) -> WorkerLost:
    return WorkerLost(f"a worker process running {what} died (killed, or out of memory); the "
                      "work finished before it is saved: run the same command again to resume")


def terminate_pool(pool: Any) -> None:
    """Stop a ``ProcessPoolExecutor``'s processes now and cancel what is queued (an error or
    Ctrl-C; the work resumes from its checkpoints)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)


class ProcessExecutor:
    """Runs units in ``workers`` local processes at once, each with ``threads`` threads
    (default :func:`~ionocraft.runtime.threads.share` of the budget), the costliest units
    first (so the long ones do not start last), each in a fresh process (so its peak memory
    is its own). Results are the same as in-process: a unit depends only on its arguments.

    Args:
        workers: processes at once (default: the thread budget divided by
            ``resources.robot_workers``, at least 1).
        threads: threads per process (default: budget // workers, at least 1).
        resources: the budget (``threads``) and the processes each MBRL unit starts for its
            robots (``robot_workers``, ``--robot-workers``), which count against the budget,
            so by default workers x robot_workers <= budget (default: resolved from the
            environment). A unit's own :attr:`Unit.resources` get this executor's
            ``threads`` per process.
    """

    name = "processes"

    def __init__(self, workers: int | None = None, threads: int | None = None,
                 resources: Resources | None = None) -> None:
        from ionocraft.runtime.resources import Resources
        from ionocraft.runtime.threads import share

        if resources is None:
            resources = Resources.resolve(cuda=False)
        budget, robot_workers = resources.threads, resources.robot_workers
        self.workers = (int(workers) if workers is not None
                        else max(1, budget // int(robot_workers)))
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        self.threads = int(threads) if threads is not None else share(self.workers, budget)
        if self.threads < 1:
            raise ValueError(f"threads per worker must be >= 1, got {threads}")
        self.timings: dict[str, UnitTiming] = {}
        self._pool: Any = None

    def prepare(self, unit: Unit) -> Unit:
        """``unit`` as a worker runs it: its resources with this executor's threads."""
        if unit.resources is None:
            return unit
        return dataclasses.replace(unit, resources=unit.resources.with_threads(self.threads))

    def map(self, jobs: Iterable[tuple[Unit, str]]) -> Iterator[tuple[Unit, dict[str, Any]]]:
        import multiprocessing
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
        from concurrent.futures.process import BrokenProcessPool

        ordered = sorted(jobs, key=lambda job: -job[0].cost)
        if not ordered:
            return
        self._pool = ProcessPoolExecutor(
            max_workers=min(self.workers, len(ordered)),
            mp_context=multiprocessing.get_context("spawn"),
            initializer=init_worker, initargs=(self.threads,), max_tasks_per_child=1)
        pending = {self._pool.submit(timed_run_unit, self.prepare(unit), workdir,
                                     self.name): unit
                   for unit, workdir in ordered}
        try:
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                # the finished ones first, so that a failure beside them loses none
                for fut in sorted(done, key=lambda f: f.exception() is not None):
                    unit = pending.pop(fut)
                    try:
                        result, self.timings[unit.key] = fut.result()
                    except BrokenProcessPool:
                        raise worker_lost(f"unit {unit.key}") from None
                    yield unit, result
        except BaseException:
            self._terminate()
            raise

    def _terminate(self) -> None:
        """Stop the workers now (an error or Ctrl-C): units resume from their checkpoints."""
        pool, self._pool = self._pool, None
        if pool is not None:
            terminate_pool(pool)

    def close(self) -> None:
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True)


def run_unit_measured(unit: Unit, workdir: str, executor: str, threads: int
                      ) -> tuple[dict[str, Any], UnitTiming]:
    """:func:`timed_run_unit` on another machine (a Ray worker): the unit's resources with
    ``threads`` and this machine's memory and CUDA devices."""
    if unit.resources is not None:
        unit = dataclasses.replace(unit,
                                   resources=unit.resources.measured_here().with_threads(threads))
    return timed_run_unit(unit, workdir, executor)


class RayExecutor:
    """Runs units as Ray tasks (``pip install 'ionocraft[ray]'``).

    Args:
        address: a running cluster's address (``ray://host:10001`` or ``auto``); ``None``
            starts a local Ray instance for this process.
        num_cpus: CPUs for a local instance (default: all).
        cpus_per_unit: CPUs each task reserves; its worker gets that many threads
            (:func:`~ionocraft.runtime.threads.worker_env`), not the node's core count.
            :func:`make_executor` reserves one per robot worker (``--robot-workers``).

    The workdir paths must be on storage the workers share (true for a local instance). A
    unit's :attr:`Unit.resources` travel with it; the worker measures its own machine's
    memory and CUDA devices (:meth:`~ionocraft.runtime.resources.Resources.measured_here`).
    """

    name = "ray"

    def __init__(self, address: str | None = None, num_cpus: int | None = None,
                 cpus_per_unit: float = 1.0) -> None:
        try:
            import ray
        except ImportError:  # pragma: no cover - depends on the environment
            raise ExecutorUnavailable(
                "the Ray executor needs Ray: pip install 'ionocraft[ray]' (or pip install ray)"
            ) from None
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address:
                kwargs["address"] = address
            else:
                kwargs["num_cpus"] = num_cpus
            ray.init(**kwargs)
        from ionocraft.runtime.threads import worker_env

        self.threads = max(1, int(cpus_per_unit))
        self._remote = ray.remote(num_cpus=cpus_per_unit,
                                  runtime_env={"env_vars": worker_env(self.threads)}
                                  )(run_unit_measured)
        self.timings: dict[str, UnitTiming] = {}

    def map(self, jobs: Iterable[tuple[Unit, str]]) -> Iterator[tuple[Unit, dict[str, Any]]]:
        ray = self._ray
        pending = {self._remote.remote(unit, workdir, self.name, self.threads): unit
                   for unit, workdir in jobs}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                unit = pending.pop(ref)
                result, self.timings[unit.key] = ray.get(ref)
                yield unit, result

    def close(self) -> None:
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()


Executor = LocalExecutor | ProcessExecutor | RayExecutor
EXECUTORS = ("local", "processes", "ray")


def make_executor(name: str, address: str | None = None, workers: int | None = None,
                  resources: Resources | None = None) -> Executor:
    """``local`` (this process), ``processes`` (``workers`` local processes, each its share
    of the threads) or ``ray`` (at ``address``). ``resources``: the thread budget and the
    processes each MBRL unit starts for its robots (``robot_workers``); ``processes`` runs
    budget // robot_workers units at once by default and Ray reserves that many CPUs per
    unit, so the cores are not oversubscribed (default: resolved from the environment)."""
    if address and name != "ray":
        raise ValueError("--address only applies to --executor ray")
    if workers is not None and name != "processes":
        raise ValueError("--workers only applies to --executor processes")
    if name == "local":
        return LocalExecutor()
    if name == "processes":
        return ProcessExecutor(workers, resources=resources)
    if name == "ray":
        robot_workers = resources.robot_workers if resources is not None else 1
        return RayExecutor(address, cpus_per_unit=float(robot_workers))
    raise ValueError(f"unknown executor {name!r}; choose from {EXECUTORS}")
