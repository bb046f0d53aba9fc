"""MBRL experiments: run trials and references, write tidy tables and the configuration.

:func:`run_experiment` writes one run folder; its files and their formats are defined once, in
the data layer (:mod:`ionocraft.runs`: :class:`~ionocraft.runs.RunLayout`, the CSV and
flights readers and writers, :func:`~ionocraft.runs.discard_run`).

Every file is written atomically (:mod:`ionocraft.runtime.files`) and rewritten after every
trial, so a run that is stopped -- even by SIGKILL -- leaves complete files of the trials it
finished; ``resume=True`` (the CLI's default) continues such a run after checking that the
files are complete and agree with each other (:class:`~ionocraft.runs.InconsistentRun` names
the file that does not). While a run writes, the folder is locked: a second process is
refused (:class:`~ionocraft.runtime.folders.FolderLocked`). :func:`discard_run` (``--restart``)
deletes only the run's own files, after checking that config.json is a whole run
configuration; anything else in the folder is kept. Figures are drawn from these files
(:mod:`ionocraft.report.mbrl_plots`).

The analyses of written runs live in :mod:`ionocraft.runs.analyses` (:func:`run_digest`,
:func:`mimic_similarity`, :func:`flight_phases`, ...); they, and the data layer's names, are
importable from here as before.
"""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np

from ionocraft.distill.agent import reference_or_student
from ionocraft.mbrl import (
    REFERENCES,
    Flights,
    MBRLConfig,
    MBRLRun,
    TrialResult,
    is_reference,
    run_mbrl,
    run_reference,
    summarize,
)
from ionocraft.records import ReferenceRow, TrialRow
from ionocraft.runs import (
    CONFIG_KEYS,
    REFERENCE_COLUMNS,
    TRIAL_COLUMNS,
    InconsistentRun,
    RunLayout,
    check_rows_digest,
    discard_run,
    load_config,
    load_flights,
    read_csv,
    read_run_config,
    save_flights,
    write_csv,
)
from ionocraft.runs.analyses import (
    flight_phases,
    mimic_similarity,
    primitive_similarity,
    run_digest,
    similarity_null,
)
from ionocraft.runtime.files import atomic_write_text
from ionocraft.runtime.folders import FolderLock, check_output_dir
from ionocraft.runtime.readers import read_json
from ionocraft.runtime.resources import Resources

Progress = Callable[[str, dict[str, Any]], None]


def _atomic_write(path: Path, text: str) -> None:
    atomic_write_text(path, text)


