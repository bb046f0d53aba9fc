"""Export of the onboard student (issue 28): ONNX and C against torch, the C source's
hygiene, the cost counts, the policy file round trip and the errors."""

from __future__ import annotations

import re
import subprocess

import numpy as np
import pytest
import torch

from ionocraft.distill.c_code import _f
from ionocraft.distill.export import (
    CompilerNotFound,
    build_harness,
    c_forces,
    c_source,
    compile_and_time,
    export_all,
    export_onnx,
    find_compiler,
    format_export_report,
    onnx_forces,
    sample_observations,
    write_c,
)
from ionocraft.distill.student import ActionScale, PolicyFileError, StudentNet, StudentPolicy

SCALE = ActionScale(0.0, 3e-4)
SPAN = SCALE.high_N - SCALE.low_N
N_STATES = 10_000


def _policy(hidden: tuple[int, ...], seed: int = 0) -> StudentPolicy:
    net = StudentNet(13, hidden, torch.Generator().manual_seed(seed))
    with torch.no_grad():  # a normaliser like flight data's: small angles, rates, actions
        net.obs_mean.copy_(torch.tensor([0.02, -0.01, 0.1, -0.2, 0.05] + [0.1, -0.1, 0.0, 0.2] * 2))
        net.obs_std.copy_(torch.tensor([0.1, 0.1, 1.5, 1.5, 0.8] + [0.4] * 8))
    return StudentPolicy.from_net(net, last_actions=2, scale=SCALE, control_dt_s=0.02)


@pytest.fixture(scope="module", params=[(32, 32), (64, 64)], ids=["2x32", "2x64"])
def policy(request: pytest.FixtureRequest) -> StudentPolicy:
    return _policy(request.param)


@pytest.fixture(scope="module")
def obs() -> np.ndarray:
    return sample_observations(_policy((32, 32)), N_STATES, seed=1)


def _torch_forces(policy: StudentPolicy, obs: np.ndarray) -> np.ndarray:
    """The reference, written out independently: to_net() then the action scale."""
    with torch.no_grad():
        a = policy.to_net()(torch.from_numpy(obs)).double().numpy()
    return SCALE.low_N + (a + 1.0) * 0.5 * SPAN


def _rel(f: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(f, float) - ref)) / SPAN)


def _need_cc() -> None:
    try:
        find_compiler()
    except CompilerNotFound as exc:
        pytest.skip(f"no C compiler (cc/gcc/clang) on PATH: {exc}")


def test_macs_per_step_is_the_hand_count():
    pol = _policy((32, 32))
    assert pol.macs_per_step() == 13 * 32 + 32 * 32 + 32 * 4
    assert pol.quantized().macs_per_step() == 13 * 32 + 32 * 32 + 32 * 4


def test_onnx_matches_torch(policy, obs, tmp_path):
    path = export_onnx(policy, tmp_path / "p.onnx")
    import onnx

    model = onnx.load(str(path))
    assert [i.name for i in model.graph.input] == ["obs"]
    assert [o.name for o in model.graph.output] == ["forces"]
    ref = _torch_forces(policy, obs)
    assert _rel(onnx_forces(path, obs), ref) <= 1e-6
    assert _rel(onnx_forces(path, obs[:1]), ref[:1]) <= 1e-6      # batch is dynamic


@pytest.mark.parametrize("int8", [False, True], ids=["float32", "int8"])
def test_c_matches_torch(policy, obs, tmp_path, int8):
    _need_cc()
    pol = policy.quantized() if int8 else policy
    f = c_forces(pol, obs, tmp_path)
    assert f.shape == (N_STATES, 4)
    assert _rel(f, _torch_forces(pol, obs)) <= 1e-5     # int8: its own (dequantised) torch
    assert _rel(f, pol.forces(obs)) <= 1e-5             # ... and its NumPy evaluation


@pytest.mark.parametrize("int8", [False, True], ids=["float32", "int8"])
def test_c_source_is_clean_pedantic_c99(tmp_path, int8):
    _need_cc()
    pol = _policy((32, 32))
    pol = pol.quantized() if int8 else pol
    build_harness(pol, tmp_path, extra_flags=("-pedantic", "-Wall", "-Wextra", "-Werror"))
    header, source = c_source(pol)
    assert "malloc" not in header + source
    assert re.findall(r"#include <(\w+)\.h>", source) == (["math", "stdint"] if int8
                                                           else ["math"])
    assert ("static const int8_t" in source) == int8
    assert re.search(r"^static (?!const)", source, re.M) is None     # no mutable globals


