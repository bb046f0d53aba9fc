"""Units of work of the paper reproduction: plain-data in, plain-data out.

Each function here takes JSON-serialisable keyword arguments plus ``workdir`` (a folder of
its own for checkpoints and bulky outputs) and returns a JSON-ready dict. The functions are
deterministic given their arguments, so the local and Ray executors give identical numbers,
and a rerun after an interruption reproduces exactly what an uninterrupted run would have.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from ionocraft.params import get_preset

if TYPE_CHECKING:
    from ionocraft.runtime.resources import Resources


def controllability_unit(preset: str, depth: int, workdir: Path) -> dict[str, Any]:
    """Linear controllability of the hover linearisation and Lie-bracket accessibility."""
    from ionocraft.analysis.summary import analyze

    return analyze(preset, depth=depth, full=depth > 0)


def lie_table_unit(preset: str, eps_s: list[float], phases: list[int], workdir: Path) -> (
    dict[str, Any]
):
    """Table II under the paper's conditions for each starting phase of the cycle."""
    from ionocraft.experiments.lie_table import compare_with_paper, lie_table_phases

    params = get_preset(preset)
    rows = lie_table_phases(params, eps_s, phases=phases)
    return {"preset": preset,
            "phases": {str(ph): compare_with_paper(r) for ph, r in rows.items()}}


def crash_claim_unit(preset: str, eps_s: list[float], robots: int, seed: int,
                     noise_std: float, workdir: Path) -> dict[str, Any]:
    """The crash claim: open-loop bracket, assembly variation, random initial attitude."""
    from ionocraft.experiments.lie_table import crash_rate

    rows = crash_rate(get_preset(preset), eps_s, n_robots=robots, seed=seed,
                      noise_std=noise_std)
    return {"preset": preset, "noise_std": noise_std, "rows": rows}


def stabilised_unit(preset: str, eps_s: list[float], robots: int, seed: int, variation: bool,
                    noise_std: float, workdir: Path) -> dict[str, Any]:
    """Sustained yaw rate and crash rate of the stabilised Lie bracket."""
    from ionocraft.experiments.lie_table import stabilised_performance

    rows = stabilised_performance(get_preset(preset), eps_s, n_robots=robots, seed=seed,
                                  variation=variation, noise_std=noise_std)
    return {"preset": preset, "variation": variation, "noise_std": noise_std, "rows": rows}


def yaw_limit_unit(preset: str, window_deg: float, collective: str, enforce: str, starts: int,
                   maxiter: int, noise_flights: int, seed: int, workdir: Path) -> dict[str, Any]:
    """The yaw limit of one window: the verified optimal pattern and its loop.

    Returns :meth:`ionocraft.control.yaw_limit.YawLimitResult.row` (wall time left out), the
    pattern's forces, and ``loop``: theta, phi (deg) at every substep of the last period of
    the verified flight, for the report's (theta, phi) figure.
    """
    import numpy as np

    from ionocraft.control.yaw_limit import fly_schedule, yaw_limit

    r = yaw_limit(preset, window_deg, collective, enforce=enforce, starts=starts,
                  maxiter=maxiter, noise_flights=noise_flights, seed=seed)
    row = r.row()
    row.pop("wall_s")
    row["pattern"] = r.pattern.to_dict()
    params = get_preset(preset)
    n = r.pattern.startup_steps + 3 * r.pattern.period_steps
    flight = fly_schedule(params, r.pattern.schedule(n))
    sub = flight["sub"][-r.pattern.period_steps * params.substeps:]
    row["loop"] = {"theta_deg": np.degrees(sub[:, 0]).round(6).tolist(),
                   "phi_deg": np.degrees(sub[:, 1]).round(6).tolist()}
    return dict(row)


def heading_fastest_unit(preset: str, window_deg: float, turns_deg: list[float],
                         noise_flights: int, seed: int, workdir: Path) -> dict[str, Any]:
    """The fastest turn inside a window (:func:`ionocraft.heading.fastest_turn`): per turn
    the noise-free and noisy times to within 5 deg, with the noise-free heading traces."""
    from ionocraft.heading.fastest import fastest_turn

    return fastest_turn(preset, window_deg, turns_deg=tuple(turns_deg),
                        n_flights=noise_flights, seed=seed, traces=True)


TIMING_FIELDS = ("plan_ms", "train_s")
"""Wall-clock fields of the MBRL records: kept in the run folder's CSVs, left out of unit
results so that those depend only on the configuration (local == Ray == resumed)."""


