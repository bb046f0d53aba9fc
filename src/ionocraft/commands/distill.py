"""``ionocraft distill``: distil a controller into an onboard policy, evaluate it, export it.

    ionocraft distill --teacher tracking_L20 --condition variation --seed 0 --out DIR
    ionocraft distill --export DIR/students/dagger_2x32.policy.safetensors --out DIR/export

The first form runs one distillation: the teacher's MBRL run (resumed if interrupted, in
``DIR/teacher``), DAgger and behavioural cloning for every student size, the held-out
evaluation, then writes ``DIR/result.json`` (the rows, curves and costs of a ``reproduce``
unit), the policies (``DIR/students/*.policy.safetensors``) and, for every final float32
DAgger student and its int8 variant, the exports (``DIR/export/<name>/``: the policy file, ONNX,
and the C99 function ``ionocraft_policy`` in ``ionocraft_policy.h`` / ``.c``), printing
MACs per step, weight bytes, the exports' agreement with torch and the C function's time
per call. Teachers are the packaged ``[[distill.teachers]]`` of
``ionocraft reproduce`` (``--teacher list`` lists them); ``--set KEY=VALUE`` changes any key
of :class:`ionocraft.distill.DistillConfig` (``teacher.*`` for the teacher's MBRL keys);
``--print-config`` prints the effective configuration. The second form exports a policy
file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

NAME = "distill"
HELP = "distil a controller into a small onboard policy (DAgger), evaluate and export it"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(NAME, help=HELP, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--teacher", default="tracking_L20",
                   help="a packaged teacher (default: %(default)s; 'list' lists them)")
    p.add_argument("--condition", default="variation",
                   help="nominal | variation | attitude (default: %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--quick", action="store_true",
                   help="the reproduction's --quick sizes (a smoke test, minutes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="set",
                   help="any DistillConfig key, dotted (teacher.max_steps=500, "
                        "hidden=[[16,16]]); JSON values; repeatable")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective configuration (JSON) and exit")
    p.add_argument("--export", metavar="POLICY", default=None,
                   help="only export this policy file (.policy.safetensors) into --out")
    p.add_argument("--out", default="results/distill", help="output folder (default: "
                                                           "%(default)s)")
    p.set_defaults(func=run)


def _section(quick: bool) -> Any:
    from ionocraft.experiments.reproduce_config import load_config

    return load_config(quick=quick, beyond=True).distill


def config_for(teacher: str, condition: str, seed: int, quick: bool = False,
               sets: list[str] | None = None) -> dict[str, Any]:
    """The effective DistillConfig (a checked dict) of a packaged teacher and ``--set``s."""
    from ionocraft.commands.mbrl import _key_values, _put
    from ionocraft.distill import DistillConfig

    sec = _section(quick)
    names = [t.name for t in sec.teachers]
    if teacher not in names:
        raise ValueError(f"unknown teacher {teacher!r}; choose from {names}")
    spec = next(t for t in sec.teachers if t.name == teacher)
    tree = sec.distill_config(spec, condition, seed)
    for key, value in _key_values(sets or [], "--set"):
        _put(tree, key, value)
    return DistillConfig.from_dict(tree).to_dict()


def _export(policy_path: Path, out: Path, console: Any) -> dict[str, Any]:
    from ionocraft.distill import StudentPolicy
    from ionocraft.distill.export import export_all, format_export_report

    pol = StudentPolicy.load(policy_path)
    name = policy_path.name.removesuffix(".safetensors").removesuffix(".policy")
    reports = {}
    for variant in ([pol] if pol.quantization != "none" else [pol, pol.quantized()]):
        tag = name if variant.quantization == "none" or name.endswith("int8") else name + "_int8"
        rep = export_all(variant, out / tag, "ionocraft_policy")   # the C function's name
        console.print(format_export_report(rep))
        reports[tag] = rep
    return reports


def _table(result: dict[str, Any]) -> Any:
    """The held-out rows per controller: median yaw, crashes, largest angle, % of teacher."""
    import numpy as np
    from rich.table import Table

    rows: dict[str, list[dict[str, Any]]] = {}
    for r in result["teacher"] + result["students"]:
        rows.setdefault(r["controller"], []).append(r)
    ref = float(np.median([r["yaw_rate_deg_s"] for r in rows["teacher"]]))
    t = Table(title=f"held-out robots ({result['n_test']}), {result['preset']} "
                    f"{result['condition']} seed {result['seed']}: yaw deg/s")
    for col in ("controller", "median yaw", "published", "of teacher", "crashed",
                "largest angle deg", "MACs/step", "weight bytes"):
        t.add_column(col, justify="right")
    for name, rs in rows.items():
        yaw = float(np.median([r["yaw_rate_deg_s"] for r in rs]))
        cost = result["costs"].get(name, {})
        macs = cost.get("macs_per_step")
        t.add_row(name, f"{yaw:.1f}",
                  f"{np.median([r['published_metric_deg_s'] for r in rs]):.1f}",
                  f"{100 * yaw / ref:.0f} %" if ref > 0 else "-",
                  f"{sum(r['crashed'] for r in rs)}/{len(rs)}",
                  f"{max(r['max_angle_deg'] for r in rs):.1f}",
                  "-" if macs is None else f"{macs:,}",
                  str(cost.get("weight_bytes", "-")))
    return t


def run(args: argparse.Namespace) -> int:
    from rich.console import Console

    from ionocraft.runtime.files import atomic_write_json
    from ionocraft.runtime.folders import check_output_dir

    console = Console(markup=False, highlight=False)
    out = Path(args.out)
    if args.export is not None:
        check_output_dir(out)
        _export(Path(args.export), out, console)
        return 0
    if args.teacher == "list":
        for t in _section(args.quick).teachers:
            console.print(f"{t.name}: {json.dumps(t.teacher)}")
        return 0
    cfg = config_for(args.teacher, args.condition, args.seed, args.quick, args.set)
    if args.print_config:
        print(json.dumps(cfg, indent=2))
        return 0
    import logging

    from ionocraft.experiments.distill import distill_experiment
    from ionocraft.runtime.runner import setup_logging

    check_output_dir(out)
    setup_logging(out)
    handler = logging.StreamHandler()
    handler.setFormatter(logging.Formatter("%(message)s"))
    logging.getLogger("ionocraft").addHandler(handler)
    handler.setLevel(logging.INFO)
    try:
        result = distill_experiment(cfg, out)
    finally:
        logging.getLogger("ionocraft").removeHandler(handler)
    atomic_write_json(out / "result.json", {"config": cfg, "result": result})
    console.print(_table(result))
    for policy in sorted((out / "students").glob("*.policy.safetensors")):
        if "int8" not in policy.name and policy.name.startswith("dagger"):
            _export(policy, out / "export", console)
    console.print(f"wrote {out / 'result.json'}, students in {out / 'students'}, exports in "
                  f"{out / 'export'}")
    return 0
