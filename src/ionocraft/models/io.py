"""Save and load learned dynamics without pickle.

Two files per model, side by side:

* ``<name>.safetensors``: the network's tensors (``weights.k``, ``biases.k``, ``max_logvar``,
  ``min_logvar``), float32;
* ``<name>.json``: format version, architecture (:class:`~ionocraft.models.mlp.MLPSpec`),
  robots and ensemble size, state inputs and predicted states, propagation, and both
  normalisers.

Both files are written atomically (:mod:`ionocraft.runtime.files`: unique temporary name,
fsync, rename), the tensors first; the JSON holds the SHA-256 of the tensor file
(``tensors_sha256``), so a pair from two different saves is detected. Loading checks that
checksum and every tensor's presence, shape and finiteness against the JSON; a corrupt,
truncated or mismatched pair raises :class:`ModelFileError` (a
:class:`~ionocraft.runtime.files.CorruptFile`) naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import torch

from ionocraft.models.dynamics import LearnedDynamics
from ionocraft.models.mlp import EnsembleMLP, MLPSpec
from ionocraft.models.normalize import Normalizer
from ionocraft.params import N_STATES
from ionocraft.runtime.files import CorruptFile, atomic_write_bytes
from ionocraft.runtime.readers import read_bytes, read_text
from ionocraft.seeding import torch_seeded

FORMAT = "ionocraft.learned_dynamics"
VERSION = 1


class ModelFileError(CorruptFile):
    """A saved model is missing, corrupt, or does not match its description."""


def _paths(path: str | Path) -> tuple[Path, Path]:
    p = Path(path)
    if p.suffix in (".safetensors", ".json"):
        p = p.with_suffix("")
    return p.with_suffix(".safetensors"), p.with_suffix(".json")


def _tensor_dict(net: EnsembleMLP) -> dict[str, torch.Tensor]:
    out: dict[str, torch.Tensor] = {}
    for k, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        out[f"weights.{k}"] = w.detach().float().contiguous().cpu()
        out[f"biases.{k}"] = b.detach().float().contiguous().cpu()
    out["max_logvar"] = net.max_logvar.detach().float().contiguous().cpu()
    out["min_logvar"] = net.min_logvar.detach().float().contiguous().cpu()
    return out


def save_dynamics(dynamics: LearnedDynamics, path: str | Path,
                  extra: dict[str, Any] | None = None) -> tuple[Path, Path]:
    """Write ``<path>.safetensors`` and ``<path>.json``; returns both paths."""
    from safetensors.torch import save

    st, js = _paths(path)
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "spec": dynamics.net.spec.to_dict(),
        "n_robots": dynamics.n_robots,
        "n_ensemble": dynamics.n_ensemble,
        "state_index": dynamics.state_index.tolist(),
        "target_index": dynamics.target_index.tolist(),
        "n_states": dynamics.state_dim,
        "propagation": dynamics.propagation,
        "sample": dynamics.sample,
        "angles": dynamics.angles,
        "control_dt_s": dynamics.control_dt_s,
        "input_norm": dynamics.input_norm.to_dict(),
        "target_norm": dynamics.target_norm.to_dict(),
        "extra": extra or {},
    }
    blob = save(_tensor_dict(dynamics.net), metadata={"format": FORMAT})
    meta["tensors_sha256"] = hashlib.sha256(blob).hexdigest()
    atomic_write_bytes(st, blob)
    atomic_write_bytes(js, json.dumps(meta, indent=1).encode("utf-8"))
    return st, js


def load_dynamics(path: str | Path, *, device: str = "cpu",
                  generators: list[torch.Generator] | None = None) -> LearnedDynamics:
    """Read a pair written by :func:`save_dynamics`; raises :class:`ModelFileError`."""
    st, js = _paths(path)
    for p in (st, js):
        if not p.is_file():
            raise ModelFileError(f"model file {p} does not exist")
    meta = _read_description(js)
    tensors = _read_tensors(st, js, meta)
    try:
        spec = MLPSpec(**meta["spec"])
        r, e = int(meta["n_robots"]), int(meta["n_ensemble"])
        net = EnsembleMLP(spec, r * e, torch_seeded(0))  # shapes only: weights are loaded
        _check_tensors(st, js, _tensor_dict(net), tensors)
        _load_weights(net, tensors)
        return LearnedDynamics(net, Normalizer.from_dict(meta["input_norm"]),
                               Normalizer.from_dict(meta["target_norm"]), meta["state_index"],
                               r, e, propagation=meta["propagation"],
                               sample=bool(meta.get("sample", False)),
                               generators=generators, device=device,
                               angles=meta.get("angles", "learned"),
                               control_dt_s=float(meta.get("control_dt_s", 0.01)),
                               target_index=meta.get("target_index"),
                               n_states=int(meta.get("n_states", N_STATES)))
    except ModelFileError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, IndexError,
            RuntimeError) as exc:
        raise ModelFileError(f"{js} does not describe a valid model: {exc}") from None


def _read_description(js: Path) -> dict[str, Any]:
    """The JSON half of a pair: readable, an ionocraft learned-dynamics description, of the
    version this ionocraft reads."""
    try:
        meta = json.loads(read_text(js, "model description (JSON)"))
    except CorruptFile as exc:
        raise ModelFileError(str(exc)) from None
    except json.JSONDecodeError as exc:
        raise ModelFileError(f"{js} is not valid JSON (truncated or corrupt): {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{js} is not an ionocraft learned-dynamics description")
    if meta.get("version") != VERSION:
        raise ModelFileError(f"{js} has format version {meta.get('version')!r}; "
                             f"this ionocraft reads version {VERSION}")
    return meta


def _read_tensors(st: Path, js: Path, meta: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The safetensors half of a pair: readable, matching the description's checksum (when
    it has one) and parseable."""
    from safetensors import SafetensorError
    from safetensors.torch import load

    try:
        blob = read_bytes(st, "safetensors file")
    except CorruptFile as exc:
        raise ModelFileError(str(exc)) from None
    want = meta.get("tensors_sha256")
    if want is not None and hashlib.sha256(blob).hexdigest() != want:
        raise ModelFileError(f"{st} fails the checksum in {js.name}: the pair comes from "
                             "two different saves, or the tensor file is damaged")
    try:
        return load(blob)
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise ModelFileError(f"{st} is not a readable safetensors file: {exc}") from None