def mbrl_unit(config: dict[str, Any], references: list[str], reference_trials: int | None,
              workdir: Path, resources: Resources | None = None,
              oracle_trials: int = 1) -> dict[str, Any]:
    """One MBRL run (all trials for R robots, batched) with its reference controllers.

    Writes its tables, flights and models into ``workdir``; resumes from the last completed
    trial found there. Returns the per-robot, per-trial records. ``resources``: the unit's
    execution field (:attr:`~ionocraft.runtime.executor.Unit.resources`; ``reproduce
    --robot-workers`` etc.), outside the unit's fingerprint, as the records are the same:
    its ``robot_workers`` processes share each trial's robots (default: resolved from the
    environment, as :func:`~ionocraft.experiments.mbrl.run_experiment` does).
    ``oracle_trials``: the oracle reference flies the start states and noise of trials
    1..N (a heading run pairs it with every learned trial).
    """
    from ionocraft.experiments.mbrl import run_experiment
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.runs import RunLayout, read_csv
    from ionocraft.runtime.runner import unit_progress

    cfg = MBRLConfig.from_dict(config)
    n_refs = max(1, len(references))
    total = n_refs + cfg.n_trials + 1
    state = {"refs": 0}

    def progress(event: str, info: dict[str, Any]) -> None:
        if event == "reference":
            state["refs"] += 1
            unit_progress(state["refs"] / total, f"reference {info['kind']}")
        elif event == "trial":
            s = next((r for r in info["summary"] if r["trial"] == info["trial"]), None)
            note = f"trial {info['trial']}/{cfg.n_trials}"
            if s is not None:
                note += f": median {s['median']:.1f} deg/s, crashed {100 * s['crash_rate']:.0f} %"
            unit_progress((n_refs + info["trial"] + 1) / total, note)

    run_experiment(cfg, workdir, references=references, reference_trials=reference_trials,
                   oracle_trials=oracle_trials, progress=progress, resume=True,
                   resources=resources)

    def clean(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
        return [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]

    layout = RunLayout(workdir)
    out: dict[str, Any] = {"trials": clean(read_csv(layout.trials)),
                           "references": clean(read_csv(layout.references))}
    if cfg.heading is not None:
        out["heading_traces"] = heading_traces(layout, cfg, references)
    return out


HEADING_TRACE_ROBOTS = 3
HEADING_TRACE_EVERY = 2
"""A heading run's unit keeps psi (deg) of its first robots every 2nd control step."""


def heading_traces(layout: Any, cfg: Any, references: list[str]) -> dict[str, Any]:
    """The heading (deg, unwrapped) of the first :data:`HEADING_TRACE_ROBOTS` robots in the
    last MPC trial and in each reference's first flights, every
    :data:`HEADING_TRACE_EVERY` control steps (None after a flight ended), for the report's
    heading-vs-time figure."""
    import numpy as np

    from ionocraft.params import PSI
    from ionocraft.runs import load_flights

    def cut(path: Any) -> list[list[float | None]]:
        psi = np.degrees(np.unwrap(
            load_flights(path).states[:HEADING_TRACE_ROBOTS, ::HEADING_TRACE_EVERY, PSI],
            axis=1))
        return [[None if not np.isfinite(v) else round(float(v), 2) for v in row]
                for row in psi]

    out: dict[str, Any] = {"dt_s": cfg.params.control_dt_s * HEADING_TRACE_EVERY,
                           "command": cfg.heading,
                           "trial": cfg.n_trials, "mpc": cut(layout.trial_flights(cfg.n_trials))}
    for kind in references:
        path = layout.reference_flights(kind)
        if path.exists():
            out[kind] = cut(path)
    return out


def planner_ceiling_unit(config: dict[str, Any], planners: list[str], horizons: list[int],
                         workdir: Path) -> dict[str, Any]:
    """Each planner x horizon flown on the true simulator (the oracle MPC): its ceiling."""
    from ionocraft.experiments.ceiling import planner_ceiling
    from ionocraft.mbrl import MBRLConfig

    rows = planner_ceiling(MBRLConfig.from_dict(config), planners, horizons)
    return {"rows": [{k: v for k, v in r.items() if k not in TIMING_FIELDS} for r in rows]}


def distill_unit(settings: dict[str, Any], workdir: Path) -> dict[str, Any]:
    """An onboard student distilled from one teacher (:mod:`ionocraft.experiments.distill`):
    per-robot held-out rows of the teacher and the students, the DAgger / BC curves, the cost
    per control step and traces; the policy files go to ``workdir / "students"``.
    ``settings``: a :class:`~ionocraft.distill.DistillConfig` as a dict."""
    from ionocraft.experiments.distill import distill_experiment

    return distill_experiment(settings, workdir)


def model_free_unit(algo: str, condition: str, seed: int, budget_s: float,
                    checkpoints_s: list[float], n_envs: int, preset: str, reward: str,
                    episode_s: float, eval_robots: int, eval_s: float,
                    hyperparameters: dict[str, Any], workdir: Path) -> dict[str, Any]:
    """PPO or SAC (Stable-Baselines3) on the yaw task, evaluated at checkpoints of seconds
    of flight data (:func:`ionocraft.experiments.model_free.model_free_run`); ImportError
    with the install line if stable-baselines3 is missing."""
    from ionocraft.experiments.model_free import model_free_run
    from ionocraft.runtime.runner import unit_progress

    return model_free_run(algo, condition, seed, budget_s=budget_s,
                          checkpoints_s=checkpoints_s, n_envs=n_envs, preset=preset,
                          reward=reward, episode_s=episode_s, eval_robots=eval_robots,
                          eval_s=eval_s, hyperparameters=hyperparameters,
                          progress=unit_progress)
