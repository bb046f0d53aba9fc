"""Model-based RL trials on many robots (paper Sec. "Data-driven Control: MBRL").

R independent agents -- one robot and one learned model each -- are simulated and planned
together in one process. Trial 0 flies random actions; every later trial first retrains each
robot's model from scratch on all of that robot's data so far, then flies an MPC flight of up
to ``max_steps`` control steps (1000 = 10 s), stopping a robot at a crash
(|theta| or |phi| > 45 deg).

Unit of work. :func:`run_trial` is one trial for all robots: its inputs are the configuration,
the trial index and each robot's data so far (plain arrays); its outputs are the flights (plain
arrays), the per-robot records and the model it trained. Every random draw of trial k of robot
r comes from a ``numpy.random.SeedSequence(seed, spawn_key=(r, k, purpose))`` stream, never
from state carried between trials, so

* a run killed after trial k resumes from the saved flights of trials 0..k alone (data arrays;
  the weights are saved too, but can be re-derived);
* robot r's numbers do not depend on which other robots share its process (per-robot
  generators everywhere, and batched training/planning equal per-robot training/planning), so
  units of work ``robot x condition x seed`` can run anywhere (e.g. on Ray) and be merged.

Conditions: ``nominal`` (symmetric nominal inertia, start at rest), ``variation`` (I_xx, I_yy
each x U(0.85, 1.15) per robot, kept for all its trials; initial roll/pitch U(+-a) each
trial), ``attitude`` (nominal inertia, random initial roll/pitch; the paper's mimic run).

Per robot and trial we record (definitions in ``docs/definitions.md``): ``yaw_rate_deg_s``
= |psi_end - psi_start| / flight time; ``published_metric_deg_s`` = max|psi| over the flight / 10 s;
``flight_time_s``; ``crashed``; ``model_data_s`` (seconds of data the flown model was trained
on) and ``data_s`` (after this trial); ``train_nll`` (flown model on its training data) and
``test_nll`` (on this trial's new data, which it never saw).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from ionocraft.models import (
    LearnedDynamics,
    ModelConfig,
    TrainConfig,
    Transitions,
    evaluate_nll,
    get_profile,
    train_dynamics,
)
from ionocraft.params import N_ACTIONS, N_STATES, PHI, THETA, IonocraftParams, get_preset
from ionocraft.planners import (
    CEM,
    MPPI,
    PLANNERS,
    ConstrainedShooting,
    PatternShooting,
    RandomShooting,
    TrueDynamics,
)
from ionocraft.rewards import angle_jumps, get_reward
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.rollout import Rollout, rollout
from ionocraft.seeding import np_rng, torch_generator
from ionocraft.seeding import seed_sequence as seed_sequence  # re-exported (its old home)
from ionocraft.sim import BatchSimulator

CONDITIONS: dict[str, tuple[bool, bool]] = {
    "nominal": (False, False),
    "variation": (True, True),
    "attitude": (False, True),
}
"""condition -> (inertia variation, random initial roll/pitch)."""

PLANNER_NAMES = tuple(PLANNERS)
DEFAULT_CANDIDATES = {"random": 500, "constrained": 500, "cem": 100, "mppi": 500, "pattern": 0}
"""Candidates per iteration when a :class:`PlannerConfig` names none (CEM: 5 iterations x
100, about random shooting's 500 per step; pattern: 0, its P phases x scales); Python, config
files and the CLI all use these."""
# purposes of the seed streams
_ROBOT, _INIT, _NOISE, _ACT, _MODEL = range(5)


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
                     0 if self.name in ("constrained", "pattern") else 1,
                     self.LIMITS["n_candidates"],
                     integer=True)
        if self.name == "pattern" and self.n_candidates:
            raise ConfigError("planner.n_candidates: the pattern planner's candidates are its "
                              "pattern's phases x scales; leave n_candidates at 0")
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
    refly_jump_deg: the published re-fly rule -- a robot's flight in which any Euler angle
    changes by more than this in one control step is discarded and flown again with fresh
    random streams (at most ``refly_attempts`` times; then the last flight is kept and
    recorded as such); 0 = off; None = 5 deg for the ``paper`` preset (the published rule;
    there such jumps are rare: random-action flights move <= 2 deg per step) and off for
    other presets (the ``physical`` robot turns > 5 deg per step in every flight that
    tumbles, so the rule would re-fly every crash). Applies to the learning trials, not to
    reference flights.

    Every value is checked when the config is made (types, NaN, ranges, the upper bounds in
    :attr:`LIMITS`, the planner's options), each problem a
    :class:`~ionocraft.runtime.config.ConfigError` (a ``ValueError``) naming the key.
    Whether it can run *here* (the CUDA device exists, the run fits in memory) is
    :meth:`check_runnable`, called before a run writes anything.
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
    refly_jump_deg: float | None = None
    refly_attempts: int = 10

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
        from ionocraft.runtime.config import ConfigError, check_fields, check_number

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
        dev, sep, index = self.device.partition(":")
        if not (self.device in ("cpu", "cuda") or (
                dev == "cuda" and sep and index.isascii() and index.isdigit())):
            raise ConfigError(f"device: must be 'cpu', 'cuda' or 'cuda:N', got "
                              f"{self.device!r}")
        m, t = self.model, self.train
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
        self._check_planner()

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
        size = ({"pattern": np.full((2, 4), lo)} if pc.name == "pattern"
                else {"n_candidates": pc.n_candidates})
        try:
            pc.planner_class(pc.name)(_StandIn(), self.reward, horizon=pc.horizon, low=lo,
                                      high=hi, rng=0, device="cpu", **size, **pc.options)
        except (ValueError, TypeError) as exc:
            raise ConfigError(f"planner.options ({pc.name}): {exc}") from None

    @property
    def params(self) -> IonocraftParams:
        p = get_preset(self.preset)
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

    def check_runnable(self, memory_limit_gb: float | None = None) -> None:
        """Whether this configuration can run here, before anything is written: the CUDA
        device exists (``torch.cuda``), and :meth:`memory_estimate_bytes` fits in
        ``memory_limit_gb`` (default: the environment variable ``IONOCRAFT_MEMORY_LIMIT_GB``,
        else this machine's memory; 0 = no check). Raises ``ConfigError`` naming the key."""
        import os

        from ionocraft.runtime.config import ConfigError

        dev, _, index = self.device.partition(":")
        if dev == "cuda" and not self.oracle:
            count = torch.cuda.device_count() if torch.cuda.is_available() else 0
            if int(index or 0) >= count:
                have = (f"cuda:0 .. cuda:{count - 1}" if count else "no CUDA device")
                raise ConfigError(f"device: {self.device!r} is not available here ({have}; "
                                  "torch.cuda); use 'cpu'")
        if memory_limit_gb is None:
            env = os.environ.get("IONOCRAFT_MEMORY_LIMIT_GB", "").strip()
            try:
                memory_limit_gb = float(env) if env else None
            except ValueError:
                raise ConfigError(f"IONOCRAFT_MEMORY_LIMIT_GB must be a number of GiB (0 = no "
                                  f"check), got {env!r}") from None
        if memory_limit_gb is not None and not memory_limit_gb >= 0:
            raise ConfigError(f"memory limit must be >= 0 GiB (0 = no check), got "
                              f"{memory_limit_gb!r}")
        if memory_limit_gb == 0:
            return
        limit = (memory_limit_gb * 2**30 if memory_limit_gb is not None
                 else self._memory_here())
        need = self.memory_estimate_bytes()
        if limit and need > limit:
            raise ConfigError(
                f"n_robots = {self.n_robots}, n_trials = {self.n_trials}, max_steps = "
                f"{self.max_steps}, planner.n_candidates = {self.planner.n_candidates}, "
                f"model.hidden = {self.model.hidden}: the run needs about "
                f"{need / 2**30:.1f} GiB of memory, more than the {limit / 2**30:.1f} GiB "
                "available; make it smaller, or raise the limit (IONOCRAFT_MEMORY_LIMIT_GB, "
                "ionocraft mbrl --memory-limit-gb; 0 = no check)")

    @staticmethod
    def _memory_here() -> float:
        """This machine's memory in bytes (or its cgroup's limit, if lower); 0 if unknown."""
        import os

        total = 0.0
        try:
            total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
        except (ValueError, OSError, AttributeError):
            pass
        for path in ("/sys/fs/cgroup/memory.max",
                     "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
            try:
                with open(path) as fh:
                    value = fh.read().strip()
            except OSError:
                continue
            if value.isdigit() and 0 < int(value) < (total or float("inf")):
                total = float(value)
        return total

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> MBRLConfig:
        """From a plain dict (TOML / config.json), through the typed loader
        (:func:`ionocraft.runtime.config.from_dict`): unknown keys, wrong types and bad
        values are a ``ConfigError`` naming the key. Partial ``model`` / ``train`` tables
        are merged onto the chosen ``profile``'s defaults."""
        from ionocraft.runtime.config import ConfigError
        from ionocraft.runtime.config import from_dict as typed_from_dict

        if not isinstance(d, dict):
            raise ConfigError(f"MBRL config: expected a table, got {type(d).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown MBRL config key(s) {unknown}; known: {sorted(known)}")
        d = dict(d)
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


# --------------------------------------------------------------------------- seeding
# seed_sequence, np_rng, torch_generator: defined in ionocraft.seeding (imported above)


def build_robots(config: MBRLConfig, robots: Sequence[int] | None = None) -> RobotBatch:
    """The run's robots (one per agent); with inertia variation each robot's own draw."""
    params = config.params
    ids = range(config.n_robots) if robots is None else robots
    inertia_var, _ = CONDITIONS[config.condition]
    if not inertia_var:
        return RobotBatch.nominal(params, len(list(ids)))
    parts = [RobotBatch.sample(params, 1, np_rng(config.seed, r, 0, _ROBOT)) for r in ids]
    return RobotBatch(params, np.concatenate([p.inertia for p in parts]),
                      np.concatenate([p.mass_kg for p in parts]),
                      np.concatenate([p.beta for p in parts]))


def initial_state_batch(config: MBRLConfig, trial: int,
                        robots: Sequence[int] | None = None,
                        attempts: Sequence[int] | NDArray[np.integer[Any]] | None = None,
                        ) -> NDArray[np.float64]:
    """(R, 12) start states of ``trial``: at rest, or with random roll/pitch (condition)."""
    params = config.params
    ids = list(range(config.n_robots) if robots is None else robots)
    att = [0] * len(ids) if attempts is None else list(attempts)
    _, random_att = CONDITIONS[config.condition]
    if not random_att:
        return initial_states(params, len(ids))
    return np.concatenate([initial_states(params, 1, np_rng(config.seed, r, trial, _INIT, a),
                                          random_attitude=True)
                           for r, a in zip(ids, att, strict=True)])


# --------------------------------------------------------------------------- controllers
class Controller:
    """``act(states (k, 12), index (k,)) -> forces (k, 4)`` for the k robots still flying."""

    name = "controller"

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        pass

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        raise NotImplementedError

    def choices(self) -> NDArray[np.int64] | None:
        """Index of the primitive chosen at the last step (constrained planner), else None."""
        return None


class RandomController(Controller):
    """Each thruster U(low, high) every step, from each robot's own generator."""

    name = "random"

    def __init__(self, low: float, high: float, rngs: Sequence[np.random.Generator]) -> None:
        self.low, self.high, self.rngs = low, high, list(rngs)

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.stack([self.rngs[int(r)].uniform(self.low, self.high, N_ACTIONS)
                         for r in index]) if len(index) else np.zeros((0, N_ACTIONS))


class ConstantController(Controller):
    """The same forces for every robot and step (hover: m g / 4 per thruster)."""

    def __init__(self, forces: Sequence[float], name: str = "hover") -> None:
        self.forces = np.asarray(forces, dtype=float).reshape(N_ACTIONS)
        self.name = name

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.repeat(self.forces[None], len(index), axis=0)


class SubsetController(Controller):
    """Flies some of a controller's robots: local robot i is robot ``members[i]`` of ``ctrl``
    (re-flown flights plan with the full run's model and generators)."""

    def __init__(self, ctrl: Controller,
                 members: Sequence[int] | NDArray[np.integer[Any]]) -> None:
        self.ctrl = ctrl
        self.members = np.asarray(members, dtype=np.int64)
        self.name = ctrl.name

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.ctrl.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return self.ctrl.act(states, self.members[np.asarray(index, dtype=np.int64)])

    def choices(self) -> NDArray[np.int64] | None:
        return self.ctrl.choices()


class PlannerController(Controller):
    """A planner of :mod:`ionocraft.planners` as a controller."""

    name = "mpc"

    def __init__(self, planner: Any) -> None:
        self.planner = planner

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.planner.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        return np.asarray(self.planner.plan(states, index), dtype=float)

    def choices(self) -> NDArray[np.int64] | None:
        return getattr(self.planner, "last_choice", None)


class OpenLoopController(Controller):
    """An open-loop controller with ``reset()`` and ``act(states (B, 12)) -> (B, 4)`` that
    acts on all robots in step (e.g. ``LieBracketController``)."""

    def __init__(self, ctrl: Any, n_robots: int, name: str = "lie_bracket") -> None:
        self.ctrl, self.n_robots, self.name = ctrl, n_robots, name

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.ctrl.reset()

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        u = np.asarray(self.ctrl.act(np.zeros((self.n_robots, N_STATES))), dtype=float)
        return u[np.asarray(index, dtype=np.int64)]


def primitive_set(name: str = "published") -> dict[str, Sequence[float]]:
    """The Lie-bracket primitive set (``ionocraft.control.lie_bracket.PRIMITIVE_SETS``)."""
    from ionocraft.control.lie_bracket import PRIMITIVE_SETS

    try:
        return dict(PRIMITIVE_SETS[name])
    except KeyError:
        raise ValueError(f"unknown primitive set {name!r}; choose from "
                         f"{sorted(PRIMITIVE_SETS)}") from None


def make_planner(config: MBRLConfig, model: Any, generators: Sequence[torch.Generator]) -> Any:
    """The configured planner over ``model`` (learned or true dynamics)."""
    pc = config.planner
    lo, hi = config.force_range_N
    common: dict[str, Any] = {"horizon": pc.horizon, "rng": list(generators),
                              "device": config.device if not config.oracle else "cpu"}
    opts = dict(pc.options)
    if pc.name == "random":
        return RandomShooting(model, config.reward, n_candidates=pc.n_candidates, low=lo,
                              high=hi, **common, **opts)
    if pc.name == "constrained":
        return ConstrainedShooting(model, config.reward, primitives=primitive_set(pc.primitives),
                                   n_candidates=pc.n_candidates or None, **common, **opts)
    if pc.name == "pattern":
        return PatternShooting(model, config.reward, preset=config.preset, low=lo, high=hi,
                               **common, **opts)
    cls = CEM if pc.name == "cem" else MPPI
    return cls(model, config.reward, n_candidates=pc.n_candidates, low=lo, high=hi, **common,
               **opts)


# --------------------------------------------------------------------------- flights
Flights = Rollout
"""R flights of one trial (:class:`ionocraft.rollout.Rollout`)."""


def fly(controller: Controller, params: IonocraftParams, robots: RobotBatch,
        x0: NDArray[np.float64], noise_rngs: Sequence[np.random.Generator] | None,
        max_steps: int, noise_std: float | None = None) -> Rollout:
    """Fly R robots together (one batch, one kernel call per step) until each stops.

    Each robot's state noise comes from its own generator (``noise_rngs[r]``), so its flight
    does not depend on the others'; the controller acts on all flying robots at once.
    """
    sigma = params.noise_std if noise_std is None else noise_std
    sim = BatchSimulator(params, robots, noise_std=sigma,
                         rng=None if noise_rngs is None else list(noise_rngs))
    return rollout(controller, sim, x0, max_steps)


# --------------------------------------------------------------------------- one trial
@dataclass
class TrialResult:
    """Outputs of one trial (all robots): records, flights, the flown model (or None)."""

    trial: int
    records: list[dict[str, Any]]
    flights: Flights
    dynamics: LearnedDynamics | None
    train_s: float


def train_models(config: MBRLConfig, trial: int, data: Sequence[Transitions],
                 robots: Sequence[int] | None = None) -> tuple[LearnedDynamics, float,
                                                                NDArray[np.float64]]:
    """Each robot's model for ``trial``, trained from scratch on its data (trials < trial):
    (dynamics, seconds, held-out NLL per robot -- NaN without a holdout)."""
    ids = list(range(config.n_robots) if robots is None else robots)
    gens = [torch_generator(config.seed, r, trial, _MODEL) for r in ids]
    t0 = time.perf_counter()
    dyn, fit = train_dynamics(data, config.model, config.train, gens, device=config.device,
                              control_dt_s=config.params.control_dt_s)
    held = fit.holdout_nll if fit.holdout_nll is not None else np.full(len(ids), np.nan)
    return dyn, time.perf_counter() - t0, held


def _trial_controller(config: MBRLConfig, trial: int, ids: Sequence[int], model: Any,
                      attempts: Sequence[int] | NDArray[np.integer[Any]]) -> Controller:
    """Trial 0: random actions; later: the configured planner over ``model`` (robot j of the
    model is run robot ``ids[j]``). Robot j's draws come from its ``attempts[j]`` streams."""
    lo, hi = config.force_range_N
    if trial == 0:
        return RandomController(lo, hi, [np_rng(config.seed, r, 0, _ACT, a)
                                         for r, a in zip(ids, attempts, strict=True)])
    gens = [torch_generator(config.seed, r, trial, _ACT, a)
            for r, a in zip(ids, attempts, strict=True)]
    return PlannerController(make_planner(config, model, gens))


def fly_trial(config: MBRLConfig, trial: int, ids: Sequence[int], batch: RobotBatch,
              model: Any) -> tuple[Flights, NDArray[np.int64]]:
    """Fly one trial of the robots ``ids``, with the re-fly rule (``refly_jump_deg``).

    Returns the kept flights and, per robot, how many times its flight was flown again.
    A re-flown robot gets fresh start-state, noise and action streams (``attempt`` k of
    :func:`seed_sequence`), so whether and how a robot is re-flown does not depend on the
    others.
    """
    params = config.params
    n = len(ids)
    steps = (config.random_steps or config.max_steps) if trial == 0 else config.max_steps
    attempts = np.zeros(n, dtype=np.int64)
    x0 = initial_state_batch(config, trial, ids)
    noise = [np_rng(config.seed, r, trial, _NOISE) for r in ids]
    flights = fly(_trial_controller(config, trial, ids, model, attempts), params, batch, x0,
                  noise, steps)
    if not config.refly_jump_deg:
        return flights, attempts
    limit = np.radians(float(config.refly_jump_deg))
    redo = np.flatnonzero(angle_jumps(flights.states, limit))
    while redo.size:
        redo = redo[attempts[redo] < config.refly_attempts]
        if not redo.size:
            break
        attempts[redo] += 1
        sub_ids = [ids[int(j)] for j in redo]
        ctrl = SubsetController(_trial_controller(config, trial, ids, model, attempts), redo)
        x0 = initial_state_batch(config, trial, sub_ids, attempts[redo])
        noise = [np_rng(config.seed, ids[int(j)], trial, _NOISE, int(attempts[j]))
                 for j in redo]
        again = fly(ctrl, params, batch.subset(redo), x0, noise, steps)
        flights = flights.with_rows(redo, again)
        redo = redo[angle_jumps(again.states, limit)]
    return flights, attempts


def run_trial(config: MBRLConfig, trial: int, data: Sequence[Transitions],
              robots: Sequence[int] | None = None) -> TrialResult:
    """One trial for the robots ``robots`` (default all): train (trial >= 1), fly, record.

    Args:
        config: the run.
        trial: 0 = random actions; >= 1 = MPC with a model trained on ``data``.
        data: per robot, all its transitions from trials 0..trial-1 (ignored for trial 0 and
            for the oracle).
        robots: robot ids (for units of work over a subset of the run's robots).
    """
    params = config.params
    ids = list(range(config.n_robots) if robots is None else robots)
    batch = build_robots(config, ids)
    dyn: LearnedDynamics | None = None
    train_s = 0.0
    held = np.full(len(ids), np.nan)
    model: Any = None
    if trial > 0:
        if config.oracle:
            model = TrueDynamics(params, batch)
        else:
            dyn, train_s, held = train_models(config, trial, data, ids)
            model = dyn
    flights, reflown = fly_trial(config, trial, ids, batch, model)
    metrics = flights.metrics(config.max_steps)
    dt = params.control_dt_s
    drop = config.train.drop_final_transition
    new = [flights.transitions(j, drop) for j in range(len(ids))]
    jumped = (angle_jumps(flights.states, np.radians(float(config.refly_jump_deg)))
              if config.refly_jump_deg else np.zeros(len(ids), dtype=bool))
    train_nll = test_nll = np.full(len(ids), np.nan)
    if dyn is not None:
        train_nll = evaluate_nll(dyn, data)
        test_nll = evaluate_nll(dyn, new)
    records = []
    for j, r in enumerate(ids):
        model_s = 0.0 if trial == 0 or config.oracle else len(data[j]) * dt
        prior_s = len(data[j]) * dt if len(data) > j else 0.0
        rec: dict[str, Any] = {
            "condition": config.condition, "seed": config.seed, "trial": trial, "robot": r,
            "controller": "random_actions" if trial == 0 else (
                ("oracle_" if config.oracle else "mbrl_") + config.planner.name),
            "reward": config.reward,
        }
        rec.update({k: float(v[j]) for k, v in metrics.items()})
        rec["crashed"] = bool(flights.crashed[j])
        rec["steps"] = int(flights.steps[j])
        rec["model_data_s"] = model_s
        rec["data_s"] = prior_s + len(new[j]) * dt
        rec["train_nll"] = float(train_nll[j])
        rec["test_nll"] = float(test_nll[j])
        rec["holdout_nll"] = float(held[j])
        rec["reflown"] = int(reflown[j])
        rec["angle_jump"] = bool(jumped[j])
        rec["plan_ms"] = flights.plan_ms
        rec["train_s"] = train_s
        rec["inertia_xx_scale"] = float(batch.inertia[j, 0, 0] / params.inertia[0, 0])
        rec["inertia_yy_scale"] = float(batch.inertia[j, 1, 1] / params.inertia[1, 1])
        records.append(rec)
    return TrialResult(trial, records, flights, dyn, train_s)


# --------------------------------------------------------------------------- the run
@dataclass
class MBRLRun:
    """All trials of a run: records (one dict per robot and trial) and flights per trial."""

    config: MBRLConfig
    records: list[dict[str, Any]] = field(default_factory=list)
    flights: list[Flights] = field(default_factory=list)
    data: list[Transitions] = field(default_factory=list)
    dynamics: LearnedDynamics | None = None


def run_mbrl(config: MBRLConfig, *, on_trial: Callable[[TrialResult, MBRLRun], None] | None
             = None, start: MBRLRun | None = None) -> MBRLRun:
    """Trial 0 (random) then ``n_trials`` MPC trials, retraining after every trial.

    Args:
        config: the run.
        on_trial: called after each trial (write files, show progress).
        start: a partial run to continue (its flights give the data; trials already in it are
            not re-run).
    """
    run = start if start is not None else MBRLRun(config)
    if not run.data:
        run.data = [Transitions.empty() for _ in range(config.n_robots)]
    done = len(run.flights)
    for trial in range(done, config.n_trials + 1):
        res = run_trial(config, trial, run.data)
        run.records.extend(res.records)
        run.flights.append(res.flights)
        drop = config.train.drop_final_transition
        run.data = [Transitions.concat([run.data[j], res.flights.transitions(j, drop)])
                    for j in range(config.n_robots)]
        run.dynamics = res.dynamics
        if on_trial is not None:
            on_trial(res, run)
    return run


# --------------------------------------------------------------------------- references
def level_reward(x: Any, u: Any = None) -> Any:
    """-(theta^2 + phi^2): keep level, no interest in yaw (the ``level`` null baseline)."""
    return -(x[..., THETA] * x[..., THETA] + x[..., PHI] * x[..., PHI])


def reference_controller(kind: str, config: MBRLConfig, trial: int,
                         batch: RobotBatch) -> Controller:
    """``hover`` (m g / 4 each thruster), ``level`` (random shooting over the true simulator
    with the yaw-blind reward -(theta^2 + phi^2): the yaw that noise alone produces on a robot
    that is kept level and does not crash), ``random``, ``lie_bracket`` (eps 0.08 s, published
    primitives), ``oracle`` (the configured planner and reward over the true simulator)."""
    params = config.params
    ids = range(len(batch))
    lo, hi = config.force_range_N
    if kind == "hover":
        return ConstantController([params.hover_force_N] * 4, "hover")
    if kind == "random":
        return RandomController(lo, hi, [np_rng(config.seed, r, trial, _ACT) for r in ids])
    if kind == "lie_bracket":
        from ionocraft.control.lie_bracket import LieBracketController

        lb = LieBracketController(eps_s=0.08, primitive_set="published",
                                  control_dt_s=params.control_dt_s)
        return OpenLoopController(lb, len(batch), "lie_bracket")
    if kind == "oracle":
        gens = [torch_generator(config.seed, r, trial, _ACT) for r in ids]
        return PlannerController(make_planner(config.with_(oracle=True),
                                              TrueDynamics(params, batch), gens))
    if kind == "level":
        gens = [torch_generator(config.seed, r, trial, _ACT) for r in ids]
        return PlannerController(RandomShooting(
            TrueDynamics(params, batch), level_reward, horizon=config.planner.horizon,
            n_candidates=500, low=lo, high=hi, rng=gens))
    raise ValueError(f"unknown reference {kind!r}; choose from {REFERENCES}")


REFERENCES = ("hover", "level", "random", "lie_bracket", "oracle")


def run_reference(kind: str, config: MBRLConfig, trials: Sequence[int] = (1,), *,
                  noise: bool = True) -> tuple[list[dict[str, Any]], list[Flights]]:
    """Fly a reference controller on the run's robots, with the start states and noise streams
    of the given MPC trials (common random numbers). ``noise=False``: noise-free flights."""
    params = config.params
    batch = build_robots(config)
    records: list[dict[str, Any]] = []
    all_flights = []
    for trial in trials:
        x0 = initial_state_batch(config, trial)
        rngs = [np_rng(config.seed, r, trial, _NOISE) for r in range(config.n_robots)]
        ctrl = reference_controller(kind, config, trial, batch)
        fl = fly(ctrl, params, batch, x0, rngs if noise else None, config.max_steps,
                 noise_std=None if noise else 0.0)
        m = fl.metrics(config.max_steps)
        for j in range(config.n_robots):
            rec: dict[str, Any] = {"condition": config.condition, "seed": config.seed,
                                   "trial": trial, "robot": j,
                                   "controller": kind if noise else kind + "_noise_free",
                                   "reward": config.reward}
            rec.update({k: float(v[j]) for k, v in m.items()})
            rec["crashed"] = bool(fl.crashed[j])
            rec["steps"] = int(fl.steps[j])
            rec["plan_ms"] = fl.plan_ms
            records.append(rec)
        all_flights.append(fl)
    return records, all_flights


def summarize(records: Sequence[dict[str, Any]], key: str = "yaw_rate_deg_s") -> (
    list[dict[str, Any]]
):
    """Per (controller, trial): median, 35/65/5/95th percentiles, max, crash rate."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for rec in records:
        groups.setdefault((str(rec["controller"]), int(rec["trial"])), []).append(rec)
    out = []
    for (ctrl, trial), recs in sorted(groups.items(), key=lambda kv: (kv[0][1], kv[0][0])):
        v = np.array([float(r[key]) for r in recs])
        pub = np.array([float(r["published_metric_deg_s"]) for r in recs])
        out.append({
            "controller": ctrl, "trial": trial, "n": len(recs),
            "median": float(np.nanmedian(v)), "p5": float(np.nanpercentile(v, 5)),
            "p35": float(np.nanpercentile(v, 35)), "p65": float(np.nanpercentile(v, 65)),
            "p95": float(np.nanpercentile(v, 95)), "max": float(np.nanmax(v)),
            "published_median": float(np.nanmedian(pub)),
            "published_max": float(np.nanmax(pub)),
            "crash_rate": float(np.mean([bool(r["crashed"]) for r in recs])),
            "mean_flight_time_s": float(np.mean([float(r["flight_time_s"]) for r in recs])),
            "model_data_s_median": float(np.median([float(r.get("model_data_s", 0.0) or 0.0)
                                                    for r in recs])),
        })
    return out
