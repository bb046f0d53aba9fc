"""How far two kernel paths (or precisions) carry the same MBRL run apart.

Runs the same MBRL command under two environments (by default ``ATEN_CPU_CAPABILITY=avx2``
and the host's own ``avx512``, one thread each, side by side; ``--args-a`` / ``--args-b``
add options to one side, e.g. ``--planning-dtype bfloat16`` for the bf16 paired study) and
compares what they wrote:

* the models trained before the last trial: largest weight difference;
* each MPC trial's flights, robot by robot: bit-identical or not, the first control step
  whose chosen action differs, the first step whose state differs, the final yaw;
* the trial records (steps, crash, yaw rate, largest angles): how many robots agree, and
  each trial's median yaw rate and crash rate on both sides.

    python benchmarks/kernel_divergence.py --out /tmp/div            # paper size, ~6 min
    python benchmarks/kernel_divergence.py --compare /tmp/div/a /tmp/div/b  # runs done
    python benchmarks/kernel_divergence.py --against-unit UNIT.json /tmp/div/b  # vs a result
    python benchmarks/kernel_divergence.py --env-a IONOCRAFT_GEMM_PATH=mkl \\
        --env-b IONOCRAFT_GEMM_PATH=onednn --out /tmp/gemm        # two GEMM paths

Prints a summary and writes ``divergence.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

RECORD_COLUMNS = ("steps", "crashed", "psi_end_deg", "yaw_rate_deg_s", "max_abs_theta_deg",
                  "max_abs_phi_deg")


def _models(folder: Path, trial: int) -> dict[str, np.ndarray]:
    from safetensors.numpy import load_file

    return load_file(str(folder / "models" / f"trial_{trial}.safetensors"))


def _differs(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Per row: any element differs in its bits' value (NaN equals NaN)."""
    return (~((x == y) | (np.isnan(x) & np.isnan(y)))).any(axis=1)


def _flights(a: Path, b: Path, trial: int) -> list[dict[str, object]]:
    """Robot by robot: identical flight, first step with another action or state."""
    fa = np.load(a / "flights" / f"trial_{trial}.npz")
    fb = np.load(b / "flights" / f"trial_{trial}.npz")
    robots: list[dict[str, object]] = []
    for r in range(fa["states"].shape[0]):
        n = int(min(fa["steps"][r], fb["steps"][r]))
        ca, cb = fa["actions"][r, :n], fb["actions"][r, :n]  # the forces the planner chose
        sa, sb = fa["states"][r, :n + 1], fb["states"][r, :n + 1]
        other = _differs(ca, cb)
        first_choice = int(np.argmax(other)) if other.any() else None
        moved = _differs(sa, sb)  # a stop's last state may be non-finite on both sides
        first_state = int(np.argmax(moved)) if moved.any() else None
        robots.append({"robot": r, "identical": bool(
            fa["steps"][r] == fb["steps"][r] and first_state is None),
            "first_choice_differs": first_choice, "first_state_differs": first_state,
            "steps": [int(fa["steps"][r]), int(fb["steps"][r])], "compared_steps": n,
            "psi_end_deg": [float(np.degrees(fa["states"][r, fa["steps"][r], 3])),
                            float(np.degrees(fb["states"][r, fb["steps"][r], 3]))]})
    return robots


def compare(a: Path, b: Path, trials: int = 1) -> dict[str, object]:
    """Models of the last trial, flights of trials 1..trials, and the records."""
    import pandas as pd

    ma, mb = _models(a, trials), _models(b, trials)
    weight_diff = max(float(np.abs(ma[k].astype(np.float64) - mb[k]).max()) for k in ma)
    weight_scale = max(float(np.abs(ma[k]).max()) for k in ma)
    flights = {t: _flights(a, b, t) for t in range(1, trials + 1)}
    ta = pd.read_csv(a / "trials.csv")
    tb = pd.read_csv(b / "trials.csv")
    ta, tb = ta[ta.controller.str.startswith("mbrl")], tb[tb.controller.str.startswith("mbrl")]
    same = (ta[list(RECORD_COLUMNS)].to_numpy() == tb[list(RECORD_COLUMNS)].to_numpy()).all(1)
    per_trial = {}
    for t in sorted(set(ta.trial)):
        sel = (ta.trial == t).to_numpy()
        f = flights.get(int(t), [])
        differs = [x["first_choice_differs"] for x in f
                   if x["first_choice_differs"] is not None]
        per_trial[int(t)] = {
            "records_identical": int(same[sel].sum()), "robots": int(sel.sum()),
            "flights_identical": sum(bool(x["identical"]) for x in f),
            "control_steps_compared": sum(int(x["compared_steps"]) for x in f),  # type: ignore
            "first_step_with_another_action": sorted(differs),
            "median_yaw_rate_deg_s": [float(ta.yaw_rate_deg_s[sel].median()),
                                      float(tb.yaw_rate_deg_s[sel].median())],
            "crash_rate": [float(ta.crashed[sel].mean()), float(tb.crashed[sel].mean())]}
    return {"trials": trials, "last_model_weight_max_abs_diff": weight_diff,
            "last_model_weight_max_abs": weight_scale, "records": per_trial,
            "per_robot": {t: f for t, f in flights.items()}}


