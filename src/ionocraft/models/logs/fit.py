"""Fitting a model to flight logs and scoring it by open-loop multi-step prediction.

This is ``ionocraft fit-model``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.models.data import Transitions
from ionocraft.models.logs.readers import read_flight_logs
from ionocraft.models.logs.schema import SCHEMA_VERSION, FlightLog
from ionocraft.params import N_STATES, STATE_NAMES
from ionocraft.seeding import torch_seeded

STATE_GROUPS: dict[str, tuple[tuple[int, ...], str, float]] = {
    "angles": ((3, 4, 5), "deg", 180 / math.pi),
    "rates": ((9, 10, 11), "deg/s", 180 / math.pi),
    "position": ((0, 1, 2), "m", 1.0),
    "velocity": ((6, 7, 8), "m/s", 1.0),
}
"""Error groups: state indices, reported unit, factor from SI to that unit."""
DEFAULT_HORIZONS: tuple[int, ...] = (1, 5, 10, 25)


def multistep_errors(dynamics: Any, logs: Sequence[FlightLog],
                     horizons: Sequence[int] = DEFAULT_HORIZONS, robot: int = 0) -> (
        dict[str, Any]):
    """Open-loop k-step prediction error of a learned model on logged flights.

    From every sample s of every log with s + k <= T, the model is rolled out k steps with the
    logged forces (its own predictions fed back, no correction) and compared with the logged
    x_{s+k}. Per state group of :data:`STATE_GROUPS` that the model predicts: the RMSE over
    all windows and the group's states, in deg (angles), deg/s (rates), m, m/s; beside it the
    same for "nothing changes" (x_{s+k} predicted as x_s), the baseline a model has to beat.

    Returns ``{"horizons", "dt_s", "windows" (per k), "groups": {name: {"unit", "states",
    "model" (per k), "persistence" (per k), "per_state": {state: per k}}}}``; NaN where no log
    is long enough.
    """
    import torch

    hs = sorted({int(k) for k in horizons})
    if not hs or hs[0] < 1:
        raise ValueError(f"horizons must be positive step counts, got {list(horizons)}")
    targets = set(int(i) for i in dynamics.target_index.tolist())
    groups = {g: v for g, v in STATE_GROUPS.items() if set(v[0]) <= targets}
    idx = sorted({i for v in groups.values() for i in v[0]})
    sq_model = np.zeros((len(hs), N_STATES))
    sq_hold = np.zeros((len(hs), N_STATES))
    count = np.zeros(len(hs))
    kmax = hs[-1]
    for log in logs:
        n = log.n_transitions
        if n < 1:
            continue
        steps = min(kmax, n)
        x_true = log.states
        starts = np.arange(n)
        x = torch.as_tensor(x_true[starts], dtype=torch.float32)[None]  # (1, K, 12)
        pad = np.concatenate([log.actions, np.repeat(log.actions[-1:], steps, axis=0)])
        for j in range(1, steps + 1):
            u = torch.as_tensor(pad[starts + j - 1], dtype=torch.float32)[None]
            x = dynamics.predict(x, u, index=torch.tensor([robot]))
            if j not in hs:
                continue
            ok = starts + j <= n
            if not ok.any():
                continue
            pred = x[0].double().cpu().numpy()[ok]
            true = x_true[starts[ok] + j]
            hold = x_true[starts[ok]]
            h = hs.index(j)
            sq_model[h] += ((pred - true) ** 2).sum(axis=0)
            sq_hold[h] += ((hold - true) ** 2).sum(axis=0)
            count[h] += int(ok.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        mse_model = sq_model / count[:, None]
        mse_hold = sq_hold / count[:, None]
    out: dict[str, Any] = {"horizons": hs, "dt_s": logs[0].dt_s if logs else None,
                           "windows": [int(c) for c in count], "groups": {}}
    for name, (states, unit, factor) in groups.items():
        sl = list(states)
        out["groups"][name] = {
            "unit": unit, "states": [STATE_NAMES[i] for i in sl],
            "model": [float(factor * np.sqrt(mse_model[h, sl].mean())) for h in range(len(hs))],
            "persistence": [float(factor * np.sqrt(mse_hold[h, sl].mean()))
                            for h in range(len(hs))],
            "per_state": {STATE_NAMES[i]: [float(factor * np.sqrt(mse_model[h, i]))
                                           for h in range(len(hs))] for i in sl},
        }
    out["state_index"] = idx
    return out


@dataclass
class LogFit:
    """What :func:`fit_flight_logs` returns: the model, its errors and the bookkeeping."""

    dynamics: Any
    errors: dict[str, Any]
    report: dict[str, Any]


def fit_flight_logs(paths: Sequence[str | Path], *, profile: str = "published",
                    holdout: float = 0.2, horizons: Sequence[int] = DEFAULT_HORIZONS,
                    seed: int = 0, model_overrides: dict[str, Any] | None = None,
                    train_overrides: dict[str, Any] | None = None) -> LogFit:
    """Train the probabilistic model of ``profile`` on logged flights; held-out errors.

    Each log is split in time: its oldest ``1 - holdout`` of transitions train one model
    (all logs together, one robot), its newest ``holdout`` are held out and scored with
    :func:`multistep_errors` and the one-step NLL. The profile's other settings apply
    (``drop_final_transition``: each log's last transition is left out); its own
    ``TrainConfig.holdout`` is replaced by this per-log split. ``model_overrides`` /
    ``train_overrides``: fields of :class:`~ionocraft.models.ModelConfig` /
    :class:`~ionocraft.models.TrainConfig` to change (e.g. ``{"epochs": 3}``).
    """
    import dataclasses
    import time

    from ionocraft.models.train import evaluate_nll, get_profile, train_dynamics

    if not paths:
        raise ValueError("no flight logs given")
    if not 0.0 < holdout < 1.0:
        raise ValueError(f"holdout must lie in (0, 1), got {holdout!r}")
    model, train = get_profile(profile)
    model = dataclasses.replace(model, **(model_overrides or {}))
    train = dataclasses.replace(train, **{**(train_overrides or {}), "holdout": 0.0})
    logs = [lg for p in paths for lg in read_flight_logs(p)]
    dt = logs[0].dt_s
    for lg in logs[1:]:
        if abs(lg.dt_s - dt) > 1e-6 * dt:
            raise ValueError(f"{lg.path}: sampled every {lg.dt_s:g} s, but {logs[0].path} "
                             f"every {dt:g} s; one model needs one time step")
    needed = sorted(set(model.state_index) | set(model.target_index))
    for lg in logs:
        gone = [STATE_NAMES[i] for i in needed if np.isnan(lg.states[:, i]).all()]
        if gone:
            raise ValueError(f"{lg.path}: profile {profile!r} needs the states "
                             f"{', '.join(gone)}, which this log does not hold (use the "
                             "'published' profile for attitude-only logs)")
    if train.drop_final_transition:
        logs = [lg.segment(0, lg.n_transitions - 1) if lg.n_transitions > 1 else lg
                for lg in logs]
    splits = [lg.split_newest(holdout) for lg in logs]
    for lg, (tr, te) in zip(logs, splits, strict=True):
        if tr.n_transitions < 1 or te.n_transitions < 1:
            raise ValueError(f"{lg.path}: {lg.n_transitions} transitions are too few to "
                             f"split {1 - holdout:.0%} / {holdout:.0%}")
    data = Transitions.concat([tr.transitions() for tr, _ in splits])
    test = Transitions.concat([te.transitions() for _, te in splits])
    t0 = time.perf_counter()
    gen = torch_seeded(seed)
    dyn, result = train_dynamics([data], model, train, [gen], control_dt_s=dt)
    train_s = time.perf_counter() - t0
    last = np.asarray(result.epoch_nll[-1] if len(result.epoch_nll) else [0.0], dtype=float)
    if not np.isfinite(last[~np.isnan(last)]).all() or np.isnan(last).all():
        raise ValueError(f"training diverged on {', '.join(str(lg.path) for lg in logs)}: the "
                         "training NLL is not finite (check the logs' values and units)")
    errors = multistep_errors(dyn, [te for _, te in splits], horizons)
    test_nll = float(evaluate_nll(dyn, [test])[0])
    report = {
        "schema_version": SCHEMA_VERSION,
        "logs": [{"path": str(lg.path), "transitions": lg.n_transitions,
                  "train_transitions": tr.n_transitions, "test_transitions": te.n_transitions,
                  "missing_states": lg.missing_states()}
                 for lg, (tr, te) in zip(logs, splits, strict=True)],
        "dt_s": dt, "profile": profile, "model": model.to_dict(), "train": train.to_dict(),
        "holdout": holdout, "seed": int(seed), "train_s": train_s,
        "train_nll_last_epoch": (float(np.nanmean(result.epoch_nll[-1]))
                                 if len(result.epoch_nll) else None),
        "test_one_step_nll": test_nll,
        "multistep": errors,
    }
    if not math.isfinite(test_nll):
        raise ValueError("the fitted model's held-out one-step NLL is not finite (the held-out "
                         "data lie far outside the training data: check the logs' values "
                         "and units)")
    return LogFit(dyn, errors, report)
