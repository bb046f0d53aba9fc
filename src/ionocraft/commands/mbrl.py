"""``ionocraft mbrl``: model-based RL trials on many robots, with reference runs and figures.

Example (the paper's learning curve, one condition)::

    ionocraft mbrl --preset paper --condition nominal --robots 25 --trials 10 \\
        --planner random --reward sliding --seed 0 --out results/mbrl/nominal

Writes trials.csv, references.csv, summary.csv, config.json, flights/ and models/ into
``--out`` (see :mod:`ionocraft.runs`) and draws the figures from those files.
The robot is the preset with the ``robot`` table's overrides (``--set robot.mass_kg=6e-5``,
``--set robot.inertia_set=imu_5mm_x_error``; see :func:`ionocraft.params.robot_params`).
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
import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

# Sugar flags: flag -> (the config key it sets, type, help). Their defaults and choices are
# read from the configuration's dataclasses and registries (:func:`_default`, :func:`_choices`),
# so the CLI cannot drift from Python; any other key is settable with --set KEY=VALUE.
_FLAGS: tuple[tuple[str, str, Any, str], ...] = (
    ("--preset", "preset", str, "parameter preset"),
    ("--condition", "condition", str, "nominal: nominal inertia, start at rest; variation: "
     "I_xx, I_yy x U(0.85, 1.15) per robot and random initial roll/pitch; attitude: random "
     "initial roll/pitch"),
    ("--robots", "n_robots", int, "robots (agents) R"),
    ("--trials", "n_trials", int, "MPC trials after the random trial 0"),
    ("--steps", "max_steps", int, "control steps per trial (1000 = 10 s)"),
    ("--planner", "planner.name", str, "sampling planner; pattern: the yaw-limit pattern at "
     "every phase and amplitude (--planner-option window_deg=20, collective=\"hover\")"),
    ("--horizon", "planner.horizon", int, "planning horizon H (control steps)"),
    ("--candidates", "planner.n_candidates", int, "N candidates per iteration (unset: "
     "the planner's: {candidates}; constrained: 0 = all P^H)"),
    ("--iterations", "planner.options.iterations", int, "CEM / MPPI iterations"),
    ("--profile", "profile", str, "model/training profile (published: 6 attitude states in "
     "and out, the published training; full_state: 12-state MLP)"),
    ("--refly-jump-deg", "refly_jump_deg", float, "re-fly a flight with a one-step "
     "Euler-angle jump above this (deg; 0 = off; unset: 5 for the paper preset, the published "
     "rule, off otherwise)"),
    ("--ensemble", "model.ensemble", int, "ensemble members per robot"),
    ("--propagation", "model.propagation", str, "ensemble propagation"),
    ("--inputs", "model.inputs", str, "model inputs: all 12 states, theta/phi/omega "
     "(attitude), or psi/theta/phi/omega (published)"),
    ("--hidden", "model.hidden", int, "hidden width"),
    ("--layers", "model.layers", int, "hidden layers"),
    ("--epochs", "train.epochs", int, "training epochs"),
    ("--angles", "model.angles", str, "Euler-angle change: learned (paper, black box) or "
     "integrated from the predicted body rates (kinematic: grey box)"),
    ("--seed", "seed", int, "root of every random stream"),
    ("--noise-std", "noise_std", float, "state noise per control step (unset: the preset's; "
     "0 = none)"),
    ("--device", "device", str, "cpu or cuda[:n] (planning)"),
    ("--planning-dtype", "planning_dtype", str, "precision of the model in planning: float32, "
     "or bfloat16 (reduced; see docs/reproducibility.md)"),
)


def _dest(key: str) -> str:
    return "cfg__" + key.replace(".", "__")


def _choices(key: str) -> list[str] | None:
    """The registry a key's value must come from (the same the config checks against)."""
    from ionocraft.mbrl import CONDITIONS, PLANNER_NAMES
    from ionocraft.mbrl.config import PLANNING_DTYPES
    from ionocraft.models.data import INPUT_SETS
    from ionocraft.models.dynamics import ANGLE_MODES, PROPAGATIONS
    from ionocraft.models.train import PROFILES
    from ionocraft.params import PRESETS

    return {"preset": sorted(PRESETS), "condition": list(CONDITIONS),
            "planner.name": list(PLANNER_NAMES), "profile": sorted(PROFILES),
            "model.propagation": list(PROPAGATIONS), "model.inputs": list(INPUT_SETS),
            "model.angles": list(ANGLE_MODES), "planning_dtype": list(PLANNING_DTYPES)}.get(key)