def against_unit(unit: Path, folder: Path) -> dict[str, object]:
    """A run folder's (or another unit file's) trial records against a committed result
    unit's (``docs/results/.../units/*.json``: computed on another machine, perhaps by an
    older version): per trial,
    the robots whose records agree to the bit, and both sides' median yaw rate and crash
    rate."""
    import pandas as pd

    theirs = pd.DataFrame(json.loads(unit.read_text())["result"]["trials"])
    ours = (pd.DataFrame(json.loads(folder.read_text())["result"]["trials"])
            if folder.suffix == ".json" else pd.read_csv(folder / "trials.csv"))
    cols = [c for c in RECORD_COLUMNS if c != "yaw_rate_deg_s"]  # derived: numpy's last bit
    out = {}
    for t in sorted(set(ours.trial)):
        a = theirs[theirs.trial == t].sort_values("robot")
        b = ours[ours.trial == t].sort_values("robot")
        same = (a[cols].to_numpy(float) == b[cols].to_numpy(float)).all(1)
        out[int(t)] = {"records_identical": int(same.sum()), "robots": len(b),
                       "differing_robots": [int(r) for r in b.robot[~same]],
                       "median_yaw_rate_deg_s": [float(a.yaw_rate_deg_s.median()),
                                                 float(b.yaw_rate_deg_s.median())],
                       "crash_rate": [float(a.crashed.mean()), float(b.crashed.mean())]}
    return {"unit": str(unit), "folder": str(folder), "records": out}


def paired_replay(folder: Path, trial: int = 1, dtype: str = "bfloat16",
                  gemm: str | None = None) -> dict[str, object]:
    """Replay side a's recorded trial-``trial`` flights step by step: at every control step,
    the robots still flying plan from the recorded (noisy) states twice, with the saved model
    as the run planned (float32, the run's GEMM path) and as the variant (``dtype``, GEMM path
    ``gemm`` or the same), each planner with the flight's own seeded streams (so both draw
    the same candidates). The first replay must give the recorded forces (checked); the
    fraction of steps where the variant picks another candidate is the paired measure. The
    replay runs in this process, with its environment, not side a's ``--env-a``: run the
    script with side a's kernel variables set (the mismatch count shows when they differ)."""
    import pandas as pd
    import torch

    from ionocraft.mbrl import MBRLConfig
    from ionocraft.mbrl.controllers import make_planner
    from ionocraft.mbrl.streams import ACTION_STREAM
    from ionocraft.models.io import load_dynamics
    from ionocraft.seeding import torch_generator

    config = MBRLConfig.from_dict(json.loads((folder / "config.json").read_text())["mbrl"])
    fl = np.load(folder / "flights" / f"trial_{trial}.npz")
    rec = pd.read_csv(folder / "trials.csv")
    rec = rec[rec.trial == trial].sort_values("robot")
    attempts = rec.reflown.to_numpy(int)
    steps = fl["steps"]
    info = json.loads((folder / "run_info.json").read_text())
    run_path = info.get("gemm_path")
    planners = {}
    for name, path in (("float32", run_path), ("variant", gemm or run_path)):
        dyn = load_dynamics(folder / "models" / f"trial_{trial}")
        dyn.dtype = getattr(torch, "float32" if name == "float32" else dtype)
        dyn.gemm_path = path
        gens = [torch_generator(config.seed, r, trial, ACTION_STREAM, int(a))
                for r, a in enumerate(attempts)]
        planners[name] = make_planner(config, dyn, gens)
        planners[name].reset()
    n_steps, differ, mismatch = 0, 0, 0
    with torch.inference_mode():
        for t in range(int(steps.max())):
            alive = np.flatnonzero(steps > t)
            x = fl["states"][alive, t]
            u32 = np.asarray(planners["float32"].plan(x, alive))
            ulow = np.asarray(planners["variant"].plan(x, alive))
            mismatch += int(_differs(u32, fl["actions"][alive, t]).sum())
            differ += int(_differs(u32, ulow).sum())
            n_steps += len(alive)
    return {"trial": trial, "run_gemm_path": run_path,
            "variant": {"dtype": dtype, "gemm_path": gemm or run_path}, "robot_steps": n_steps,
            "steps_with_another_action": differ, "fraction": differ / max(1, n_steps),
            "float32_replay_mismatches": mismatch}


