"""``ionocraft bench [WHAT] [--json]``: benchmarks, each beside a same-process reference.

WHAT: ``sim`` (simulator vs plain NumPy), ``gemm`` (GEMM rate per path, the float32 peak
and the path planning takes), ``planning`` (MPC step, GFLOP/s, fraction of that peak),
``mppi`` (ours vs pytorch_mppi), ``train`` (model training samples/s), ``e2e`` (reproduce
--quick wall time, full-run estimate),
``contention`` (planning step and simulator quiet, then beside ``--busy N`` busy processes the
benchmark starts itself, as slowdown ratios, under ionocraft's thread policy and under
spinning OpenMP threads), ``robots`` (one paper-size MBRL trial in one process against the
same trial shared by ``--workers N`` processes, ``--robot-workers``), ``distill`` (the onboard
student's C function and NumPy forward pass per control step, beside one random-shooting
step), ``model_free`` (PPO's env steps/s through the batched SB3 adapter beside SB3's
DummyVecEnv of single envs, and SAC's; needs stable-baselines3), or ``all`` (default;
everything but e2e, contention, robots and model_free).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from typing import Any

WHATS = ("all", "sim", "gemm", "planning", "mppi", "train", "e2e", "contention", "robots",
         "distill", "model_free")


NAME = "bench"
HELP = "benchmarks beside same-process references"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("what", nargs="?", default="all", choices=WHATS,
                   help="which benchmark (see above)")
    p.add_argument("--json", action="store_true", help="print JSON only")
    p.add_argument("--note", default="",
                   help="what else ran on the machine, recorded with the figures (--json)")
    p.add_argument("--preset", action="append", help="simulator preset(s) (default: both)")
    p.add_argument("--min-time", type=float, default=0.3, help="seconds per measurement")
    p.add_argument("--repeat", type=int, default=20, help="planning steps timed")
    p.add_argument("--dtype", default="float32", choices=("float32", "bfloat16"),
                   help="planning precision of the model's forward pass")
    p.add_argument("--device", default="cpu", help="torch device for planning (cpu, cuda)")
    p.add_argument("--e2e", action="store_true", help="with 'all': also run reproduce --quick")
    p.add_argument("--busy", type=int, action="append", default=None, metavar="N",
                   help="contention: busy co-running processes (repeatable; default 1)")
    p.add_argument("--workers", type=int, default=2, metavar="N",
                   help="robots: processes sharing the trial's robots (default 2)")
    p.add_argument("--steps", type=int, default=150, metavar="T",
                   help="robots: control steps of the timed trial (default 150)")
    p.set_defaults(func=run)


def measured(note: str = "") -> dict[str, Any]:
    """When and what was measured: UTC date, ionocraft's version, the source's git commit
    (None outside a checkout) and ``note`` (what else was running)."""
    import subprocess
    import time
    from pathlib import Path

    from ionocraft import __version__

    try:
        commit: str | None = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=Path(__file__).parent,
            capture_output=True, text=True, timeout=10, check=True).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        commit = None
    return {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "ionocraft": __version__, "commit": commit, "note": note}


def collect(args: argparse.Namespace) -> dict[str, Any]:
    from ionocraft.runtime.machine import describe
    from ionocraft.runtime.threads import available_cpus

    res: dict[str, Any] = {"machine": {**describe(), "usable_cpus": available_cpus()},
                           "measured": measured(getattr(args, "note", ""))}
    w = args.what
    if w in ("all", "sim"):
        from ionocraft.bench.sim import bench_sim

        res["sim"] = bench_sim(tuple(args.preset) if args.preset else ("physical", "paper"),
                               min_time_s=args.min_time)
    if w in ("all", "gemm", "planning"):
        from ionocraft.bench.gemm import gemm_peak

        res["gemm"] = gemm_peak(min_time_s=args.min_time, device=args.device)
    if w in ("all", "planning"):
        from ionocraft.bench.planning import bench_planning

        res["planning"] = bench_planning(args.repeat, dtype=args.dtype, device=args.device,
                                         peak_gflops=res["gemm"]["peak_gflops"])
    if w in ("all", "mppi"):
        from ionocraft.bench.planning import bench_vs_pytorch_mppi

        res["mppi"] = bench_vs_pytorch_mppi(args.repeat)
    if w in ("all", "train"):
        from ionocraft.bench.planning import bench_training

        res["train"] = bench_training()
    if w in ("all", "distill"):
        from ionocraft.bench.distill import bench_distill

        res["distill"] = bench_distill(args.repeat)
    if w == "contention":
        from ionocraft.bench.contention import bench_contention

        res["contention"] = bench_contention(tuple(args.busy or [1]))
    if w == "robots":
        from ionocraft.bench.robots import bench_robot_workers

        res["robots"] = bench_robot_workers(args.workers, args.steps)
    if w == "model_free":
        from ionocraft.bench.model_free import bench_model_free

        res["model_free"] = bench_model_free()
    if w == "e2e" or (w == "all" and args.e2e):
        from ionocraft.bench.e2e import bench_e2e

        res["e2e"] = bench_e2e()
    return res


COLUMNS = ("what", "ours", "reference", "ratio / fraction", "target", "met")
"""The columns of the benchmark table (the console's and ``docs/performance.md``'s)."""


def title(res: dict[str, Any]) -> str:
    """The table's title: the CPU, torch's CPU capability, its flags and the usable CPUs."""
    m = res["machine"]
    flags = " ".join(m["cpu_flags"]) or "no flags read"
    return (f"{m['cpu']}, torch CPU capability {m['cpu_capability']} ({flags}), "
            f"{m['usable_cpus']} usable CPU(s)")


_Row = tuple[str, str, str, str, str, str]  # one row of the benchmark table, in COLUMNS order


def _row(what: str, ours: str, reference: str = "", ratio: str = "", target: str = "",
         met: bool | None = None) -> _Row:
    """A row; ``met``: whether the figure meets its target (None: it has none)."""
    return (what, ours, reference, ratio, target,
            "" if met is None else ("yes" if met else "no"))


def _sim_rows(sim: dict[str, Any]) -> list[_Row]:
    """Per preset: one robot through ``env.step``, then the kernel at each batch size beside
    the NumPy reference."""
    from ionocraft.bench.sim import TARGETS as ST

    rows = []
    for name, r in sim["presets"].items():
        one = ST["one_robot_substeps_per_s"]
        rows.append(_row(f"{name}: env.step, 1 robot", f"{r['env_substeps_per_s']:,.0f} substeps/s",
                         "", "", f">= {one:,}", r["env_substeps_per_s"] >= one))
        for row in r["batches"]:
            goal = {1: one, 4096: ST["batch4096_robot_substeps_per_s"]}.get(row["batch"])
            rows.append(_row(f"{name}: kernel, batch {row['batch']}",
                             f"{row['robot_substeps_per_s']:,.0f} robot-substeps/s",
                             f"{row['reference_robot_substeps_per_s']:,.0f} (NumPy)",
                             f"{row['ratio']:.1f}x", "" if goal is None else f">= {goal:,}",
                             None if goal is None else row["robot_substeps_per_s"] >= goal))
    return rows


def _gemm_rows(gm: dict[str, Any]) -> list[_Row]:
    """One row per GEMM path (reduced-precision ones labelled), then the float32 peak and the
    path planning takes."""
    rows = []
    for path, r in gm.get("paths", {}).items():
        err = "" if r["relative_error"] is None else f"error {r['relative_error']:.1e}"
        kind = "" if r["float32_accurate"] else (
            " (reduced precision, emulated: no bf16 instructions)" if r.get("emulated")
            else " (reduced precision)")
        rows.append(_row(f"GEMM, {path}{kind}", f"{r['best_gflops']:.0f} GFLOP/s",
                         f"{gm['threads']} threads", err, ""))
    chosen = gm.get("chosen_path") or {}
    rows.append(_row("float32 GEMM peak",
                     f"{gm['peak_gflops']:.0f} GFLOP/s ({gm.get('peak_path', '?')})",
                     f"planning: {chosen.get('path', '?')}",
                     f"choice: {chosen.get('source', '?')}", ""))
    return rows


def _planning_rows(planning: dict[str, Any]) -> list[_Row]:
    """Random-shooting MPC per robot count, as a fraction of the GEMM peak."""
    return [_row(f"MPC step N=500 H=5, {row['robots']} robot(s), {planning['profile']}",
                 f"{row['ms_per_step']:.2f} ms ({row['gflops']:.0f} GFLOP/s, "
                 f"{row.get('gemm_path', '?')})", "GEMM peak",
                 f"{row['fraction_of_gemm_peak']:.2f}",
                 ">= 0.7, <= 2.5 ms" if row["robots"] == 1 else ">= 0.7",
                 row["fraction_of_gemm_peak"] >= 0.7
                 and (row["robots"] != 1 or row["ms_per_step"] <= 2.5))
            for row in planning["random_shooting"]]


def _mppi_rows(mp: dict[str, Any]) -> list[_Row]:
    """MPPI beside pytorch_mppi (no row when the reference was not measured)."""
    if "ratio" not in mp:
        return []
    return [_row("MPPI step N=500 H=5, 1 robot", f"{mp['ours_ms']:.2f} ms",
                 f"{mp['pytorch_mppi_ms']:.2f} ms (pytorch_mppi)", f"{mp['ratio']:.2f}x",
                 ">= 1.5x", mp["ratio"] >= 1.5)]


def _train_rows(train: dict[str, Any]) -> list[_Row]:
    """Training throughput per profile and ensemble size, beside the autograd loop where it
    was measured."""
    rows = []
    for row in train["rows"]:
        ref = ("", "")
        if "ratio" in row:
            same = "bit-identical" if row["bit_identical"] else "NOT bit-identical"
            ref = (f"{row['reference_samples_per_s']:,.0f} (autograd loop)",
                   f"{row['ratio']:.2f}x, {same}")
        goal = row["models"] > 1 and "ratio" in row
        rows.append(_row(f"training, {row['profile']}, {row['models']} model(s)",
                         f"{row['samples_per_s']:,.0f} samples/s", *ref,
                         ">= 3x" if goal else "", row["ratio"] >= 3 if goal else None))
    return rows


def _e2e_rows(e: dict[str, Any]) -> list[_Row]:
    """``reproduce --quick``'s wall time and peak memory, and the full run's upper bound."""
    goal = e["targets"]
    return [_row("reproduce --quick", f"{e['quick_wall_s']:.0f} s",
                 f"peak {e['quick_peak_rss_gib']:.2f} GiB", "",
                 f"<= {goal['quick_s']:.0f} s, <= {goal['peak_memory_gib']:g} GiB",
                 e["quick_wall_s"] <= goal["quick_s"]
                 and e["quick_peak_rss_gib"] <= goal["peak_memory_gib"]),
            _row("full reproduction (upper bound)", f"{e['full_upper_bound_s'] / 60:.0f} min",
                 "all flights full length", "", f"<= {goal['full_s'] / 60:.0f} min",
                 e["full_upper_bound_s"] <= goal["full_s"])]


def _contention_rows(c: dict[str, Any]) -> list[_Row]:
    """Each figure under each thread policy with ``n`` busy processes, beside quiet."""
    return [_row(f"{row['figure']}, {row['policy']} threads, {n} busy",
                 f"{row[f'busy{n}_ms']:.1f} ms", f"{row['quiet_ms']:.1f} ms quiet",
                 f"{row[f'busy{n}_ratio']:.2f}x slower",
                 f"<= {c['target_ratio']}x" if row["policy"] == "ionocraft" else "",
                 row[f"busy{n}_ratio"] <= c["target_ratio"] if row["policy"] == "ionocraft"
                 else None)
            for row in c["rows"] for n in c["busy"]]


def _robots_rows(r: dict[str, Any]) -> list[_Row]:
    """An MBRL trial over robot workers beside one process, and the workers' start cost."""
    return [_row(f"MBRL trial, {r['robots']} robots x {r['steps']} steps, {r['workers']} "
                 f"robot workers ({r['threads_per_worker']} thread(s) each)",
                 f"{r['workers_s']:.1f} s", f"{r['one_process_s']:.1f} s (one process, "
                 f"{r['threads']} thread(s))",
                 f"{r['speedup']:.2f}x, flights {'identical' if r['identical'] else 'DIFFER'}"),
            _row("  robot workers' start, once per run", f"{r['pool_start_s']:.1f} s")]