@functools.lru_cache(maxsize=1)
def _default_config() -> Any:
    from ionocraft.mbrl import MBRLConfig

    return MBRLConfig()


def _default(key: str) -> Any:
    """A key's default as its dataclass declares it (model and train: the default
    profile's); None where it has none or derives it when the config is made (then the
    flag's help says how)."""
    import dataclasses

    from ionocraft.mbrl import MBRLConfig

    head, _, rest = key.partition(".")
    if head in ("model", "train"):
        return getattr(getattr(_default_config(), head), rest)
    cls: Any = MBRLConfig
    for part in key.split("."):
        found = {f.name: f for f in dataclasses.fields(cls)}.get(part) if cls else None
        if found is None:
            return None
        if found.default is not dataclasses.MISSING:
            value: Any = found.default
        else:
            value = found.default_factory()  # type: ignore[misc,operator]
        cls = type(value) if dataclasses.is_dataclass(value) else None
    return value


NAME = "mbrl"
HELP = "model-based RL trials (probabilistic models + sampling MPC)"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP,
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    from ionocraft.mbrl import DEFAULT_CANDIDATES
    from ionocraft.rewards import REWARDS, get_reward

    candidates = ", ".join(f"{k} {v}" for k, v in DEFAULT_CANDIDATES.items())
    for flag, key, kind, text in _FLAGS:
        text = text.replace("{candidates}", candidates)
        default = _default(key)
        shown = "" if default is None else f"; default: {default}"
        if default is not None and key.split(".")[0] in ("model", "train"):
            shown = f"; default: the --profile's, {_default('profile')}: {default}"
        p.add_argument(flag, dest=_dest(key), type=kind, default=None, choices=_choices(key),
                       metavar={int: "N", float: "X"}.get(kind, "NAME") if _choices(key) is None
                       else None, help=f"{text} (sets {key}{shown})")

    def reward_name(text: str) -> str:
        try:
            get_reward(text)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    p.add_argument("--reward", dest=_dest("reward"), default=None, type=reward_name,
                   metavar="NAME[@DEG]",
                   help=f"planning reward, one of {', '.join(sorted(REWARDS))} (sets reward; "
                        f"default: {_default('reward')}, the published code's psi^2 inside "
                        "10 deg; sliding: the text's |psi|; progress: signed yaw with the "
                        "window as a barrier); a window reward takes its window as NAME@DEG, "
                        "e.g. progress@20")
    p.add_argument("--heading", dest=_dest("heading"), default=None, metavar="SPEC",
                   help="fly a commanded heading instead of the yaw task (sets heading; with "
                        "--reward heading@DEG): step:90, staircase:45/2, ramp:19.6 (deg/s), "
                        "sine:30/4, hold; @T0 delays it (ionocraft.heading)")
    p.add_argument("--oracle", dest=_dest("oracle"), action="store_const", const=True,
                   default=None, help="plan with the true simulator instead of a learned "
                                      "model (sets oracle)")
    p.add_argument("--planner-option", action="append", default=[], metavar="KEY=VALUE",
                   help="extra planner argument, e.g. n_elites=10 (sets planner.options.KEY; "
                        "repeatable; JSON values)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="set",
                   help="any configuration key, dotted, e.g. --set planner.name=cem --set "
                        "train.lr=1e-3 --set planner.force_range_N=[0,5e-4] (repeatable; "
                        "JSON values, else a string; applied after the flags above, a table "
                        "merged into them); the robot flown: --set robot.KEY=VALUE, any "
                        "parameter of the preset, e.g. --set robot.inertia_set=imu_5mm_x_error "
                        "--set robot.beta_spread=0.1; "
                        "--print-config lists the keys")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective configuration (JSON, every key) and exit")
    p.add_argument("--references", default="hover,level,random,lie_bracket,oracle",
                   help="comma-separated reference runs ('' for none; default: %(default)s)")
    p.add_argument("--keep-models", default="last", choices=["all", "last", "none"],
                   help="trained weights to keep (default: %(default)s)")
    p.add_argument("--memory-limit-gb", type=float, default=None,
                   help="refuse a run whose memory estimate exceeds this (GiB; 0 = no "
                        "check; default: IONOCRAFT_MEMORY_LIMIT_GB, else this machine's "
                        "memory)")
    p.add_argument("--robot-workers", type=int, default=None, metavar="N",
                   help="processes that share each trial's robots, so the run uses N cores "
                        "(each its share of --threads; same results; default: "
                        "IONOCRAFT_ROBOT_WORKERS, else 1)")
    p.add_argument("--out", default="results/mbrl", help="output folder (default: %(default)s)")
    p.add_argument("--restart", action="store_true",
                   help="start over instead of resuming the run already in --out")
    p.add_argument("--replot", nargs="+", metavar="DIR", default=None,
                   help="only redraw the figures of finished runs (first DIR gets them)")
    p.set_defaults(func=run)


