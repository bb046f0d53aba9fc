"""A robot's numbers must not depend on which robots share its kernel calls, nor on the thread
count: the facts behind "robot workers give the one-process run" (README), to the bit.

Each test here puts one model's computation inside a batch of others at a position where
SIMD vectors straddle the member boundary (widths with 18 x width not a multiple of 8 or 16
floats), and compares it with the model alone. These assertions depend on the CPU's kernels,
so ``make test-cpus`` runs them (marker ``kernel_paths``) under several
``ATEN_CPU_CAPABILITY`` values and thread counts.
"""

from dataclasses import replace

import numpy as np
import pytest
import torch
from torch.nn import functional

from ionocraft.models import ModelConfig, TrainConfig, Transitions, train_dynamics
from ionocraft.models.gemm_path import available_paths, plan_act
from ionocraft.models.mlp import (
    ACTIVATIONS,
    EnsembleMLP,
    MLPSpec,
    sigmoid,
    sigmoid_values,
    softplus,
)
from ionocraft.models.train import PAPER_MODEL, PAPER_TRAIN, evaluate_nll
from ionocraft.runtime.threads import torch_threads

pytestmark = pytest.mark.kernel_paths

M = 7                                   # members in the batch
SHAPES = [(18, 250), (500, 250), (18, 6), (18, 20), (5, 3)]
"""Per-member blocks of the training step, planning and the output head; none a whole number
of AVX-512 register pairs (32 floats), so batch and single calls split them differently."""


def _members_alone(fn, xs):
    return [fn(*[x[m:m + 1].clone() for x in xs])[0] for m in range(M)]


def _assert_batch_is_alone(fn, xs, what):
    full = fn(*xs)
    alone = _members_alone(fn, xs)
    bad = [m for m in range(M) if not torch.equal(full[m], alone[m])]
    assert not bad, f"{what}: members {bad} differ between the batch and alone"