def _distill_rows(d: dict[str, Any]) -> list[_Row]:
    """Per student size and precision: MACs and bytes against their targets, the C function's
    calls/s and its time beside one random-shooting step."""
    goal = d["targets"]
    rows = []
    for r in d["rows"]:
        name = f"student {len(r['hidden'])}x{r['hidden'][0]}, {r['quantization']}"
        rows.append(_row(f"{name}: MACs, weight bytes per step",
                         f"{r['macs_per_step']:,} MACs, {r['weight_bytes']:,} B",
                         "random shooting 645 MFLOP",
                         f"{r['flops_ratio_random_shooting']:,.0f}x fewer FLOPs",
                         f"<= {goal['macs']:,}, <= {goal['weight_bytes']:,} B, "
                         f">= {goal['flops_ratio']:,}x",
                         r["macs_per_step"] <= goal["macs"]
                         and r["weight_bytes"] <= goal["weight_bytes"]
                         and r["flops_ratio_random_shooting"] >= goal["flops_ratio"]))
        if "c_ns_per_call" in r:
            rows.append(_row(f"{name}: C function, one core",
                             f"{r['c_calls_per_s']:,.0f} calls/s ({r['c_ns_per_call']:.0f} ns)",
                             f"{d['random_shooting_ms']:.2f} ms (random shooting step)",
                             f"{r['random_shooting_over_c']:,.0f}x faster",
                             f">= {goal['calls_per_s']:,} calls/s",
                             r["c_calls_per_s"] >= goal["calls_per_s"]))
        else:
            rows.append(_row(f"{name}: C function", f"not measured: {r['c_skipped']}"))
        rows.append(_row(f"{name}: NumPy float32 forward", f"{r['numpy_us_per_call']:.1f} us"))
    return rows


