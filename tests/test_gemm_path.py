"""The planning GEMM path: both paths compute the same network to float32 accuracy, and the
choice is made once per machine, kept, overridable and refused where it would lose precision."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from ionocraft.models import ModelConfig, TrainConfig, Transitions, train_dynamics
from ionocraft.models import gemm_path as gemm
from ionocraft.models.train import PAPER_MODEL, PAPER_TRAIN

needs_onednn = pytest.mark.skipif(not gemm.onednn_available(),
                                  reason="no oneDNN float32 inner product in this build")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(gemm.ENV, raising=False)
    monkeypatch.setattr(gemm, "_chosen", {})
    return tmp_path


def _data(n_robots):
    rng = np.random.default_rng(0)
    out = []
    for _ in range(n_robots):
        s = rng.normal(size=(120, 12)) * 0.1
        a = rng.uniform(0, 1e-4, size=(120, 4))
        out.append(Transitions(s, a, s + rng.normal(size=(120, 12)) * 0.01))
    return out


@needs_onednn
@pytest.mark.parametrize("activation", ["flipped_swish", "swish", "relu", "tanh"])
def test_paths_predict_the_same_returns_to_float32_accuracy(activation):
    """Every activation's fused oneDNN post-op (the flipped swish through its sign fold)
    against the MKL path: candidates' returns agree to float32 roundoff, and so does the
    ranking of clearly separated candidates."""
    from ionocraft.rewards import get_reward

    model = replace(PAPER_MODEL, hidden=64, activation=activation)
    dyn, _ = train_dynamics(_data(3), model, replace(PAPER_TRAIN, epochs=1), [1, 2, 3])
    g = torch.Generator().manual_seed(2)
    states = torch.randn(3, 12, generator=g) * 0.1
    acts = torch.rand(3, 200, 5, 4, generator=g) * 1e-4
    reward = get_reward("sliding_sq")
    out = {}
    for path in ("mkl", "onednn"):
        dyn.gemm_path = path
        out[path] = dyn.returns(states, acts, reward)
    scale = out["mkl"].abs().max()
    assert (out["onednn"] - out["mkl"]).abs().max() <= 1e-5 * scale
    assert not torch.equal(out["onednn"], out["mkl"])  # two kernels really ran


def test_prepare_folds_the_flipped_swish_signs_exactly():
    """oneDNN's layout: rows of W^T, with the signs of the identity z sigmoid(-z) =
    -swish(-z) folded in (first layer and hidden biases negated, output weights negated)."""
    g = torch.Generator().manual_seed(0)
    params = []
    for a, b in [(10, 8), (8, 8), (8, 6)]:
        params += [torch.randn(2, a, b, generator=g), torch.randn(2, 1, b, generator=g)]
    p = gemm.prepare("onednn", params, "flipped_swish")
    assert torch.equal(p[0], -params[0].transpose(1, 2)) and torch.equal(p[1], -params[1][:, 0])
    assert torch.equal(p[2], params[2].transpose(1, 2)) and torch.equal(p[3], -params[3][:, 0])
    assert torch.equal(p[4], -params[4].transpose(1, 2)) and torch.equal(p[5], params[5][:, 0])
    q = gemm.prepare("onednn", params, "relu")
    assert torch.equal(q[1], params[1][:, 0]) and torch.equal(q[4], params[4].transpose(1, 2))
    with pytest.raises(ValueError, match="unknown GEMM path 'blas'"):
        gemm.prepare("blas", params, "relu")


def test_measure_times_every_path_and_checks_its_accuracy():
    m = gemm.measure(rounds=1, reps=2, widths=(10, 32, 32, 6), n=50)
    assert set(m["ms"]) == set(gemm.available_paths())
    assert all(e < gemm.MAX_RELATIVE_ERROR for e in m["relative_error"].values())
    assert all(v > 0 for v in m["gflops"].values())


def test_decide_takes_the_fastest_accurate_path_past_the_margin():
    err = {"mkl": 3e-7, "onednn": 5e-7}
    assert gemm.decide({"ms": {"mkl": 1.5, "onednn": 0.7}, "relative_error": err}) == "onednn"
    # within the margin, the default stays
    assert gemm.decide({"ms": {"mkl": 1.0, "onednn": 0.95}, "relative_error": err}) == "mkl"
    assert gemm.decide({"ms": {"mkl": 0.7, "onednn": 1.5}, "relative_error": err}) == "mkl"
    # a fast path that loses float32 accuracy (bf16 arithmetic: 3e-3) is never taken
    bad = {"mkl": 3e-7, "onednn": 3e-3}
    assert gemm.decide({"ms": {"mkl": 1.5, "onednn": 0.3}, "relative_error": bad}) == "mkl"


def test_choice_is_measured_once_then_read_from_the_cache(cache, monkeypatch):
    calls = []
    real = gemm.measure

    def counted(*a, **k):
        calls.append(1)
        return real(rounds=1, reps=1, widths=(10, 16, 6), n=20)

    monkeypatch.setattr(gemm, "measure", counted)
    first = gemm.choice()
    assert first["source"] == "measured" and first["path"] in gemm.available_paths()
    monkeypatch.setattr(gemm, "_chosen", {})  # a new process
    second = gemm.choice()
    assert second["source"] == "cache" and second["path"] == first["path"]
    assert len(calls) == 1
    files = list((cache / "gemm_path").glob("*.json"))
    assert len(files) == 1 and json.loads(files[0].read_text())["key"]["torch"] == \
        torch.__version__


def test_the_first_writer_decides_for_every_process(cache):
    """Two processes measuring at once may disagree; the file one wrote first stands, and
    the other takes its choice (so robot workers never take different paths)."""
    target = gemm.cache_file()
    mine = gemm._write_once(target, {"path": "mkl", "time": "first"})
    theirs = gemm._write_once(target, {"path": "onednn", "time": "second"})
    assert mine["path"] == theirs["path"] == "mkl"
    assert gemm.choice()["path"] == "mkl" and gemm.choice()["source"] == "cache"


def test_the_kernel_variables_are_part_of_the_key(cache, monkeypatch):
    for var in gemm.KERNEL_ENV:  # the matrix runs this under some of them
        monkeypatch.delenv(var, raising=False)
    a = gemm.cache_file()
    monkeypatch.setenv("MKL_ENABLE_INSTRUCTIONS", "AVX2")
    assert gemm.cache_file() != a
    monkeypatch.delenv("MKL_ENABLE_INSTRUCTIONS")
    monkeypatch.setattr(torch, "get_num_threads", lambda: 7)  # threads are not
    assert gemm.cache_file() == a


def test_env_forces_a_path_and_rejects_unknown_ones(cache, monkeypatch):
    monkeypatch.setenv(gemm.ENV, "mkl")
    assert gemm.choice() == {"path": "mkl", "source": "env"}
    monkeypatch.setenv(gemm.ENV, "cublas")
    with pytest.raises(ValueError, match="IONOCRAFT_GEMM_PATH='cublas': choose from auto, mkl"):
        gemm.choice()


@needs_onednn
def test_reduced_matmul_precision_rules_out_onednn(cache, monkeypatch):
    """``torch.set_float32_matmul_precision("medium")`` lets oneDNN compute float32 matmuls
    in bfloat16 (where the CPU has it): then the oneDNN path is no float32 path."""
    old = torch.get_float32_matmul_precision()
    torch.set_float32_matmul_precision("medium")
    try:
        assert not gemm.onednn_available()
        assert gemm.available_paths() == ["mkl"]
        monkeypatch.setenv(gemm.ENV, "onednn")
        with pytest.raises(ValueError, match="float32 matmul precision"):
            gemm.choice()
    finally:
        torch.set_float32_matmul_precision(old)


def test_a_model_keeps_its_path_and_other_dtypes_take_mkl(cache, monkeypatch):
    monkeypatch.setenv(gemm.ENV, "mkl")
    dyn, _ = train_dynamics(_data(1), ModelConfig(hidden=8, layers=1), TrainConfig(epochs=1),
                            [0])
    assert dyn.planning_gemm_path() == "mkl"
    monkeypatch.setenv(gemm.ENV, "onednn")
    assert dyn.planning_gemm_path() == "mkl"  # fixed at first use
    dyn.gemm_path, dyn.dtype = None, torch.float64
    assert dyn.planning_gemm_path() == "mkl"  # oneDNN's inner product has no float64
    dyn.gemm_path, dyn.dtype = "onednn", torch.bfloat16
    monkeypatch.setattr(gemm, "onednn_bf16_available", lambda: False)
    assert dyn.planning_gemm_path() == "mkl"  # no bf16 instructions: oneDNN has no primitive
    assert dyn.gemm_path == "onednn"  # float32 keeps its path


@needs_onednn
def test_bfloat16_planning_takes_the_fused_path_where_the_cpu_has_bf16(cache, monkeypatch):
    """bf16 on either path: close to float32 at bf16's precision (8 bits of mantissa). On a
    CPU without bf16 instructions oneDNN cannot make the bf16 primitive: mkl then."""
    from ionocraft.rewards import get_reward

    monkeypatch.setenv(gemm.ENV, "onednn")
    dyn, _ = train_dynamics(_data(2), replace(PAPER_MODEL, hidden=64),
                            replace(PAPER_TRAIN, epochs=1), [1, 2])
    g = torch.Generator().manual_seed(2)
    states = torch.randn(2, 12, generator=g) * 0.1
    acts = torch.rand(2, 100, 3, 4, generator=g) * 1e-4
    reward = get_reward("sliding_sq")
    f32 = dyn.returns(states, acts, reward)
    dyn.dtype = torch.bfloat16
    expected = "onednn" if gemm.onednn_bf16_available() else "mkl"
    assert dyn.planning_gemm_path() == expected
    fused = dyn.returns(states, acts, reward)
    dyn.gemm_path = "mkl"
    plain = dyn.returns(states, acts, reward)
    for got in (fused, plain):
        assert got.dtype == torch.float32
        assert (got - f32).abs().max() <= 0.05 * f32.abs().max()


def test_an_unwritable_cache_falls_back_to_the_default_for_every_process(tmp_path,
                                                                       monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("IONOCRAFT_CACHE_DIR", str(blocker))
    monkeypatch.delenv(gemm.ENV, raising=False)
    monkeypatch.setattr(gemm, "_chosen", {})
    monkeypatch.setattr(gemm, "measure", lambda: {"ms": {"mkl": 2.0, "onednn": 1.0},
                                                  "relative_error": {"mkl": 0, "onednn": 0}})
    rec = gemm.choice()
    assert rec["path"] == "mkl" and rec["source"] == "fallback"
    assert "not usable" in caplog.text and "IONOCRAFT_CACHE_DIR" in caplog.text


@pytest.mark.parametrize("content", ["", "{not json", '{"path": "blas"}', "[1, 2]"])
def test_a_corrupt_or_foreign_cache_record_falls_back_to_the_default(cache, content, caplog):
    """An empty or unparsable file (a crash mid-write on another filesystem), or one naming a
    path this build lacks, is not re-decided per process (processes could split): mkl."""
    target = gemm.cache_file()
    target.parent.mkdir(parents=True)
    target.write_text(content)
    rec = gemm.choice()
    assert rec == {"path": "mkl", "source": "fallback", "file": str(target)}
    assert "not usable" in caplog.text


def test_robot_workers_follow_the_parents_path(cache, monkeypatch):
    """A worker takes the path its parent resolved, whatever its own environment says."""
    monkeypatch.setattr(gemm, "_followed", None)
    monkeypatch.setenv(gemm.ENV, "mkl")
    gemm.follow("onednn")
    assert gemm.choice() == {"path": "onednn", "source": "parent"}
    with pytest.raises(ValueError, match="unknown GEMM path 'blas'"):
        gemm.follow("blas")


def test_a_network_without_hidden_layers_is_not_sign_folded():
    params = [torch.randn(1, 10, 6), torch.randn(1, 1, 6)]
    p = gemm.prepare("onednn", params, "flipped_swish")
    assert torch.equal(p[0], params[0].transpose(1, 2)) and torch.equal(p[1], params[1][:, 0])
