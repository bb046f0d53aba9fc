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
import os
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ionocraft.params import PRESETS
from ionocraft.runs import RUN_META as RUN_META  # re-exported: the old home of these names
from ionocraft.runs import read_run_meta, write_run_meta
from ionocraft.runs import run_is_quick as run_is_quick
from ionocraft.runtime.config import (
    ConfigError,
    deep_merge,
    dumps_toml,
    from_dict,
    load_toml,
    to_dict,
)
from ionocraft.runtime.executor import Unit, make_executor, peak_rss_mib
from ionocraft.runtime.files import atomic_write_text, check_output_dir
from ionocraft.runtime.runner import run_units, setup_logging, unit_fingerprint
from ionocraft.runtime.store import UnitStore

log = logging.getLogger("ionocraft.reproduce")


def _check_presets(presets: list[str], key: str) -> None:
    for p in presets:
        if p not in PRESETS:
            raise ConfigError(f"{key}: unknown preset {p!r}; choose from {sorted(PRESETS)}")


def _check_eps(eps: list[float], key: str) -> None:
    if not eps or any(not 0 < e < 1e3 for e in eps):
        raise ConfigError(f"{key}: hold times must be a non-empty list of positive seconds")


def _check_positive(value: int, key: str) -> None:
    if value < 1:
        raise ConfigError(f"{key} must be >= 1, got {value}")


@dataclass(frozen=True)
class ControllabilityConfig:
    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    depth: int = 4

    def __post_init__(self) -> None:
        _check_presets(self.presets, "controllability.presets")
        if self.depth < 0:
            raise ConfigError(f"controllability.depth must be >= 0, got {self.depth}")


@dataclass(frozen=True)
class LieTableConfig:
    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    eps_s: list[float] = field(default_factory=lambda: [0.01, 0.02, 0.03, 0.04, 0.06, 0.08])
    phases: list[int] = field(default_factory=lambda: [0, 1, 2, 3])

    def __post_init__(self) -> None:
        _check_presets(self.presets, "lie_table.presets")
        _check_eps(self.eps_s, "lie_table.eps_s")
        if not self.phases or any(not 0 <= p < 4 for p in self.phases):
            raise ConfigError("lie_table.phases must be a non-empty list of 0..3")


@dataclass(frozen=True)
class CrashClaimConfig:
    preset: str = "paper"
    eps_s: list[float] = field(default_factory=lambda: [0.01, 0.02, 0.03, 0.04, 0.06, 0.08])
    robots: int = 100
    noise_std: list[float] = field(default_factory=lambda: [0.0, 0.01])

    def __post_init__(self) -> None:
        _check_presets([self.preset], "crash_claim.preset")
        _check_eps(self.eps_s, "crash_claim.eps_s")
        _check_positive(self.robots, "crash_claim.robots")
        if any(not 0 <= s < 1e3 for s in self.noise_std):
            raise ConfigError(f"crash_claim.noise_std values must be finite and >= 0, got "
                              f"{self.noise_std}")


@dataclass(frozen=True)
class StabilisedConfig:
    preset: str = "paper"
    eps_s: list[float] = field(default_factory=lambda: [0.01, 0.02, 0.04, 0.08, 0.12, 0.16])
    robots: int = 100
    variation: list[bool] = field(default_factory=lambda: [False, True])
    noise_std: float = 0.0

    def __post_init__(self) -> None:
        _check_presets([self.preset], "stabilised.preset")
        _check_eps(self.eps_s, "stabilised.eps_s")
        _check_positive(self.robots, "stabilised.robots")
        if not 0 <= self.noise_std < 1e3:
            raise ConfigError(f"stabilised.noise_std must be finite and >= 0, got "
                              f"{self.noise_std}")


