"""Planning and training throughput, beside same-process references.

* one MPC step with the paper's settings (random shooting, N = 500, H = 5, the ``published``
  3 x 250 model, :data:`PLANNING_PROFILE`) for 1 and 25 robots: ms per step, achieved
  GFLOP/s (the model's matrix multiplies, counted as 2 m k n each), the GEMM path planning
  took (:mod:`ionocraft.models.gemm_path`), and the ratio to this machine's float32 GEMM peak
  (:func:`ionocraft.bench.gemm.gemm_peak`: the fastest float32-accurate path, same threads);
* the same work through ``pytorch_mppi`` (optional ``bench`` extra): their time over ours for
  one MPPI step (N = 500, H = 5, the same model, one robot), ours being
  :class:`ionocraft.planners.MPPI` with one iteration;
* model training: samples per second at a profile's settings (``published`` -- the paper's --
  and ``full_state``: Adam, batch 18, 17 epochs), one model and 25 models batched, for the
  fast training engine and, interleaved in the same process, the reference engine (the
  plain autograd loop the fast one replaced): their ratio, and whether the trained
  parameters are bit-identical.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from ionocraft.models import Transitions, get_profile, train_dynamics
from ionocraft.params import PAPER

TARGETS = {"gemm_fraction": 0.7, "one_robot_ms": 2.5, "vs_pytorch_mppi": 1.5}


def _data(n_robots: int, n: int = 256, seed: int = 0) -> list[Transitions]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_robots):
        x = rng.normal(scale=0.1, size=(n, 12))
        u = rng.uniform(0, 0.75e-3, size=(n, 4))
        out.append(Transitions(x, u, x + 0.01 * rng.normal(size=x.shape)))
    return out


PLANNING_PROFILE = "published"
"""The model profile the planning benchmarks use: the ``paper`` preset's default (six
attitude states and four actions in, six changes out, 3 x 250 flipped swish)."""


def _model(n_robots: int, dtype: torch.dtype = torch.float32, device: str = "cpu",
           profile: str = PLANNING_PROFILE) -> Any:
    model, train = get_profile(profile)
    dyn, _ = train_dynamics(_data(n_robots), model, replace(train, epochs=1),
                            list(range(n_robots)), device=device)
    dyn.dtype = dtype
    return dyn


def _flops_per_step(dyn: Any, n_robots: int, n: int, h: int) -> float:
    spec = dyn.net.spec
    widths = [spec.in_dim] + [spec.hidden] * spec.layers + [spec.out_dim]
    per_sample = sum(2.0 * a * b for a, b in zip(widths[:-1], widths[1:], strict=True))
    return per_sample * n_robots * n * h * dyn.n_ensemble


def _time_ms(fn: Any, repeat: int) -> float:
    for _ in range(3):
        fn()
    ms = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ms.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(ms)


def bench_planning(repeat: int = 20, robots: tuple[int, ...] = (1, 25),
                   dtype: str = "float32", device: str = "cpu",
                   peak_gflops: float | None = None) -> dict[str, Any]:
    from ionocraft.planners import RandomShooting

    if peak_gflops is None:
        from ionocraft.bench.gemm import gemm_peak

        peak_gflops = gemm_peak(device=device)["peak_gflops"]
    lo, hi = PAPER.planner_force_range_N
    rows = []
    for r in robots:
        dyn = _model(r, getattr(torch, dtype), device)
        planner = RandomShooting(dyn, "sliding", horizon=5, n_candidates=500, low=lo, high=hi,
                                 rng=0, device=device)
        states = np.zeros((r, 12))
        ms = _time_ms(lambda p=planner, s=states: p.plan(s), repeat if r == 1 else
                      max(5, repeat // 3))
        gflops = _flops_per_step(dyn, r, 500, 5) / (ms * 1e-3) / 1e9
        rows.append({"robots": r, "ms_per_step": ms, "ms_per_robot": ms / r,
                     "gemm_path": dyn.planning_gemm_path() if device == "cpu" else device,
                     "gflops": gflops, "fraction_of_gemm_peak": gflops / peak_gflops})
    return {"dtype": dtype, "device": device, "threads": torch.get_num_threads(),
            "profile": PLANNING_PROFILE, "gemm_peak_gflops": peak_gflops,
            "random_shooting": rows}


def bench_vs_pytorch_mppi(repeat: int = 20) -> dict[str, Any]:
    """Our MPPI step vs ``pytorch_mppi.MPPI.command`` at N = 500, H = 5, same model."""
    try:
        from pytorch_mppi import MPPI as TheirMPPI
    except ImportError:
        return {"skipped": "pytorch_mppi not installed (pip install 'ionocraft[bench]')"}
    from ionocraft.planners import MPPI
    from ionocraft.rewards import sliding_mode_reward

    lo, hi = PAPER.planner_force_range_N
    dyn = _model(1)
    ours = MPPI(dyn, "sliding", horizon=5, n_candidates=500, iterations=1, low=lo, high=hi,
                rng=0)
    state = np.zeros((1, 12))
    ours_ms = _time_ms(lambda: ours.plan(state), repeat)

    def dynamics(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return dyn.predict(x[None].float(), u[None].float())[0].to(x.dtype)

    def cost(x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return -sliding_mode_reward(x)

    sigma = (0.3 * (hi - lo)) ** 2 * torch.eye(4)
    theirs = TheirMPPI(dynamics, cost, 12, sigma, num_samples=500, horizon=5, lambda_=1.0,
                       u_min=torch.full((4,), lo), u_max=torch.full((4,), hi),
                       noise_mu=torch.zeros(4))
    x0 = torch.zeros(12)
    theirs_ms = _time_ms(lambda: theirs.command(x0), repeat)
    return {"ours_ms": ours_ms, "pytorch_mppi_ms": theirs_ms, "ratio": theirs_ms / ours_ms,
            "samples": 500, "horizon": 5}


def bench_training(robots: tuple[int, ...] = (1, 25), n: int = 1000,
                   profiles: tuple[str, ...] = ("published", "full_state"), repeat: int = 2,
                   compare: bool = True, epochs: int | None = None) -> dict[str, Any]:
    """Samples per second of training (``train_dynamics``) at each profile's settings.

    n transitions per robot (``published`` trains on the oldest 80 %); samples = trained rows
    x epochs (``epochs`` overrides the profile's 17, for quick looks). With ``compare`` the
    reference engine runs interleaved with the fast one (A B A B, ``repeat`` pairs, same data
    and seeds, so a loaded machine slows both alike): ``ratio`` is the median over pairs of
    reference / fast wall time (``cpu_ratio``: the same on this thread's CPU time), and
    ``bit_identical`` whether both trained exactly the same parameters.
    """
    rows = []
    batch = None
    for profile in profiles:
        model, train = get_profile(profile)
        if epochs is not None:
            train = replace(train, epochs=epochs)
        batch = train.batch_size
        for r in robots:
            data = _data(r, n)
            engines = ("fast", "autograd") if compare else ("fast",)
            wall: dict[str, list[float]] = {k: [] for k in engines}
            cpu: dict[str, list[float]] = {k: [] for k in engines}
            nets: dict[str, Any] = {}
            samples = 0
            for _ in range(max(1, repeat)):
                for engine in engines:
                    t0, c0 = time.perf_counter(), time.thread_time()
                    dyn, res = train_dynamics(data, model, train, list(range(r)), engine=engine)
                    wall[engine].append(time.perf_counter() - t0)
                    cpu[engine].append(time.thread_time() - c0)
                    nets[engine] = dyn.net
                    samples = sum(res.member_rows) * train.epochs
            el = statistics.median(wall["fast"])
            row: dict[str, Any] = {"profile": profile, "models": r,
                                   "samples_per_model": samples // max(1, r * train.epochs),
                                   "epochs": train.epochs, "seconds": el,
                                   "samples_per_s": samples / el}
            if compare:
                row.update(
                    reference_samples_per_s=samples / statistics.median(wall["autograd"]),
                    ratio=statistics.median(a / b for a, b in zip(wall["autograd"],
                                                                  wall["fast"], strict=True)),
                    cpu_ratio=statistics.median(a / b for a, b in zip(cpu["autograd"],
                                                                      cpu["fast"], strict=True)),
                    bit_identical=all(torch.equal(a, b) for a, b in zip(
                        nets["fast"].parameters(), nets["autograd"].parameters(), strict=True)))
            rows.append(row)
    return {"batch_size": batch, "threads": torch.get_num_threads(), "rows": rows}