# --------------------------------------------------------------------------- the run
def run_experiment(config: MBRLConfig, out: str | Path, *,
                   references: Sequence[str] = REFERENCES, reference_trials: int | None = None,
                   oracle_trials: int = 1, keep_models: str = "last",
                   progress: Progress | None = None, resume: bool = False,
                   restart: bool = False, resources: Resources | None = None) -> Path:
    """Run ``config`` and its references, writing a run folder (:mod:`ionocraft.runs`).

    The one place that validates, locks and restarts a run folder: the arguments and
    ``config.check_runnable(resources)`` are checked first, then (``restart``) the folder's
    earlier run, all before anything is created; then the folder is locked
    (:class:`~ionocraft.runtime.folders.FolderLock`) for the whole run, the earlier run
    discarded (``restart``) and the run resumed or started.

    Args:
        config: the MBRL run.
        out: output folder (created; an empty path, a file or an unwritable folder is an
            :class:`~ionocraft.runtime.files.OutputPathError`). Locked while the run
            writes: a second process is refused.
        references: any of ``hover``, ``level``, ``random``, ``lie_bracket``, ``oracle``.
        reference_trials: flights per robot for hover/random/Lie bracket, flown with the start
            states and noise streams of MPC trials 1..K (default K = max(1, n_trials));
            must be >= 1.
        oracle_trials: flights per robot of the oracle MPC and of ``level`` (they plan with
            the simulator), >= 1.
        keep_models: ``"all"`` (every trial's model), ``"last"`` or ``"none"``.
        progress: ``progress(event, info)`` callback (events ``restart`` -- an earlier
            run's files deleted, ``resume`` -- a run in ``out`` checked and continued,
            ``reference``, ``trial``).
        resume: continue a run that was interrupted in ``out``: references already in
            ``references.csv`` and trials already in ``trials.csv`` (with their flights) are
            kept, the rest is run. Every trial depends only on the flights before it and on
            seeded streams, so the final files equal an uninterrupted run's. A folder holding
            a different configuration raises ``ValueError``; one whose files are incomplete
            or disagree (rows lost, a flights file missing) raises :class:`InconsistentRun`
            naming the file. Starting from scratch (``resume=False``, or no config.json),
            an earlier run's files are deleted first (:func:`discard_run`), and files named
            like a run's without a config.json are refused rather than overwritten.
        restart: start over (CLI ``--restart``): the earlier run's files in ``out`` are
            deleted (:func:`discard_run`: only those; a non-empty folder whose config.json
            is not a whole run configuration is refused, :class:`InconsistentRun`, before
            anything is deleted or created).
        resources: how the run may use the machine
            (:class:`~ionocraft.runtime.resources.Resources`; default: resolved from the
            environment and this machine): the device and memory ``config`` needs are
            checked against it before anything is written; ``robot_workers`` processes share
            each trial's robots (see :func:`~ionocraft.mbrl.trial.run_mbrl`) on its
            ``threads``; the files are the same, run_info.json says how many robot workers.
            A run may resume with another number.
    """
    from ionocraft.models import save_dynamics
    from ionocraft.runtime.config import ConfigError

    if keep_models not in ("all", "last", "none"):
        raise ValueError(f"keep_models must be 'all', 'last' or 'none', got {keep_models!r}")
    if isinstance(references, str) or not all(isinstance(r, str) for r in references):
        raise ConfigError(f"references must be a list of names, got {references!r}")
    unknown = sorted(r for r in references if not is_reference(r))
    if unknown:
        raise ValueError(f"unknown reference(s) {unknown}; choose from {list(REFERENCES)} "
                         "or student=PATH (a distilled policy file)")
    if len(set(references)) != len(references):
        raise ConfigError(f"references: repeated names in {list(references)}")
    names = [Path(r.partition("=")[2]).name for r in references if r.startswith("student=")]
    if len(set(names)) != len(names):
        raise ConfigError(f"references: two students with one file name in {names}; their "
                          "flights would share flights/ref_student_<file name>.npz")
    for key, value in (("reference_trials", reference_trials), ("oracle_trials",
                                                                 oracle_trials)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int)
                                  or not 1 <= value <= config.LIMITS["n_trials"]):
            raise ConfigError(f"{key}: must be an integer in [1, {config.LIMITS['n_trials']}]"
                              f", got {value!r}")
    if resources is None:  # a Python caller's edge: the environment and this machine
        resources = Resources.resolve()
    config.check_runnable(resources)
    from ionocraft.mbrl.trial import robot_shards

    robot_shards(config.n_robots, resources.robot_workers)  # fails before anything is written
    if restart:
        try:  # before anything is created or deleted
            discard_run(out, dry_run=True)
        except InconsistentRun as exc:
            raise InconsistentRun(f"cannot restart (--restart): {exc}") from None
    out = check_output_dir(out, "output folder")
    with FolderLock(out, "run folder"):
        if restart:
            gone = discard_run(out)  # checked again, now that no other process can write
            if progress:
                progress("restart", {"out": str(out), "deleted": len(gone)})
        return _run_locked(config, out, list(references), reference_trials, oracle_trials,
                           keep_models, progress, resume and not restart, save_dynamics,
                           resources)