def _key_values(items: list[str], flag: str) -> list[tuple[str, Any]]:
    """``KEY=VALUE`` items as (key, value), the value parsed as JSON where it is JSON."""
    out = []
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ValueError(f"{flag} must be KEY=VALUE, got {item!r}")
        try:
            out.append((key, json.loads(value)))
        except json.JSONDecodeError:
            out.append((key, value))
    return out


def _put(tree: dict[str, Any], key: str, value: Any) -> None:
    """Set dotted ``key`` in the nested dict ``tree``; a table value is merged into what the
    flags already set there (``--set 'model={"layers": 2}'`` keeps ``--hidden``)."""
    from ionocraft.runtime.config import deep_merge

    *path, last = key.split(".")
    node = tree
    for i, part in enumerate(path):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ValueError(f"--set {key}: {'.'.join(path[:i + 1])} is not a table")
        node = child
    if isinstance(value, dict) and isinstance(node.get(last), dict):
        value = deep_merge(node[last], value)
    node[last] = value


def _print_digests(console: Any, dirs: list[Path]) -> None:
    """One line per run folder: last / best median, crashes, crash-free-from trial."""
    from rich.table import Table

    from ionocraft.runs import RunLayout, read_csv
    from ionocraft.runs.analyses import run_digest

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
    """The run's :class:`~ionocraft.mbrl.MBRLConfig` from ``--planner-option``, the flags and
    ``--set`` (later ones win: ``--iterations`` over ``--planner-option iterations=``, ``--set``
    over both), through :meth:`MBRLConfig.from_dict` -- the typed loader that config files
    use: an unknown key, a wrong type or a bad value is a ``ConfigError`` naming the key.
    Keys nobody set keep the dataclass defaults."""
    from ionocraft.mbrl import MBRLConfig

    tree: dict[str, Any] = {}
    for key, value in _key_values(args.planner_option, "--planner-option"):
        _put(tree, f"planner.options.{key}", value)
    for name, value in vars(args).items():
        if name.startswith("cfg__") and value is not None:
            _put(tree, name[len("cfg__"):].replace("__", "."), value)
    for key, value in _key_values(args.set, "--set"):
        _put(tree, key, value)
    return MBRLConfig.from_dict(tree)


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from ionocraft import sim
    from ionocraft.report.mbrl_plots import plot_run
    from ionocraft.runs import RunLayout

    sim.kernels()  # compiled (or loaded) before the run starts, announced once
    console = Console()
    if args.replot:
        return _replot([Path(d) for d in args.replot], console)
    from ionocraft.experiments.mbrl import run_experiment

    config = build_config(args)
    if args.print_config:
        print(json.dumps(config.to_dict(), indent=2))
        return 0
    refs = [r for r in args.references.split(",") if r]
    from ionocraft.runtime.resources import Resources

    resources = Resources.resolve(getattr(args, "threads", None), args.robot_workers,
                                  args.memory_limit_gb)
    console.print(f"[bold]ionocraft mbrl[/bold]: {config.condition}, R = {config.n_robots}, "
                  f"{config.n_trials} trials, planner {config.planner.name}, reward "
                  f"{config.reward}, seed {config.seed} -> {args.out}")
    out = run_experiment(config, args.out, references=refs, keep_models=args.keep_models,
                         progress=_progress_printer(console), resume=not args.restart,
                         restart=args.restart, resources=resources)
    figs = plot_run([out], RunLayout(out).figures_dir)
    for f in figs:
        console.print(f"figure: {f}")
    return 0


