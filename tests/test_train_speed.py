"""The fast training engine: bit-identical to the plain autograd loop it replaced.

``fit(engine="fast")`` (explicit backward into preallocated buffers, one gather per epoch,
direct fused-Adam calls with cached slice lists) must train exactly -- ``torch.equal`` --
what ``fit(engine="autograd")`` (gather, forward, ``torch.autograd.grad``, torch's Adam
wrapper each step; the code before the fast engine) trains.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from ionocraft.models import (
    BatchedAdam,
    EnsembleMLP,
    MLPSpec,
    TrainConfig,
    fit,
    gaussian_nll,
    get_profile,
    summed_gaussian_loss,
    train_dynamics,
)
from ionocraft.models.mlp import ACTIVATIONS, GradBuffers
from ionocraft.models.train import FIT_ENGINES

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.kernel_paths]


def _train(engine, spec, sizes, cfg, e=1, seed=0):
    rng = np.random.default_rng(seed)
    xs = [rng.normal(size=(n, spec.in_dim)) for n in sizes]
    ys = [rng.normal(size=(n, spec.out_dim)) for n in sizes]
    m = len(sizes) * e
    net = EnsembleMLP(spec, m, [torch.Generator().manual_seed(50 + i) for i in range(m)])
    res = fit(net, xs, ys, cfg, [torch.Generator().manual_seed(i) for i in range(len(sizes))],
              members_per_dataset=e, engine=engine)
    return net, res


def _assert_same(a, b):
    for (name, pa), pb in zip(a.named_parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb), name


@pytest.mark.parametrize("profile", ["published", "full_state"])
@pytest.mark.parametrize("activation", sorted(ACTIVATIONS))
def test_fast_engine_is_bit_identical(profile, activation):
    """Unequal data sizes (members stop early within epochs, step counts diverge), an empty
    dataset, both losses, every activation, the lr schedule: same parameters, same losses."""
    model, train = get_profile(profile)
    spec = dataclasses.replace(model.spec(), hidden=24, activation=activation)
    cfg = dataclasses.replace(train, epochs=3, batch_size=7)
    sizes = [30, 13, 0, 22]
    fast, rf = _train("fast", spec, sizes, cfg)
    ref, rr = _train("autograd", spec, sizes, cfg)
    _assert_same(fast, ref)
    np.testing.assert_array_equal(rf.epoch_nll, rr.epoch_nll)
    assert rf.steps == rr.steps


def test_fast_engine_bit_identical_ensembles_weight_decay():
    spec = MLPSpec(5, 3, hidden=16, layers=2, activation="tanh")
    cfg = TrainConfig(epochs=2, batch_size=5, weight_decay=0.01, bootstrap=True)
    fast, rf = _train("fast", spec, [17, 9], cfg, e=3)
    ref, rr = _train("autograd", spec, [17, 9], cfg, e=3)
    _assert_same(fast, ref)
    np.testing.assert_array_equal(rf.epoch_nll, rr.epoch_nll)


@pytest.mark.parametrize("profile", ["published", "full_state"])
def test_fast_engine_bit_identical_at_paper_width(profile):
    """The profiles' own networks (3 x 250) through train_dynamics, holdout and all."""
    from ionocraft.bench.planning import _data

    model, train = get_profile(profile)
    train = dataclasses.replace(train, epochs=2)
    data = _data(3, 60)
    a, ra = train_dynamics(data, model, train, [0, 1, 2], engine="fast")
    b, rb = train_dynamics(data, model, train, [0, 1, 2], engine="autograd")
    _assert_same(a.net, b.net)
    np.testing.assert_array_equal(ra.epoch_nll, rb.epoch_nll)
    if ra.holdout_nll is not None:
        np.testing.assert_array_equal(ra.holdout_nll, rb.holdout_nll)


@pytest.mark.parametrize("activation", sorted(ACTIVATIONS))
@pytest.mark.parametrize("summed", [True, False])
def test_loss_grads_equal_autograd(activation, summed):
    spec = MLPSpec(4, 3, hidden=20, layers=3, activation=activation)
    net = EnsembleMLP(spec, 3, torch.Generator().manual_seed(0))
    g = torch.Generator().manual_seed(1)
    x, y = torch.randn(3, 7, 4, generator=g), torch.randn(3, 7, 3, generator=g)
    loss_fn = summed_gaussian_loss if summed else gaussian_nll

    def head(mean, logvar):
        return loss_fn(mean, logvar, y).sum() + 0.01 * net.logvar_bound_penalty().sum(), None

    buffers = GradBuffers(net, 7)
    ptrs = [b.data_ptr() for b in buffers]
    net.loss_grads(x, head, buffers)
    assert [b.data_ptr() for b in buffers] == ptrs  # written in place
    ref = torch.autograd.grad(head(*net(x))[0], list(net.parameters()))
    for ours, theirs in zip(buffers, ref, strict=True):
        assert torch.equal(ours, theirs)


def test_batched_adam_cached_lists_equal_reference_call():
    """Cached slice lists (same buffers each step, changing active sets, then fresh gradient
    tensors) step exactly as torch's Adam wrapper on one step tensor per slice."""
    torch.manual_seed(0)
    w = [torch.randn(4, 5, 6), torch.randn(4, 1, 6)]
    fast = BatchedAdam([t.clone() for t in w], 4, lr=0.01, weight_decay=0.1)
    ref = BatchedAdam([t.clone() for t in w], 4, lr=0.01, weight_decay=0.1, reference=True)
    bufs = [torch.empty_like(t) for t in w]
    for step in range(12):
        active = torch.tensor([True, step % 2 == 0, step < 4, step % 3 != 1])
        if step < 8:
            for b in bufs:
                b.copy_(torch.randn_like(b))
            grads = bufs
        else:
            grads = [torch.randn_like(t) for t in w]
        fast.lr = ref.lr = 0.01 * 0.9 ** step
        fast.step(grads, active)
        ref.step([g.clone() for g in grads], active)
    for a, b in zip(fast.params, ref.params, strict=True):
        assert torch.equal(a, b)
    assert torch.equal(fast.step_count, ref.step_count)
    assert fast.step_count.tolist() == [12, 6, 4, 8]


def test_unknown_engine_raises():
    spec = MLPSpec(2, 1, hidden=4, layers=1)
    with pytest.raises(ValueError, match="engine"):
        fit(EnsembleMLP(spec, 1), [np.zeros((3, 2))], [np.zeros((3, 1))], TrainConfig(),
            [torch.Generator()], engine="compiled")
    assert FIT_ENGINES[0] == "fast"


def test_bench_training_reports_ratio_and_identity():
    from ionocraft.bench.planning import bench_training

    res = bench_training(robots=(2,), n=40, profiles=("published",), repeat=1, epochs=1)
    (row,) = res["rows"]
    assert row["profile"] == "published" and row["models"] == 2
    assert row["samples_per_model"] == 32  # the oldest 80 % train
    assert row["samples_per_s"] > 0 and row["ratio"] > 0 and row["cpu_ratio"] > 0
    assert row["bit_identical"] is True