def _inputs(shape, scale=4.0, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(M, *shape, generator=g) * scale


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("name", ["sigmoid", "softplus", *sorted(ACTIVATIONS)])
def test_elementwise_ops_are_lane_invariant(name, shape):
    """Each element's value is the same wherever it sits in the tensor and on 1 or 2 threads
    (torch's own sigmoid / silu / softplus are not: their leftover elements take another
    formula)."""
    fn = {"sigmoid": sigmoid_values, "softplus": softplus, **ACTIVATIONS}[name]
    x = _inputs(shape)
    _assert_batch_is_alone(fn, [x], name)
    with torch_threads(1):
        one = fn(x)
    with torch_threads(2):
        two = fn(x)
    assert torch.equal(one, two), f"{name}: 1 and 2 threads differ"


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_activation_gradients_are_lane_invariant(name, shape):
    x = _inputs(shape)
    g = _inputs(shape, 1.0, seed=1)

    def grad(xb, gb):
        xb = xb.detach().requires_grad_(True)
        (out,) = torch.autograd.grad(ACTIVATIONS[name](xb), xb, gb)
        return out

    _assert_batch_is_alone(grad, [x, g], f"d {name}")


@pytest.mark.parametrize("shape", SHAPES)
@pytest.mark.parametrize("name", sorted(ACTIVATIONS))
def test_planning_activation_is_lane_invariant(name, shape):
    def plan(z):
        z = z.clone()
        plan_act(name, z, torch.empty_like(z))
        return z

    _assert_batch_is_alone(plan, [_inputs(shape)], f"planning {name}")
    x = _inputs(shape)
    torch.testing.assert_close(plan(x), ACTIVATIONS[name](x), rtol=4e-7, atol=1e-30)


def test_lane_invariant_functions_are_the_functions():
    """Within a couple of float32 roundings of torch's own kernels, gradients included."""
    x = torch.linspace(-30, 30, 20001, dtype=torch.float32)
    torch.testing.assert_close(sigmoid_values(x), torch.sigmoid(x), rtol=3e-7, atol=1e-37)
    torch.testing.assert_close(softplus(x), functional.softplus(x), rtol=3e-7, atol=1e-37)
    assert softplus(torch.tensor(100.0)).item() == 100.0  # linear above the threshold
    torch.testing.assert_close(ACTIVATIONS["swish"](x), functional.silu(x), rtol=5e-7,
                               atol=1e-37)
    xr = x.clone().requires_grad_(True)
    (ours,) = torch.autograd.grad(sigmoid(xr).sum(), xr)
    (ref,) = torch.autograd.grad(torch.sigmoid(xr).sum(), xr)
    # s (1 - s) cancels where s -> 1: one rounding of s is then up to ~1e-7 absolute
    torch.testing.assert_close(ours, ref, rtol=1e-6, atol=2e-7)
    xr = torch.tensor([-1e4, 0.0, 50.0, 1e4], requires_grad=True)
    (gs,) = torch.autograd.grad(softplus(xr).sum(), xr)
    assert torch.isfinite(gs).all() and gs.tolist() == pytest.approx([0.0, 0.5, 1.0, 1.0])


GEMMS = {
    "layer 18x10 @ 10x250": [(1, 250), (18, 10), (10, 250)],
    "layer 18x250 @ 250x250": [(1, 250), (18, 250), (250, 250)],
    "layer 18x250 @ 250x12": [(1, 12), (18, 250), (250, 12)],
    "layer 18x20 @ 20x20": [(1, 20), (18, 20), (20, 20)],
}


@pytest.mark.parametrize("what", sorted(GEMMS))
def test_one_thread_batched_gemm_is_each_members_own(what):
    """The fact :data:`ionocraft.models.train.FIT_THREADS` = 1 relies on: on one thread the
    batched GEMMs of the training step give each member the result of its own GEMM."""
    xs = [_inputs(s, 1.0, seed=k) for k, s in enumerate(GEMMS[what])]
    with torch_threads(1):
        _assert_batch_is_alone(torch.baddbmm, xs, what)
        a, g = xs[1], _inputs((xs[1].shape[1], xs[2].shape[2]), 1.0, seed=9)
        _assert_batch_is_alone(lambda p, q: torch.bmm(p.transpose(1, 2), q), [a, g],
                               f"weight gradient of {what}")
        _assert_batch_is_alone(lambda q, w: torch.bmm(q, w.transpose(1, 2)), [g, xs[2]],
                               f"input gradient of {what}")


@pytest.mark.parametrize("rows,width", [(500, 250), (500, 20), (18, 250), (2500, 10)])
def test_planning_gemm_does_not_depend_on_threads(rows, width):
    """Planning multiplies one member at a time (``member_loop``): those GEMMs must give the
    same bits on 1 and 2 threads, or a robot worker (1 thread) would plan otherwise than
    one process (2)."""
    g = torch.Generator().manual_seed(0)
    b, x, w = (torch.randn(width, generator=g), torch.randn(rows, width, generator=g),
               torch.randn(width, width, generator=g))
    wt = torch.randn(6, width, generator=g)
    out = []
    for n in (1, 2):
        with torch_threads(n):
            calls = [torch.addmm(b, x, w), torch.addmm(b[:6], x, wt.t())]
            if "onednn" in GEMM_PATHS:  # the fused inner product, each post-op it uses
                lin = torch.ops.mkldnn._linear_pointwise
                calls += [lin(x, w.t().contiguous(), b, post, [], "")
                          for post in ("none", "swish", "relu", "tanh")]
                calls.append(lin(x, wt, b[:6], "none", [], ""))
            out.append(calls)
    for one, two in zip(*out, strict=True):
        assert torch.equal(one, two)


def _data(n_robots, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for r in range(n_robots):
        n = 90 + 17 * r
        s = rng.normal(size=(n, 12)) * 0.1
        a = rng.uniform(0, 1e-4, size=(n, 4))
        out.append(Transitions(s, a, s + rng.normal(size=(n, 12)) * 0.01))
    return out


MODELS = {
    "published": (replace(PAPER_MODEL, hidden=20), PAPER_TRAIN),
    "full_state": (ModelConfig(hidden=20, layers=2), TrainConfig(epochs=2)),
    "grey_box_swish": (ModelConfig(hidden=20, layers=2, activation="swish",
                                   angles="kinematic"), TrainConfig(epochs=2, loss="sum")),
}


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("profile", sorted(MODELS))
def test_a_robots_model_does_not_depend_on_its_group(profile, threads):
    """Robot 2 trained with robots 0-3, with robot 1 only, and alone: the same weights,
    normalisers and held-out NLL, to the bit, whatever the process's thread count."""
    model, train = MODELS[profile]
    data = _data(4)
    with torch_threads(threads):
        groups = {ids: train_dynamics([data[i] for i in ids], model, train, [10 + i for i in ids])
                  for ids in [(0, 1, 2, 3), (1, 2), (2,)]}
    ref, ref_fit = groups[(2,)]
    for ids, (dyn, fit) in groups.items():
        j = ids.index(2)
        for p_group, p_alone in zip(dyn.net.parameters(), ref.net.parameters(), strict=True):
            assert torch.equal(p_group[j], p_alone[0]), f"robot 2 among {ids}"
        assert fit.holdout_nll is None or fit.holdout_nll[j] == ref_fit.holdout_nll[0]
        assert torch.equal(dyn.input_norm.std[j], ref.input_norm.std[0])
        nll = evaluate_nll(dyn, [data[2]], [j])
        assert nll[0] == evaluate_nll(ref, [data[2]], [0])[0]


GEMM_PATHS = available_paths()
"""Every float32 planning path this build can take (``ionocraft.models.gemm_path``)."""

PLANNING = {**{k: (m, t, 37) for k, (m, t) in MODELS.items()},
            "published_paper_size": (PAPER_MODEL, replace(PAPER_TRAIN, epochs=1), 500)}
"""Models and candidate counts: at the paper's N = 500 x 250 an activation block is larger
than one thread's share, so two threads split it mid-member."""


@pytest.mark.parametrize("path", GEMM_PATHS)
@pytest.mark.parametrize("profile", sorted(PLANNING))
def test_a_robots_planning_does_not_depend_on_its_group_or_threads(profile, path):
    """Predicted returns of robot 2's candidates: the same bits planned among four robots or
    alone, on 1 or 2 threads (the candidates' rows not a whole number of SIMD vectors)."""
    from ionocraft.rewards import get_reward

    model, train, n = PLANNING[profile]
    data = _data(4)
    dyn, _ = train_dynamics(data, model, train, [10, 11, 12, 13])
    dyn.gemm_path = path
    g = torch.Generator().manual_seed(5)
    states = torch.randn(4, 12, generator=g) * 0.1
    acts = torch.rand(4, n, 3, 4, generator=g) * 1e-4
    reward = get_reward("sliding_sq")
    out = {}
    for n in (1, 2):
        with torch_threads(n):
            out[n, "all"] = dyn.returns(states, acts, reward)[2]
            out[n, "alone"] = dyn.returns(states[2:3], acts[2:3], reward, index=[2])[0]
            out[n, "pair"] = dyn.returns(states[1:3], acts[1:3], reward, index=[1, 2])[1]
    ref = out[1, "alone"]
    for key, value in out.items():
        assert torch.equal(value, ref), f"robot 2's returns differ: {key}"


def test_ensemble_members_do_not_depend_on_their_neighbours():
    """Also E members of one robot: member m of a 5-member net gives what a 1-member net
    with its weights gives (forward, the path evaluate_nll and planning's fallback use)."""
    spec = MLPSpec(10, 6, hidden=20, layers=3, activation="flipped_swish", init="orthogonal")
    net = EnsembleMLP(spec, 5, [torch.Generator().manual_seed(i) for i in range(5)])
    x = torch.randn(5, 33, 10, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        mean, logvar = net(x)
        for m in range(5):
            one = EnsembleMLP(spec, 1)
            for p1, p in zip(one.parameters(), net.parameters(), strict=True):
                p1.copy_(p[m:m + 1])
            m1, l1 = one(x[m:m + 1])
            assert torch.equal(m1[0], mean[m]) and torch.equal(l1[0], logvar[m])
