"""The float32 GEMM path planning takes on this machine: measured once per CPU, then cached.

Planning spends nearly all its time in each ensemble member's layers, z = x W + b followed by
the hidden activation, with x the (N x K) activations of its N candidates (the paper's
N = 500 and 250-wide layers: 645 MFLOP per control step). Two paths compute them, both in
float32 arithmetic throughout:

* ``mkl``: ``torch.addmm`` (torch's BLAS; MKL in the x86 wheels), then the activation in
  place (:func:`plan_act`);
* ``onednn``: oneDNN's inner-product primitive (``torch.ops.mkldnn._linear_pointwise``, the
  kernel torch.compile's CPU backend lowers linear layers to) with the activation fused as a
  post-op, so the activations are written once: ``swish``, ``relu`` and ``tanh`` directly,
  the flipped swish through the identity z sigmoid(-z) = -swish(-z) with the signs folded
  into the weights (first layer's weights and bias, every later hidden bias and the output
  weights negated; negation is exact), so the hidden values carried between layers are
  -y and each post-op is a plain swish.

They differ in summation order and in the activation's exp, so predictions agree to float32
roundoff (relative 1e-6), not to the bit. Each path gives a member the same bits whatever
other members share the call, and on 1 and 2 threads (``tests/test_kernel_paths.py``, the
counts this project runs on), which is what keeps robot workers, shards and ``--threads``
bit-identical. MKL picks its kernels by
CPU vendor, so on AMD CPUs with AVX-512 its float32 GEMM runs at about half of oneDNN's
(measured: 86 vs 193 GFLOP/s at 500 x 250 x 250 on one thread of an AMD EPYC with AVX-512).

``torch.compile`` is not a candidate: compiling one member's forward (Inductor, with and
without ``freezing``) gave 2.0-2.2 ms against eager MKL's 2.2 ms and the fused oneDNN path's
0.83-0.94 ms on the same AMD EPYC, one thread (Inductor lowers float32 linear layers to MKL),
after 3-36 s of compilation.

Reduced precision is never a candidate: bfloat16 planning is
``LearnedDynamics(dtype=torch.bfloat16)``, asked for by name. The oneDNN path is refused
if torch has been told to trade float32 matmul precision (``torch.backends.mkldnn.matmul.
fp32_precision`` not ``"ieee"``/``"none"``, as ``torch.set_float32_matmul_precision("medium")``
sets it), and any candidate whose error against float64 exceeds :data:`MAX_RELATIVE_ERROR`.

Which path (:func:`chosen_path`): ``IONOCRAFT_GEMM_PATH`` = ``mkl``, ``onednn`` or ``auto``
(the default). ``auto`` reads the choice for this machine -- CPU model and flags, torch
version, and the variables that steer kernels (``ATEN_CPU_CAPABILITY``,
``MKL_ENABLE_INSTRUCTIONS``, ``ONEDNN_MAX_CPU_ISA``, ``DNNL_MAX_CPU_ISA``) -- from
``<cache>/gemm_path/<key>.json`` (``IONOCRAFT_CACHE_DIR``, else ``~/.cache/ionocraft``). If
there is none it times the candidates on one published-profile member forward (N = 500,
3 x 250 flipped swish, interleaved rounds, best of each) and takes the fastest accurate one;
``onednn`` must beat ``mkl`` by :data:`MARGIN` to displace it. The first process to write
the file decides for all (the write is a hard link that fails if another got there first,
and every process then reads the file), and robot workers take their parent's path
(:func:`follow`), so the processes of one run never take different paths; a cache record
that cannot be used (unwritable folder, corrupt file) means ``mkl`` in every process, with a
warning. The choice does not depend on the thread count, for the same reason.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch

from ionocraft.models.mlp import _act_forward

PATHS = ("mkl", "onednn")
"""Float32-accurate candidates, the default first."""

ENV = "IONOCRAFT_GEMM_PATH"
KERNEL_ENV = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "ONEDNN_MAX_CPU_ISA",
              "DNNL_MAX_CPU_ISA")
"""Variables that change which kernels run, and so belong to the cache key."""

MARGIN = 1.1
"""Speed-up a candidate needs over ``mkl`` to be chosen (measurements on a shared host
scatter by a few per cent; the cache keeps one decision)."""

MAX_RELATIVE_ERROR = 1e-5
"""Largest error of a path against float64, relative to the output's largest magnitude, that
still counts as float32 accuracy (measured: 2-5e-7 for both paths at 500 x 250 x 250;
bfloat16: 3-4e-3)."""

_FUSED = {"flipped_swish": "swish", "swish": "swish", "relu": "relu", "tanh": "tanh"}
_chosen: dict[str, dict[str, Any]] = {}


def plan_act(name: str, z: torch.Tensor, aux: torch.Tensor) -> None:
    """A hidden activation in place for planning on the ``mkl`` path, lane-invariant like
    :data:`~ionocraft.models.mlp.ACTIVATIONS` (see there): the flipped swish as
    z / (1 + e^z) and the swish as z / (1 + e^-z), one rounding fewer than the training
    pass's sigmoid-then-multiply (the last bit may differ); ``relu`` and ``tanh`` as there."""
    if name == "flipped_swish":
        z.div_(torch.exp(z, out=aux).add_(1))
    elif name == "swish":
        z.div_(torch.exp(torch.neg(z, out=aux), out=aux).add_(1))
    else:
        _act_forward(name, z, z, aux)


