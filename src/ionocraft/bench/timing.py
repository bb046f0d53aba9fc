"""Small timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_rate(fn: Callable[[], object], work_per_call: float, min_time_s: float = 0.3,
              repeats: int = 3) -> float:
    """Best of ``repeats`` measurements of work units per second for ``fn``.

    Each measurement calls ``fn`` until ``min_time_s`` has passed.
    """
    fn()  # warm-up (compilation, caches)
    best = 0.0
    for _ in range(repeats):
        calls = 0
        t0 = time.perf_counter()
        while True:
            fn()
            calls += 1
            elapsed = time.perf_counter() - t0
            if elapsed >= min_time_s:
                break
        best = max(best, calls * work_per_call / elapsed)
    return best