@dataclass(frozen=True)
class YawLimitConfig:
    """The yaw limit (:mod:`ionocraft.control.yaw_limit`): one unit per preset x window x
    collective x enforce mode; ``control_presets`` are also optimised with the window held
    only at control steps (the ``physical`` preset overshoots a lot between them)."""

    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    windows_deg: list[float] = field(default_factory=lambda: [10.0, 20.0, 30.0, 45.0])
    collectives: list[str] = field(default_factory=lambda: ["free", "hover"])
    control_presets: list[str] = field(default_factory=lambda: ["physical"])
    starts: int = 2
    maxiter: int = 60
    noise_flights: int = 20

    def __post_init__(self) -> None:
        from ionocraft.control.yaw_limit import COLLECTIVES

        _check_presets(self.presets, "yaw_limit.presets")
        _check_presets(self.control_presets, "yaw_limit.control_presets")
        from ionocraft.control.yaw_limit import MIN_WINDOW_DEG
        from ionocraft.runtime.config import check_number

        if not self.windows_deg or any(not MIN_WINDOW_DEG <= w < 90 for w in self.windows_deg):
            raise ConfigError(f"yaw_limit.windows_deg must be in [{MIN_WINDOW_DEG:g}, 90) "
                              f"degrees, got {self.windows_deg}")
        for key, value, hi in (("starts", self.starts, 1_000), ("maxiter", self.maxiter,
                                                                100_000),
                               ("noise_flights", self.noise_flights, 100_000)):
            check_number(f"yaw_limit.{key}", value, 0 if key == "noise_flights" else 1, hi,
                         integer=True)
        bad = sorted(set(self.collectives) - set(COLLECTIVES))
        if bad:
            raise ConfigError(f"yaw_limit.collectives: unknown {bad}; choose from "
                              f"{list(COLLECTIVES)}")
        _check_positive(self.starts, "yaw_limit.starts")
        _check_positive(self.maxiter, "yaw_limit.maxiter")
        if self.noise_flights < 0:
            raise ConfigError(f"yaw_limit.noise_flights must be >= 0, got {self.noise_flights}")


def _mbrl_dict(data: dict[str, Any], where: str) -> dict[str, Any]:
    """``data`` validated as an :class:`ionocraft.mbrl.MBRLConfig`, as a plain dict; errors
    become ConfigError prefixed with ``where``."""
    from ionocraft.mbrl import MBRLConfig

    try:
        return MBRLConfig.from_dict(data).to_dict()
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


@dataclass(frozen=True)
class PlannerCeilingConfig:
    """Oracle MPC (planning on the true simulator) for each planner x horizon."""

    conditions: list[str] = field(default_factory=lambda: ["nominal", "variation"])
    planners: list[str] = field(default_factory=lambda: ["random", "cem", "mppi"])
    horizons: list[int] = field(default_factory=lambda: [5, 10, 20])
    base: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        from ionocraft.experiments.ceiling import CEILING_PLANNERS

        bad = sorted(set(self.planners) - set(CEILING_PLANNERS))
        if bad:
            raise ConfigError(f"planner_ceiling.planners: unknown {bad}; choose from "
                              f"{sorted(CEILING_PLANNERS)}")
        for key, values in (("planners", self.planners), ("horizons", self.horizons),
                            ("conditions", self.conditions)):
            if not values or len(set(values)) != len(values):
                raise ConfigError(f"planner_ceiling.{key} must be a non-empty list without "
                                  f"repeats, got {values}")
        if any(h < 1 for h in self.horizons):
            raise ConfigError(f"planner_ceiling.horizons must be integers >= 1, got "
                              f"{self.horizons}")
        if "planner" in self.base:
            raise ConfigError("planner_ceiling.base.planner: not allowed (the ceiling sets "
                              "the planner itself; choose planners and horizons instead)")
        _no_per_run_keys(self.base, "planner_ceiling.base", "conditions and the top-level "
                                                            "seed")
        for cond in self.conditions:
            self.mbrl_config(cond, 0)

    def mbrl_config(self, condition: str, seed: int) -> dict[str, Any]:
        return _mbrl_dict(deep_merge(self.base, {"condition": condition, "seed": seed}),
                          f"planner_ceiling ({condition})")


