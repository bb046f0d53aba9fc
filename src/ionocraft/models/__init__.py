"""Learned dynamics: transition data, normalisers, probabilistic MLP ensembles, training, I/O.

Pieces (each its own module): :mod:`~ionocraft.models.data` (transitions, delta targets),
:mod:`~ionocraft.models.normalize` (standardisation), :mod:`~ionocraft.models.mlp` (batched
Gaussian MLP members), :mod:`~ionocraft.models.profiles` (model and training configurations,
paper presets), :mod:`~ionocraft.models.adam` (batched Adam), :mod:`~ionocraft.models.train`
(NLL training), :mod:`~ionocraft.models.logs` (flight logs),
:mod:`~ionocraft.models.dynamics` (the planner-facing predictor), :mod:`~ionocraft.models.io`
(safetensors + JSON). The other rollout models the planners take:
:mod:`~ionocraft.models.oracle` (the true simulator, :class:`TrueDynamics`) and
:mod:`~ionocraft.models.function` (your own system's step function, :class:`FunctionDynamics`).
"""

from ionocraft.models.adam import BatchedAdam
from ionocraft.models.data import (
    ALL_INPUTS,
    ATTITUDE_INPUTS,
    PUBLISHED_STATES,
    Transitions,
    input_index,
)
from ionocraft.models.dynamics import PROPAGATIONS, LearnedDynamics
from ionocraft.models.function import FunctionDynamics
from ionocraft.models.io import ModelFileError, load_dynamics, save_dynamics
from ionocraft.models.mlp import (
    EnsembleMLP,
    MLPSpec,
    flipped_swish,
    gaussian_nll,
    summed_gaussian_loss,
)
from ionocraft.models.normalize import Normalizer
from ionocraft.models.oracle import TrueDynamics
from ionocraft.models.profiles import (
    FULL_STATE_MODEL,
    FULL_STATE_TRAIN,
    PAPER_MODEL,
    PAPER_TRAIN,
    PROFILES,
    PUBLISHED_MODEL,
    PUBLISHED_TRAIN,
    ModelConfig,
    TrainConfig,
    get_profile,
)
from ionocraft.models.train import FitResult, evaluate_nll, fit, train_dynamics

__all__ = [
    "ALL_INPUTS", "ATTITUDE_INPUTS", "BatchedAdam", "EnsembleMLP", "FULL_STATE_MODEL",
    "FULL_STATE_TRAIN", "FitResult", "FunctionDynamics", "LearnedDynamics", "MLPSpec",
    "ModelConfig", "ModelFileError", "Normalizer", "PAPER_MODEL", "PAPER_TRAIN", "PROFILES",
    "PROPAGATIONS", "PUBLISHED_MODEL", "PUBLISHED_STATES", "PUBLISHED_TRAIN", "TrainConfig",
    "Transitions", "TrueDynamics", "evaluate_nll", "fit", "flipped_swish", "gaussian_nll",
    "get_profile", "input_index", "load_dynamics", "save_dynamics", "summed_gaussian_loss",
    "train_dynamics",
]