def _check_tensors(st: Path, js: Path, expected: dict[str, torch.Tensor],
                   tensors: dict[str, torch.Tensor]) -> None:
    """The file holds exactly the tensors the description implies, of their shapes, all
    finite."""
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    if missing or unexpected:
        raise ModelFileError(f"{st} does not match {js.name}: missing tensors {missing}, "
                             f"unexpected tensors {unexpected}")
    for name, ref in expected.items():
        got = tensors[name]
        if tuple(got.shape) != tuple(ref.shape):
            raise ModelFileError(f"{st}: tensor {name!r} has shape {tuple(got.shape)}, "
                                 f"{js.name} implies {tuple(ref.shape)}")
        if not torch.isfinite(got).all():
            raise ModelFileError(f"{st}: tensor {name!r} holds non-finite values")


def _load_weights(net: EnsembleMLP, tensors: dict[str, torch.Tensor]) -> None:
    """Copy the checked tensors into ``net`` and freeze it for inference."""
    with torch.no_grad():
        for k in range(len(net.weights)):
            net.weights[k].copy_(tensors[f"weights.{k}"])
            net.biases[k].copy_(tensors[f"biases.{k}"])
        net.max_logvar.copy_(tensors["max_logvar"])
        net.min_logvar.copy_(tensors["min_logvar"])
    net.eval()
    for param in net.parameters():
        param.requires_grad_(False)
