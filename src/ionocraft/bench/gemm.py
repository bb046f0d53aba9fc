"""This machine's dense float32 matrix-multiply rate (torch, same threads as the planner).

The planning benchmark reports its GFLOP/s as a fraction of this peak.
"""

from __future__ import annotations

from typing import Any

from ionocraft.bench.timing import best_rate


def gemm_peak(sizes: tuple[tuple[int, int, int], ...] = ((2048, 2048, 2048), (2500, 250, 250),
                                                          (12500, 250, 250)),
              min_time_s: float = 0.3, device: str = "cpu") -> dict[str, Any]:
    """GFLOP/s of C = A @ B for (m, k, n) shapes; ``peak_gflops`` is the best of them."""
    import torch

    rows = []
    for m, k, n in sizes:
        a = torch.randn(m, k, device=device)
        b = torch.randn(k, n, device=device)
        out = torch.empty(m, n, device=device)

        def mm(a: torch.Tensor = a, b: torch.Tensor = b, out: torch.Tensor = out) -> None:
            torch.mm(a, b, out=out)
            if device != "cpu":
                torch.cuda.synchronize()

        rate = best_rate(mm, 2.0 * m * k * n / 1e9, min_time_s)
        rows.append({"m": m, "k": k, "n": n, "gflops": rate})
    return {"threads": torch.get_num_threads(), "device": device, "shapes": rows,
            "peak_gflops": max(r["gflops"] for r in rows)}