@dataclass(frozen=True)
class MBRLRunSpec:
    name: str
    conditions: list[str] = field(default_factory=lambda: ["nominal"])
    seeds: list[int] = field(default_factory=lambda: [0])
    references: list[str] | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    beyond: bool = False           # a beyond-the-paper run: built only when ``beyond = true``

    def __post_init__(self) -> None:
        if not self.name.replace("_", "").isalnum():
            raise ConfigError(f"mbrl.runs.name must be alphanumeric/underscore: {self.name!r}")
        if not self.conditions or not self.seeds:
            raise ConfigError(f"mbrl.runs[{self.name}]: conditions and seeds must be non-empty")
        if len(set(self.seeds)) != len(self.seeds) or len(set(self.conditions)) != len(
                self.conditions):
            raise ConfigError(f"mbrl.runs[{self.name}]: conditions and seeds must not repeat")
        if self.references is not None:
            _check_references(self.references, f"mbrl.runs[{self.name}].references")
        _no_per_run_keys(self.overrides, f"mbrl.runs[{self.name}].overrides",
                         "run's conditions and seeds")


def _no_per_run_keys(table: dict[str, Any], key: str, where: str) -> None:
    """``condition`` and ``seed`` are set per unit: given in a shared table they would be
    overridden without a word."""
    for name in ("condition", "seed"):
        if name in table:
            raise ConfigError(f"{key}.{name}: not allowed (set per run by the {where})")


def _check_references(refs: list[str], key: str) -> None:
    from ionocraft.mbrl import REFERENCES

    bad = sorted(set(refs) - set(REFERENCES))
    if bad or len(set(refs)) != len(refs):
        raise ConfigError(f"{key}: must be distinct names from {list(REFERENCES)}, got {refs}")


@dataclass(frozen=True)
class MBRLSection:
    references: list[str] = field(default_factory=lambda: ["hover", "random", "lie_bracket",
                                                           "oracle"])
    reference_trials: int | None = None
    base: dict[str, Any] = field(default_factory=dict)
    runs: list[MBRLRunSpec] = field(default_factory=list)
    max_seeds: int | None = None   # run only each run's first k seeds (``--quick``: 1)

    def __post_init__(self) -> None:
        from ionocraft.runtime.config import check_number

        if self.max_seeds is not None and self.max_seeds < 1:
            raise ConfigError(f"mbrl.max_seeds must be >= 1, got {self.max_seeds}")
        if self.reference_trials is not None:
            check_number("mbrl.reference_trials", self.reference_trials, 1, 10_000,
                         integer=True)
        _check_references(self.references, "mbrl.references")
        _no_per_run_keys(self.base, "mbrl.base", "runs' conditions and seeds")
        names = [r.name for r in self.runs]
        if len(set(names)) != len(names):
            raise ConfigError(f"mbrl.runs: names must be unique, got {names}")
        for r in self.runs:
            for cond in r.conditions:
                for seed in r.seeds:
                    self.mbrl_config(r, cond, seed)  # validates every key and value

    def mbrl_config(self, run: MBRLRunSpec, condition: str, seed: int) -> dict[str, Any]:
        merged = deep_merge(deep_merge(self.base, run.overrides),
                            {"condition": condition, "seed": seed})
        return _mbrl_dict(merged, f"mbrl.runs[{run.name}] ({condition}, seed {seed})")


@dataclass(frozen=True)
class ReproduceConfig:
    seed: int = 0
    beyond: bool = False          # also run the beyond-the-paper units (planner ceilings, runs
                                  # marked ``beyond = true``); ``ionocraft reproduce --beyond``
    controllability: ControllabilityConfig = field(default_factory=ControllabilityConfig)
    lie_table: LieTableConfig = field(default_factory=LieTableConfig)
    crash_claim: CrashClaimConfig = field(default_factory=CrashClaimConfig)
    stabilised: StabilisedConfig = field(default_factory=StabilisedConfig)
    yaw_limit: YawLimitConfig = field(default_factory=YawLimitConfig)
    mbrl: MBRLSection = field(default_factory=MBRLSection)
    planner_ceiling: PlannerCeilingConfig = field(default_factory=PlannerCeilingConfig)
    quick: dict[str, Any] = field(default_factory=dict)


