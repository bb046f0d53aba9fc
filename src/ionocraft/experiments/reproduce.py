"""``ionocraft reproduce``: every table and figure of the paper, resumable, distributable.

The run is a list of units of work (:mod:`ionocraft.experiments.units`), one per
experiment x preset x condition x seed. Each completed unit is stored atomically in
``<out>/units/``; a rerun of the same command skips what is complete, so killing the process
at any moment loses at most the unit in progress (MBRL units also checkpoint every trial).
Afterwards the tables and figures are written from the stored results and the report is
generated from those files (``ionocraft report <out>`` redraws it without re-running).

Before anything is written, the whole configuration is validated, every stored unit result
is read and checked against it (a unit of another configuration is refused, naming the
file; so is a ``--quick`` run into a full-size folder and the reverse), and the MBRL units
are checked to fit this machine (CUDA device, memory). The report is always written from
every stored unit of the configuration, so ``--only PREFIX`` adds to a report instead of
replacing the other sections with "Not run".

The configuration and its sections are :mod:`ionocraft.experiments.reproduce_config`; the
execution resources (threads, robot workers, memory limit, devices) come resolved from the
edge (:class:`~ionocraft.runtime.resources.Resources`) and reach the units through their
execution field, outside their fingerprints.

Output folder::

    config.toml            the full configuration used (defaults + --quick + --config)
    run_meta.json          how the folder was made: quick or full size, --beyond, and one
                           entry per invocation (time, --only, --config, executor, version)
    run.log                log of the run
    units/*.json           one result per unit of work (with its configuration fingerprint)
    work/<unit>/           a unit's own files (MBRL: tables, flights, models per trial)
    tables/*.json|csv      the paper's tables, ours beside theirs
    figures/*.png          every figure
    report.md, report.html the report (HTML self-contained)
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

from ionocraft.experiments.reproduce_config import ReproduceConfig, load_config
from ionocraft.runs import RUN_META as RUN_META  # re-exported: the old home of these names
from ionocraft.runs import read_run_meta, write_run_meta
from ionocraft.runs import run_is_quick as run_is_quick
from ionocraft.runtime.config import ConfigError, dumps_toml, to_dict
from ionocraft.runtime.executor import Unit, make_executor, peak_rss_mib
from ionocraft.runtime.files import atomic_write_text
from ionocraft.runtime.folders import check_output_dir
from ionocraft.runtime.resources import Resources
from ionocraft.runtime.runner import run_units, setup_logging, unit_fingerprint
from ionocraft.runtime.store import UnitStore

log = logging.getLogger("ionocraft.reproduce")


def build_units(cfg: ReproduceConfig) -> list[Unit]:
    """Every unit of work of the reproduction, cheapest first."""
    units: list[Unit] = []
    mod = "ionocraft.experiments.units"
    for preset in cfg.lie_table.presets:
        units.append(Unit(f"lie_table/{preset}", f"{mod}:lie_table_unit",
                          {"preset": preset, "eps_s": cfg.lie_table.eps_s,
                           "phases": cfg.lie_table.phases}, cost=0.5))
    for preset in cfg.controllability.presets:
        units.append(Unit(f"controllability/{preset}", f"{mod}:controllability_unit",
                          {"preset": preset, "depth": cfg.controllability.depth},
                          cost=2.0 if cfg.controllability.depth else 0.5))
    cc = cfg.crash_claim
    for sigma in cc.noise_std:
        units.append(Unit(f"crash_claim/{cc.preset}/noise{sigma:g}", f"{mod}:crash_claim_unit",
                          {"preset": cc.preset, "eps_s": cc.eps_s, "robots": cc.robots,
                           "seed": cfg.seed, "noise_std": sigma}, cost=cc.robots / 50))
    st = cfg.stabilised
    for var in st.variation:
        units.append(Unit(f"stabilised/{st.preset}/{'variation' if var else 'nominal'}",
                          f"{mod}:stabilised_unit",
                          {"preset": st.preset, "eps_s": st.eps_s, "robots": st.robots,
                           "seed": cfg.seed, "variation": var, "noise_std": st.noise_std},
                          cost=st.robots / 50))
    yl = cfg.yaw_limit
    for preset in yl.presets:
        modes = ["substep"] + (["control"] if preset in yl.control_presets else [])
        for enforce in modes:
            for collective in yl.collectives:
                for w in yl.windows_deg:
                    units.append(Unit(
                        f"yaw_limit/{preset}/{collective}/{enforce}/L{w:g}",
                        f"{mod}:yaw_limit_unit",
                        {"preset": preset, "window_deg": float(w), "collective": collective,
                         "enforce": enforce, "starts": yl.starts, "maxiter": yl.maxiter,
                         "noise_flights": yl.noise_flights, "seed": cfg.seed},
                        cost=0.5 + yl.starts * yl.maxiter / 60 * (1 + w / 30)))
    pc = cfg.planner_ceiling
    for cond in pc.conditions if cfg.beyond else []:
        c = pc.mbrl_config(cond, cfg.seed)
        cost = 0.5 + len(pc.planners) * sum(pc.horizons) * c["n_robots"] * c["max_steps"] / 2e5
        units.append(Unit(f"planner_ceiling/{cond}", f"{mod}:planner_ceiling_unit",
                          {"config": c, "planners": pc.planners, "horizons": pc.horizons},
                          cost=cost))
    units += _distill_units(cfg) if cfg.beyond else []
    units += _heading_units(cfg) if cfg.beyond else []
    units += cfg.model_free.units() if cfg.beyond else []
    units += (cfg.robustness.units(cfg.mbrl.base, cfg.mbrl.reference_trials) if cfg.beyond
              else [])
    m = cfg.mbrl
    for run in m.runs:
        if run.beyond and not cfg.beyond:
            continue
        refs = m.references if run.references is None else run.references
        seeds = run.seeds if m.max_seeds is None else run.seeds[: m.max_seeds]
        for cond in run.conditions:
            for seed in seeds:
                c = m.mbrl_config(run, cond, seed)
                cost = (5.0 + c["n_robots"] * (c["n_trials"] + 1) * c["max_steps"] / 2000) * (
                    1 + 0.5 * (c["model"]["ensemble"] - 1))
                kw = {"config": c, "references": refs, "reference_trials": m.reference_trials}
                if run.oracle_trials is not None:       # only where set: fingerprints stay
                    kw["oracle_trials"] = run.oracle_trials
                units.append(Unit(f"mbrl/{run.name}/{cond}/seed{seed}", f"{mod}:mbrl_unit",
                                  kw, cost=cost))
    return units


def _heading_units(cfg: ReproduceConfig) -> list[Unit]:
    """``heading_fastest/<preset>/L<window>``: the fastest-turn yardstick."""
    hd = cfg.heading
    return [Unit(f"heading_fastest/{preset}/L{w:g}",
                 "ionocraft.experiments.units:heading_fastest_unit",
                 {"preset": preset, "window_deg": float(w),
                  "turns_deg": [float(t) for t in hd.turns_deg],
                  "noise_flights": hd.noise_flights, "seed": cfg.seed},
                 cost=1.0 + hd.noise_flights / 40)
            for preset in hd.presets for w in hd.windows_deg]


def _distill_units(cfg: ReproduceConfig) -> list[Unit]:
    """``distill/<teacher>/<condition>/seed<k>``, one per teacher x condition x seed."""
    units = []
    ds = cfg.distill
    for t in ds.teachers:
        for cond in ds.conditions_of(t):
            for seed in ds.seeds_of(t):
                c = ds.distill_config(t, cond, seed)
                tc = c["teacher"]
                flights = c["iterations"] * len(c["hidden"]) * len(c["methods"]) + (
                    0 if tc["oracle"] else tc["n_trials"] + 1)
                units.append(Unit(f"distill/{t.name}/{cond}/seed{seed}",
                                  "ionocraft.experiments.units:distill_unit", {"settings": c},
                                  cost=5.0 + flights * (c["n_train"] + c["n_test"])
                                  * tc["max_steps"] / 4000))
    return units


class RunMismatch(ValueError):
    """This invocation would mix a ``--quick`` and a full-size run in one folder."""


_write_run_meta = write_run_meta  # the metadata file's format: ionocraft.runs
__all__ = ["RUN_META", "RunMismatch", "build_units", "check_units_fit", "flight_unit_bytes",
           "read_run_meta", "reproduce", "run_is_quick"]


def flight_unit_bytes(unit: Unit) -> int | None:
    """A generous estimate of the peak memory of a crash-claim or stabilised unit (None for
    other units): all ``robots`` x hold times x 2 controllers fly at once, each keeping its
    state, force and attitude history at every control step of the preset's ``max_steps``
    (float64) and the simulator's RK4 work buffers, plus 0.5 GiB for the libraries."""
    from ionocraft.params import get_preset

    kw = unit.kwargs
    if not {"robots", "eps_s", "preset"} <= set(kw):
        return None
    steps = get_preset(kw["preset"]).max_steps + 1
    flights = int(kw["robots"]) * len(kw["eps_s"]) * 2
    return flights * (steps * (12 + 4 + 4) * 8 + 12 * 8 * 8 * 4) + 2**29