def _run(env_pairs: list[str], extra: str, out: Path,
         args: argparse.Namespace) -> subprocess.Popen[bytes]:
    import shlex

    env = {**os.environ, **dict(p.split("=", 1) for p in env_pairs)}
    cmd = [sys.executable, "-m", "ionocraft", "--threads", "1", "-q", "mbrl",
           "--preset", args.preset, "--condition", "nominal", "--robots", str(args.robots),
           "--trials", str(args.trials), "--steps", str(args.steps), "--profile", "published",
           "--seed", str(args.seed), "--references", "", "--keep-models", "all",
           "--out", str(out), *shlex.split(extra)]
    return subprocess.Popen(cmd, env=env)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("divergence"))
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    ap.add_argument("--replay", metavar="DTYPE[,GEMM]", default=None,
                    help="also replay side a's trial-1 flights as run and as this variant, "
                         "e.g. bfloat16 or float32,mkl (see paired_replay); on by default "
                         "(bfloat16) when side b plans in bfloat16")
    ap.add_argument("--against-unit", nargs=2, type=Path, metavar=("UNIT_JSON", "FOLDER"),
                    help="a committed result unit against a run folder of the same settings")
    ap.add_argument("--env-a", nargs="*", default=["ATEN_CPU_CAPABILITY=avx2"])
    ap.add_argument("--env-b", nargs="*", default=["ATEN_CPU_CAPABILITY=avx512"])
    ap.add_argument("--args-a", default="", help="extra ionocraft mbrl options, side a")
    ap.add_argument("--args-b", default="", help="extra ionocraft mbrl options, side b")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--robots", type=int, default=25)
    ap.add_argument("--trials", type=int, default=1)
    ap.add_argument("--steps", type=int, default=1000)
    args = ap.parse_args(argv)
    if args.against_unit:
        res = against_unit(*args.against_unit)
        for t, r in res["records"].items():  # type: ignore[attr-defined]
            print(f"trial {t}: records identical {r['records_identical']}/{r['robots']} "
                  f"(differ: {r['differing_robots'] or 'none'}), median yaw rate "
                  f"{r['median_yaw_rate_deg_s'][0]:.2f} vs {r['median_yaw_rate_deg_s'][1]:.2f}"
                  f" deg/s, crash rate {r['crash_rate'][0]:.2f} vs {r['crash_rate'][1]:.2f}")
        print(json.dumps(res))
        return 0
    if args.compare:
        a, b = args.compare
    else:
        a, b = args.out / "a", args.out / "b"
        procs = [_run(args.env_a, args.args_a, a, args), _run(args.env_b, args.args_b, b, args)]
        if any(p.wait() != 0 for p in procs):
            print("a run failed", file=sys.stderr)
            return 1
    res = {"a": {"folder": str(a), "env": args.env_a, "args": args.args_a},
           "b": {"folder": str(b), "env": args.env_b, "args": args.args_b},
           "settings": {"preset": args.preset, "robots": args.robots, "steps": args.steps,
                        "seed": args.seed, "condition": "nominal", "profile": "published"}}
    from ionocraft.runtime.machine import describe

    res["machine"] = describe()
    res["run_info"] = {side: json.loads((f / "run_info.json").read_text())
                       for side, f in (("a", a), ("b", b))}
    res.update(compare(a, b, args.trials))
    replay = args.replay or ("bfloat16" if "bfloat16" in args.args_b else None)
    if replay:
        dtype, _, gemm = replay.partition(",")
        res["paired_replay"] = paired_replay(a, 1, dtype, gemm or None)
        pr = res["paired_replay"]
        print(f"paired replay of trial 1 (side a's flights): {replay} chose another action in "
              f"{pr['steps_with_another_action']} of {pr['robot_steps']} robot-steps "
              f"({100 * pr['fraction']:.1f} %); float32 replay mismatches: "
              f"{pr['float32_replay_mismatches']}")
    (args.out if not args.compare else a.parent).mkdir(parents=True, exist_ok=True)
    target = (args.out if not args.compare else a.parent) / "divergence.json"
    target.write_text(json.dumps(res, indent=2))
    print(f"models trained after trial {args.trials - 1}: largest weight difference "
          f"{res['last_model_weight_max_abs_diff']:.3g} (largest weight "
          f"{res['last_model_weight_max_abs']:.3g})")
    for t, r in res["records"].items():
        print(f"trial {t}: records identical {r['records_identical']}/{r['robots']}, flights "
              f"identical {r['flights_identical']} ({r['control_steps_compared']} control steps "
              f"compared; first step with another action: "
              f"{r['first_step_with_another_action'] or 'none'}), median yaw rate "
              f"{r['median_yaw_rate_deg_s'][0]:.2f} vs {r['median_yaw_rate_deg_s'][1]:.2f} "
              f"deg/s, crash rate {r['crash_rate'][0]:.2f} vs {r['crash_rate'][1]:.2f}")
    print(f"written: {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
