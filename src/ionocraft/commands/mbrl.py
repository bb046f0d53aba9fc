"""``ionocraft mbrl``: model-based RL trials on many robots, with reference runs and figures.

Example (the paper's learning curve, one condition)::

    ionocraft mbrl --preset paper --condition nominal --robots 25 --trials 10 \\
        --planner random --reward sliding --seed 0 --out results/mbrl/nominal

Writes trials.csv, references.csv, summary.csv, config.json, flights/ and models/ into
``--out`` (see :mod:`ionocraft.runs`) and draws the figures from those files.
``--replot DIR [DIR ...]`` redraws figures from finished runs without running anything, and
with several folders also compares them (a table and ``figures/mbrl_comparison.png``).
An interrupted run continues where it stopped when the same command is given again (the
folder's config.json must match, and its files must be complete: a table that lost rows or
a missing flights file is an error naming the file). ``--restart`` discards what an earlier
run wrote instead -- only the files a run writes, after checking that the folder's
config.json is a whole run configuration; other files in the folder are kept. One process
at a time writes a folder: a second one is refused, naming the first.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("mbrl", help="model-based RL trials (probabilistic models + sampling MPC)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--preset", default="paper", help="parameter preset (default: paper)")
    p.add_argument("--condition", default="nominal", choices=["nominal", "variation", "attitude"])
    p.add_argument("--robots", type=int, default=25, help="robots (agents) R (default 25)")
    p.add_argument("--trials", type=int, default=10, help="MPC trials after trial 0 (default 10)")
    p.add_argument("--steps", type=int, default=1000, help="control steps per trial (1000)")
    p.add_argument("--planner", default="random", choices=["random", "constrained", "cem",
                                                          "mppi", "pattern"],
                   help="default: random; pattern: the yaw-limit pattern at every phase and "
                        "amplitude (--planner-option window_deg=20, collective=\"hover\")")
    from ionocraft.models.train import PROFILES
    from ionocraft.rewards import REWARDS, get_reward

    def reward_name(text: str) -> str:
        try:
            get_reward(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    p.add_argument("--reward", default="sliding_sq", type=reward_name, metavar="NAME[@DEG]",
                   help=f"planning reward, one of {', '.join(sorted(REWARDS))} (default "
                        "sliding_sq: the published code's psi^2 inside 10 deg; sliding: the "
                        "text's |psi|; progress: signed yaw with the window as a barrier); "
                        "a window reward takes its window as NAME@DEG, e.g. progress@20")
    p.add_argument("--profile", default="published", choices=sorted(PROFILES),
                   help="model/training profile (default published: 6 attitude states in and "
                        "out, the published training; full_state: 12-state MLP)")
    p.add_argument("--refly-jump-deg", type=float, default=None,
                   help="re-fly a flight with a one-step Euler-angle jump above this (deg; "
                        "0 = off; default: 5 for the paper preset, the published rule, off "
                        "otherwise)")
    p.add_argument("--candidates", type=int, default=None,
                   help="N candidates per iteration (default 500; cem 100; constrained 500, "
                        "0 = all P^H)")
    p.add_argument("--horizon", type=int, default=5)
    p.add_argument("--iterations", type=int, default=None, help="CEM / MPPI iterations")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra planner argument, e.g. n_elites=10 (repeatable; JSON values)")
    p.add_argument("--ensemble", type=int, default=None,
                   help="ensemble members per robot (profile's: 1)")
    p.add_argument("--propagation", default=None, choices=["mean", "random", "fixed"],
                   help="ensemble propagation (profile's: mean)")
    p.add_argument("--inputs", default=None, choices=["all", "attitude", "published"],
                   help="model inputs (profile's): all 12 states, theta/phi/omega, or "
                        "psi/theta/phi/omega (published)")
    p.add_argument("--hidden", type=int, default=None, help="hidden width (profile's: 250)")
    p.add_argument("--layers", type=int, default=None, help="hidden layers (profile's: 3)")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (profile's: 17)")
    p.add_argument("--oracle", action="store_true",
                   help="plan with the true simulator instead of a learned model")
    p.add_argument("--angles", default=None, choices=["learned", "kinematic"],
                   help="Euler-angle change: learned (paper, black box) or integrated from the "
                        "predicted body rates (grey box)")
    p.add_argument("--references", default="hover,level,random,lie_bracket,oracle",
                   help="comma-separated reference runs ('' for none)")
    p.add_argument("--keep-models", default="last", choices=["all", "last", "none"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--noise-std", type=float, default=None, metavar="SIGMA",
                   help="state noise per control step (default: the preset's; 0 = none)")
    p.add_argument("--device", default="cpu", help="cpu or cuda[:n] (planning)")
    p.add_argument("--memory-limit-gb", type=float, default=None,
                   help="refuse a run whose memory estimate exceeds this (GiB; 0 = no "
                        "check; default: IONOCRAFT_MEMORY_LIMIT_GB, else this machine's "
                        "memory)")
    p.add_argument("--out", default="results/mbrl", help="output folder")
    p.add_argument("--restart", action="store_true",
                   help="start over instead of resuming the run already in --out")
    p.add_argument("--replot", nargs="+", metavar="DIR", default=None,
                   help="only redraw the figures of finished runs (first DIR gets them)")
    p.set_defaults(func=run)


def _options(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--planner-option must be KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _print_digests(console: Any, dirs: list[Path]) -> None:
    """One line per run folder: last / best median, crashes, crash-free-from trial."""
    from rich.table import Table

    from ionocraft.analysis.mbrl_runs import run_digest
    from ionocraft.runs import RunLayout, read_csv

    table = Table(title="runs (MPC trials; yaw rate deg/s)", show_edge=False)
    for col in ("run", "trials", "last median", "best median (trial)", "max",
                "last crashed", "crash-free from", "crashed, >= 20 s data"):
        table.add_column(col, justify="right")
    for d in dirs:
        trials = RunLayout(d).trials
        if not trials.is_file():
            table.add_row(d.name, f"no {trials.name}", *[""] * 6)
            continue
        g = run_digest(read_csv(trials))
        if not g.get("trials"):
            table.add_row(d.name, "0", *[""] * 6)
            continue
        table.add_row(d.name, str(g["trials"]), f"{g['final_median']:.1f}",
                      f"{g['best_median']:.1f} ({g['best_trial']})", f"{g['max']:.1f}",
                      f"{g['final_crash_rate']:.0%}",
                      "never" if g["crash_free_from"] is None else str(g["crash_free_from"]),
                      "n/a" if g["trained_flights"] == 0 else f"{g['trained_crash_rate']:.0%}")
    console.print(table)


def build_config(args: argparse.Namespace) -> Any:
    import dataclasses

    from ionocraft.mbrl import MBRLConfig, PlannerConfig
    from ionocraft.models import get_profile

    opts = _options(args.planner_option)
    if args.iterations is not None:
        if args.planner not in ("cem", "mppi"):
            raise ValueError("--iterations applies to cem and mppi only")
        opts["iterations"] = args.iterations
    planner = PlannerConfig(args.planner, args.horizon, args.candidates, opts)
    model, train = get_profile(args.profile)
    given = {k: getattr(args, k) for k in ("hidden", "layers", "ensemble", "inputs",
                                            "propagation", "angles")
             if getattr(args, k) is not None}
    model = dataclasses.replace(model, **given)
    if args.epochs is not None:
        train = dataclasses.replace(train, epochs=args.epochs)
    return MBRLConfig(preset=args.preset, condition=args.condition, n_robots=args.robots,
                      n_trials=args.trials, max_steps=args.steps, reward=args.reward,
                      planner=planner, profile=args.profile, model=model, train=train,
                      oracle=args.oracle, seed=args.seed, device=args.device,
                      refly_jump_deg=args.refly_jump_deg, noise_std=args.noise_std)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from ionocraft.report.mbrl_plots import plot_run
    from ionocraft.runs import RunLayout
    from ionocraft.runtime.files import FolderLock, check_output_dir, import_kernels

    import_kernels()  # a kernel cache path that is a file: a clear error, not a traceback
    console = Console()
    if args.replot:
        dirs = [Path(d) for d in args.replot]
        for d in dirs:
            if not d.is_dir():
                raise FileNotFoundError(f"--replot: {d or '(empty path)'} is not a folder")
        fig_dir = RunLayout(dirs[0]).figures_dir
        check_output_dir(fig_dir, "--replot figures folder")
        figs = plot_run(dirs, fig_dir)
        if len(dirs) > 1:
            from ionocraft.report.mbrl_plots import plot_run_comparison

            figs.append(plot_run_comparison({d.name: d for d in dirs},
                                            fig_dir / "mbrl_comparison.png"))
        _print_digests(console, dirs)
        for f in figs:
            console.print(f"figure: {f}")
        return 0
    from ionocraft.experiments.mbrl import run_experiment

    config = build_config(args)
    refs = [r for r in args.references.split(",") if r]
    out = check_output_dir(args.out, "--out", create=False)
    config.check_runnable(args.memory_limit_gb)
    console.print(f"[bold]ionocraft mbrl[/bold]: {config.condition}, R = {config.n_robots}, "
                  f"{config.n_trials} trials, planner {config.planner.name}, reward "
                  f"{config.reward}, seed {config.seed} -> {out}")

    def progress(event: str, info: dict[str, Any]) -> None:
        if event == "reference":
            for s in info["summary"]:
                console.print(f"reference {s['controller']:>22s}: median yaw rate "
                              f"{s['median']:6.2f} deg/s, max {s['max']:6.2f}, crash rate "
                              f"{s['crash_rate']:.0%}")
            return
        table = Table(title=f"trial {info['trial']}", show_edge=False)
        for col in ("controller", "median deg/s", "p95", "max", "published median",
                    "crashes", "flight s", "model data s", "train s"):
            table.add_column(col, justify="right")
        for s in info["summary"]:
            table.add_row(s["controller"], f"{s['median']:.2f}", f"{s['p95']:.2f}",
                          f"{s['max']:.2f}", f"{s['published_median']:.2f}",
                          f"{s['crash_rate']:.0%}", f"{s['mean_flight_time_s']:.2f}",
                          f"{s['model_data_s_median']:.1f}", f"{info['train_s']:.1f}")
        console.print(table)

    from ionocraft.mbrl import REFERENCES

    unknown = sorted(set(refs) - set(REFERENCES))
    if unknown:  # checked before --restart deletes anything
        raise ValueError(f"unknown reference(s) {unknown}; choose from {list(REFERENCES)}")
    from ionocraft.runs import InconsistentRun, discard_run, is_run

    def restart_error(exc: InconsistentRun) -> InconsistentRun:
        return InconsistentRun(f"--restart: {exc}")

    if args.restart:
        try:  # before anything is created or deleted
            discard_run(out, dry_run=True)
        except InconsistentRun as exc:
            raise restart_error(exc) from None
    with FolderLock(out, "run folder"):
        if args.restart:
            gone = discard_run(out)
            if gone:
                console.print(f"--restart: deleted {len(gone)} files of the earlier run")
        elif is_run(out):
            console.print(f"resuming the run in {out} (--restart to start over)")
        run_experiment(config, out, references=refs, keep_models=args.keep_models,
                       progress=progress, resume=not args.restart,
                       memory_limit_gb=args.memory_limit_gb)
        figs = plot_run([out], RunLayout(out).figures_dir)
    for f in figs:
        console.print(f"figure: {f}")
    return 0
