"""Every random-number generator maker of ionocraft, in one place.

Each maker here is the definition of a stream: the numbers a seeded experiment draws depend
on it, so a change to any of them changes stored results (``tests/test_seeding.py`` pins the
first draws of each). The modules that used to define them re-export them under their old
names.

* MBRL (:mod:`ionocraft.mbrl`): :func:`seed_sequence` -- one ``SeedSequence(seed,
  spawn_key=(robot, trial, purpose[, attempt]))`` per robot, trial and purpose, so a robot's
  numbers do not depend on how many robots fly or on the others; :func:`np_rng` and
  :func:`torch_generator` draw from it.
* Planners (:mod:`ionocraft.planners`): :func:`robot_generators` -- an int seed split into
  one torch generator per robot (``SeedSequence(seed).generate_state(R, uint64)``, 63 bits
  kept), or the caller's generators checked; :func:`make_generators` -- one generator per
  given seed.
* Lie-bracket experiments (:mod:`ionocraft.experiments.lie_table`): :func:`labelled_rng` --
  a group's NumPy stream keyed by the CRC-32 of its label (``eps=0.080000``, or a name).
* Yaw-limit robustness flights (:mod:`ionocraft.control.yaw_limit.verify`):
  :func:`flight_rngs` -- flight k's stream is :func:`labelled_rng` of (seed,
  ``yaw-limit flight k``), so a flight's noise does not depend on how many fly.
* Model-free baseline (:mod:`ionocraft.experiments.model_free`): :func:`model_free_seeds`
  -- the learner's seed and the held-out robots' seed, both from the unit's seed.
* Model training (:mod:`ionocraft.models.train`): :func:`as_torch_generator` -- a given
  generator, or one seeded with an int (:func:`torch_seeded`).

torch is imported only by the makers that return torch generators.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import torch


# --------------------------------------------------------------------------- MBRL streams
def seed_sequence(seed: int, robot: int, trial: int, purpose: int,
                  attempt: int = 0) -> np.random.SeedSequence:
    """The stream of one robot, trial and purpose (independent of R and of other robots);
    ``attempt`` > 0: the streams of a re-flown flight (attempt 0 keeps the original key)."""
    key = (int(robot), int(trial), int(purpose)) + ((int(attempt),) if attempt else ())
    return np.random.SeedSequence(int(seed), spawn_key=key)


def np_rng(seed: int, robot: int, trial: int, purpose: int,
           attempt: int = 0) -> np.random.Generator:
    """A NumPy generator on :func:`seed_sequence`."""
    return np.random.default_rng(seed_sequence(seed, robot, trial, purpose, attempt))


def torch_generator(seed: int, robot: int, trial: int, purpose: int,
                    attempt: int = 0) -> torch.Generator:
    """A CPU torch generator seeded from two 32-bit words of :func:`seed_sequence`."""
    s = seed_sequence(seed, robot, trial, purpose, attempt).generate_state(2, dtype=np.uint32)
    return torch_seeded((int(s[0]) << 31) ^ int(s[1]))


# --------------------------------------------------------------------------- torch seeds
def torch_seeded(seed: int) -> torch.Generator:
    """A CPU ``torch.Generator`` with ``manual_seed(seed)``."""
    import torch

    g = torch.Generator()
    g.manual_seed(int(seed))
    return g


def as_torch_generator(seed_or_gen: torch.Generator | int) -> torch.Generator:
    """``seed_or_gen`` itself if it is a generator, else :func:`torch_seeded`."""
    import torch

    if isinstance(seed_or_gen, torch.Generator):
        return seed_or_gen
    return torch_seeded(int(seed_or_gen))


def make_generators(seeds: Sequence[int]) -> list[torch.Generator]:
    """One seeded CPU ``torch.Generator`` per robot (:func:`torch_seeded` of each seed)."""
    return [torch_seeded(int(s)) for s in seeds]


def robot_generators(rng: int | Sequence[torch.Generator],
                     n_robots: int) -> list[torch.Generator]:
    """One torch generator per robot: from an int seed, ``SeedSequence(rng)``'s first
    ``n_robots`` 64-bit words (low 63 bits) as the robots' seeds; or the ``n_robots``
    generators given (checked: anything else is a ``ValueError``)."""
    import torch

    if isinstance(rng, int | np.integer):
        seeds = np.random.SeedSequence(int(rng)).generate_state(n_robots, dtype=np.uint64)
        return [torch_seeded(int(s) & ((1 << 63) - 1)) for s in seeds]
    gens = list(rng)
    if len(gens) != n_robots or not all(isinstance(g, torch.Generator) for g in gens):
        raise ValueError(f"rng must be an int seed or {n_robots} torch.Generator objects")
    return gens


# --------------------------------------------------------------------------- labelled streams
def labelled_rng(seed: int, tag: float | str) -> np.random.Generator:
    """A NumPy generator seeded by (``seed``, ``tag``): ``SeedSequence(seed, spawn_key=
    (crc32(label),))`` with label ``eps=<tag:.6f>`` for a number, the string itself for a
    name. The Lie-table experiments give each group of a batch its own noise this way, so a
    group's numbers do not depend on which other groups share its batch."""
    label = f"eps={float(tag):.6f}" if isinstance(tag, float | int) else str(tag)
    key = zlib.crc32(label.encode())
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(key,)))


def flight_rngs(seed: int, n_flights: int,
                label: str = "yaw-limit flight") -> list[np.random.Generator]:
    """One NumPy generator per flight: flight k's is :func:`labelled_rng` (``seed``,
    ``f"{label} {k}"``), a function of the seed and k alone (not of ``n_flights``)."""
    return [labelled_rng(seed, f"{label} {k}") for k in range(int(n_flights))]


MODEL_FREE_TRAIN, MODEL_FREE_EVAL = 0, 1
"""The spawn keys of the model-free baseline's two streams (:func:`model_free_seeds`)."""


def model_free_seeds(seed: int) -> tuple[int, int]:
    """(train, eval) 31-bit seeds of the model-free baseline: the first word of
    ``SeedSequence(seed, spawn_key=(k,))`` for k = 0 (SB3's ``seed``: its torch, NumPy and
    action-space generators, and the training env's robots) and k = 1 (the held-out robots:
    their inertia, start states and state noise)."""
    return tuple(  # type: ignore[return-value]
        int(np.random.SeedSequence(int(seed), spawn_key=(k,)).generate_state(1)[0] >> 1)
        for k in (MODEL_FREE_TRAIN, MODEL_FREE_EVAL))


__all__ = ["as_torch_generator", "flight_rngs", "labelled_rng", "make_generators",
           "model_free_seeds", "np_rng", "robot_generators", "seed_sequence", "torch_generator",
           "torch_seeded"]
