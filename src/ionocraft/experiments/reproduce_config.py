"""The configuration of ``ionocraft reproduce``: one frozen dataclass per section of
``configs/reproduce.toml`` (:class:`ReproduceConfig`), each checked when made (a bad key or
value is a :class:`~ionocraft.runtime.config.ConfigError` naming it), and
:func:`load_config`: the packaged defaults, ``[quick]``, then the user's file.

The units of work these sections give are :func:`ionocraft.experiments.reproduce.build_units`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ionocraft.experiments.model_free import ModelFreeConfig
from ionocraft.experiments.robustness import RobustnessSection
from ionocraft.params import PRESETS
from ionocraft.runtime.config import ConfigError, deep_merge, from_dict, load_toml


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


@dataclass(frozen=True)
class HeadingFastestConfig:
    """The fastest-turn yardstick (:func:`ionocraft.heading.fastest_turn`, beyond the paper):
    one unit per preset x window; each turn of ``turns_deg`` flown without noise and in
    ``noise_flights`` noisy flights."""

    presets: list[str] = field(default_factory=lambda: ["paper", "physical"])
    windows_deg: list[float] = field(default_factory=lambda: [10.0, 20.0])
    turns_deg: list[float] = field(default_factory=lambda: [90.0, 180.0])
    noise_flights: int = 20

    def __post_init__(self) -> None:
        from ionocraft.runtime.config import check_number

        _check_presets(self.presets, "heading.presets")
        if not self.windows_deg or any(not 0 < w < 90 for w in self.windows_deg):
            raise ConfigError(f"heading.windows_deg must be in (0, 90) degrees, got "
                              f"{self.windows_deg}")
        if not self.turns_deg or any(not 0 < t <= 180 for t in self.turns_deg):
            raise ConfigError(f"heading.turns_deg must be in (0, 180] degrees (wrapped "
                              f"headings: a larger turn is a shorter one the other way), got "
                              f"{self.turns_deg}")
        check_number("heading.noise_flights", self.noise_flights, 1, 100_000, integer=True)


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
    oracle_trials: int | None = None  # the oracle reference flies the streams of trials
                                      # 1..N (default 1): paired with the learned trials

    def __post_init__(self) -> None:
        if self.oracle_trials is not None and (
                isinstance(self.oracle_trials, bool) or not isinstance(self.oracle_trials, int)
                or self.oracle_trials < 1):
            raise ConfigError(f"mbrl.runs[{self.name}].oracle_trials must be an integer >= 1, "
                              f"got {self.oracle_trials!r}")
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
    from ionocraft.mbrl import REFERENCES, is_reference

    bad = sorted(r for r in refs if not is_reference(r))
    if bad or len(set(refs)) != len(refs):
        raise ConfigError(f"{key}: must be distinct names from {list(REFERENCES)} or "
                          f"student=PATH, got {refs}")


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
class DistillTeacherSpec:
    """One teacher of the distillation: an MBRL configuration (the keys of
    :class:`ionocraft.mbrl.MBRLConfig`), the conditions and seeds it is distilled in (default:
    the section's) and DistillConfig options of its own (a costly teacher's smaller sizes)."""

    name: str
    teacher: dict[str, Any] = field(default_factory=dict)
    conditions: list[str] | None = None     # None: the section's
    seeds: list[int] | None = None          # None: the section's
    options: dict[str, Any] = field(default_factory=dict)  # on top of the section's options


@dataclass(frozen=True)
class DistillSection:
    """Onboard students (beyond = true only): per teacher, condition and seed one unit
    ``distill/<teacher>/<condition>/seed<k>``. ``options``: the keys of
    :class:`ionocraft.distill.DistillConfig` other than ``teacher`` (student sizes, DAgger's
    schedule, robots, training); ``teacher_overrides``: MBRL keys merged on top of every
    teacher's table (``--quick``: shorter flights)."""

    conditions: list[str] = field(default_factory=lambda: ["nominal", "variation"])
    seeds: list[int] = field(default_factory=lambda: [0])
    options: dict[str, Any] = field(default_factory=dict)
    teacher_overrides: dict[str, Any] = field(default_factory=dict)  # on top of every teacher
    max_seeds: int | None = None   # only each teacher's first k seeds (``--quick``: 1)
    teachers: list[DistillTeacherSpec] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [t.name for t in self.teachers]
        if len(set(names)) != len(names):
            raise ConfigError(f"distill.teachers: names must be unique, got {names}")
        if "teacher" in self.options:
            raise ConfigError("distill.options.teacher: not allowed (give teachers as "
                              "[[distill.teachers]] tables)")
        for t in self.teachers:
            if not t.name.replace("_", "").isalnum():
                raise ConfigError(f"distill.teachers.name must be alphanumeric/underscore: "
                                  f"{t.name!r}")
            _no_per_run_keys(t.teacher, f"distill.teachers[{t.name}].teacher",
                             "section's conditions and seeds")
        _no_per_run_keys(self.teacher_overrides, "distill.teacher_overrides",
                         "section's conditions and seeds")
        for t in self.teachers:
            for cond in self.conditions_of(t):
                self.distill_config(t, cond, (self.seeds_of(t) or [0])[0])

    def conditions_of(self, t: DistillTeacherSpec) -> list[str]:
        return self.conditions if t.conditions is None else t.conditions

    def seeds_of(self, t: DistillTeacherSpec) -> list[int]:
        seeds = self.seeds if t.seeds is None else t.seeds
        return seeds if self.max_seeds is None else seeds[: self.max_seeds]

    def distill_config(self, t: DistillTeacherSpec, condition: str, seed: int) -> (
        dict[str, Any]
    ):
        """The unit's :class:`~ionocraft.distill.DistillConfig` as a plain dict (checked)."""
        from ionocraft.distill import DistillConfig

        teacher = deep_merge(deep_merge(t.teacher, self.teacher_overrides),
                             {"condition": condition, "seed": seed})
        try:
            return DistillConfig.from_dict({**self.options, **t.options,
                                            "teacher": teacher}).to_dict()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"distill.teachers[{t.name}] ({condition}, seed {seed}): "
                              f"{exc}") from None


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
    distill: DistillSection = field(default_factory=DistillSection)
    heading: HeadingFastestConfig = field(default_factory=HeadingFastestConfig)
    robustness: RobustnessSection = field(default_factory=RobustnessSection)
    model_free: ModelFreeConfig = field(default_factory=ModelFreeConfig)
    quick: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.robustness.units(self.mbrl.base, self.mbrl.reference_trials)  # validates them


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