def default_config_text() -> str:
    return resources.files("ionocraft").joinpath("configs/reproduce.toml").read_text()


def load_config(quick: bool = False, path: str | Path | None = None,
                beyond: bool = False) -> ReproduceConfig:
    """Packaged defaults, then ``[quick]`` if asked, then the user's file on top;
    ``beyond=True`` switches the beyond-the-paper units on (as ``beyond = true`` does).

    Tables merge key by key. ``[[mbrl.runs]]`` merge by name: a user's run replaces the
    packaged run of its name (whole), a new name is added, the other packaged runs stay
    (``--only`` picks which run)."""
    import tomllib

    data = tomllib.loads(default_config_text())
    user = load_toml(path) if path is not None else {}
    if not isinstance(user.get("quick", {}), dict):
        raise ConfigError(f"quick: expected a table, got {type(user['quick']).__name__}")
    if quick:
        data = deep_merge(data, data.get("quick", {}))
        data = deep_merge(data, user.get("quick", {}))
    packaged = data.get("mbrl", {}).get("runs", [])
    data = deep_merge(data, user)
    mine = user.get("mbrl", {}).get("runs") if isinstance(user.get("mbrl"), dict) else None
    if isinstance(mine, list) and all(isinstance(r, dict) for r in mine):
        names = {r.get("name") for r in mine}
        data["mbrl"]["runs"] = [r for r in packaged if r.get("name") not in names] + mine
    data.pop("quick", None)
    if beyond:
        data["beyond"] = True
    return from_dict(ReproduceConfig, data)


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
                units.append(Unit(f"mbrl/{run.name}/{cond}/seed{seed}", f"{mod}:mbrl_unit",
                                  {"config": c, "references": refs,
                                   "reference_trials": m.reference_trials}, cost=cost))
    return units


class RunMismatch(ValueError):
    """This invocation would mix a ``--quick`` and a full-size run in one folder."""


_write_run_meta = write_run_meta  # the metadata file's format: ionocraft.runs


def _memory_share(limit_gb: float | None, workers: int | None) -> float | None:
    """Each of ``workers`` parallel units' share of the memory limit in GiB
    (:meth:`~ionocraft.mbrl.MBRLConfig.memory_limit_bytes` divided; 0 = no check)."""
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.runtime.threads import requested_threads

    limit = MBRLConfig.memory_limit_bytes(limit_gb)
    if not limit:  # no check, or this machine's memory unknown
        return 0.0 if limit is None else None
    n = workers if workers is not None else requested_threads()
    return limit / 2**30 / max(1, n)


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


def _check_flight_unit_memory(unit: Unit, limit_gb: float | None) -> None:
    """Refuse (ConfigError naming the key) a flight unit that cannot fit in memory
    (:func:`flight_unit_bytes`, against ``MBRLConfig.memory_limit_bytes``)."""
    from ionocraft.mbrl import MBRLConfig

    need = flight_unit_bytes(unit)
    limit = MBRLConfig.memory_limit_bytes(limit_gb)
    if need is None or not limit or need <= limit:
        return
    section = unit.key.split("/")[0]
    raise ConfigError(f"unit {unit.key}: {section}.robots = {unit.kwargs['robots']} robots x "
                      f"{len(unit.kwargs['eps_s'])} hold times need about {need / 2**30:.3g} "
                      f"GiB of memory, more than the {limit / 2**30:.1f} GiB available; use "
                      "fewer robots, or raise the limit (--memory-limit-gb, "
                      "IONOCRAFT_MEMORY_LIMIT_GB; 0 = no check)")