def _check_flight_unit_memory(unit: Unit, limit: float | None) -> None:
    """Refuse (ConfigError naming the key) a flight unit that cannot fit in ``limit`` bytes
    of memory (:func:`flight_unit_bytes`; None: no check)."""
    need = flight_unit_bytes(unit)
    if need is None or limit is None or need <= limit:
        return
    section = unit.key.split("/")[0]
    raise ConfigError(f"unit {unit.key}: {section}.robots = {unit.kwargs['robots']} robots x "
                      f"{len(unit.kwargs['eps_s'])} hold times need about {need / 2**30:.3g} "
                      f"GiB of memory, more than the {limit / 2**30:.1f} GiB available; use "
                      "fewer robots, or raise the limit (--memory-limit-gb, "
                      "IONOCRAFT_MEMORY_LIMIT_GB; 0 = no check)")


def check_units_fit(units: list[Unit], resources: Resources, executor: str,
                    workers: int | None) -> None:
    """Refuse (ConfigError naming the unit) a unit that cannot run with ``resources``: an
    MBRL unit's device or memory (:meth:`~ionocraft.mbrl.MBRLConfig.check_runnable`), a
    flight unit's memory (:func:`flight_unit_bytes`). With ``processes``, the units at once
    (``workers``, default the thread budget) share the memory limit. Ray units run on other
    machines: they are checked there (:func:`~ionocraft.experiments.mbrl.run_experiment`)."""
    from ionocraft.mbrl import MBRLConfig

    if executor not in ("local", "processes"):
        return
    if executor == "processes":  # units at once share the machine's memory
        n = workers if workers is not None else resources.threads
        resources = dataclasses.replace(resources, memory_limit_bytes=resources.memory_share(n))
    for u in units:
        mbrl = u.kwargs.get("config", u.kwargs.get("settings", {}).get("teacher"))
        if mbrl is not None:
            try:
                MBRLConfig.from_dict(mbrl).check_runnable(resources)
            except ConfigError as exc:
                raise ConfigError(f"unit {u.key}: {exc}") from None
    for u in units:
        _check_flight_unit_memory(u, resources.memory_limit_bytes)