def onednn_available() -> bool:
    """Whether the fused oneDNN inner product can run here in float32 (x86 torch builds
    with oneDNN, matmul precision left at float32)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return False
    if not torch.backends.mkldnn.is_available():
        return False
    precision = getattr(getattr(torch.backends.mkldnn, "matmul", None), "fp32_precision",
                        "none")
    return precision in ("none", "ieee") and hasattr(torch.ops.mkldnn, "_linear_pointwise")


def onednn_bf16_available() -> bool:
    """Whether the fused oneDNN inner product also runs in bfloat16 here: it needs the
    CPU's bf16 instructions (avx512_bf16, AVX-512 or AMX; oneDNN cannot make the primitive
    on an AVX2-only CPU, seen on an AMD EPYC with AVX2)."""
    return onednn_available() and bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())


def prepare(path: str, params: Sequence[torch.Tensor], activation: str) -> list[torch.Tensor]:
    """Per-path layout of folded planning weights ``[W_0, b_0, ..., W_L, b_L]`` (W: (M, K,
    K'), b: (M, 1, K')): ``mkl`` keeps them and adds the output weights transposed (MKL's
    faster kernel for a thin right-hand side); ``onednn`` stores each W as (M, K', K) rows
    and each b as (M, K'), signs folded for the flipped swish (module docstring)."""
    if path == "mkl":
        return [*params, params[-2].transpose(1, 2).contiguous()]
    if path != "onednn":
        raise ValueError(f"unknown GEMM path {path!r}; choose from {PATHS}")
    n_layers = len(params) // 2
    flip = activation == "flipped_swish" and n_layers > 1  # no hidden layer: nothing to fold
    out = []
    for k in range(n_layers):
        w = params[2 * k].transpose(1, 2)
        b = params[2 * k + 1][:, 0, :]
        if flip:
            if k == 0:
                w, b = -w, -b
            elif k < n_layers - 1:
                b = -b
            else:
                w = -w
        out += [w.contiguous(), b.contiguous()]
    return out


def forward_member(path: str, activation: str, prepared: Sequence[torch.Tensor], i: int,
                   x: torch.Tensor, hidden: Sequence[torch.Tensor],
                   aux: Sequence[torch.Tensor], out: torch.Tensor) -> None:
    """Member i's network on its (N, K) inputs x into ``out`` (N, K_out): the hidden layers
    then the output layer, on ``path``; ``hidden`` and ``aux`` are (N, width) work buffers
    per hidden layer (``mkl`` writes into them; ``onednn`` allocates its outputs)."""
    n_layers = (len(prepared) - (1 if path == "mkl" else 0)) // 2
    if path == "mkl":
        for j in range(n_layers - 1):
            torch.addmm(prepared[2 * j + 1][i], x, prepared[2 * j][i], out=hidden[j])
            plan_act(activation, hidden[j], aux[j])
            x = hidden[j]
        torch.addmm(prepared[2 * n_layers - 1][i], x, prepared[-1][i].t(), out=out)
        return
    lin = torch.ops.mkldnn._linear_pointwise
    post = _FUSED[activation]
    for j in range(n_layers - 1):
        x = lin(x, prepared[2 * j][i], prepared[2 * j + 1][i], post, [], "")
    out.copy_(lin(x, prepared[-2][i], prepared[-1][i], "none", [], ""))


def available_paths() -> list[str]:
    return [p for p in PATHS if p != "onednn" or onednn_available()]


def _reference_forward(params: Sequence[torch.Tensor], activation: str,
                       x: torch.Tensor) -> torch.Tensor:
    """Member 0's forward in float64 (the accuracy yardstick)."""
    h = x.double()
    n_layers = len(params) // 2
    for k in range(n_layers):
        h = h @ params[2 * k][0].double() + params[2 * k + 1][0, 0].double()
        if k < n_layers - 1:
            h = {"flipped_swish": lambda z: z * torch.sigmoid(-z),
                 "swish": lambda z: z * torch.sigmoid(z), "relu": torch.relu,
                 "tanh": torch.tanh}[activation](h)
    return h


def measure(paths: Sequence[str] | None = None, rounds: int = 5, reps: int = 10,
            widths: Sequence[int] = (10, 250, 250, 250, 6), n: int = 500,
            activation: str = "flipped_swish") -> dict[str, Any]:
    """Time one member's planning forward (``widths``: the published profile's layers, N
    candidates) on each path, interleaved over ``rounds`` (best ms of ``reps`` calls per
    round, then the best round), with each path's error against float64.

    Returns {"ms": {path: ms}, "gflops": {path: GFLOP/s}, "relative_error": {path: err}}."""
    paths = list(paths or available_paths())
    g = torch.Generator().manual_seed(0)
    params: list[torch.Tensor] = []
    for a, b in zip(widths[:-1], widths[1:], strict=True):
        params += [torch.randn(1, a, b, generator=g) * (2.0 / a) ** 0.5,
                   torch.randn(1, 1, b, generator=g) * 0.1]
    x = torch.randn(n, widths[0], generator=g)
    hidden = [torch.empty(n, w) for w in widths[1:-1]]
    aux = [torch.empty(n, w) for w in widths[1:-1]]
    out = torch.empty(n, widths[-1])
    prepared = {p: prepare(p, params, activation) for p in paths}
    ref = _reference_forward(params, activation, x)
    scale = ref.abs().max().item()

    def call(p: str) -> Callable[[], None]:
        return lambda: forward_member(p, activation, prepared[p], 0, x, hidden, aux, out)

    err: dict[str, float] = {}
    for p in paths:
        call(p)()
        err[p] = (out.double() - ref).abs().max().item() / scale
    best = {p: float("inf") for p in paths}
    with torch.inference_mode():
        for _ in range(rounds):
            for p in paths:
                fn = call(p)
                fn()
                for _ in range(reps):
                    t0 = time.perf_counter()
                    fn()
                    best[p] = min(best[p], time.perf_counter() - t0)
    flop = sum(2.0 * n * a * b for a, b in zip(widths[:-1], widths[1:], strict=True))
    return {"ms": {p: 1e3 * s for p, s in best.items()},
            "gflops": {p: flop / s / 1e9 for p, s in best.items()},
            "relative_error": err, "threads": torch.get_num_threads(),
            "shape": {"n": n, "widths": list(widths), "activation": activation}}


def decide(measured: dict[str, Any]) -> str:
    """The fastest path within :data:`MAX_RELATIVE_ERROR`; ``mkl`` unless another beats it by
    :data:`MARGIN`."""
    ok = [p for p, e in measured["relative_error"].items() if e <= MAX_RELATIVE_ERROR]
    ms = measured["ms"]
    best = min(ok, key=lambda p: ms[p]) if ok else "mkl"
    if best != "mkl" and "mkl" in ms and ms["mkl"] < MARGIN * ms[best]:
        return "mkl"
    return best


def machine_key() -> dict[str, Any]:
    """What the choice depends on: the CPU, torch and the kernel-steering variables."""
    from ionocraft.runtime.machine import cpu_flags, cpu_model

    return {"cpu": cpu_model(), "cpu_flags": cpu_flags(), "torch": torch.__version__,
            "capability": str(torch.backends.cpu.get_cpu_capability()),
            "env": {k: os.environ[k] for k in KERNEL_ENV if k in os.environ},
            "onednn": onednn_available()}


def cache_file(key: dict[str, Any] | None = None) -> Path:
    key = machine_key() if key is None else key
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    root = os.environ.get("IONOCRAFT_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.join(os.path.expanduser("~"), ".cache")),
        "ionocraft")
    return Path(root) / "gemm_path" / f"{digest}.json"


def _write_once(path: Path, record: dict[str, Any]) -> dict[str, Any]:
    """Write ``record`` unless the file exists; return what the file holds (complete: the
    file is written and synced under another name, then linked into place)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".gemm.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(record, f, indent=2, sort_keys=True)
            f.flush()
            os.fsync(f.fileno())
        try:
            os.link(tmp, path)  # fails if another process wrote first: theirs stands
        except FileExistsError:
            pass
    finally:
        os.unlink(tmp)
    return dict(json.loads(path.read_text()))


def follow(path: str) -> None:
    """Take ``path`` for the rest of this process, as its parent decided (robot workers:
    the processes of one run plan on one path whatever their own cache or settings say)."""
    if path not in PATHS:
        raise ValueError(f"unknown GEMM path {path!r}; choose from {PATHS}")
    global _followed
    _followed = path


_followed: str | None = None


def _fallback(path: Path, why: Exception) -> dict[str, Any]:
    """No usable shared record, so the processes of one run could decide differently: take
    the default, which every process takes alike, and say so."""
    import logging

    reason = why.strerror if isinstance(why, OSError) and why.strerror else why
    logging.getLogger(__name__).warning(
        "GEMM path cache %s is not usable (%s): planning takes 'mkl'; delete the file, point "
        "IONOCRAFT_CACHE_DIR at a writable folder, or set %s", path, reason, ENV)
    return {"path": "mkl", "source": "fallback"}


def _read_record(path: Path) -> dict[str, Any]:
    try:
        rec = dict(json.loads(path.read_text()))
    except (OSError, ValueError, TypeError) as exc:
        return _fallback(path, exc)
    if rec.get("path") not in available_paths():
        return _fallback(path, ValueError(f"it names path {rec.get('path')!r}, not one of "
                                          f"{available_paths()}"))
    rec["source"] = "cache"
    return rec


def choice() -> dict[str, Any]:
    """The record of this process's path: {"path", "source", ...} (:func:`chosen_path`);
    ``source`` is ``"parent"`` (:func:`follow`), ``"env"``, ``"cache"``, ``"measured"`` or
    ``"fallback"`` (no usable cache record -- unwritable folder, unreadable or corrupt file,
    a path this build lacks: ``mkl``, the one choice every process makes alike without a
    shared record, with a warning)."""
    if _followed is not None:
        return {"path": _followed, "source": "parent"}
    forced = os.environ.get(ENV, "auto").strip().lower() or "auto"
    if forced != "auto":
        if forced not in PATHS:
            raise ValueError(f"{ENV}={forced!r}: choose from auto, {', '.join(PATHS)}")
        if forced == "onednn" and not onednn_available():
            raise ValueError(f"{ENV}=onednn, but oneDNN's float32 inner product is not "
                             "available here (a non-x86 build, or a float32 matmul precision "
                             "other than 'ieee' was set)")
        return {"path": forced, "source": "env"}
    key = machine_key()
    memo = json.dumps(key, sort_keys=True)
    if memo in _chosen:
        return _chosen[memo]
    path = cache_file(key)
    rec: dict[str, Any] | None = None
    if path.exists():
        rec = _read_record(path)
    else:
        from ionocraft.runtime.threads import torch_threads

        with torch_threads(1):  # a unit's share in `make run`; the choice holds for any count
            measured = measure()
        new = {"path": decide(measured), "measured": measured, "key": key,
               "time": time.strftime("%Y-%m-%d %H:%M:%S"), "id": os.urandom(8).hex()}
        try:
            rec = _write_once(path, new)
            rec["source"] = "measured" if rec.get("id") == new["id"] else "cache"
        except (OSError, ValueError) as exc:
            rec = _fallback(path, exc)
        if rec.get("path") not in available_paths():
            rec = _fallback(path, ValueError(f"it names path {rec.get('path')!r}"))
    rec["file"] = str(path)
    _chosen[memo] = rec
    return rec


def chosen_path() -> str:
    """``mkl`` or ``onednn``: the path planning takes in this process (module docstring)."""
    return str(choice()["path"])
