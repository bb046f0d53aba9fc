"""What decides a distillation's numbers (:class:`DistillConfig`), checked when it is made.

A distillation has a teacher (an MBRL configuration: its preset, condition, reward, planner and
model; ``teacher.oracle = true`` plans on the true simulator), ``n_train`` robots whose
flights give the labels and ``n_test`` held-out robots (their own inertia and beta draws under
``variation``) that only the evaluation flies, from held-out start states (``eval_trial``).
The teacher's MBRL run flies all ``n_train + n_test`` robots (each learns its own model);
the student never sees a held-out robot's data.

DAgger (Ross, Gordon & Bagnell 2011): iteration i flies every training robot once for
``teacher.max_steps`` control steps under the mixture beta_i pi* + (1 - beta_i) pi_hat_i,
labels every visited state with the teacher, adds the pairs to the aggregated dataset and
trains the next student from scratch on all of it. ``beta`` lists beta_i per iteration
(beta_0 = 1: the first iteration is the teacher's own flights). Behavioural cloning (``bc``)
is the same loop with beta_i = 1 throughout, so both methods get the same number of teacher
labels per iteration and their curves compare at equal labels.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace
from typing import Any

from ionocraft.mbrl.config import MBRLConfig
from ionocraft.runtime.config import ConfigError, check_number

METHODS = ("dagger", "bc")


def _default_teacher() -> MBRLConfig:
    return MBRLConfig(condition="variation", n_trials=3, reward="progress@20",
                      planner=_tracking_planner())


def _tracking_planner() -> Any:
    from ionocraft.mbrl.config import PlannerConfig

    return PlannerConfig("tracking", 1, 0, {"window_deg": 16.0, "authority": 0.8,
                                            "natural_frequency_rad_s": 20.0})


@dataclass(frozen=True)
class DistillConfig:
    """teacher: the teacher's MBRL configuration (its ``n_robots`` is replaced by
    n_train + n_test). hidden: the student sizes, each a list of hidden widths. last_actions:
    k applied actions in the observation. iterations, beta: DAgger's schedule (one beta per
    iteration, beta_0 = 1). methods: ``dagger`` and/or ``bc``. epochs, batch_size, lr,
    weight_decay: the student's training (Adam on the mean squared error of the normalised
    actions, from scratch each iteration). eval_trial: the trial index whose start states
    and noise streams the held-out evaluation uses (the teacher's run uses 0..n_trials,
    DAgger iteration i uses ``100 + i``). The student of size ``hidden[j]`` is initialised
    and shuffled from stream j (the same for DAgger and BC), so a size's student depends on
    its place in ``hidden``: keep the list to reproduce a result."""

    teacher: MBRLConfig = field(default_factory=_default_teacher)
    n_train: int = 10
    n_test: int = 10
    hidden: tuple[tuple[int, ...], ...] = ((32, 32), (64, 64))
    last_actions: int = 2
    iterations: int = 6
    beta: tuple[float, ...] = (1.0, 0.5, 0.25, 0.0, 0.0, 0.0)
    methods: tuple[str, ...] = METHODS
    epochs: int = 60
    batch_size: int = 256
    lr: float = 3e-3
    weight_decay: float = 0.0
    eval_trial: int = 1000

    LIMITS = {"robots": 100_000, "hidden": 4096, "layers": 8, "last_actions": 64,
              "iterations": 1000, "epochs": 100_000, "batch_size": 10_000_000}

    def __post_init__(self) -> None:
        lim = self.LIMITS
        check_number("n_train", self.n_train, 1, lim["robots"], integer=True)
        check_number("n_test", self.n_test, 1, lim["robots"], integer=True)
        if not self.hidden:
            raise ConfigError("hidden: give at least one student size, e.g. [[32, 32]]")
        for i, h in enumerate(self.hidden):
            if not 1 <= len(h) <= lim["layers"]:
                raise ConfigError(f"hidden[{i}]: 1 to {lim['layers']} hidden layers, got {h}")
            for j, n in enumerate(h):
                check_number(f"hidden[{i}][{j}]", n, 1, lim["hidden"], integer=True)
        check_number("last_actions", self.last_actions, 0, lim["last_actions"], integer=True)
        check_number("iterations", self.iterations, 1, lim["iterations"], integer=True)
        if len(self.beta) != self.iterations:
            raise ConfigError(f"beta: one value per iteration ({self.iterations}), got "
                              f"{len(self.beta)}")
        for i, b in enumerate(self.beta):
            check_number(f"beta[{i}]", b, 0, 1)
        if self.beta[0] != 1.0:
            raise ConfigError("beta[0]: must be 1 (the first iteration flies the teacher: "
                              "there is no student yet)")
        if not self.methods or set(self.methods) - set(METHODS):
            raise ConfigError(f"methods: choose from {list(METHODS)}, got {list(self.methods)}")
        check_number("epochs", self.epochs, 1, lim["epochs"], integer=True)
        check_number("batch_size", self.batch_size, 1, lim["batch_size"], integer=True)
        check_number("lr", self.lr, 0, 10.0, lo_open=True)
        check_number("weight_decay", self.weight_decay, 0, 1e3)
        check_number("eval_trial", self.eval_trial, 0, 2**31 - 1, integer=True)
        if self.teacher.heading is not None:
            from ionocraft.heading.commands import HeadingCommand

            kind = HeadingCommand.parse(self.teacher.heading).kind
            if kind in ("ramp", "sine"):
                raise ConfigError(f"teacher.heading: a {kind} command moves; in the command's "
                                  "frame the teacher holds 0 without the command's rate, so "
                                  "it would not be the teacher that flew it. Distil a step, "
                                  "staircase or hold teacher (the student learns a law of the "
                                  "heading error)")
        if self.teacher.n_trials >= 100:
            raise ConfigError(f"teacher.n_trials: {self.teacher.n_trials} trials would reuse "
                              "the start states of DAgger's trials 100 + i; use fewer than 100")
        if self.eval_trial < self.teacher.n_trials + 1 or 100 <= self.eval_trial < (
                100 + self.iterations):
            raise ConfigError(f"eval_trial: {self.eval_trial} is a trial the teacher's run or "
                              "DAgger flies; held-out start states need another index")

    @property
    def n_robots(self) -> int:
        return self.n_train + self.n_test

    @property
    def teacher_config(self) -> MBRLConfig:
        """The teacher's MBRL run: all n_train + n_test robots."""
        return self.teacher.with_(n_robots=self.n_robots)

    def to_dict(self) -> dict[str, Any]:
        from ionocraft.runtime.config import to_dict

        out: dict[str, Any] = {f.name: to_dict(getattr(self, f.name)) for f in fields(self)}
        out["teacher"] = self.teacher.to_dict()
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DistillConfig:
        """From a plain dict (TOML / JSON): unknown keys and bad values are a
        :class:`~ionocraft.runtime.config.ConfigError` naming the key; ``teacher`` is an
        MBRL table (:meth:`ionocraft.mbrl.MBRLConfig.from_dict`)."""
        from ionocraft.runtime.config import check_table
        from ionocraft.runtime.config import from_dict as typed_from_dict

        d = check_table(d, cls, "distill config")
        teacher = MBRLConfig.from_dict(d.pop("teacher", {}))
        if "hidden" in d:
            d["hidden"] = _tuples(d["hidden"])
        base = typed_from_dict(cls, {k: v for k, v in d.items() if k != "hidden"}
                               | ({"hidden": d["hidden"]} if "hidden" in d else {}))
        return replace(base, teacher=teacher)

    def with_(self, **changes: Any) -> DistillConfig:
        return replace(self, **changes)


def _tuples(value: Any) -> Any:
    if isinstance(value, list | tuple) and all(isinstance(h, list | tuple) for h in value):
        return tuple(tuple(h) for h in value)
    raise ConfigError(f"hidden: expected a list of lists of widths, e.g. [[32, 32]], got "
                      f"{value!r}")
