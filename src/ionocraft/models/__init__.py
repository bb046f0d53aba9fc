"""Learned dynamics: transition data, normalisers, probabilistic MLP ensembles, training, I/O.

Pieces (each its own module): :mod:`~ionocraft.models.data` (transitions, delta targets),
:mod:`~ionocraft.models.normalize` (standardisation), :mod:`~ionocraft.models.mlp` (batched
Gaussian MLP members), :mod:`~ionocraft.models.train` (NLL + batched Adam, paper presets),
:mod:`~ionocraft.models.dynamics` (the planner-facing predictor), :mod:`~ionocraft.models.io`
(safetensors + JSON).
"""

from ionocraft.models.data import ALL_INPUTS, ATTITUDE_INPUTS, Transitions, input_index
from ionocraft.models.dynamics import PROPAGATIONS, LearnedDynamics
from ionocraft.models.io import ModelFileError, load_dynamics, save_dynamics
from ionocraft.models.mlp import EnsembleMLP, MLPSpec, gaussian_nll
from ionocraft.models.normalize import Normalizer
from ionocraft.models.train import (
    PAPER_MODEL,
    PAPER_TRAIN,
    BatchedAdam,
    FitResult,
    ModelConfig,
    TrainConfig,
    evaluate_nll,
    fit,
    train_dynamics,
)

__all__ = [
    "ALL_INPUTS", "ATTITUDE_INPUTS", "PAPER_MODEL", "PAPER_TRAIN", "PROPAGATIONS",
    "BatchedAdam", "EnsembleMLP", "FitResult", "LearnedDynamics", "MLPSpec", "ModelConfig",
    "ModelFileError", "Normalizer", "TrainConfig", "Transitions", "evaluate_nll", "fit",
    "gaussian_nll", "input_index", "load_dynamics", "save_dynamics", "train_dynamics",
]