def _model_free_rows(m: dict[str, Any]) -> list[_Row]:
    """PPO's collection through the adapter beside DummyVecEnv per robot count, its whole
    learn, SAC's learn."""
    goal = m["targets"]["ppo_collect_ratio"]
    rows = [_row(f"PPO rollout collection, {r['n_envs']} robots, SB3 adapter",
                 f"{r['collect_steps_per_s']:,.0f} env steps/s",
                 f"{r['reference_collect_steps_per_s']:,.0f} (DummyVecEnv)",
                 f"{r['collect_ratio']:.1f}x", f">= {goal:g}x", r["collect_ratio"] >= goal)
            for r in m["collect"]]
    le = m["learn"]
    rows.append(_row(f"PPO learn (with updates), {le['n_envs']} robots, SB3 adapter",
                     f"{le['learn_steps_per_s']:,.0f} env steps/s",
                     f"{le['reference_learn_steps_per_s']:,.0f} (DummyVecEnv)",
                     f"{le['learn_ratio']:.1f}x"))
    rows.append(_row("SAC learn, 1 robot, SB3 adapter",
                     f"{m['sac_steps_per_s']:,.0f} env steps/s"))
    return rows


_SECTIONS: tuple[tuple[str, Callable[[dict[str, Any]], list[_Row]]], ...] = (
    ("sim", _sim_rows), ("gemm", _gemm_rows), ("planning", _planning_rows),
    ("mppi", _mppi_rows), ("train", _train_rows), ("e2e", _e2e_rows),
    ("contention", _contention_rows), ("robots", _robots_rows), ("distill", _distill_rows),
    ("model_free", _model_free_rows),
)
"""The table's sections in print order: a ``collect()`` key and the rows it gives."""


def table_rows(res: dict[str, Any]) -> list[_Row]:
    """The rows of the benchmark table for a ``collect()`` result (one per figure), in
    :data:`COLUMNS` order."""
    rows: list[_Row] = []
    for key, section in _SECTIONS:
        if key in res:
            rows += section(res[key])
    return rows


def run(args: argparse.Namespace) -> int:
    res = collect(args)
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"ionocraft benchmarks: {title(res)}")
    for col in COLUMNS:
        t.add_column(col, justify="right")
    for row in table_rows(res):
        t.add_row(*row)
    Console(width=160).print(t)
    return 0
