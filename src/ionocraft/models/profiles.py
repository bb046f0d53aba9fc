"""Model and training configurations, and the named profiles made of them.

:class:`ModelConfig` (architecture, inputs/targets, scaling, propagation) and
:class:`TrainConfig` (Adam, loss, learning-rate schedule, hold-out) are frozen data; a
profile in :data:`PROFILES` is one of each. ``published`` (``PAPER_MODEL``/``PAPER_TRAIN``,
the published implementation's model and training, the ``paper`` default) and
``full_state`` (our earlier 12-state black box). Both: Adam, lr 0.0025, batch 18, 17 epochs,
3 hidden layers of width 250, one model per robot. :mod:`ionocraft.models.train` runs them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from ionocraft.models.data import input_index
from ionocraft.models.dynamics import ANGLE_MODES, PROPAGATIONS
from ionocraft.models.mlp import ACTIVATIONS, MLPSpec
from ionocraft.params import N_ACTIONS, N_STATES


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser settings and the training loss.

    lr, batch_size, epochs, betas, eps, weight_decay: Adam over minibatches.
    loss: ``"mean"`` -- per-row Gaussian NLL averaged over dimensions and rows, plus
    ``logvar_reg / out_dim`` x the PETS penalty sum(max_lv) - sum(min_lv); ``"sum"`` -- the
    published loss, summed over the minibatch's rows and dimensions,
    sum [(y - mu)^2 exp(-lv) + lv] + ``logvar_reg`` x (sum(max_lv) - sum(min_lv)).
    lr_step_epochs, lr_gamma: step decay, lr_epoch = lr x gamma^(epoch // step) (torch's
    ``StepLR`` stepped once per epoch; 0 = constant lr).
    holdout: fraction of each robot's newest rows held out as its test set (0 = train on
    all; published: 0.2, the oldest 80 % train, unshuffled split).
    drop_final_transition: drop each flight's last transition from the data (published).
    bootstrap: ensemble members train on resamples of their robot's data.
    """

    lr: float = 0.0025
    batch_size: int = 18
    epochs: int = 17
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    weight_decay: float = 0.0
    logvar_reg: float = 0.01
    bootstrap: bool = True
    loss: str = "mean"
    lr_step_epochs: int = 0
    lr_gamma: float = 1.0
    holdout: float = 0.0
    drop_final_transition: bool = False

    def __post_init__(self) -> None:
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        if self.batch_size < 1 or self.epochs < 0:
            raise ValueError("batch_size must be >= 1 and epochs >= 0")
        if not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"betas must lie in [0, 1), got {self.betas!r}")
        if self.weight_decay < 0 or self.logvar_reg < 0:
            raise ValueError("weight_decay and logvar_reg must be >= 0")
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r}; choose from {LOSSES}")
        if self.lr_step_epochs < 0 or not (0 < self.lr_gamma <= 1):
            raise ValueError("lr_step_epochs must be >= 0 and lr_gamma in (0, 1]")
        if not 0 <= self.holdout < 1:
            raise ValueError(f"holdout must lie in [0, 1), got {self.holdout!r}")

    def lr_at(self, epoch: int) -> float:
        """Learning rate of ``epoch`` (0-based) under the step schedule."""
        if self.lr_step_epochs <= 0:
            return self.lr
        return self.lr * self.lr_gamma ** (epoch // self.lr_step_epochs)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


LOSSES = ("mean", "sum")
SCALING_CHOICES = ("standard", "minmax")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and use of the per-robot models.

    hidden, layers, activation, init: the MLP (see :mod:`ionocraft.models.mlp`).
    ensemble: E members per robot (1 = paper). inputs: states fed to the network, targets:
    states whose change it predicts (names in :data:`ionocraft.models.data.INPUT_SETS` or
    explicit indices; ``"published"`` = psi, theta, phi, omega). state_scaling,
    action_scaling, target_scaling: ``standard`` (mean/std) or ``minmax`` (range to [-1, 1]).
    init_max_logvar, init_min_logvar: initial soft log-variance bounds (learned).
    propagation: ``mean``/``random``/``fixed`` (ensembles). sample: add aleatoric noise.
    angles: ``"learned"`` (black box) or ``"kinematic"`` (Euler-angle change integrated
    from the predicted body rates; see :mod:`ionocraft.models.dynamics`).
    """

    hidden: int = 250
    layers: int = 3
    activation: str = "relu"
    ensemble: int = 1
    inputs: str | tuple[int, ...] = "all"
    propagation: str = "mean"
    sample: bool = False
    angles: str = "learned"
    targets: str | tuple[int, ...] = "all"
    init: str = "uniform"
    state_scaling: str = "standard"
    action_scaling: str = "standard"
    target_scaling: str = "standard"
    init_max_logvar: float = 0.5
    init_min_logvar: float = -10.0

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1 or self.ensemble < 1:
            raise ValueError("hidden, layers and ensemble must be >= 1")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; choose from "
                             f"{sorted(ACTIVATIONS)}")
        if self.propagation not in PROPAGATIONS:
            raise ValueError(f"unknown propagation {self.propagation!r}; choose from "
                             f"{PROPAGATIONS}")
        # any system's indices: the width they must fit is checked by indices(n_states) once
        # the data say it; here, the smallest width they fit (at least the ionocraft's)
        width = max([N_STATES] + [1 + int(i) for key in ("inputs", "targets")
                                  if not isinstance(getattr(self, key), str)
                                  for i in getattr(self, key)])
        _, targets = self.indices(width)
        if self.angles not in ANGLE_MODES:
            raise ValueError(f"unknown angles mode {self.angles!r}; choose from {ANGLE_MODES}")
        if self.angles == "kinematic" and not {9, 10, 11} <= set(targets):
            raise ValueError("angles = 'kinematic' needs the body rates (9, 10, 11) among the "
                             "targets")
        for key in ("state_scaling", "action_scaling", "target_scaling"):
            if getattr(self, key) not in SCALING_CHOICES:
                raise ValueError(f"{key} must be one of {SCALING_CHOICES}, got "
                                 f"{getattr(self, key)!r}")
        self.spec(width)  # validates init and the log-variance bounds

    @property
    def state_index(self) -> tuple[int, ...]:
        """The input states of the ionocraft (12 states); :meth:`indices` for any system."""
        return input_index(self.inputs)

    @property
    def target_index(self) -> tuple[int, ...]:
        return input_index(self.targets)

    def indices(self, n_states: int = N_STATES) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(input states, target states) of a system with ``n_states`` states."""
        return input_index(self.inputs, n_states), input_index(self.targets, n_states)

    def spec(self, n_states: int = N_STATES, n_actions: int = N_ACTIONS) -> MLPSpec:
        """The network of a system with ``n_states`` states and ``n_actions`` actions
        (default: the ionocraft's 12 and 4)."""
        sidx, tidx = self.indices(n_states)
        return MLPSpec(len(sidx) + n_actions, len(tidx), self.hidden, self.layers,
                       self.activation, self.init_max_logvar, self.init_min_logvar, self.init)

    def input_scaling(self, n_states: int = N_STATES, n_actions: int = N_ACTIONS) -> list[str]:
        """Per input column: the states' scaling, then the actions'."""
        return ([self.state_scaling] * len(self.indices(n_states)[0])
                + [self.action_scaling] * n_actions)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("inputs", "targets"):
            if isinstance(getattr(self, key), tuple):
                d[key] = list(getattr(self, key))
        return d


PUBLISHED_MODEL = ModelConfig(activation="flipped_swish", inputs="published",
                              targets="published", init="orthogonal",
                              action_scaling="minmax", target_scaling="minmax",
                              init_max_logvar=1.0, init_min_logvar=-1.0)
"""The published dynamics model: [psi, theta, phi, omega] + 4 actions in, the changes of those
six states out; 3 x 250 hidden, x sigmoid(-x), orthogonal weights; states standardised,
actions and targets min/max-scaled to [-1, 1]; log-variance bounds start at +1 / -1."""
PUBLISHED_TRAIN = TrainConfig(loss="sum", lr_step_epochs=6, lr_gamma=0.7, holdout=0.2,
                              drop_final_transition=True)
"""The published training: summed loss + 0.01 x bound penalty, Adam 0.0025, batch 18, 17
epochs, lr x 0.7 every 6 epochs, oldest 80 % of the rows train (newest 20 % test), each
flight's final transition dropped."""
FULL_STATE_MODEL = ModelConfig()
"""Our earlier black box: all 12 states in and out, ReLU, standardised everything."""
FULL_STATE_TRAIN = TrainConfig()
"""Its training: per-dimension mean NLL, constant lr, all rows."""

PROFILES: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "published": (PUBLISHED_MODEL, PUBLISHED_TRAIN),
    "full_state": (FULL_STATE_MODEL, FULL_STATE_TRAIN),
}
"""Model/training profiles by name: the pieces are data, one trainer runs them all."""
PAPER_MODEL, PAPER_TRAIN = PROFILES["published"]


def get_profile(name: str) -> tuple[ModelConfig, TrainConfig]:
    """(ModelConfig, TrainConfig) of a profile in :data:`PROFILES`."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown model profile {name!r}; choose from {sorted(PROFILES)}"
                         ) from None

