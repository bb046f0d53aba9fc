"""What machine computed a figure: the CPU model and the kernel path torch takes on it.

Bit-level results are a property of the kernels (``tests/test_kernel_paths.py``), and speed
figures of the machine, so benchmarks and run folders name both: :func:`describe` gives the
CPU model, torch's CPU capability (``torch.backends.cpu.get_cpu_capability()``: the ATen
kernel family in use, ``DEFAULT``, ``AVX2`` or ``AVX512`` on x86, lowered by
``ATEN_CPU_CAPABILITY``) and the matrix-unit features the CPU reports.

The facts a run is checked against before it starts -- the memory it may use
(:func:`memory_bytes`, capped by the cgroup) and the CUDA devices (:func:`cuda_devices`) --
are measured here too, once, by :meth:`ionocraft.runtime.resources.Resources.resolve`.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

MATRIX_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_vnni", "amx_bf16", "amx_tile")
"""CPU flags (``/proc/cpuinfo``) that decide which GEMM and elementwise kernels can run."""


def _cpuinfo() -> list[str]:
    try:
        return Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return []


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo`` on Linux, else ``platform.processor()``):
    benchmark figures from different machines are not comparable, so every report names it."""
    for line in _cpuinfo():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_flags() -> list[str]:
    """Those of :data:`MATRIX_FLAGS` the CPU reports (empty where /proc/cpuinfo is absent)."""
    for line in _cpuinfo():
        if line.startswith("flags"):
            have = set(line.split(":", 1)[1].split())
            return [f for f in MATRIX_FLAGS if f in have]
    return []


def cpu_capability() -> str:
    """torch's CPU capability in use (e.g. ``AVX2``); imports torch."""
    import torch

    return str(torch.backends.cpu.get_cpu_capability())


def describe() -> dict[str, object]:
    """{"cpu", "cpu_capability", "cpu_flags"} of this process."""
    return {"cpu": cpu_model(), "cpu_capability": cpu_capability(), "cpu_flags": cpu_flags()}


def memory_bytes() -> float:
    """This machine's memory in bytes (physical pages x page size), or its cgroup's memory
    limit (``memory.max`` / ``memory.limit_in_bytes``) where that is lower; 0 if unknown."""
    total = 0.0
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        pass
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            value = Path(path).read_text().strip()
        except OSError:
            continue
        if value.isdigit() and 0 < int(value) < (total or float("inf")):
            total = float(value)
    return total


def cuda_devices() -> int:
    """CUDA devices torch can use here (0 without CUDA); imports torch."""
    import torch

    return int(torch.cuda.device_count()) if torch.cuda.is_available() else 0
