"""This machine's dense matrix-multiply rate per GEMM path (torch, same threads as the planner).

Each float32-accurate path of :mod:`ionocraft.models.gemm_path` (``mkl``: ``torch.mm``;
``onednn``: oneDNN's inner product, ``torch.ops.mkldnn._linear_pointwise``) is timed on the
same shapes, and, for information only, bfloat16 (``torch.mm`` on bfloat16 tensors, oneDNN's
bf16 kernels where the CPU has avx512_bf16 or AMX; on other CPUs bfloat16 is emulated at a
few GFLOP/s, so only the planning shape is timed there). ``peak_gflops`` is the best rate of the
float32-accurate paths: the yardstick the planning benchmark divides by. Each path's error
against float64 on the planning shape is reported beside it.
"""

from __future__ import annotations

from typing import Any

from ionocraft.bench.timing import best_rate

SHAPES = ((2048, 2048, 2048), (2500, 250, 250), (12500, 250, 250), (500, 250, 250))
"""(m, k, n): a large square, the planning layer for 5 and 25 members' rows, one member's."""


def gemm_peak(sizes: tuple[tuple[int, int, int], ...] = SHAPES, min_time_s: float = 0.3,
              device: str = "cpu") -> dict[str, Any]:
    """GFLOP/s of C = A @ B for (m, k, n) shapes on each path (CUDA: ``torch.mm`` only).

    Returns {"paths": {path: {"shapes": [...], "best_gflops", "relative_error",
    "float32_accurate"}}, "peak_gflops", "peak_path", "chosen_path", "threads", "device"}."""
    import torch

    from ionocraft.models import gemm_path

    cpu = device == "cpu"
    paths = [*gemm_path.available_paths(), "bfloat16"] if cpu else ["cuda float32"]
    out: dict[str, Any] = {}
    for path in paths:
        rows = []
        err = None
        shapes = sizes
        if path == "bfloat16" and not gemm_path.onednn_bf16_available():
            shapes = sizes[-1:]  # emulated bf16 (3 GFLOP/s on an AVX2 EPYC): minutes otherwise
        for m, k, n in shapes:
            dtype = torch.bfloat16 if path == "bfloat16" else torch.float32
            g = torch.Generator(device=device).manual_seed(0)
            a = torch.randn(m, k, device=device, generator=g)
            b = torch.randn(k, n, device=device, generator=g) / k ** 0.5
            a_, b_ = a.to(dtype), b.to(dtype)
            bt = b.t().contiguous()
            zero = torch.zeros(n, device=device)
            res = torch.empty(m, n, device=device, dtype=dtype)

            def mm(a: torch.Tensor = a_, b: torch.Tensor = b_, bt: torch.Tensor = bt,
                   zero: torch.Tensor = zero, res: torch.Tensor = res,
                   path: str = path) -> torch.Tensor:
                if path == "onednn":
                    return torch.ops.mkldnn._linear_pointwise(a, bt, zero, "none", [], "")
                torch.mm(a, b, out=res)
                if not cpu:
                    torch.cuda.synchronize()
                return res

            rows.append({"m": m, "k": k, "n": n,
                         "gflops": best_rate(mm, 2.0 * m * k * n / 1e9, min_time_s)})
            if (m, k, n) == sizes[-1]:  # the error on the last shape (one planning layer)
                ref = a.double() @ b.double()
                err = ((mm().double() - ref).abs().max() / ref.abs().max()).item()
        accurate = path != "bfloat16" and (err is None or err <= gemm_path.MAX_RELATIVE_ERROR)
        out[path] = {"shapes": rows, "best_gflops": max(r["gflops"] for r in rows),
                     "relative_error": err, "float32_accurate": accurate,
                     "emulated": shapes is not sizes}
    exact = {p: v for p, v in out.items() if v["float32_accurate"]}
    peak_path = max(exact, key=lambda p: exact[p]["best_gflops"])
    return {"threads": torch.get_num_threads(), "device": device, "paths": out,
            "peak_gflops": exact[peak_path]["best_gflops"], "peak_path": peak_path,
            "chosen_path": gemm_path.choice() if cpu else None}
