"""Thread policy: as many threads as CPUs this process may use, waiting without spinning.

OpenMP (torch's CPU kernels) and Numba start their thread pools once, from environment
variables read when the pool starts, and by default take one thread per core of the machine
and spin while they wait at barriers. On a shared machine -- a laptop with a browser, a CI
runner, a cluster node with other jobs -- a spinning thread that waits for a core another
process holds stalls the whole parallel region: measured on a 2-core machine with one other
busy process, a 1-robot planning step went from 4 ms to 248 ms (60x), where simply using the
core it could get would cost about 2x.

The policy (:func:`apply`), applied by ``import ionocraft`` and by every CLI command before
torch or Numba start:

* threads = the CPUs this process may actually run on: its affinity mask
  (``os.sched_getaffinity``) capped by its cgroup CPU quota (``cpu.max`` / CFS quota), not
  the machine's core count; ``IONOCRAFT_THREADS`` or ``--threads N`` override it;
* ``OMP_WAIT_POLICY=PASSIVE`` (and ``KMP_BLOCKTIME=0``): a waiting thread yields its core;
* ``OMP_NUM_THREADS``, ``MKL_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``NUMBA_NUM_THREADS``
  set to that count -- only where the user has not set them (theirs win);
* if torch or Numba are already imported, their thread counts are set directly.

Process pools and Ray workers get :func:`share` of the threads each, never all of them.
"""

from __future__ import annotations

import math
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ENV_OVERRIDE = "IONOCRAFT_THREADS"
ROBOT_WORKERS_ENV = "IONOCRAFT_ROBOT_WORKERS"
"""Processes that share each MBRL trial's robots (``--robot-workers``, where the flag is not
given): read once at the edge into :class:`~ionocraft.runtime.resources.Resources`, which
carries it to the units."""
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS",
               "NUMBA_NUM_THREADS")


def cgroup_cpu_limit(root: str | Path = "/sys/fs/cgroup") -> float | None:
    """CPUs allowed by the cgroup quota (quota / period), or None if unlimited/unknown.

    Reads cgroup v2 ``cpu.max`` ("max 100000" or "200000 100000") or v1
    ``cpu/cpu.cfs_quota_us`` and ``cpu.cfs_period_us`` under ``root``.
    """
    root = Path(root)
    try:
        text = (root / "cpu.max").read_text().split()
        if text and text[0] != "max":
            return float(text[0]) / float(text[1])
        if text:
            return None
    except (OSError, ValueError, IndexError):
        pass
    try:
        quota = float((root / "cpu" / "cpu.cfs_quota_us").read_text())
        period = float((root / "cpu" / "cpu.cfs_period_us").read_text())
        return quota / period if quota > 0 and period > 0 else None
    except (OSError, ValueError):
        return None


def available_cpus() -> int:
    """CPUs this process may use: its affinity, capped by the cgroup quota (at least 1)."""
    try:
        n = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        n = os.cpu_count() or 1
    limit = cgroup_cpu_limit()
    if limit is not None:
        n = min(n, max(1, math.floor(limit)))
    return max(1, n)


def _setting(value: int | None, env_var: str, name: str) -> int | None:
    """A positive-integer setting: ``value`` if given, else the environment variable
    ``env_var``, else None; anything else is a ``ValueError`` naming where it came from
    (``name`` for ``value``)."""
    if value is None:
        env = os.environ.get(env_var, "").strip()
        if not env:
            return None
        try:
            value = int(env)
        except ValueError:
            raise ValueError(f"{env_var} must be a positive integer, got {env!r}") from None
        name = env_var
    if isinstance(value, bool) or int(value) != value or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def requested_threads(threads: int | None = None) -> int:
    """``threads`` if given, else ``IONOCRAFT_THREADS``, else :func:`available_cpus`."""
    n = _setting(threads, ENV_OVERRIDE, "threads")
    return available_cpus() if n is None else n


def apply(threads: int | None = None, *, force: bool = False) -> int:
    """Apply the thread policy (see the module docstring); returns the thread count.

    ``threads`` (or ``force``) overrides thread variables the user set; without it their
    settings win. Safe to call more than once.
    """
    n = requested_threads(threads)
    override = force or threads is not None
    if threads is not None:  # the budget that pools and Ray workers share (share())
        os.environ[ENV_OVERRIDE] = str(n)
    for var in THREAD_VARS:
        if override or var not in os.environ:
            os.environ[var] = str(n)
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("KMP_BLOCKTIME", "0")
    if "torch" in sys.modules:
        import torch

        if override or torch.get_num_threads() > n:
            torch.set_num_threads(n)
    if "numba" in sys.modules:
        import numba

        # numba.config sets NUMBA_NUM_THREADS at import via globals(), invisible to mypy
        max_threads = int(numba.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]
        numba.set_num_threads(min(n, max_threads))
    return n


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """torch's intra-op thread count set to ``n`` inside the block, restored after (also on
    an error). Model training runs inside ``torch_threads(1)``: see
    :data:`ionocraft.models.train.FIT_THREADS`."""
    import torch

    before = torch.get_num_threads()
    if before != n:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def share(workers: int, threads: int | None = None) -> int:
    """Threads for each of ``workers`` parallel processes so that they add up to the
    budget (at least 1 each)."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return max(1, requested_threads(threads) // int(workers))


def robot_workers(workers: int | None = None) -> int:
    """``workers`` if given, else ``IONOCRAFT_ROBOT_WORKERS``, else 1 (a positive integer;
    anything else is a ``ValueError`` naming where it came from)."""
    n = _setting(workers, ROBOT_WORKERS_ENV, "--robot-workers")
    return 1 if n is None else n


def worker_env(threads: int) -> dict[str, str]:
    """Environment variables that give a child process ``threads`` threads, not spinning."""
    env = {var: str(int(threads)) for var in THREAD_VARS}
    env.update(OMP_WAIT_POLICY="PASSIVE", KMP_BLOCKTIME="0", **{ENV_OVERRIDE: str(threads)})
    return env
