"""``ionocraft fit-model LOG [LOG ...] --out DIR``: learn a dynamics model from flight logs.

Each LOG is one flight in the flight-log schema (a ``.csv`` or ``.npz``; see
:mod:`ionocraft.models.logs`; ``ionocraft demo`` writes one), or an MBRL run's flights file
(``<run>/flights/trial_K.npz``, ``ref_*.npz``: one log per robot). The oldest 80 % of every log
train one probabilistic model of the chosen profile (default ``published``: psi, theta, phi
and the body rates plus the four forces in, their changes out); the newest 20 % of every log
is held out and scored with open-loop k-step rollouts (the model's own predictions fed back
with the logged forces): RMSE in deg for the angles and deg/s for the rates at
k = 1, 5, 10, 25 steps, beside "nothing changes" as the baseline to beat.

Writes ``DIR/model.safetensors`` + ``DIR/model.json`` (load with
:func:`ionocraft.models.load_dynamics`) and ``DIR/fit_report.json`` (the errors, per state
too, and the settings).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

NAME = "fit-model"
HELP = "train a dynamics model on flight logs, report held-out multi-step error"
"""The command's name and its one line in ``ionocraft --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    from ionocraft.models.train import PROFILES

    p = sub.add_parser(NAME, help=HELP, description=__doc__)
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="flight-log files (.csv / .npz), or an MBRL run's flights/*.npz")
    p.add_argument("--out", default="results/fit_model", help="output folder")
    p.add_argument("--profile", default="published", choices=sorted(PROFILES),
                   help="model/training profile")
    p.add_argument("--holdout", type=float, default=0.2,
                   help="newest fraction of each log held out for scoring")
    p.add_argument("--horizons", default="1,5,10,25",
                   help="comma-separated rollout lengths k (control steps) to score")
    p.add_argument("--epochs", type=int, default=None, help="training epochs (profile's)")
    p.add_argument("--hidden", type=int, default=None, help="hidden width (profile's)")
    p.add_argument("--layers", type=int, default=None, help="hidden layers (profile's)")
    p.add_argument("--ensemble", type=int, default=None,
                   help="ensemble members (profile's)")
    p.add_argument("--seed", type=int, default=0, help="seed of weights and shuffles")
    p.add_argument("--json", action="store_true", help="print the fit report as JSON only")
    p.set_defaults(func=run)


def _horizons(text: str) -> list[int]:
    try:
        hs = [int(h) for h in text.split(",") if h.strip()]
    except ValueError:
        raise ValueError(f"--horizons must be comma-separated integers, got {text!r}") from None
    if not hs or min(hs) < 1:
        raise ValueError(f"--horizons must be positive step counts, got {text!r}")
    return hs


def run(args: argparse.Namespace) -> int:
    import sys

    from ionocraft.models import save_dynamics
    from ionocraft.models.logs import fit_flight_logs
    from ionocraft.runtime.files import atomic_write_text
    from ionocraft.runtime.folders import check_output_dir

    horizons = _horizons(args.horizons)
    out = check_output_dir(args.out, "fit-model output folder")  # before the training
    model_over = {k: getattr(args, k) for k in ("hidden", "layers", "ensemble")
                  if getattr(args, k) is not None}
    train_over: dict[str, Any] = {} if args.epochs is None else {"epochs": args.epochs}
    if not args.json:
        print(f"fitting a {args.profile!r} model to {len(args.logs)} flight log(s) ...",
              file=sys.stderr)
    fit = fit_flight_logs(args.logs, profile=args.profile, holdout=args.holdout,
                          horizons=horizons, seed=args.seed, model_overrides=model_over,
                          train_overrides=train_over)
    st, js = save_dynamics(fit.dynamics, out / "model",
                           extra={"fit_report": "fit_report.json", "profile": args.profile,
                                  "dt_s": fit.report["dt_s"],
                                  "logs": [lg["path"] for lg in fit.report["logs"]]})
    report = dict(fit.report, model_files=[str(st), str(js)])
    atomic_write_text(out / "fit_report.json", json.dumps(report, indent=1, allow_nan=True))
    if args.json:
        print(json.dumps(report, indent=1))
        return 0
    _print(report, out)
    return 0


def _print(report: dict[str, Any], out: Path) -> None:
    from rich.console import Console
    from rich.table import Table

    con = Console(markup=False, highlight=False)
    ms = report["multistep"]
    dt = ms["dt_s"]
    n_train = sum(lg["train_transitions"] for lg in report["logs"])
    n_test = sum(lg["test_transitions"] for lg in report["logs"])
    t = Table(title=f"held-out open-loop prediction error ({report['profile']} profile, "
                    f"{n_train} training / {n_test} held-out transitions, "
                    f"{report['train_s']:.1f} s training)")
    t.add_column("k (steps)", justify="right", overflow="fold")
    t.add_column("ahead", justify="right", overflow="fold")
    t.add_column("windows", justify="right", overflow="fold")
    for name, g in ms["groups"].items():
        t.add_column(f"{name} RMSE ({g['unit']})", justify="right", overflow="fold")
        t.add_column("no-change baseline", justify="right", overflow="fold")
    for i, k in enumerate(ms["horizons"]):
        cells = [str(k), f"{k * dt * 1000:.0f} ms", str(ms["windows"][i])]
        for g in ms["groups"].values():
            cells += [f"{g['model'][i]:.3g}", f"{g['persistence'][i]:.3g}"]
        t.add_row(*cells)
    con.print(t)
    con.print(f"one-step NLL on held-out data: {report['test_one_step_nll']:.3f} nats per "
              "predicted state (normalised)")
    con.print(f"model: {out / 'model.safetensors'} (+ .json); report: "
              f"{out / 'fit_report.json'}")
