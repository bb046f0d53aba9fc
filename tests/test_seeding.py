"""One seeding module (issue 12): every generator maker lives in :mod:`ionocraft.seeding`, the
old names still work, and no stream changed.

The expected numbers below were drawn with the makers as they were before they moved (from
ionocraft.mbrl, ionocraft.planners._base, ionocraft.planners, ionocraft.experiments.lie_table
and ionocraft.models.train); any change to a stream -- and with it to stored results -- fails
here."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ionocraft import seeding

SEED_SEQUENCE = [2608898304, 2352862190, 3808077269, 4254976983]
SEED_SEQUENCE_ATTEMPT = [1147973272, 1528926173, 3046911586, 2477603674]
NP_RNG = [0.008882749037521176, 0.3184348289018579, 0.6784286064984297]
NP_RNG_ATTEMPT = [0.0641970470794, 0.7437147185469253, 0.15992040911779826]
TORCH_GENERATOR_SEED = 5602566449487795182
TORCH_GENERATOR = [0.004452263918554689, 0.17792206066493832, 0.5778601458642981]
ROBOT_SEEDS = [3408106289409078375, 4464650224815488352, 6320729261375576658]
ROBOT_DRAWS = [[0.4248119824059069, 0.6986011489935947],
               [0.6742368755550769, 0.8226746263854188],
               [0.5740506719076719, 0.7371842485111135]]
MAKE_GENERATORS = [[0.9700530018065531, 0.707819864399788],
                   [0.19233373084394845, 0.8852923701860037]]
LABELLED_EPS = [0.9693695274366155, 0.6661977391519971, 0.634925130176376]
LABELLED_INT = [0.2332416477766761, 0.24841195461921406]
LABELLED_NAME = [0.847810399921624, 0.8792878440928465]
FLIGHT_RNGS = [[0.25000270888239073, 0.14131030167657022],
               [0.32372463142587726, 0.505398244137023]]
TORCH_SEEDED_9 = [0.24627607558299358, 0.8391716476108387]


def draws(g: torch.Generator, n: int) -> list[float]:
    return torch.rand(n, generator=g, dtype=torch.float64).tolist()


def test_mbrl_streams_are_unchanged():
    from ionocraft import mbrl

    for mod in (seeding, mbrl):
        assert mod.seed_sequence(7, 3, 2, 1).generate_state(4).tolist() == SEED_SEQUENCE
        assert (mod.seed_sequence(7, 3, 2, 1, attempt=2).generate_state(4).tolist()
                == SEED_SEQUENCE_ATTEMPT)
        assert mod.np_rng(7, 3, 2, 1).random(3).tolist() == NP_RNG
        assert mod.np_rng(7, 3, 2, 1, 1).random(3).tolist() == NP_RNG_ATTEMPT
        g = mod.torch_generator(7, 3, 2, 1)
        assert g.initial_seed() == TORCH_GENERATOR_SEED
        assert draws(g, 3) == TORCH_GENERATOR
    # attempt 0 is the original key, not a fourth key element
    assert (seeding.seed_sequence(7, 3, 2, 1, attempt=0).generate_state(4).tolist()
            == SEED_SEQUENCE)


def test_planner_generators_are_unchanged():
    from ionocraft.planners import make_generators
    from ionocraft.planners._base import _generators

    for split in (seeding.robot_generators, _generators):
        gens = split(5, 3)
        assert [g.initial_seed() for g in gens] == ROBOT_SEEDS
        assert [draws(g, 2) for g in gens] == ROBOT_DRAWS
        # a NumPy integer seed is the same seed; the first robots do not depend on R
        assert [g.initial_seed() for g in split(np.int64(5), 2)] == ROBOT_SEEDS[:2]
        given = seeding.make_generators([1, 2])
        assert split(given, 2) == given
        with pytest.raises(ValueError, match="int seed or 3 torch.Generator"):
            split(given, 3)
    for make in (seeding.make_generators, make_generators):
        gens = make([0, 11])
        assert [g.initial_seed() for g in gens] == [0, 11]
        assert [draws(g, 2) for g in gens] == MAKE_GENERATORS


def test_lie_table_noise_is_unchanged():
    from ionocraft.experiments.lie_table import noise_generator

    for make in (seeding.labelled_rng, noise_generator):
        assert make(3, 0.08).random(3).tolist() == LABELLED_EPS
        assert make(3, 1).random(2).tolist() == LABELLED_INT
        assert make(3, "hover").random(2).tolist() == LABELLED_NAME
        # an eps is labelled by its value, to 6 decimals: 1 and 1.0 are one stream
        assert make(3, 1.0).random(2).tolist() == LABELLED_INT


def test_training_generators_are_unchanged():
    from ionocraft.models.train import _generator

    for make in (seeding.as_torch_generator, _generator):
        g = make(9)
        assert g.initial_seed() == 9 and draws(g, 2) == TORCH_SEEDED_9
        given = torch.Generator()
        assert make(given) is given
    assert draws(seeding.torch_seeded(9), 2) == TORCH_SEEDED_9


def test_old_names_are_the_seeding_modules_makers():
    from ionocraft import mbrl, planners
    from ionocraft.experiments import lie_table
    from ionocraft.models import train
    from ionocraft.planners import _base

    assert mbrl.seed_sequence is seeding.seed_sequence
    assert mbrl.np_rng is seeding.np_rng and mbrl.torch_generator is seeding.torch_generator
    assert _base._generators is seeding.robot_generators
    assert planners.make_generators is seeding.make_generators
    assert lie_table.noise_generator is seeding.labelled_rng
    assert train._generator is seeding.as_torch_generator


def test_importing_seeding_loads_no_torch():
    import subprocess
    import sys

    code = ("import sys, ionocraft.seeding as s\n"
            "s.labelled_rng(0, 0.01); s.np_rng(0, 0, 0, 0)\n"
            "print('torch' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr


def test_flight_streams_are_pinned_and_do_not_depend_on_the_count():
    """The yaw-limit robustness flights: flight k's stream is a function of (seed, k)."""
    assert [g.random(2).tolist() for g in seeding.flight_rngs(7, 2)] == FLIGHT_RNGS
    assert [g.random(2).tolist() for g in seeding.flight_rngs(7, 5)[:2]] == FLIGHT_RNGS
    assert (seeding.flight_rngs(7, 1)[0].random(2).tolist()
            == seeding.labelled_rng(7, "yaw-limit flight 0").random(2).tolist())
