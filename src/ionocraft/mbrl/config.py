"""MBRL run configuration: :class:`MBRLConfig` (everything that decides a run's numbers)
and :class:`PlannerConfig`, each checked when made."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from ionocraft.models import ModelConfig, TrainConfig, get_profile
from ionocraft.params import (
    N_ACTIONS,
    N_STATES,
    IonocraftParams,
    check_robot_overrides,
    get_preset,
    robot_params,
)
from ionocraft.planners import PLANNERS
from ionocraft.rewards import get_reward

if TYPE_CHECKING:
    from ionocraft.runtime.resources import Resources

CONDITIONS: dict[str, tuple[bool, bool]] = {
    "nominal": (False, False),
    "variation": (True, True),
    "attitude": (False, True),
}
"""condition -> (inertia variation, random initial roll/pitch)."""

PLANNER_NAMES = tuple(PLANNERS)
PLANNING_DTYPES = ("float32", "bfloat16")
"""Precisions of the planning forward pass (``MBRLConfig.planning_dtype``)."""
DEFAULT_CANDIDATES = {"random": 500, "constrained": 500, "cem": 100, "mppi": 500, "pattern": 0,
                      "tracking": 0, "heading_tracking": 0}
"""Candidates per iteration when a :class:`PlannerConfig` names none (CEM: 5 iterations x
100, about random shooting's 500 per step; pattern: 0, its P phases x scales); Python, config
files and the CLI all use these."""
SAMPLE_FREE = {"pattern": "takes its candidates from its pattern's phases x scales",
               "tracking": "samples nothing", "heading_tracking": "samples nothing"}
"""Planners that draw no candidates (n_candidates must be 0); they also take the preset."""
HEADING_PLANNERS = ("heading_tracking", "random", "cem", "mppi")
"""Planners that fly a heading command (``MBRLConfig.heading``): they plan on the heading
reward, whose target follows the command."""

# --------------------------------------------------------------------------- configuration
@dataclass(frozen=True)
class PlannerConfig:
    """Planner choice and its settings.

    name: ``random`` | ``constrained`` | ``cem`` | ``mppi`` | ``pattern`` (the yaw-limit
    pattern at every phase and amplitude, :mod:`ionocraft.planners.pattern`; options
    ``window_deg``, ``collective``, ``scales``). horizon: H. n_candidates: N per
    iteration (for ``constrained``, 0 = all P^H sequences; ``pattern``: 0, always; None = the
    planner's default,
    :data:`DEFAULT_CANDIDATES`). options: extra keyword arguments of
    the planner class (e.g. ``iterations``, ``n_elites``, ``temperature``). primitives: name in
    ``ionocraft.control.lie_bracket.PRIMITIVE_SETS`` (``constrained`` only). force_range_N:
    per-thruster sampling range; None = the preset's ``planner_force_range_N``.

    Checked when made, every problem a :class:`~ionocraft.runtime.config.ConfigError` naming
    ``planner.KEY``: types, bounds (:attr:`LIMITS`), option names (the planner class's
    keyword arguments that :func:`make_planner` does not set itself, :meth:`option_defaults`)
    and option types (those of the defaults; numbers finite). Option values are range-checked
    by the planner class itself when the :class:`MBRLConfig` is made.
    """

    name: str = "random"
    horizon: int = 5
    n_candidates: int = None  # type: ignore[assignment]  # None: DEFAULT_CANDIDATES[name]
    options: dict[str, Any] = field(default_factory=dict)
    primitives: str = "published"
    force_range_N: tuple[float, float] | None = None

    LIMITS = {"horizon": 1_000, "n_candidates": 10_000_000, "option": 10_000_000,
              "force_N": 1e3}
    """Upper bounds: a guard against typos (``MBRLConfig.check_runnable`` estimates memory)."""
    SET_BY_MBRL = ("self", "model", "reward", "horizon", "n_candidates", "low", "high", "rng",
                   "device", "primitives", "pattern", "preset")
    """Planner arguments that :func:`make_planner` fills in (not options)."""

    @staticmethod
    def planner_class(name: str) -> type[Any]:
        return PLANNERS[name]

    @classmethod
    def option_defaults(cls, name: str) -> dict[str, Any]:
        """The options planner ``name`` takes, with their defaults (from its signature)."""
        import inspect

        sig = inspect.signature(cls.planner_class(name).__init__)
        return {k: p.default for k, p in sig.parameters.items()
                if k not in cls.SET_BY_MBRL and p.default is not p.empty
                and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}

    def __post_init__(self) -> None:
        from ionocraft.runtime.config import ConfigError, check_fields, check_number

        if self.name not in PLANNER_NAMES:
            raise ConfigError(f"planner.name: unknown planner {self.name!r}; choose from "
                              f"{PLANNER_NAMES}")
        if self.n_candidates is None:
            object.__setattr__(self, "n_candidates", DEFAULT_CANDIDATES[self.name])
        check_fields(self, "planner")
        check_number("planner.horizon", self.horizon, 1, self.LIMITS["horizon"], integer=True)
        check_number("planner.n_candidates", self.n_candidates,
                     0 if self.name == "constrained" or self.name in SAMPLE_FREE else 1,
                     self.LIMITS["n_candidates"],
                     integer=True)
        if self.name in SAMPLE_FREE and self.n_candidates:
            raise ConfigError(f"planner.n_candidates: the {self.name} planner "
                              f"{SAMPLE_FREE[self.name]}; leave n_candidates at 0")
        allowed = self.option_defaults(self.name)
        unknown = sorted(set(self.options) - set(allowed))
        if unknown:
            takes = ", ".join(sorted(allowed)) or "no options"
            raise ConfigError(f"planner.options: unknown option(s) {unknown} for planner "
                              f"{self.name!r} (it takes {takes})")
        for key, value in self.options.items():
            default, where = allowed[key], f"planner.options.{key}"
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise ConfigError(f"{where}: expected true/false, got {value!r}")
            elif isinstance(default, int):
                check_number(where, value, None, self.LIMITS["option"], integer=True)
            elif isinstance(default, float):
                check_number(where, value, -self.LIMITS["option"], self.LIMITS["option"])
            elif isinstance(default, str) and not isinstance(value, str):
                raise ConfigError(f"{where}: expected a string, got {value!r}")
        from ionocraft.control.lie_bracket import PRIMITIVE_SETS

        if self.primitives not in PRIMITIVE_SETS:
            raise ConfigError(f"planner.primitives: unknown primitive set "
                              f"{self.primitives!r}; choose from {sorted(PRIMITIVE_SETS)}")
        if self.force_range_N is not None:
            lo, hi = self.force_range_N
            check_number("planner.force_range_N[0]", lo, 0, self.LIMITS["force_N"])
            check_number("planner.force_range_N[1]", hi, 0, self.LIMITS["force_N"])
            if not lo < hi:
                raise ConfigError(f"planner.force_range_N: low must be below high, got "
                                  f"{self.force_range_N}")


@dataclass(frozen=True)
class MBRLConfig:
    """Everything that decides a run's numbers (serialised to JSON beside the results).

    preset: parameter preset name. condition: ``nominal`` | ``variation`` | ``attitude``.
    n_robots: R agents. n_trials: MPC trials after the random trial 0. max_steps: control steps
    per trial (1000 = 10 s). random_steps: length of trial 0 (default ``max_steps``).
    reward: a name in :data:`ionocraft.rewards.REWARDS` (default ``sliding_sq``, the
    published code's psi^2 inside the 10 deg window; ``sliding`` is the text's |psi|).
    planner: see :class:`PlannerConfig`. profile: model/training profile
    (:data:`ionocraft.models.PROFILES`: ``published`` or ``full_state``) that ``model`` and
    ``train`` start from; given ``model`` / ``train`` replace it (``from_dict`` merges partial
    tables onto the profile). oracle: plan with the true simulator (noise off) instead of a
    learned model -- no training. seed: root of every random stream. noise_std: state noise
    (None = preset's, 0.01). device: where the model plans (training runs on CPU).
    planning_dtype: precision of the model's forward pass in planning, ``float32`` (default)
    or ``bfloat16`` (bf16 matrix units where the CPU has them; states, rewards and training
    stay float32): a reduced precision, asked for by name, never chosen for you (the paired
    study in ``docs/reproducibility.md`` measures what it changes).
    refly_jump_deg: the published re-fly rule -- a robot's flight in which any Euler angle
    changes by more than this in one control step is discarded and flown again with fresh
    random streams (at most ``refly_attempts`` times; then the last flight is kept and
    recorded as such); 0 = off; None = 5 deg for the ``paper`` preset (the published rule;
    there such jumps are rare: random-action flights move <= 2 deg per step) and off for
    other presets (the ``physical`` robot turns > 5 deg per step in every flight that
    tumbles, so the rule would re-fly every crash). Applies to the learning trials, not to
    reference flights.
    robot: the robot table, overrides of the preset's parameters
    (:func:`ionocraft.params.robot_params`): any :class:`~ionocraft.params.IonocraftParams`
    field but ``name``/``description``, plus ``inertia_set`` (a Table I column), e.g.
    ``{"inertia_set": "imu_5mm_x_error", "beta_spread": 0.1}``; empty (default) = the preset.
    The simulator, the robots, the oracle and the references fly :attr:`params` (the
    overridden robot); the ``pattern``, ``tracking`` and ``heading_tracking`` planners are
    designed on the preset's nominal robot (by name). ``noise_std`` goes in one place only.

    Every value is checked when the config is made (types, NaN, ranges, the upper bounds in
    :attr:`LIMITS`, the planner's options), each problem a
    :class:`~ionocraft.runtime.config.ConfigError` (a ``ValueError``) naming the key.
    Whether it can run *here* (the CUDA device exists, the run fits in memory) is
    :meth:`check_runnable` against the resources resolved at the edge, called before a run
    writes anything; the config itself reads no machine facts.
    """

    preset: str = "paper"
    condition: str = "nominal"
    n_robots: int = 25
    n_trials: int = 10
    max_steps: int = 1000
    random_steps: int | None = None
    reward: str = "sliding_sq"
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    profile: str = "published"
    model: ModelConfig = None  # type: ignore[assignment]  # None: the profile's
    train: TrainConfig = None  # type: ignore[assignment]  # None: the profile's
    oracle: bool = False
    seed: int = 0
    noise_std: float | None = None
    device: str = "cpu"
    planning_dtype: str = "float32"
    refly_jump_deg: float | None = None
    refly_attempts: int = 10
    heading: str | None = None
    robot: dict[str, Any] = field(default_factory=dict)

    LIMITS = {"n_robots": 100_000, "n_trials": 10_000, "max_steps": 10_000_000,
              "refly_attempts": 1_000, "seed": 2**63 - 1, "noise_std": 10.0,
              "refly_jump_deg": 360.0, "model.hidden": 100_000, "model.layers": 100,
              "model.ensemble": 1_000, "train.epochs": 100_000,
              "train.batch_size": 10_000_000, "train.lr_step_epochs": 100_000,
              "train.lr": 10.0, "train.eps": 1.0, "train.weight_decay": 1e3,
              "train.logvar_reg": 1e6, "model.init_logvar": 100.0}
    """Upper bounds: a guard against typos and absurd sizes; what fits in this machine's
    memory is :meth:`check_runnable`'s estimate."""

    def __post_init__(self) -> None:
        from ionocraft.runtime.config import ConfigError, check_fields

        if not isinstance(self.profile, str):
            raise ConfigError(f"profile: expected a string, got {self.profile!r}")
        try:
            model, train = get_profile(self.profile)
        except ValueError as exc:
            raise ConfigError(f"profile: {exc}") from None
        if self.model is None:
            object.__setattr__(self, "model", model)
        if self.train is None:
            object.__setattr__(self, "train", train)
        check_fields(self)
        check_fields(self.model, "model")
        check_fields(self.train, "train")
        self._check_run()
        self._check_model_and_training()
        self._check_planner()

    def _check_run(self) -> None:
        """The run's own settings: condition, preset, reward, sizes, seed, noise, the re-fly
        rule (its default set here: 5 deg on ``paper``, off elsewhere), dtype and device."""
        from ionocraft.runtime.config import ConfigError, check_number

        lim = self.LIMITS
        if self.condition not in CONDITIONS:
            raise ConfigError(f"condition: unknown condition {self.condition!r}; choose from "
                              f"{sorted(CONDITIONS)}")
        for key, value in (("preset", self.preset), ("reward", self.reward)):
            try:
                get_preset(value) if key == "preset" else get_reward(value)
            except (ValueError, KeyError) as exc:
                raise ConfigError(f"{key}: {exc.args[0] if exc.args else exc}") from None
        check_number("n_robots", self.n_robots, 1, lim["n_robots"], integer=True)
        check_number("n_trials", self.n_trials, 0, lim["n_trials"], integer=True)
        check_number("max_steps", self.max_steps, 1, lim["max_steps"], integer=True)
        if self.random_steps is not None:
            check_number("random_steps", self.random_steps, 1, lim["max_steps"], integer=True)
        check_number("refly_attempts", self.refly_attempts, 1, lim["refly_attempts"],
                     integer=True)
        check_number("seed", self.seed, 0, lim["seed"], integer=True)
        if self.noise_std is not None:
            check_number("noise_std", self.noise_std, 0, lim["noise_std"])
        if self.refly_jump_deg is None:
            object.__setattr__(self, "refly_jump_deg", 5.0 if self.preset == "paper" else 0.0)
        check_number("refly_jump_deg", self.refly_jump_deg, 0, lim["refly_jump_deg"])
        self._check_heading()
        self._check_robot()
        if self.planning_dtype not in PLANNING_DTYPES:
            raise ConfigError(f"planning_dtype: must be one of {', '.join(PLANNING_DTYPES)}, "
                              f"got {self.planning_dtype!r}")
        dev, sep, index = self.device.partition(":")
        if not (self.device in ("cpu", "cuda") or (
                dev == "cuda" and sep and index.isascii() and index.isdigit())):
            raise ConfigError(f"device: must be 'cpu', 'cuda' or 'cuda:N', got "
                              f"{self.device!r}")

    def _check_heading(self) -> None:
        """A heading command parses, and comes with the heading reward (and only then)."""
        from ionocraft.heading.commands import HeadingCommand
        from ionocraft.rewards import parse_reward
        from ionocraft.runtime.config import ConfigError

        is_heading = parse_reward(self.reward)[0] == "heading"
        if self.heading is None:
            if is_heading:
                raise ConfigError("reward: the heading reward needs a command; set heading "
                                  "(e.g. heading = 'step:90')")
            return
        if not isinstance(self.heading, str):
            raise ConfigError(f"heading: expected a command string such as 'step:90', got "
                              f"{self.heading!r}")
        try:
            HeadingCommand.parse(self.heading)
        except ValueError as exc:
            raise ConfigError(f"heading: {exc}") from None
        if not is_heading:
            raise ConfigError(f"heading: a heading command is flown with the heading reward; "
                              f"set reward = 'heading@DEG' (got {self.reward!r})")
        if self.planner.name not in HEADING_PLANNERS:
            raise ConfigError(f"planner.name: a heading command is flown by one of "
                              f"{HEADING_PLANNERS} (planners that read the heading reward's "
                              f"target), got {self.planner.name!r}")

    def _check_robot(self) -> None:
        """The robot table, key by key (its values in the fields' own types, tuples for
        lists), and the parameters it makes; ``noise_std`` not set in both places."""
        from ionocraft.runtime.config import ConfigError

        object.__setattr__(self, "robot", check_robot_overrides(self.robot, "robot"))
        if "noise_std" in self.robot and self.noise_std is not None:
            raise ConfigError("robot.noise_std: the noise is set twice (noise_std and "
                              "robot.noise_std); give one")
        robot_params(self.preset, self.robot, "robot")

    def _check_model_and_training(self) -> None:
        """The network's sizes and log-variance bounds, and the training settings."""
        from ionocraft.runtime.config import check_number

        lim, m, t = self.LIMITS, self.model, self.train
        for key in ("hidden", "layers", "ensemble"):
            check_number(f"model.{key}", getattr(m, key), 1, lim[f"model.{key}"], integer=True)
        for key in ("init_max_logvar", "init_min_logvar"):
            check_number(f"model.{key}", getattr(m, key), -lim["model.init_logvar"],
                         lim["model.init_logvar"])
        check_number("train.epochs", t.epochs, 0, lim["train.epochs"], integer=True)
        check_number("train.batch_size", t.batch_size, 1, lim["train.batch_size"],
                     integer=True)
        check_number("train.lr_step_epochs", t.lr_step_epochs, 0, lim["train.lr_step_epochs"],
                     integer=True)
        check_number("train.lr", t.lr, 0, lim["train.lr"], lo_open=True)
        check_number("train.eps", t.eps, 0, lim["train.eps"], lo_open=True)
        check_number("train.weight_decay", t.weight_decay, 0, lim["train.weight_decay"])
        check_number("train.logvar_reg", t.logvar_reg, 0, lim["train.logvar_reg"])
        check_number("train.lr_gamma", t.lr_gamma, 0, 1, lo_open=True)
        check_number("train.holdout", t.holdout, 0, 1, hi_open=True)
        for i, b in enumerate(t.betas):
            check_number(f"train.betas[{i}]", b, 0, 1, hi_open=True)

    def _check_planner(self) -> None:
        """The planner's own range checks, run now on a stand-in model (so a bad option
        fails here, naming it, not at trial 1 after trial 0 has flown)."""
        from ionocraft.planners.constrained import MAX_EXHAUSTIVE
        from ionocraft.runtime.config import ConfigError

        pc = self.planner
        if pc.name == "constrained":
            from ionocraft.control.lie_bracket import PRIMITIVE_SETS

            p = len(PRIMITIVE_SETS[pc.primitives])
            if pc.n_candidates == 0 and p ** pc.horizon > MAX_EXHAUSTIVE:
                raise ConfigError(f"planner.n_candidates: 0 (all {p}^{pc.horizon} sequences) "
                                  f"is more than {MAX_EXHAUSTIVE:_}; give n_candidates or a "
                                  "shorter horizon")
            return
        if not pc.options and pc.name == "random":
            return

        class _StandIn:  # the planners' constructors only ask for these
            n_robots = 1

            def returns(self, *args: Any, **kwargs: Any) -> Any:
                raise NotImplementedError

        lo, hi = self.force_range_N
        # the pattern planner is checked on a stand-in pattern (its own takes an optimisation)
        size: dict[str, Any] = ({"preset": self.preset} if pc.name in SAMPLE_FREE
                                else {"n_candidates": pc.n_candidates})
        if pc.name == "pattern":
            size["pattern"] = np.full((2, 4), lo)
        try:
            pc.planner_class(pc.name)(_StandIn(), self.reward, horizon=pc.horizon, low=lo,
                                      high=hi, rng=0, device="cpu", **size, **pc.options)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"planner.options ({pc.name}): {exc}") from None

    @property
    def params(self) -> IonocraftParams:
        """The robot flown: the preset with the robot table and ``noise_std`` applied."""
        p = robot_params(self.preset, self.robot)
        return p if self.noise_std is None else p.replace(noise_std=self.noise_std)

    @property
    def force_range_N(self) -> tuple[float, float]:
        r = self.planner.force_range_N
        return tuple(r) if r is not None else self.params.planner_force_range_N  # type: ignore

    def memory_estimate_bytes(self) -> int:
        """A generous estimate of the peak memory of a run of this configuration: every
        trial's flights and transitions (kept for retraining), the models with their Adam
        state, training minibatches and the planner's candidate rollouts, plus 0.5 GiB for
        the libraries."""
        r, e = self.n_robots, self.model.ensemble
        steps = r * (self.n_trials + 1) * (max(self.max_steps, self.random_steps or 0) + 1)
        data = steps * (136 + 224 + 2 * 4 * 28)
        m, pc = self.model, self.planner
        n_in, n_out = len(m.state_index) + N_ACTIONS, len(m.target_index)
        weights = ((n_in + 1) * m.hidden + (m.layers - 1) * (m.hidden + 1) * m.hidden
                   + (m.hidden + 1) * 2 * n_out)
        models = 0 if self.oracle else r * e * weights * 4 * 4
        n = pc.n_candidates
        if pc.name == "constrained" and n == 0:
            from ionocraft.control.lie_bracket import PRIMITIVE_SETS

            n = len(PRIMITIVE_SETS[pc.primitives]) ** pc.horizon
        plan = r * e * n * (max(m.hidden, 16) * 3 + pc.horizon * 20) * 4
        plan = max(plan, r * n * N_STATES * 8 * 8)  # the true simulator's RK4 buffers
        train = 0 if self.oracle else r * e * self.train.batch_size * m.hidden * m.layers * 16
        return int(data + models + plan + train + 2**29)

    def check_runnable(self, resources: Resources) -> None:
        """Whether this configuration can run with ``resources`` (resolved at the edge:
        :meth:`~ionocraft.runtime.resources.Resources.resolve`), before anything is
        written: the CUDA device exists, and :meth:`memory_estimate_bytes` fits in the
        memory limit (none: no check). Raises ``ConfigError`` naming the key."""

        from ionocraft.runtime.config import ConfigError

        problem = None if self.oracle else resources.device_problem(self.device)
        if problem is not None:
            raise ConfigError(f"device: {problem}; use 'cpu'")
        limit = resources.memory_limit_bytes
        need = self.memory_estimate_bytes()
        if limit is not None and need > limit:
            raise ConfigError(
                f"n_robots = {self.n_robots}, n_trials = {self.n_trials}, max_steps = "
                f"{self.max_steps}, planner.n_candidates = {self.planner.n_candidates}, "
                f"model.hidden = {self.model.hidden}: the run needs about "
                f"{need / 2**30:.1f} GiB of memory, more than the {limit / 2**30:.1f} GiB "
                "available; make it smaller, or raise the limit (IONOCRAFT_MEMORY_LIMIT_GB, "
                "ionocraft mbrl --memory-limit-gb; 0 = no check)")

    def to_dict(self) -> dict[str, Any]:
        """Plain values; ``heading`` only when set and ``robot`` only when not empty (a
        yaw-task run on a preset's robot has the dict, and the fingerprints, of before)."""
        d = asdict(self)
        d["model"] = self.model.to_dict()
        if d["heading"] is None:
            del d["heading"]
        if not d["robot"]:
            del d["robot"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MBRLConfig:
        """From a plain dict (TOML / config.json), through the typed loader
        (:func:`ionocraft.runtime.config.from_dict`): unknown keys, wrong types and bad
        values are a ``ConfigError`` naming the key. Partial ``model`` / ``train`` tables
        are merged onto the chosen ``profile``'s defaults."""
        from ionocraft.runtime.config import ConfigError, check_table
        from ionocraft.runtime.config import from_dict as typed_from_dict

        d = check_table(d, cls, "MBRL config")
        profile = d.get("profile", "published")
        if not isinstance(profile, str):
            raise ConfigError(f"profile: expected a string, got {profile!r}")
        try:
            base_model, base_train = get_profile(profile)
        except ValueError as exc:
            raise ConfigError(f"profile: {exc}") from None
        if isinstance(d.get("model"), dict):
            d["model"] = {**base_model.to_dict(), **d["model"]}
        if isinstance(d.get("train"), dict):
            d["train"] = {**base_train.to_dict(), **d["train"]}
        return typed_from_dict(cls, d)

    def with_(self, **changes: Any) -> MBRLConfig:
        return replace(self, **changes)


def paper_config(**changes: Any) -> MBRLConfig:
    """The published learning experiment: ``paper`` preset, R = 25, 10 trials of 1000 steps,
    random shooting N = 500, H = 5, the code's sliding reward (psi^2 inside 10 deg), the
    re-fly rule, the ``published`` model/training profile."""
    return MBRLConfig(**changes)