def reproduce(out: str | Path = "results", *, quick: bool = False, beyond: bool = False,
              config: str | Path | None = None, executor: str = "local",
              address: str | None = None, show_progress: bool = True,
              only: list[str] | None = None, workers: int | None = None,
              resources: Resources | None = None) -> Path:
    """Run (or resume) the reproduction into ``out`` and write tables, figures and report.

    ``executor``: ``local`` (one unit after another in this process), ``processes``
    (``workers`` units at once in local processes, each its share of the threads; default
    workers: the thread budget) or ``ray`` (at ``address``). Each unit's wall time and peak
    memory go to ``timings.json`` and the report. ``resources``
    (:class:`~ionocraft.runtime.resources.Resources`; default: resolved from the environment
    and this machine): the thread budget, the memory limit and devices the units are checked
    against, and ``robot_workers``, the processes that share each MBRL trial's robots inside
    a unit, so one long unit can use several cores; its results are the same. The units get
    them through their execution field (:attr:`~ionocraft.runtime.executor.Unit.resources`),
    outside their fingerprints.

    ``only``: unit-key prefixes to run (e.g. ``["lie_table", "mbrl/mimic"]``); the report
    still shows every stored unit. ``beyond``: also the beyond-the-paper units (model and
    planner comparisons).

    Nothing is written until the configuration, the stored units (same configuration,
    undamaged), the quick/full size of the folder and the MBRL units' device and memory
    have been checked.
    """
    from ionocraft.report.reproduction import write_report

    if resources is None:  # a Python caller's edge: the environment and this machine
        resources = Resources.resolve()
    out = check_output_dir(out, "--out", create=False)
    cfg = load_config(quick, config, beyond=beyond)
    units = build_units(cfg)
    every = build_units(dataclasses.replace(cfg, beyond=True))  # what the report can show
    if only:
        if any(not isinstance(p, str) or not p for p in only):
            raise ValueError(f"--only: prefixes must be non-empty, got {only}")
        units = [u for u in units if any(u.key.startswith(p) for p in only)]
        if not units:
            raise ValueError(f"--only {only} matches no unit")
    prior = read_run_meta(out)
    if prior is not None and bool(prior["quick"]) != quick:
        was = "a --quick run" if prior["quick"] else "a full-size run"
        now = "--quick" if quick else "full size"
        raise RunMismatch(f"{out} holds {was}; this one is {now}: one report would mix the "
                          f"two sizes. Give {'--quick' if prior['quick'] else 'no --quick'}, "
                          "or use another --out folder")
    store = UnitStore(out)
    stored = store.check({u.key: unit_fingerprint(u) for u in every})
    units = [dataclasses.replace(u, resources=resources) for u in units]
    check_units_fit([u for u in units if u.key not in stored], resources, executor, workers)
    known = {u.key for u in every}
    foreign = [k for k in store.keys() if k not in known]
    if executor == "processes" and any(u.key not in stored for u in units):
        # compile (or load) the simulator kernels here, once, before the workers start: each
        # worker then loads them from the cache, and the compile notice prints once
        from ionocraft.sim import warmup

        warmup()
    ex = make_executor(executor, address, workers, resources)
    try:
        setup_logging(out)
        if foreign:
            log.warning("%d stored unit(s) are not part of this configuration and are left "
                        "out of the report: %s", len(foreign), ", ".join(foreign))
        text = dumps_toml(to_dict(dataclasses.replace(cfg, quick={})))
        # the first line is read by reports of older versions; run_meta.json is the record
        atomic_write_text(out / "config.toml", f"# quick = {str(quick).lower()}\n" + text)
        write_run_meta(out, prior, quick=quick, beyond=beyond, config=config, only=only,
                       executor=executor)
        t0 = time.perf_counter()
        started = time.strftime("%Y-%m-%d %H:%M:%S")
        results = run_units(units, store, ex, show_progress=show_progress,
                            description="reproduce")
    finally:
        ex.close()
    wall = time.perf_counter() - t0
    log.info("units complete in %.1f s", wall)
    store.put_run_timing({"started": started, "wall_s": wall, "executor": executor,
                          "workers": getattr(ex, "workers", 1),
                          "robot_workers": resources.robot_workers,
                          "units_run": len([u for u in units if u.key not in stored]),
                          "peak_rss_mib": peak_rss_mib()})
    merged = {**stored, **results}
    write_report(out, {u.key: merged[u.key] for u in every if u.key in merged}, quick=quick)
    return out
