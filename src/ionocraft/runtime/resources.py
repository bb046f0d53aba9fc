"""Execution resources: one resolved object for how a run may use this machine.

A run's numbers depend on its configuration; *how* it runs -- the threads, the processes
that share each MBRL trial's robots, the memory it may use, the CUDA devices there are -- is
:class:`Resources`, resolved once at the edge (the CLI commands, or a Python entry point
called without one) from flags, then environment variables, then the machine:

* ``threads``: ``--threads``, else ``IONOCRAFT_THREADS``, else the CPUs this process may
  use (:func:`~ionocraft.runtime.threads.available_cpus`: affinity and cgroup quota);
* ``robot_workers``: ``--robot-workers``, else ``IONOCRAFT_ROBOT_WORKERS``, else 1;
* the memory limit: ``--memory-limit-gb``, else ``IONOCRAFT_MEMORY_LIMIT_GB``, else this
  machine's memory (:func:`~ionocraft.runtime.machine.memory_bytes`, capped by the cgroup);
  0 = no check;
* ``cuda_devices``: what ``torch.cuda`` sees (:func:`~ionocraft.runtime.machine.cuda_devices`),

and passed down explicitly: to :func:`~ionocraft.experiments.mbrl.run_experiment`, to the
executors, and to units of work through their execution field
(:attr:`~ionocraft.runtime.executor.Unit.resources`, outside the unit's fingerprint: the
same unit gives the same result however it runs). Nothing below the edge reads these
environment variables, cgroup files or ``torch.cuda`` again. A process pool's workers get
:meth:`Resources.with_threads` of their share; a Ray worker on another machine measures that
machine (:meth:`Resources.measured_here`), keeping the settings.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

MEMORY_LIMIT_ENV = "IONOCRAFT_MEMORY_LIMIT_GB"
"""The memory a run may use in GiB (0 = no check), where ``--memory-limit-gb`` is not given."""


def requested_memory_gb(value: float | None = None) -> float | None:
    """``value`` if given, else ``IONOCRAFT_MEMORY_LIMIT_GB``, else None (this machine's
    memory); a bad or negative value is a ``ConfigError`` naming where it came from."""
    from ionocraft.runtime.config import ConfigError

    if value is None:
        env = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
        try:
            value = float(env) if env else None
        except ValueError:
            raise ConfigError(f"{MEMORY_LIMIT_ENV} must be a number of GiB (0 = no check), "
                              f"got {env!r}") from None
    if value is not None and not value >= 0:
        raise ConfigError(f"memory limit must be >= 0 GiB (0 = no check), got {value!r}")
    return value


def _limit_bytes(limit_gb: float | None) -> float | None:
    """The limit in bytes: ``limit_gb`` GiB, or this machine's memory where None; None where
    there is nothing to check against (0 GiB asked, or the machine's memory unknown)."""
    from ionocraft.runtime.machine import memory_bytes

    if limit_gb == 0:
        return None
    limit = limit_gb * 2**30 if limit_gb is not None else memory_bytes()
    return limit or None


@dataclass(frozen=True)
class Resources:
    """How a run may use the machine (see the module docstring); checked when made.

    threads: the thread budget (torch, Numba, BLAS; pools share it). robot_workers:
    processes that share each MBRL trial's robots. memory_limit_gb: the limit as asked
    (``--memory-limit-gb`` or ``IONOCRAFT_MEMORY_LIMIT_GB``; None: this machine's memory; 0:
    no check). memory_limit_bytes: the limit resolved, in bytes (None: no check).
    cuda_devices: CUDA devices torch can use here.
    """

    threads: int = 1
    robot_workers: int = 1
    memory_limit_gb: float | None = 0.0
    memory_limit_bytes: float | None = None
    cuda_devices: int = 0

    def __post_init__(self) -> None:
        for name in ("threads", "robot_workers"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name.replace('_', ' ')} must be a positive integer, got "
                                 f"{value!r}")
        if self.cuda_devices < 0:
            raise ValueError(f"cuda_devices must be >= 0, got {self.cuda_devices}")

    @classmethod
    def resolve(cls, threads: int | None = None, robot_workers: int | None = None,
                memory_limit_gb: float | None = None, *, cuda: bool = True) -> Resources:
        """From flags (the arguments; None: not given), then the environment, then the
        machine (see the module docstring). ``cuda=False``: do not ask torch for CUDA
        devices (0), for commands that never use them. A bad value is a ``ValueError``
        naming the flag or variable it came from."""
        from ionocraft.runtime import threads as policy
        from ionocraft.runtime.machine import cuda_devices

        limit = requested_memory_gb(memory_limit_gb)
        return cls(threads=policy.requested_threads(threads),
                   robot_workers=policy.robot_workers(robot_workers),
                   memory_limit_gb=limit, memory_limit_bytes=_limit_bytes(limit),
                   cuda_devices=cuda_devices() if cuda else 0)

    def measured_here(self) -> Resources:
        """The same settings with this machine's facts (memory, CUDA devices): for a unit
        that runs on another machine (a Ray worker)."""
        from ionocraft.runtime.machine import cuda_devices

        return dataclasses.replace(self, memory_limit_bytes=_limit_bytes(self.memory_limit_gb),
                                   cuda_devices=cuda_devices())

    def with_threads(self, threads: int) -> Resources:
        """The same resources with ``threads`` threads (a pool worker's share)."""
        return dataclasses.replace(self, threads=int(threads))

    def memory_share(self, n: int) -> float | None:
        """Each of ``n`` parallel units' share of the memory limit in bytes (None: no
        check)."""
        if self.memory_limit_bytes is None:
            return None
        return self.memory_limit_bytes / max(1, int(n))

    def device_problem(self, device: str) -> str | None:
        """Why ``device`` (``cpu``, ``cuda``, ``cuda:N``) cannot be used here, or None."""
        dev, _, index = device.partition(":")
        if dev != "cuda" or int(index or 0) < self.cuda_devices:
            return None
        have = (f"cuda:0 .. cuda:{self.cuda_devices - 1}" if self.cuda_devices
                else "no CUDA device")
        return f"{device!r} is not available here ({have}; torch.cuda)"


__all__ = ["MEMORY_LIMIT_ENV", "Resources", "requested_memory_gb"]
