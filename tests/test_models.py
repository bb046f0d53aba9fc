"""Learned dynamics: normaliser, batched probabilistic MLP, training, planning path, I/O."""

import json

import numpy as np
import pytest
import torch

from ionocraft.models import (
    BatchedAdam,
    EnsembleMLP,
    MLPSpec,
    ModelConfig,
    ModelFileError,
    Normalizer,
    TrainConfig,
    Transitions,
    evaluate_nll,
    fit,
    gaussian_nll,
    load_dynamics,
    save_dynamics,
    train_dynamics,
)

SMALL = ModelConfig(hidden=32, layers=2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def linear_data(rng, n=600, noise=0.01, a_scale=0.05, a=None, b=None):
    a = rng.normal(size=(12, 12)) * a_scale if a is None else a
    b = rng.normal(size=(12, 4)) * 1e3 if b is None else b
    x = rng.normal(size=(n, 12))
    u = rng.uniform(0, 0.75e-3, size=(n, 4))
    xn = x + x @ a.T + u @ b.T + noise * rng.normal(size=x.shape)
    return Transitions(x, u, xn), a, b


def test_transitions_delta_targets_and_inputs():
    states = np.arange(3 * 12, dtype=float).reshape(3, 12)
    actions = np.ones((2, 4))
    t = Transitions.from_flight(states, actions)
    assert len(t) == 2
    np.testing.assert_array_equal(t.targets(), np.full((2, 12), 12.0))
    assert t.inputs((4, 5)).shape == (2, 6)
    both = Transitions.concat([t, t])
    assert len(both) == 4
    with pytest.raises(ValueError):
        Transitions(np.zeros((3, 12)), np.zeros((2, 4)), np.zeros((3, 12)))


def test_normalizer_roundtrip_and_constant_feature(rng):
    a = rng.normal(3.0, 2.0, size=(100, 5))
    a[:, 2] = 7.0  # no spread: passes through unscaled
    b = rng.normal(-1.0, 0.1, size=(50, 5))
    norm = Normalizer.fit([a, b])
    assert norm.mean.shape == (2, 5)
    assert norm.std[0, 2] == 1.0
    x = torch.as_tensor(np.stack([a[:50], b]))
    z = norm.normalize(x)
    np.testing.assert_allclose(z[1].mean(0).numpy(), 0.0, atol=1e-12)
    np.testing.assert_allclose(norm.denormalize(z).numpy(), x.numpy(), atol=1e-12)
    again = Normalizer.from_dict(json.loads(json.dumps(norm.to_dict())))
    np.testing.assert_array_equal(again.std.numpy(), norm.std.numpy())
    with pytest.raises(ValueError):
        Normalizer(np.zeros((2, 3)), -np.ones((2, 3)))


def test_gaussian_nll_matches_closed_form():
    mean, logvar, y = torch.zeros(1, 3, 2), torch.zeros(1, 3, 2), torch.ones(1, 3, 2)
    expected = 0.5 * (1.0 + np.log(2 * np.pi))
    np.testing.assert_allclose(gaussian_nll(mean, logvar, y).numpy(), expected)


def test_logvar_is_soft_bounded():
    net = EnsembleMLP(MLPSpec(3, 2, hidden=8, layers=1), 2, torch.Generator().manual_seed(0))
    _, logvar = net(torch.full((2, 4, 3), 1e4))
    # soft bounds: exceeded by at most softplus(-(max - min)) ~ 3e-5
    assert (logvar <= net.max_logvar + 1e-4).all() and (logvar >= net.min_logvar - 1e-4).all()


def test_model_fits_known_linear_system(rng):
    data, a, b = linear_data(rng)
    dyn, res = train_dynamics([data], SMALL, TrainConfig(epochs=15, batch_size=32), [0])
    test, _, _ = linear_data(np.random.default_rng(99), n=200, a=a, b=b)  # held out
    x = torch.as_tensor(test.states)[None]
    u = torch.as_tensor(test.actions)[None]
    pred = dyn.predict(x, u)[0].double().numpy()
    err = np.abs(pred - test.next_states).mean()
    spread = np.abs(test.targets() - test.targets().mean(0)).mean()
    assert err < 0.2 * spread, (err, spread)


def test_nll_decreases(rng):
    data, _, _ = linear_data(rng, n=400)
    _, res = train_dynamics([data], SMALL, TrainConfig(epochs=8), [3])
    nll = res.epoch_nll[:, 0]
    assert nll[-1] < nll[0] - 0.5
    assert np.all(np.isfinite(nll))


def test_batched_training_equals_per_member_training(rng):
    """Two members with different data sizes trained together == each trained alone
    (own shuffles, own Adam steps; the member with less data stops early each epoch)."""
    spec = MLPSpec(5, 3, hidden=16, layers=2)
    cfg = TrainConfig(epochs=3, batch_size=7)
    xs = [rng.normal(size=(30, 5)), rng.normal(size=(13, 5))]
    ys = [rng.normal(size=(30, 3)), rng.normal(size=(13, 3))]
    gens = [torch.Generator().manual_seed(s) for s in (1, 2)]
    init_gens = [torch.Generator().manual_seed(s) for s in (10, 20)]
    both = EnsembleMLP(spec, 2, init_gens)
    fit(both, xs, ys, cfg, gens)
    for m in range(2):
        alone = EnsembleMLP(spec, 1, [torch.Generator().manual_seed((10, 20)[m])])
        fit(alone, [xs[m]], [ys[m]], cfg, [torch.Generator().manual_seed((1, 2)[m])])
        for p_both, p_alone in zip(both.parameters(), alone.parameters(), strict=True):
            torch.testing.assert_close(p_both[m], p_alone[0], rtol=1e-5, atol=1e-6)


def test_batched_adam_equals_torch_adam():
    torch.manual_seed(0)
    w = torch.randn(3, 4, 5)
    ours = w.clone().requires_grad_(True)
    refs = [w[m].clone().requires_grad_(True) for m in range(3)]
    opt = BatchedAdam([ours], 3, lr=0.01, weight_decay=0.1)
    topts = [torch.optim.Adam([r], lr=0.01, weight_decay=0.1) for r in refs]
    for step in range(5):
        g = torch.randn(3, 4, 5)
        active = torch.tensor([True, step % 2 == 0, step < 2])
        opt.step([g], active)
        for m in range(3):
            if active[m]:
                refs[m].grad = g[m].clone()
                topts[m].step()
    for m in range(3):
        torch.testing.assert_close(ours.detach()[m], refs[m].detach())


@pytest.mark.parametrize("activation", ["relu", "flipped_swish"])
@pytest.mark.parametrize("member_loop", [True, False])
def test_planning_path_equals_normalised_forward(rng, activation, member_loop):
    """The folded float32 planning weights (for the flipped swish also sign-folded, so that
    its activation is silu) predict what normalise -> net -> denormalise does in float64."""
    data = []
    for _ in range(2):
        x = rng.normal(size=(200, 12)) * np.r_[1, 1, 50, 1, .1, .1, 3, 3, 30, 1, 1, 1]
        u = rng.uniform(0, 7.5e-4, size=(200, 4))
        data.append(Transitions(x, u, x + 0.01 * rng.normal(size=x.shape)))
    dyn, _ = train_dynamics(data, ModelConfig(hidden=16, layers=2, ensemble=2,
                                              activation=activation),
                            TrainConfig(epochs=1), [1, 2])
    dyn.member_loop = member_loop
    x = torch.as_tensor(np.stack([d.states[:6] for d in data]))
    u = torch.as_tensor(np.stack([d.actions[:6] for d in data]))
    fast = dyn.predict(x, u).double()
    members = dyn.members(torch.arange(2))
    inp = torch.cat([x, u], -1).repeat_interleave(2, 0)
    net64 = [p.double() for p in dyn.net.member_params(members)]
    mean, _ = dyn.net.apply_params(net64, dyn.input_norm.normalize(inp, members))
    ref = x + dyn.target_norm.denormalize(mean, members).reshape(2, 2, 6, 12).mean(1)
    torch.testing.assert_close(fast, ref, rtol=0, atol=2e-5)


@pytest.mark.parametrize("activation", ["relu", "swish", "tanh", "flipped_swish"])
@pytest.mark.parametrize("robots", [1, 3])
@pytest.mark.parametrize("candidates", [64, 63])
def test_member_loop_planning_equals_the_batched_gemm(rng, activation, robots, candidates):
    """The CPU planning path, one member at a time through the whole network, predicts what
    one batched baddbmm per layer does, to the rounding of other kernels (the elementwise
    kernels' scalar tails where a block is not whole SIMD vectors, as with 63 candidates;
    the transposed output layer), as a different thread count differs too."""
    data = [Transitions(x, rng.uniform(0, 7.5e-4, size=(120, 4)), x + 0.01)
            for x in (rng.normal(size=(120, 12)) for _ in range(robots))]
    dyn, _ = train_dynamics(data, ModelConfig(hidden=32, layers=3, ensemble=2,
                                              activation=activation),
                            TrainConfig(epochs=1), list(range(robots)))
    x = torch.as_tensor(rng.normal(size=(robots, 12)))
    a = torch.as_tensor(rng.uniform(0, 7.5e-4, size=(robots, candidates, 4, 4)))
    from ionocraft.rewards import get_reward

    assert dyn.member_loop
    loop = dyn.returns(x, a, get_reward("sliding"))
    dyn.member_loop = False
    batched = dyn.returns(x, a, get_reward("sliding"))
    torch.testing.assert_close(loop, batched, rtol=1e-5, atol=1e-6)
    assert loop.abs().min() > 0


@pytest.mark.parametrize("propagation", ["mean", "random", "fixed"])
def test_ensemble_propagation_modes(rng, propagation):
    data = [linear_data(rng, n=100)[0] for _ in range(2)]
    model = ModelConfig(hidden=16, layers=1, ensemble=3, propagation=propagation)
    dyn, _ = train_dynamics(data, model, TrainConfig(epochs=1), [5, 6])
    states = torch.zeros(2, 12)
    actions = torch.rand(2, 7, 4, 4, generator=torch.Generator().manual_seed(0)) * 7.5e-4
    ret = dyn.returns(states, actions, lambda x, u: x[..., 0])
    assert ret.shape == (2, 7) and torch.isfinite(ret).all()
    one = dyn.returns(states[1:], actions[1:], lambda x, u: x[..., 0], index=[1])
    if propagation != "random":  # random draws depend on the generator state
        torch.testing.assert_close(one[0], ret[1])


def test_kinematic_angles_follow_the_predicted_rates(rng):
    """angles='kinematic': Delta angles = dt W^-1(theta, phi) (omega + Delta omega / 2)."""
    from ionocraft.dynamics import state_derivative

    data = [linear_data(rng, n=100)[0]]
    dyn, _ = train_dynamics(data, ModelConfig(hidden=8, layers=1, angles="kinematic"),
                            TrainConfig(epochs=1), [2], control_dt_s=0.01)
    x = torch.as_tensor(rng.uniform(-0.3, 0.3, size=(1, 6, 12)))
    u = torch.as_tensor(rng.uniform(0, 7.5e-4, size=(1, 6, 4)))
    nxt = dyn.predict(x, u)[0].double().numpy()
    x0 = x[0].numpy()
    mid = x0.copy()
    mid[:, 9:12] = 0.5 * (x0[:, 9:12] + nxt[:, 9:12])
    from ionocraft.params import PAPER

    rates = state_derivative(mid, np.zeros((6, 4)), PAPER)[:, 3:6]
    np.testing.assert_allclose(nxt[:, 3:6] - x0[:, 3:6], 0.01 * rates, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError):
        ModelConfig(angles="quaternion")


def test_predict_takes_one_state_per_robot_and_names_a_wrong_shape(rng):
    """predict on (R', 12) / (R', 4) is the K = 1 case of (R', K, 12); a wrong shape is a
    ValueError naming both shapes, not an unpacking error from inside."""
    data = [linear_data(rng, n=60)[0]]
    dyn, _ = train_dynamics(data, ModelConfig(hidden=8, layers=1), TrainConfig(epochs=1), [1])
    x = torch.as_tensor(rng.uniform(-0.3, 0.3, size=(1, 12)))
    u = torch.as_tensor(rng.uniform(0, 7.5e-4, size=(1, 4)))
    one = dyn.predict(x, u)
    assert one.shape == (1, 12)
    torch.testing.assert_close(one, dyn.predict(x[:, None], u[:, None])[:, 0])
    with pytest.raises(ValueError, match=r"predict takes states .*got states \(12,\)"):
        dyn.predict(x[0], u[0])
    with pytest.raises(ValueError, match=r"got states \(1, 12\) and actions \(1, 3\)"):
        dyn.predict(x, u[:, :3])


def test_single_member_propagation_modes_coincide(rng):
    data = [linear_data(rng, n=80)[0]]
    rets = []
    for prop in ("mean", "random", "fixed"):
        dyn, _ = train_dynamics(data, ModelConfig(hidden=8, layers=1, propagation=prop),
                                TrainConfig(epochs=1), [9])
        acts = torch.rand(1, 5, 3, 4, generator=torch.Generator().manual_seed(1)) * 7.5e-4
        rets.append(dyn.returns(torch.zeros(1, 12), acts, lambda x, u: x[..., 1]))
    torch.testing.assert_close(rets[0], rets[1])
    torch.testing.assert_close(rets[0], rets[2])


def test_training_is_deterministic(rng):
    data = [linear_data(rng, n=120)[0]]
    a, _ = train_dynamics(data, SMALL, TrainConfig(epochs=2), [4])
    b, _ = train_dynamics(data, SMALL, TrainConfig(epochs=2), [4])
    for pa, pb in zip(a.net.parameters(), b.net.parameters(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=0, atol=0)


def test_save_load_roundtrip(tmp_path, rng):
    data = [linear_data(rng, n=100)[0] for _ in range(2)]
    dyn, _ = train_dynamics(data, ModelConfig(hidden=16, layers=2, ensemble=2),
                            TrainConfig(epochs=1), [1, 2])
    st, js = save_dynamics(dyn, tmp_path / "m")
    assert st.suffix == ".safetensors" and js.suffix == ".json"
    back = load_dynamics(tmp_path / "m")
    x = torch.as_tensor(np.stack([d.states[:4] for d in data]))
    u = torch.as_tensor(np.stack([d.actions[:4] for d in data]))
    torch.testing.assert_close(back.predict(x, u), dyn.predict(x, u), rtol=0, atol=0)
    np.testing.assert_allclose(evaluate_nll(back, data), evaluate_nll(dyn, data))


def test_load_corrupt_or_mismatched_raises(tmp_path, rng):
    data = [linear_data(rng, n=50)[0]]
    dyn, _ = train_dynamics(data, ModelConfig(hidden=8, layers=1), TrainConfig(epochs=1), [1])
    st, js = save_dynamics(dyn, tmp_path / "m")
    with pytest.raises(ModelFileError, match="does not exist"):
        load_dynamics(tmp_path / "missing")
    # mismatched: the JSON claims a wider network than the tensors hold
    meta = json.loads(js.read_text())
    meta["spec"]["hidden"] = 9
    js.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="shape"):
        load_dynamics(tmp_path / "m")
    save_dynamics(dyn, tmp_path / "m")
    st.write_bytes(st.read_bytes()[:100])  # truncated
    with pytest.raises(ModelFileError, match="safetensors"):
        load_dynamics(tmp_path / "m")
    save_dynamics(dyn, tmp_path / "m")
    js.write_text("{not json")
    with pytest.raises(ModelFileError, match="JSON"):
        load_dynamics(tmp_path / "m")


@pytest.mark.parametrize("bad", [
    lambda: MLPSpec(4, 2, hidden=0),
    lambda: MLPSpec(4, 2, activation="gelu2"),
    lambda: ModelConfig(propagation="sometimes"),
    lambda: ModelConfig(inputs="velocity"),
    lambda: ModelConfig(inputs=(0, 0)),
    lambda: ModelConfig(ensemble=0),
    lambda: TrainConfig(lr=-1.0),
    lambda: TrainConfig(batch_size=0),
    lambda: train_dynamics([Transitions.empty()]),
])
def test_bad_configuration_raises(bad):
    with pytest.raises(ValueError):
        bad()