def _replot(dirs: list[Path], console: Any) -> int:
    """``--replot``: redraw the figures of finished runs (a comparison too for several) into
    the first run's figures folder, without flying anything."""
    from ionocraft.report.mbrl_plots import plot_run
    from ionocraft.runs import RunLayout, is_run
    from ionocraft.runtime.folders import check_output_dir

    for d in dirs:
        if not d.is_dir():
            raise FileNotFoundError(f"--replot: {d or '(empty path)'} is not a folder")
        if not is_run(d):
            raise FileNotFoundError(f"--replot: {d} holds no MBRL run (no config.json); "
                                    "give a folder that `ionocraft mbrl --out` wrote")
        trials = RunLayout(d).trials
        if not trials.is_file() or len(trials.read_bytes().strip().splitlines()) < 2:
            raise ValueError(f"--replot: {d} holds no finished trial yet ({trials.name} "
                             "has no rows): nothing to plot")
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


def _progress_printer(console: Any) -> Callable[[str, dict[str, Any]], None]:
    """The experiment's ``progress`` callback: one console line per restart, resume and
    reference summary, and a table per finished trial."""

    def progress(event: str, info: dict[str, Any]) -> None:
        if event == "restart":  # under the folder's lock, before the run starts
            if info["deleted"]:
                console.print(f"--restart: deleted {info['deleted']} files of the earlier run")
            return
        if event == "resume":  # after the folder's configuration and files were checked
            console.print(f"resuming the run in {info['out']} ({info['trials_done']} trial(s) "
                          "done; --restart to start over)")
            return
        if event == "reference":
            console.print(reference_line(info["summary"]))
            if "heading" in info:
                console.print(f"  {info['heading']}")
            return
        console.print(_trial_table(info))
        if "heading" in info:       # a heading run: its own measures, not only yaw rates
            console.print(f"  {info['heading']}")

    return progress


def reference_line(summary: list[dict[str, Any]]) -> str:
    """One labelled line for a reference's flights over its trials (issue 31: once, not once
    per trial): the median of the trials' median yaw rates and their range, the largest
    rate, the crash rate over all flights."""
    import numpy as np

    med = np.array([s["median"] for s in summary])
    trials = sorted(int(s["trial"]) for s in summary)
    n = int(sum(s["n"] for s in summary))
    crash = sum(s["crash_rate"] * s["n"] for s in summary) / max(n, 1)
    span = f"trial {trials[0]}" if len(trials) == 1 else f"trials {trials[0]}-{trials[-1]}"
    spread = "" if len(trials) == 1 else f" (trial medians {med.min():.2f}-{med.max():.2f})"
    return (f"reference {summary[0]['controller']} ({span}, {n} flights): median yaw rate "
            f"{np.median(med):.2f} deg/s{spread}, max {max(s['max'] for s in summary):.2f}, "
            f"crash rate {crash:.0%}")


def _trial_table(info: dict[str, Any]) -> Any:
    """A finished trial's summary as a rich table, one row per controller."""
    from rich.table import Table

    table = Table(title=f"trial {info['trial']}", show_edge=False)
    for col in ("controller", "median deg/s", "p95", "max", "published median",
                "crashes", "flight s", "model data s", "train s"):
        table.add_column(col, justify="right")
    for s in info["summary"]:
        table.add_row(s["controller"], f"{s['median']:.2f}", f"{s['p95']:.2f}",
                      f"{s['max']:.2f}", f"{s['published_median']:.2f}",
                      f"{s['crash_rate']:.0%}", f"{s['mean_flight_time_s']:.2f}",
                      f"{s['model_data_s_median']:.1f}", f"{info['train_s']:.1f}")
    return table
