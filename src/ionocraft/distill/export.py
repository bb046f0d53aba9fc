r"""Export the onboard student: ONNX, dependency-free C99, a timed C build, and a checked bundle.

Every export computes the same function as :meth:`StudentPolicy.forces`,

.. math::

    z_0 = (o - \mu) / \sigma_o, \quad z_j = \tanh(W_j z_{j-1} + b_j), \quad
    F = F_{lo} + (z_{m+1} + 1) (F_{hi} - F_{lo}) / 2 \quad [N],

from the observation o (n_0 = 5 + 4 k floats: theta, phi in rad, omega in rad/s, the last k
applied actions in [-1, 1]) to the four thruster forces F in N, in float32 arithmetic.

* ONNX (:func:`export_onnx`, :func:`onnx_forces`): a graph with input ``obs`` (batch, n_0)
  and output ``forces`` (batch, 4) in N; the int8 variant is exported with its dequantised
  weights (as it is flown).
* C (:func:`c_source`, :func:`write_c`, :func:`compile_and_time`, :func:`c_forces`; written
  in :mod:`ionocraft.distill.c_code` and re-exported here): one dependency-free C99 function
  ``void <name>(const float obs[N], float forces[4])``, compiled with a generated harness
  (``cc -O2 -std=c99 ... -lm``) that times it (ns per call, one thread) or evaluates it on
  observations read from a file.
* :func:`export_all` writes all of it and checks ONNX and C against torch on random flight-like
  observations; :func:`format_export_report` prints the result.
"""

from __future__ import annotations

import contextlib
import logging
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.distill.c_code import (
    CHECK_STATES,
    CompileError,
    CompilerNotFound,
    build_harness,
    c_forces,
    c_source,
    compile_and_time,
    find_compiler,
    sample_observations,
    write_c,
)
from ionocraft.distill.student import StudentPolicy

__all__ = ["EXPORT_TOLERANCE", "RANDOM_SHOOTING_FLOPS", "RANDOM_SHOOTING_MACS", "CompileError",
           "CompilerNotFound", "ExportMismatch", "ForceNet",
           "build_harness", "c_forces", "c_source", "compile_and_time", "export_all",
           "export_onnx", "find_compiler", "format_export_report", "onnx_forces",
           "sample_observations", "torch_forces", "write_c"]

RANDOM_SHOOTING_FLOPS = 645e6
"""FLOPs of one random-shooting MPC step for one robot (the paper's planner: N = 500
candidates x H = 5 steps through the ``published`` 3 x 250 model; each multiply-accumulate
counts 2), 322.5 M multiply-accumulates."""
RANDOM_SHOOTING_MACS = RANDOM_SHOOTING_FLOPS / 2


# --------------------------------------------------------------------------- ONNX
class ForceNet(torch.nn.Module):
    """The student with its action scale: ``forward(obs (n, n_0)) -> F (n, 4)`` in N,
    F = lo + (a + 1) (hi - lo) / 2 with a the student network's output."""

    def __init__(self, policy: StudentPolicy) -> None:
        super().__init__()
        self.net = policy.to_net()
        self.low_N = float(policy.scale.low_N)
        self.half_range_N = 0.5 * (float(policy.scale.high_N) - float(policy.scale.low_N))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.low_N + (self.net(obs) + 1.0) * self.half_range_N


@contextlib.contextmanager
def _quiet_export() -> Iterator[None]:
    """Silence the exporter's log lines (e.g. 'torchvision is not installed') and warnings,
    only while it runs (the loggers' levels are restored afterwards)."""
    loggers = [logging.getLogger(n) for n in ("torch.onnx", "torch.export", "torch._export",
                                              "torch._dynamo", "onnxscript")]
    levels = [lg.level for lg in loggers]
    for lg in loggers:
        lg.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        for lg, lv in zip(loggers, levels, strict=True):
            lg.setLevel(lv)


def export_onnx(policy: StudentPolicy, path: str | Path) -> Path:
    """Write the policy as ONNX (input ``obs`` (batch, n_0) float32, output ``forces``
    (batch, 4) float32 in N; batch dynamic; weights inside the file); returns the path.

    Uses torch's default exporter (``dynamo=True``, torch.export + onnxscript, opset 20): the
    TorchScript exporter (``dynamo=False``) is deprecated since torch 2.9. It is run with
    ``verbose=False`` (no progress lines) and its logging and warnings silenced for the
    duration of the call (:func:`_quiet_export`); the first export in a process takes ~3 s
    (imports), later ones ~1 s.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    model = ForceNet(policy).eval()
    example = (torch.zeros(2, policy.n_obs, dtype=torch.float32),)
    with _quiet_export(), torch.no_grad():
        torch.onnx.export(model, example, str(p), input_names=["obs"], output_names=["forces"],
                          dynamic_shapes={"obs": {0: torch.export.Dim("batch")}},
                          dynamo=True, verbose=False, external_data=False)
    return p


def onnx_forces(path: str | Path, obs: ArrayLike) -> NDArray[np.float32]:
    """Forces (n, 4) in N from an exported ONNX file on observations (n, n_0), run by
    onnxruntime (CPUExecutionProvider, one intra-op thread)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    x = np.ascontiguousarray(np.atleast_2d(np.asarray(obs, dtype=np.float32)))
    return np.asarray(sess.run(["forces"], {"obs": x})[0], dtype=np.float32)