def test_header_documents_the_observation_and_the_costs():
    pol = _policy((32, 32))
    header, _ = c_source(pol)
    for i, name in enumerate(pol.observation_names):
        assert re.search(rf"obs\[\s*{i}\]\s+{name}\s", header), name
    assert "#define IONOCRAFT_POLICY_N_OBS 13" in header
    assert f"{pol.macs_per_step()} multiply-accumulates" in header
    assert f"{pol.weight_bytes()} bytes" in header
    assert "void ionocraft_policy(const float obs[IONOCRAFT_POLICY_N_OBS]" in header


def test_constants_round_trip_exactly():
    rng = np.random.default_rng(0)
    vals = np.concatenate([rng.normal(0, 1, 2000), 10.0 ** rng.uniform(-30, 30, 2000),
                           [0.0, -0.0, 1.0, -2.0, 3e-4, 1e-45]]).astype(np.float32)
    for v in vals:
        s = _f(float(v))
        assert s.endswith("f") and re.fullmatch(r"-?[0-9.]+(e[-+][0-9]+)?f", s), s
        assert np.float32(float(s[:-1])) == v, s
    with pytest.raises(ValueError, match="non-finite"):
        _f(float("nan"))


def test_write_c_names_the_files(tmp_path):
    h, c = write_c(_policy((32, 32)), tmp_path, name="robot7")
    assert (h.name, c.name) == ("robot7.h", "robot7.c")
    assert "#define ROBOT7_N_OBS 13" in h.read_text()
    assert "void robot7(const float obs[ROBOT7_N_OBS]" in c.read_text()
    with pytest.raises(ValueError, match="identifier"):
        c_source(_policy((32, 32)), name="not a name")


def test_compile_and_time_reports_a_rate(tmp_path):
    _need_cc()
    t = compile_and_time(_policy((32, 32)), tmp_path, calls=2000, repeats=2)
    assert t["ns_per_call"] > 0 and t["calls_per_s"] == pytest.approx(1e9 / t["ns_per_call"])
    exe = tmp_path / "ionocraft_policy_bench"
    bad = subprocess.run([str(exe)], capture_output=True, text=True, check=False)
    assert bad.returncode == 1 and "usage" in bad.stderr


def test_export_all_writes_checks_and_reports(tmp_path):
    _need_cc()
    rep = export_all(_policy((32, 32)), tmp_path, "p32", states=2000, calls=2000)
    for suffix in (".policy.safetensors", ".onnx", ".h", ".c"):
        assert (tmp_path / f"p32{suffix}").is_file()
    assert rep["onnx"]["max_rel_range"] <= 1e-6 and rep["c"]["max_rel_range"] <= 1e-5
    assert rep["macs_ratio_random_shooting"] == pytest.approx(322.5e6 / 1568)  # 645 MFLOP
    assert rep["flops_ratio_random_shooting"] == pytest.approx(645e6 / (2 * 1568))
    assert rep["weight_bytes_float32"] > rep["weight_bytes_int8"]
    text = format_export_report(rep)
    assert "MACs per step: 1568" in text and "ns/call" in text


def test_missing_compiler_is_named_and_export_goes_on(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/ionocraft-cc --flag")
    with pytest.raises(CompilerNotFound, match="/nonexistent/ionocraft-cc"):
        find_compiler()
    with pytest.raises(CompilerNotFound, match="/nonexistent/ionocraft-cc"):
        c_forces(_policy((32, 32)), np.zeros((1, 13), np.float32), tmp_path)
    rep = export_all(_policy((32, 32)), tmp_path, states=500)
    text = format_export_report(rep)
    assert "C function: not compiled (no C compiler: $CC=" in text
    assert "ONNX vs torch" in text and (tmp_path / "ionocraft_policy.onnx").is_file()


@pytest.mark.parametrize("int8", [False, True], ids=["float32", "int8"])
def test_policy_file_round_trip_keeps_actions(tmp_path, obs, int8):
    pol = _policy((32, 32))
    pol = pol.quantized() if int8 else pol
    back = StudentPolicy.load(pol.save(tmp_path / "p.policy.safetensors"))
    assert back.quantization == pol.quantization
    assert np.array_equal(back.actions(obs), pol.actions(obs))


def test_corrupt_policy_file_is_named(tmp_path):
    p = _policy((32, 32)).save(tmp_path / "p.policy.safetensors")
    blob = bytearray(p.read_bytes())
    p.write_bytes(bytes(blob[: len(blob) // 2]))                 # truncated
    with pytest.raises(PolicyFileError, match=re.escape(str(p))):
        StudentPolicy.load(p)
    blob[8:40] = b"\xff" * 32                                   # garbled header
    p.write_bytes(bytes(blob))
    with pytest.raises(PolicyFileError, match=re.escape(str(p))):
        StudentPolicy.load(p)