def _run_locked(config: MBRLConfig, out: Path, references: list[str],
                reference_trials: int | None, oracle_trials: int, keep_models: str,
                progress: Progress | None, resume: bool, save_dynamics: Any,
                resources: Resources) -> Path:
    layout = RunLayout(out)
    k_ref = max(1, config.n_trials) if reference_trials is None else reference_trials
    full_config = {"mbrl": config.to_dict(), "references": list(references),
                   "reference_trials": k_ref, "oracle_trials": int(oracle_trials),
                   "params": config.params.to_dict()}
    start: MBRLRun | None = None
    done_refs: list[ReferenceRow] = []
    if not (resume and layout.config.is_file()):
        _prepare_fresh(layout)
    else:
        prior = read_json(layout.config, "run configuration (config.json)")
        if prior != json.loads(json.dumps(full_config)):
            raise ValueError(f"{out} holds a run with a different configuration; use another "
                             "folder, or start over (CLI: --restart; API: resume=False)")
        read_run_config(out)  # its whole shape
        start, done_refs = _resume_state(config, out, full_config)
        if progress:
            progress("resume", {"out": str(out), "trials_done": len(start.flights)
                                if start is not None else 0})
    _atomic_write(layout.config, json.dumps(full_config, indent=2, sort_keys=True))
    import torch

    from ionocraft.models.gemm_path import choice
    from ionocraft.runtime.machine import describe

    cpu_member_loop = str(config.device) == "cpu" and not config.oracle
    gemm = choice() if cpu_member_loop else {"path": None, "source": "not used"}
    info: dict[str, Any] = {**describe(), "gemm_path": gemm["path"],
                            "gemm_path_source": gemm["source"],
                            "python": platform.python_version(),
                            "torch": torch.__version__,
                            "numpy": np.__version__, "torch_threads": torch.get_num_threads(),
                            "robot_workers": resources.robot_workers,
                            "started": time.strftime("%Y-%m-%d %H:%M:%S"), "wall_s": {}}
    _atomic_write(layout.run_info, json.dumps(info, indent=2))
    ref_records: list[ReferenceRow] = list(done_refs)
    finished = {str(r["controller"]) for r in done_refs}
    for kind in references:
        if kind in finished:
            continue
        t0 = time.perf_counter()
        trials = range(1, (oracle_trials if kind in ("oracle", "level") else k_ref) + 1)
        recs, fls = run_reference(kind, config, list(trials), make=reference_or_student)
        ref_records += recs
        save_flights(layout.reference_flights(kind), fls[0], recs)
        if kind == "lie_bracket":  # the paper's "ideal" line: no noise
            recs0, fls0 = run_reference(kind, config, [1], noise=False)
            ref_records += recs0
            save_flights(layout.reference_flights(f"{kind}_noise_free"), fls0[0], recs0)
        info["wall_s"][f"ref_{kind}"] = time.perf_counter() - t0
        write_csv(layout.references, ref_records)
        _atomic_write(layout.run_info, json.dumps(info, indent=2))
        if progress:
            mine = [r for r in ref_records if r["controller"] == kind]
            ev: dict[str, Any] = {"kind": kind, "summary": summarize(mine)}
            if config.heading is not None:
                from ionocraft.heading.metrics import records_line

                ev["heading"] = records_line(mine)
            progress("reference", ev)

    t_start = time.perf_counter()

    def on_trial(res: TrialResult, run: MBRLRun) -> None:
        save_flights(layout.trial_flights(res.trial), res.flights, res.records)
        if res.dynamics is not None and keep_models != "none":
            name = f"trial_{res.trial}" if keep_models == "all" else "last"
            save_dynamics(res.dynamics, layout.model(name), extra={"trial": res.trial})
        write_csv(layout.trials, run.records)
        write_csv(layout.summary, summarize(run.records) + summarize(ref_records))
        info["wall_s"][f"trial_{res.trial}"] = time.perf_counter() - t_start
        _atomic_write(layout.run_info, json.dumps(info, indent=2))
        if progress:
            event: dict[str, Any] = {"trial": res.trial, "train_s": res.train_s,
                                     "summary": summarize(res.records)}
            if config.heading is not None and res.trial > 0:
                from ionocraft.heading.metrics import records_line

                event["heading"] = records_line(res.records)
            progress("trial", event)

    if not ref_records:
        write_csv(layout.references, [])
    run = run_mbrl(config, on_trial=on_trial, start=start, report=False,
                   workers=resources.robot_workers,
                   threads=resources.threads)
    if run.worker_peak_rss_mib:
        info["robot_worker_peak_rss_mib"] = [round(m, 1) for m in run.worker_peak_rss_mib]
    info["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    _atomic_write(layout.run_info, json.dumps(info, indent=2))
    return out


def _prepare_fresh(layout: RunLayout) -> None:
    """Before a run starts from scratch in ``layout.root``: an earlier run there is
    discarded (:func:`discard_run`: only its files), and a folder that holds files named
    like a run's but no config.json is refused -- they would be overwritten."""
    if layout.config.exists():
        discard_run(layout.root)
        return
    clash = layout.run_files()
    if clash:
        names = ", ".join(str(p.relative_to(layout.root)) for p in clash[:5])
        raise InconsistentRun(layout.config, f"missing, but the folder holds files a run "
                                             f"writes ({names}{', ...' if len(clash) > 5 else ''}"
                                             "): move them or use another folder")


def _expected_references(full_config: dict[str, Any]) -> dict[str, int]:
    """Reference controller -> flights per robot, as ``run_experiment`` writes them."""
    out = {}
    for kind in full_config["references"]:
        out[kind] = (full_config["oracle_trials"] if kind in ("oracle", "level")
                     else full_config["reference_trials"])
        if kind == "lie_bracket":
            out[f"{kind}_noise_free"] = 1
    return out


def _check_rows(path: Path, rows: Sequence[TrialRow | ReferenceRow], config: MBRLConfig
                ) -> None:
    for i, r in enumerate(rows, start=1):
        try:
            trial, robot, steps = int(r["trial"]), int(r["robot"]), int(r["steps"])
        except (TypeError, ValueError):
            raise InconsistentRun(path, f"row {i}: trial, robot and steps must be integers, "
                                        f"got {r['trial']!r}, {r['robot']!r}, {r['steps']!r}"
                                  ) from None
        if r["condition"] != config.condition or r["seed"] != config.seed:
            raise InconsistentRun(path, f"row {i} is of condition {r['condition']!r}, seed "
                                        f"{r['seed']!r}; config.json says "
                                        f"{config.condition!r}, seed {config.seed}")
        if not (0 <= robot < config.n_robots and 0 <= trial and 0 <= steps):
            raise InconsistentRun(path, f"row {i}: robot {robot}, trial {trial}, steps {steps} "
                                        f"out of range (n_robots = {config.n_robots})")


def _check_against_flights(table: Path, rows: Sequence[TrialRow | ReferenceRow],
                           flights_path: Path, config: MBRLConfig) -> Flights:
    if not flights_path.is_file():
        raise InconsistentRun(flights_path, f"is missing, though {table.name} holds its rows; "
                                            "restore it or start over (--restart)")
    fl = load_flights(flights_path)
    steps = np.asarray(fl.steps)
    if steps.shape != (config.n_robots,):
        raise InconsistentRun(flights_path, f"holds {steps.shape[0]} robots' flights, "
                                            f"config.json says n_robots = {config.n_robots}")
    for r in rows:
        if int(r["steps"]) != int(steps[int(r["robot"])]):
            raise InconsistentRun(flights_path, f"does not match {table.name}: robot "
                                                f"{r['robot']} flew {int(steps[int(r['robot'])])}"
                                                f" steps here, {r['steps']} in the table")
    return fl


def _resume_state(config: MBRLConfig, out: Path, full_config: dict[str, Any]) -> (
    tuple[MBRLRun | None, list[ReferenceRow]]
):
    """What an interrupted run in ``out`` completed: its trials (as a partial MBRLRun) and
    its reference records, after checking that they are whole: every trial 0..K in
    trials.csv has one row per robot and a flights file that agrees with it, every reference
    in references.csv has n_robots x its flights rows (and its flights file). A trial whose
    flights were saved but whose rows were not (a stop between the two writes) is flown
    again; anything else that does not add up raises :class:`InconsistentRun`."""
    from ionocraft.models import Transitions

    layout = RunLayout(out)
    n = config.n_robots
    refs = cast(list[ReferenceRow], read_csv(layout.references, REFERENCE_COLUMNS)
                if layout.references.is_file() and layout.references.read_bytes().strip()
                else [])
    _check_rows(layout.references, refs, config)
    expected = _expected_references(full_config)
    by_ref: dict[str, list[ReferenceRow]] = {}
    for r in refs:
        by_ref.setdefault(str(r["controller"]), []).append(r)
    for ctrl, ref_rows in by_ref.items():
        if ctrl not in expected:
            raise InconsistentRun(layout.references, f"holds rows of {ctrl!r}, a reference "
                                                     "config.json does not list")
        k = expected[ctrl]
        want = {(t, j) for t in range(1, k + 1) for j in range(n)}
        got = [(int(r["trial"]), int(r["robot"])) for r in ref_rows]
        if len(got) != len(want) or set(got) != want:
            raise InconsistentRun(layout.references, f"has {len(got)} rows of reference "
                                                     f"{ctrl!r}, expected n_robots x flights = "
                                                     f"{n} x {k} = {len(want)} (trials 1..{k},"
                                                     " each robot once): rows were lost or "
                                                     "added; restore the file or start over "
                                                     "(--restart)")
        _check_against_flights(layout.references, [r for r in ref_rows if int(r["trial"]) == 1],
                               layout.reference_flights(ctrl), config)
        check_rows_digest(layout.references, "controller", ctrl,
                          layout.reference_flights(ctrl))
    for kind in full_config["references"]:
        if kind == "lie_bracket" and (kind in by_ref) != (f"{kind}_noise_free" in by_ref):
            raise InconsistentRun(layout.references, "holds only one of lie_bracket and "
                                                     "lie_bracket_noise_free (written together)")

    rows = cast(list[TrialRow], read_csv(layout.trials, TRIAL_COLUMNS)
                if layout.trials.is_file() and layout.trials.read_bytes().strip() else [])
    _check_rows(layout.trials, rows, config)
    by_trial: dict[int, list[TrialRow]] = {}
    for r in rows:
        by_trial.setdefault(int(r["trial"]), []).append(r)
    done = sorted(by_trial)
    if done != list(range(len(done))) or (done and done[-1] > config.n_trials):
        raise InconsistentRun(layout.trials, f"holds trials {done}, expected 0..K without gaps "
                                             f"(K <= n_trials = {config.n_trials})")
    flights: list[Flights] = []
    for t in done:
        robots = sorted(int(r["robot"]) for r in by_trial[t])
        if robots != list(range(n)):
            raise InconsistentRun(layout.trials, f"has {len(robots)} rows of trial {t}, "
                                                 f"expected one per robot (n_robots = {n}): "
                                                 "rows were lost or added; restore the file or "
                                                 "start over (--restart)")
        flights.append(_check_against_flights(layout.trials, by_trial[t],
                                              layout.trial_flights(t), config))
        check_rows_digest(layout.trials, "trial", t, layout.trial_flights(t))
    if not flights:
        return None, refs
    drop = config.train.drop_final_transition
    data = [Transitions.concat([Transitions.from_rollout(f, j, drop) for f in flights])
            for j in range(n)]
    return MBRLRun(config, records=rows, flights=flights, data=data), refs


__all__ = ["CONFIG_KEYS", "REFERENCE_COLUMNS", "TRIAL_COLUMNS", "InconsistentRun", "Progress",
           "RunLayout", "discard_run", "flight_phases", "load_config", "load_flights",
           "mimic_similarity", "primitive_similarity", "read_csv", "read_run_config",
           "run_digest", "run_experiment", "similarity_null", "write_csv"]