def torch_forces(policy: StudentPolicy, obs: ArrayLike) -> NDArray[np.float32]:
    """The reference: forces (n, 4) in N from :class:`ForceNet` in torch (float32)."""
    with torch.no_grad():
        x = torch.as_tensor(np.atleast_2d(np.asarray(obs, dtype=np.float32)))
        return ForceNet(policy).eval()(x).numpy()


# --------------------------------------------------------------------------- bundle
def _float32_weight_bytes(policy: StudentPolicy) -> int:
    return 4 * (sum(w.size + b.size for w, b in zip(policy.weights, policy.biases, strict=True))
                + 2 * policy.n_obs)


def _diff(a: NDArray[Any], ref: NDArray[Any], span: float) -> dict[str, float]:
    d = float(np.max(np.abs(np.asarray(a, float) - np.asarray(ref, float))))
    return {"max_abs_N": d, "max_rel_range": d / span}


EXPORT_TOLERANCE = 1e-5
"""Largest |dF| / (F_hi - F_lo) an export may differ from torch by (float32 rounding is
~1e-7)."""


class ExportMismatch(RuntimeError):
    """An exported policy (ONNX or C) does not give torch's forces."""


def export_all(policy: StudentPolicy, folder: str | Path, name: str = "ionocraft_policy", *,
               states: int = CHECK_STATES, calls: int = 200_000) -> dict[str, Any]:
    """Write ``<name>.policy.safetensors``, ``<name>.onnx``, ``<name>.h``, ``<name>.c`` into
    ``folder``; check onnxruntime and the C function against torch (:func:`torch_forces`) on
    ``states`` observations (:func:`sample_observations`) and time the C function.

    Differences are max |dF| in N and relative to the force range, |dF| / (F_hi - F_lo);
    an export whose difference exceeds :data:`EXPORT_TOLERANCE` of the force range raises
    :class:`ExportMismatch` (naming the file), so a bad export is never left looking like a
    good one. Without a C compiler the ``c`` entry holds ``{"error": "<why>"}`` and the rest
    is done.
    """
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    span = policy.scale.high_N - policy.scale.low_N
    files = {"policy": policy.save(d / f"{name}.policy.safetensors"),
             "onnx": export_onnx(policy, d / f"{name}.onnx")}
    files["header"], files["source"] = write_c(policy, d, name)
    obs = sample_observations(policy, states)
    ref = torch_forces(policy, obs)
    report: dict[str, Any] = {
        "name": name, "quantization": policy.quantization, "hidden": list(policy.hidden),
        "n_obs": policy.n_obs, "macs_per_step": policy.macs_per_step(),
        "weight_bytes": policy.weight_bytes(),
        "weight_bytes_float32": _float32_weight_bytes(policy),
        "weight_bytes_int8": policy.quantized().weight_bytes(),
        "macs_ratio_random_shooting": RANDOM_SHOOTING_MACS / policy.macs_per_step(),
        "flops_ratio_random_shooting": RANDOM_SHOOTING_FLOPS / (2 * policy.macs_per_step()),
        "states": int(states), "files": {k: str(v) for k, v in files.items()},
        "onnx": _diff(onnx_forces(files["onnx"], obs), ref, span)}
    try:
        build = d / "build"
        build.mkdir(exist_ok=True)
        c_diff = _diff(c_forces(policy, obs, build, name), ref, span)
        report["c"] = {**c_diff, **compile_and_time(policy, build, calls=calls, name=name)}
    except CompilerNotFound as exc:
        report["c"] = {"error": f"no C compiler: {exc}"}
    for key, path in (("onnx", files["onnx"]), ("c", files["source"])):
        rel = report[key].get("max_rel_range")
        if rel is not None and not rel <= EXPORT_TOLERANCE:
            raise ExportMismatch(f"{path}: gives forces {rel:.3g} of the force range away "
                                 f"from torch's on {states} states (tolerance "
                                 f"{EXPORT_TOLERANCE:g})")
    return report


def format_export_report(report: dict[str, Any]) -> str:
    """The export report (:func:`export_all`) as text."""
    on, c = report["onnx"], report["c"]
    lines = [f"policy {report['name']}: hidden {report['hidden']}, {report['n_obs']} "
             f"observations, {report['quantization']}",
             f"MACs per step: {report['macs_per_step']} (random shooting "
             f"{RANDOM_SHOOTING_MACS:.4g} MACs = {RANDOM_SHOOTING_FLOPS:.3g} FLOPs: "
             f"{report['macs_ratio_random_shooting']:.3g} x more)",
             f"weight bytes: {report['weight_bytes_float32']} float32, "
             f"{report['weight_bytes_int8']} int8 per row",
             f"ONNX vs torch on {report['states']} states: max |dF| {on['max_abs_N']:.3g} N "
             f"({on['max_rel_range']:.3g} of the force range)"]
    if "error" in c:
        lines.append(f"C function: not compiled ({c['error']})")
    else:
        lines += [f"C vs torch on {report['states']} states: max |dF| {c['max_abs_N']:.3g} N "
                  f"({c['max_rel_range']:.3g} of the force range)",
                  f"C function ({Path(c['compiler']).name} {c['cflags']}, one thread): "
                  f"{c['ns_per_call']:.1f} ns/call, {c['calls_per_s']:.3g} calls/s"]
    return "\n".join(lines)