def reproduce(out: str | Path = "results", *, quick: bool = False, beyond: bool = False,
              config: str | Path | None = None, executor: str = "local",
              address: str | None = None, show_progress: bool = True,
              only: list[str] | None = None, memory_limit_gb: float | None = None,
              workers: int | None = None, robot_workers: int | None = None) -> Path:
    """Run (or resume) the reproduction into ``out`` and write tables, figures and report.

    ``executor``: ``local`` (one unit after another in this process), ``processes``
    (``workers`` units at once in local processes, each its share of the threads; default
    workers: the thread budget) or ``ray`` (at ``address``). Each unit's wall time and peak
    memory go to ``timings.json`` and the report. ``robot_workers``: processes that share
    each MBRL trial's robots inside a unit (sets ``IONOCRAFT_ROBOT_WORKERS``; default: that
    variable, else 1), so one long unit can use several cores; its results are the same.

    ``only``: unit-key prefixes to run (e.g. ``["lie_table", "mbrl/mimic"]``); the report
    still shows every stored unit. ``beyond``: also the beyond-the-paper units (model and
    planner comparisons). ``memory_limit_gb``: see
    :meth:`ionocraft.mbrl.MBRLConfig.check_runnable`.

    Nothing is written until the configuration, the stored units (same configuration,
    undamaged), the quick/full size of the folder and the MBRL units' device and memory
    have been checked.
    """
    from ionocraft.runtime import threads

    n = threads.robot_workers(robot_workers)  # a bad value fails before anything runs
    before = os.environ.get(threads.ROBOT_WORKERS_ENV)
    os.environ[threads.ROBOT_WORKERS_ENV] = str(n)  # read by the units, also in pools
    try:
        return _reproduce(out, quick=quick, beyond=beyond, config=config, executor=executor,
                          address=address, show_progress=show_progress, only=only,
                          memory_limit_gb=memory_limit_gb, workers=workers, robot_workers=n)
    finally:
        if before is None:
            os.environ.pop(threads.ROBOT_WORKERS_ENV, None)
        else:
            os.environ[threads.ROBOT_WORKERS_ENV] = before


def _reproduce(out: str | Path, *, quick: bool, beyond: bool, config: str | Path | None,
               executor: str, address: str | None, show_progress: bool,
               only: list[str] | None, memory_limit_gb: float | None, workers: int | None,
               robot_workers: int) -> Path:
    from ionocraft.mbrl import MBRLConfig
    from ionocraft.report.reproduction import write_report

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
    if executor in ("local", "processes"):
        limit = memory_limit_gb
        if executor == "processes":  # units at once share the machine's memory
            limit = _memory_share(memory_limit_gb, workers)
        for u in units:
            if u.key not in stored and "config" in u.kwargs:
                try:
                    MBRLConfig.from_dict(u.kwargs["config"]).check_runnable(limit)
                except ConfigError as exc:
                    raise ConfigError(f"unit {u.key}: {exc}") from None
        for u in units:
            if u.key not in stored:
                _check_flight_unit_memory(u, limit)
    known = {u.key for u in every}
    foreign = [k for k in store.keys() if k not in known]
    ex = make_executor(executor, address, workers, robot_workers)
    try:
        setup_logging(out)
        if foreign:
            log.warning("%d stored unit(s) are not part of this configuration and are left "
                        "out of the report: %s", len(foreign), ", ".join(foreign))
        text = dumps_toml(to_dict(dataclasses.replace(cfg, quick={})))
        # the first line is read by reports of older versions; run_meta.json is the record
        atomic_write_text(out / "config.toml", f"# quick = {str(quick).lower()}\n" + text)
        _write_run_meta(out, prior, quick=quick, beyond=beyond, config=config, only=only,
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
                          "robot_workers": robot_workers,
                          "units_run": len([u for u in units if u.key not in stored]),
                          "peak_rss_mib": peak_rss_mib()})
    merged = {**stored, **results}
    write_report(out, {u.key: merged[u.key] for u in every if u.key in merged}, quick=quick)
    return out
