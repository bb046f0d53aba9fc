"""The distillation experiment: one teacher, condition and seed -> students, curves, rows.

:func:`distill_experiment` runs :func:`ionocraft.distill.distill` and turns it into plain
data for a unit result and the report:

* ``teacher`` and ``students``: one row per held-out robot and controller (the teacher, and
  each method x size, float32 and int8): yaw rate on both metrics (deg/s), crash, largest
  angle (deg), the robot's inertia scales;
* ``curves``: per method x size and iteration the teacher labels so far and the student's
  held-out summary (DAgger's and behavioural cloning's curves at equal labels);
* ``costs``: per controller the multiply-accumulates of one control step (the student's
  exact count; the teacher's, :func:`ionocraft.distill.teachers.teacher_macs`);
* ``traces``: held-out robot 0's yaw over time (every 5th step) and the first 60 steps of
  forces (mN), for the teacher and each final student.

The teacher's MBRL run is ``<workdir>/teacher`` (a run folder, resumed after an
interruption); the policies are written to
``<workdir>/students/<method>_<size>.policy.safetensors``.
Timings are left out of the result (its numbers depend only on the configuration).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ionocraft.distill.config import DistillConfig
from ionocraft.params import PSI
from ionocraft.records import CRASHED, PUBLISHED, YAW_RATE
from ionocraft.rollout import Rollout

TRACE_EVERY = 5
TRACE_FORCE_STEPS = 60


def flight_rows(fl: Rollout, controller: str, robots: np.ndarray, batch: Any,
                heading: str | None = None) -> list[dict[str, Any]]:
    """One row per robot of a held-out flight (with a ``heading`` command also its
    ``heading_*`` columns, :func:`ionocraft.heading.metrics.record_columns`)."""
    m = fl.metrics(fl.max_steps)
    h: dict[str, Any] = {}
    if heading is not None:
        from ionocraft.heading.metrics import record_columns

        h = record_columns(fl, heading)
    att = np.degrees(fl.max_attitude_rad)
    scale = batch.inertia[:, [0, 1], [0, 1]] / np.diag(batch.params.inertia)[:2]
    rows = []
    for j, r in enumerate(robots):
        rows.append({"controller": controller, "robot": int(r),
                     YAW_RATE: float(m[YAW_RATE][j]), PUBLISHED: float(m[PUBLISHED][j]),
                     CRASHED: bool(m[CRASHED][j]), "max_angle_deg": float(att[j]),
                     "flight_time_s": float(fl.flight_time_s[j]),
                     "inertia_xx_scale": float(scale[j, 0]),
                     "inertia_yy_scale": float(scale[j, 1]),
                     **{k: float(v[j]) for k, v in h.items()}})
    return rows


def trace(fl: Rollout) -> dict[str, list[float]]:
    """Held-out robot 0: yaw (deg) every TRACE_EVERY steps, forces (mN) of the first steps."""
    n = int(fl.steps[0])
    psi = np.degrees(fl.states[0, : n + 1 : TRACE_EVERY, PSI] - fl.states[0, 0, PSI])
    forces = 1e3 * fl.actions[0, :min(n, TRACE_FORCE_STEPS)]
    return {"psi_deg": np.round(psi, 4).tolist(),
            "forces_mN": np.round(forces, 6).tolist()}


def teacher_from_run_folder(config: Any, folder: Path,
                            progress: Any = None) -> Any:
    """The teacher's model (:func:`ionocraft.distill.teachers.teacher_model`) with its MBRL
    run in ``folder`` (a run folder, resumed if interrupted; its ``models/last`` loaded)."""
    from ionocraft.distill.teachers import planning_model, teacher_model
    from ionocraft.experiments.mbrl import run_experiment
    from ionocraft.models.io import load_dynamics
    from ionocraft.runs import RunLayout

    if config.oracle:
        return teacher_model(config)
    run_experiment(config, folder, references=(), resume=True, keep_models="last",
                   progress=progress)
    return planning_model(config, load_dynamics(RunLayout(folder).model("last")))


def distill_experiment(config: dict[str, Any], workdir: Path) -> dict[str, Any]:
    """Run one distillation (module docstring) and return its result."""
    from ionocraft.distill import distill
    from ionocraft.mbrl.streams import build_robots
    from ionocraft.runtime.files import make_dirs
    from ionocraft.runtime.runner import unit_progress

    cfg = DistillConfig.from_dict(config)
    n_steps = len(cfg.methods) * len(cfg.hidden) * cfg.iterations + 1
    done = {"n": 0}

    def progress(event: str, info: dict[str, Any]) -> None:
        if event == "trial":
            unit_progress(0.0, f"teacher's run: trial {info.get('trial')}")
        elif event in ("teacher", "iteration"):
            done["n"] += 1
            what = (f"{info['median_time_to_tol_s']:.2f} s to 5 deg"
                    if "median_time_to_tol_s" in info
                    else f"{info.get('median_yaw_deg_s', float('nan')):.1f} deg/s")
            note = ("teacher flown" if event == "teacher" else
                    f"{info['method']} {info['size']} iteration {info['iteration']}: "
                    f"{what}, crashed {100 * info['crash_rate']:.0f} %")
            unit_progress(done["n"] / n_steps, note)

    tc = cfg.teacher_config
    model = teacher_from_run_folder(tc, Path(workdir) / "teacher", progress)
    res = distill(cfg, model=model, progress=progress)
    test = np.arange(cfg.n_train, cfg.n_robots)
    batch = build_robots(tc).subset(test)
    teacher = flight_rows(res.teacher_eval, "teacher", test, batch, tc.heading)
    students, traces = [], {"teacher": trace(res.teacher_eval)}
    costs: dict[str, Any] = {"teacher": {"macs_per_step": res.teacher_macs,
                                         "planner": tc.planner.name, "oracle": tc.oracle}}
    folder = make_dirs(Path(workdir) / "students", "students folder")
    for (method, size), fl in res.evals.items():
        name = f"{method}_{size}"
        students += flight_rows(fl, name, test, batch, tc.heading)
        traces[name] = trace(fl)
        pol = res.students[(method, size)]
        pol.save(folder / f"{name}.policy.safetensors")
        costs[name] = {"macs_per_step": pol.macs_per_step(), "weight_bytes": pol.weight_bytes(),
                       "hidden": list(pol.hidden), "quantization": pol.quantization}
    return {"preset": tc.preset, "condition": tc.condition, "seed": tc.seed,
            "reward": tc.reward, "planner": tc.planner.name, "oracle": tc.oracle,
            **({"heading": tc.heading} if tc.heading is not None else {}),
            **({"robot": dict(tc.robot)} if tc.robot else {}),
            "n_train": cfg.n_train, "n_test": cfg.n_test, "max_steps": tc.max_steps,
            "teacher": teacher, "students": students, "curves": res.curves,
            "costs": costs, "traces": traces}
