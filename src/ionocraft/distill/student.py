r"""The onboard student: a small network from what the robot measures to four thruster forces.

Observation (what an IMU and the controller's own memory give; no position, no velocity):

.. math::

    o = (\theta, \phi, \omega_x, \omega_y, \omega_z,\; a_{t-1}, \dots, a_{t-k})

with theta, phi in rad (the Euler angles; yaw psi is left out because the yaw task is the same
at every heading: a teacher with a signed-progress reward acts the same at every psi),
omega in rad/s (body rates), and the last k *applied* actions in the student's normalised
scale a in [-1, 1] (k = ``last_actions``; the hover action before the first step). A student
for commanded headings (``heading_input``) also sees the heading error e = wrap(psi* - psi)
(rad, after omega_z): it is flown on states in the command's frame
(:class:`ionocraft.heading.CommandFrame`, whose yaw is wrap(psi - psi*)), so e = -psi there. The
simulator adds the preset's noise (sigma to every state, once per control step) to what the
controller sees, so the student is trained and flown on noisy measurements.

Network (``hidden`` = (h_1, ..., h_m), tanh throughout):

.. math::

    z_0 = (o - \mu) / \sigma_o, \quad z_j = \tanh(W_j z_{j-1} + b_j),\quad
    a = \tanh(W_{m+1} z_m + b_{m+1}) \in (-1, 1)^4,

    F = F_{lo} + (a + 1) (F_{hi} - F_{lo}) / 2 \quad [N]

with mu, sigma_o the training set's mean and standard deviation of each observation entry
(sigma_o floored at 1e-6) and [F_lo, F_hi] the preset's force range.
MACs per step: sum_j (n_{j-1} n_j) over the m + 1 layers (n_0 = 5 + h + 4 k, h = 1 with
the heading input, n_{m+1} = 4).

The int8 variant (:meth:`StudentPolicy.quantized`) stores every weight matrix as int8 with one
float32 scale per output row, W ~ s_i q_ij, s_i = max_j |W_ij| / 127 (symmetric,
per-row); biases, normalisation and activations stay float32. It is flown as it would run
onboard: dequantised weights (the matrix products then differ from the float ones only by
the weight rounding).

File format (``*.policy.safetensors``, one file, no pickle): a safetensors file whose
metadata key ``ionocraft`` holds a JSON description (:data:`FORMAT`, :data:`VERSION`, the
observation names, ``last_actions``, ``heading_input`` (absent: false), ``hidden``,
``activation``, ``force_range_N``, ``control_dt_s``, ``quantization`` -- ``none`` or
``int8_per_row`` -- and free-form ``provenance``), and tensors

* ``obs_mean``, ``obs_std`` (n_0,) float32;
* ``layers.j.weight`` (n_j, n_{j-1}) float32 -- or ``layers.j.weight_q`` int8 with
  ``layers.j.weight_scale`` (n_j,) float32 when quantised -- and ``layers.j.bias`` (n_j,)
  float32, for j = 0..m.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray

from ionocraft.params import N_ACTIONS, OMEGA_X, OMEGA_Y, OMEGA_Z, PHI, PSI, THETA
from ionocraft.rewards import wrap_angle
from ionocraft.runtime.files import CorruptFile, atomic_write_bytes
from ionocraft.runtime.readers import read_bytes

FORMAT = "ionocraft.onboard_policy"
VERSION = 1
STATE_OBS: tuple[tuple[str, int], ...] = (("theta", THETA), ("phi", PHI), ("omega_x", OMEGA_X),
                                          ("omega_y", OMEGA_Y), ("omega_z", OMEGA_Z))
"""The measured entries of the 12-state vector the student sees: (name, state index)."""
HEADING_OBS = "heading_error"
"""The heading input's name: wrap(psi* - psi) (rad), after the state entries."""
QUANTIZATIONS = ("none", "int8_per_row")
STD_FLOOR = 1e-6


class PolicyFileError(CorruptFile):
    """A saved policy is missing, corrupt, or does not describe a valid student."""


def observation_names(last_actions: int, heading: bool = False) -> tuple[str, ...]:
    """Names of the observation entries, in order (``a{j}_prev{i}``: thruster j's applied
    action i steps ago, normalised; ``heading``: the heading error after the states)."""
    names = [n for n, _ in STATE_OBS] + ([HEADING_OBS] if heading else [])
    for i in range(1, last_actions + 1):
        names += [f"a{j}_prev{i}" for j in range(1, N_ACTIONS + 1)]
    return tuple(names)


def observe(states: ArrayLike, past: ArrayLike | None = None,
            heading: bool = False) -> NDArray[np.float64]:
    """Onboard observation (k, 5 + h + 4 K) from states (k, 12) and the last K applied actions
    (k, K, 4) in the normalised scale (newest first); ``past=None``: K = 0. ``heading``
    (h = 1): also e = -wrap(psi) of states in the command frame (module docstring)."""
    x = np.atleast_2d(np.asarray(states, dtype=float))
    parts = [x[:, [i for _, i in STATE_OBS]]]
    if heading:
        parts.append(-wrap_angle(x[:, PSI:PSI + 1]))
    if past is not None:
        p = np.asarray(past, dtype=float)
        parts.append(p.reshape(len(x), -1))
    return np.concatenate(parts, axis=1)


@dataclass(frozen=True)
class ActionScale:
    """Normalised action a in [-1, 1] <-> force F in N: F = lo + (a + 1) (hi - lo) / 2."""

    low_N: float
    high_N: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.low_N) and np.isfinite(self.high_N)
                and 0.0 <= self.low_N < self.high_N):
            raise ValueError(f"force range must be finite with 0 <= low < high, got "
                             f"({self.low_N}, {self.high_N}) N")

    def to_forces(self, a: ArrayLike) -> NDArray[np.float64]:
        return self.low_N + (np.asarray(a, dtype=float) + 1.0) * 0.5 * (self.high_N - self.low_N)

    def to_actions(self, forces: ArrayLike) -> NDArray[np.float64]:
        f = np.asarray(forces, dtype=float)
        return np.clip(2.0 * (f - self.low_N) / (self.high_N - self.low_N) - 1.0, -1.0, 1.0)


class StudentNet(torch.nn.Module):
    """The float32 network of the module docstring: normalisation, tanh layers, tanh output
    (the normalised action). ``forward(obs (n, n_0)) -> a (n, 4)``."""

    obs_mean: torch.Tensor
    obs_std: torch.Tensor

    def __init__(self, n_obs: int, hidden: Sequence[int], generator: torch.Generator | None
                 = None) -> None:
        super().__init__()
        sizes = [int(n_obs), *[int(h) for h in hidden], N_ACTIONS]
        if n_obs < 1 or any(h < 1 for h in sizes):
            raise ValueError(f"layer sizes must be >= 1, got {sizes}")
        self.layers = torch.nn.ModuleList(
            torch.nn.Linear(a, b) for a, b in zip(sizes[:-1], sizes[1:], strict=True))
        if generator is not None:       # seeded init: PyTorch's default Linear init
            with torch.no_grad():
                for lin in self.linears():
                    bound = 1.0 / float(np.sqrt(lin.in_features))
                    lin.weight.uniform_(-bound, bound, generator=generator)
                    lin.bias.uniform_(-bound, bound, generator=generator)
        self.register_buffer("obs_mean", torch.zeros(n_obs))
        self.register_buffer("obs_std", torch.ones(n_obs))

    def linears(self) -> list[torch.nn.Linear]:
        return [cast(torch.nn.Linear, lin) for lin in self.layers]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        z = (obs - self.obs_mean) / self.obs_std
        for lin in self.linears():
            z = torch.tanh(lin(z))
        return z


def _quantize_rows(w: NDArray[np.float32]) -> tuple[NDArray[np.int8], NDArray[np.float32]]:
    """Symmetric per-row int8: w_ij ~ s_i q_ij, s_i = max_j |w_ij| / 127."""
    amax = np.abs(w).max(axis=1)
    scale = np.where(amax > 0, amax / 127.0, 1.0).astype(np.float32)
    q = np.clip(np.rint(w / scale[:, None]), -127, 127).astype(np.int8)
    return q, scale


class StudentPolicy:
    """A trained student with everything needed to fly it: the observation layout, the
    normalisation, the action scale, the weights (float32 or int8).

    ``actions(obs)`` evaluates the network in float32 NumPy (the same arithmetic as the C
    export); ``forces(obs)`` applies the action scale.
    """

    def __init__(self, weights: Sequence[NDArray[np.float32]],
                 biases: Sequence[NDArray[np.float32]], obs_mean: ArrayLike,
                 obs_std: ArrayLike, *, last_actions: int,
                 scale: ActionScale, control_dt_s: float, quantization: str = "none",
                 weight_q: Sequence[NDArray[np.int8]] | None = None,
                 weight_scale: Sequence[NDArray[np.float32]] | None = None,
                 provenance: dict[str, Any] | None = None, heading_input: bool = False) -> None:
        self.heading_input = bool(heading_input)
        if quantization not in QUANTIZATIONS:
            raise ValueError(f"quantization must be one of {QUANTIZATIONS}, got {quantization!r}")
        self.weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float32) for b in biases]
        self.obs_mean = np.asarray(obs_mean, dtype=np.float32).reshape(-1)
        self.obs_std = np.maximum(np.asarray(obs_std, dtype=np.float32).reshape(-1), STD_FLOOR)
        self.last_actions = int(last_actions)
        self.scale = scale
        self.control_dt_s = float(control_dt_s)
        self.quantization = quantization
        self.weight_q = None if weight_q is None else [np.asarray(q, np.int8) for q in weight_q]
        self.weight_scale = (None if weight_scale is None
                             else [np.asarray(s, np.float32) for s in weight_scale])
        self.provenance = dict(provenance or {})
        self._check()

    # ------------------------------------------------------------------ shape
    @property
    def n_obs(self) -> int:
        return 5 + int(self.heading_input) + N_ACTIONS * self.last_actions

    @property
    def hidden(self) -> tuple[int, ...]:
        return tuple(int(w.shape[0]) for w in self.weights[:-1])

    @property
    def observation_names(self) -> tuple[str, ...]:
        return observation_names(self.last_actions, self.heading_input)

    def macs_per_step(self) -> int:
        """Multiply-accumulates of one forward pass (the matrix products)."""
        return int(sum(w.size for w in self.weights))

    def weight_bytes(self) -> int:
        """Bytes of the parameters a robot stores: weights (int8 or float32), biases, the
        per-row scales of the int8 variant, and the normaliser (float32)."""
        n = 4 * (sum(b.size for b in self.biases) + 2 * self.n_obs)
        if self.quantization == "none":
            return n + 4 * sum(w.size for w in self.weights)
        assert self.weight_q is not None and self.weight_scale is not None
        return n + sum(q.size for q in self.weight_q) + 4 * sum(s.size for s in self.weight_scale)

    def _check(self) -> None:
        if len(self.weights) != len(self.biases) or len(self.weights) < 1:
            raise ValueError("need one bias per weight matrix and at least one layer")
        n_in = self.n_obs
        if self.obs_mean.shape != (n_in,) or self.obs_std.shape != (n_in,):
            raise ValueError(f"obs_mean and obs_std must have {n_in} entries "
                             f"{self.observation_names}")
        for j, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or w.shape[1] != n_in or b.shape != (w.shape[0],):
                raise ValueError(f"layer {j}: weight {w.shape} / bias {b.shape} do not chain "
                                 f"from {n_in} inputs")
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"layer {j} holds non-finite values")
            n_in = w.shape[0]
        if n_in != N_ACTIONS:
            raise ValueError(f"the last layer must give {N_ACTIONS} actions, gives {n_in}")

    # ------------------------------------------------------------------ evaluation
    def actions(self, obs: ArrayLike) -> NDArray[np.float32]:
        """Normalised actions (n, 4) in (-1, 1) for observations (n, n_obs), float32."""
        z = np.atleast_2d(np.asarray(obs, dtype=np.float32))
        if z.shape[1] != self.n_obs:
            raise ValueError(f"observations must have {self.n_obs} columns "
                             f"{self.observation_names}, got shape {z.shape}")
        z = (z - self.obs_mean) / self.obs_std
        for w, b in zip(self.weights, self.biases, strict=True):
            z = np.tanh(z @ w.T + b)
        return z

    def forces(self, obs: ArrayLike) -> NDArray[np.float64]:
        """Thruster forces (n, 4) in N for observations (n, n_obs)."""
        return self.scale.to_forces(self.actions(obs))

    def hover_action(self, hover_force_N: float) -> NDArray[np.float64]:
        """The normalised action of m g / 4 on every thruster (the memory before step 1)."""
        return self.scale.to_actions(np.full(N_ACTIONS, hover_force_N))

    # ------------------------------------------------------------------ conversions
    @classmethod
    def from_net(cls, net: StudentNet, *, last_actions: int, scale: ActionScale,
                 control_dt_s: float, provenance: dict[str, Any] | None = None,
                 heading_input: bool = False) -> StudentPolicy:
        ws = [lin.weight.detach().float().cpu().numpy() for lin in net.linears()]
        bs = [lin.bias.detach().float().cpu().numpy() for lin in net.linears()]
        return cls(ws, bs, net.obs_mean.cpu().numpy(), net.obs_std.cpu().numpy(),
                   last_actions=last_actions, scale=scale, control_dt_s=control_dt_s,
                   provenance=provenance, heading_input=heading_input)

    def to_net(self) -> StudentNet:
        """A torch module with these (dequantised) weights, for export and checks."""
        net = StudentNet(self.n_obs, self.hidden)
        with torch.no_grad():
            for lin, w, b in zip(net.linears(), self.weights, self.biases, strict=True):
                lin.weight.copy_(torch.from_numpy(w))
                lin.bias.copy_(torch.from_numpy(b))
            net.obs_mean.copy_(torch.from_numpy(self.obs_mean))
            net.obs_std.copy_(torch.from_numpy(self.obs_std))
        return net.eval()

    def quantized(self) -> StudentPolicy:
        """The int8 per-row variant (module docstring); flown with dequantised weights."""
        qs, ss = zip(*(_quantize_rows(w) for w in self.weights), strict=True)
        deq = [q.astype(np.float32) * s[:, None] for q, s in zip(qs, ss, strict=True)]
        return StudentPolicy(deq, self.biases, self.obs_mean, self.obs_std,
                             last_actions=self.last_actions, scale=self.scale,
                             control_dt_s=self.control_dt_s, quantization="int8_per_row",
                             weight_q=list(qs), weight_scale=list(ss),
                             provenance={**self.provenance, "quantized_from": "float32"},
                             heading_input=self.heading_input)

    def describe(self) -> dict[str, Any]:
        return {"format": FORMAT, "version": VERSION,
                "observation": list(self.observation_names),
                "last_actions": self.last_actions, "heading_input": self.heading_input,
                "hidden": list(self.hidden),
                "activation": "tanh", "output": "tanh",
                "force_range_N": [self.scale.low_N, self.scale.high_N],
                "control_dt_s": self.control_dt_s, "quantization": self.quantization,
                "macs_per_step": self.macs_per_step(), "weight_bytes": self.weight_bytes(),
                "provenance": self.provenance}

    # ------------------------------------------------------------------ files
    def tensors(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {"obs_mean": self.obs_mean, "obs_std": self.obs_std}
        for j, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if self.quantization == "none":
                out[f"layers.{j}.weight"] = w
            else:
                assert self.weight_q is not None and self.weight_scale is not None
                out[f"layers.{j}.weight_q"] = self.weight_q[j]
                out[f"layers.{j}.weight_scale"] = self.weight_scale[j]
            out[f"layers.{j}.bias"] = b
        return out

    def save(self, path: str | Path) -> Path:
        """Write the policy file (module docstring) atomically; returns its path."""
        from safetensors.numpy import save

        p = Path(path)
        blob = save({k: np.ascontiguousarray(v) for k, v in self.tensors().items()},
                    metadata={"ionocraft": json.dumps(self.describe(), sort_keys=True)})
        atomic_write_bytes(p, blob)
        return p

    @classmethod
    def load(cls, path: str | Path) -> StudentPolicy:
        """Read a policy file; raises :class:`PolicyFileError` naming the file and problem."""
        from safetensors import SafetensorError
        from safetensors.numpy import load

        p = Path(path)
        if not p.is_file():
            raise PolicyFileError(p, "policy file does not exist")
        try:
            blob = read_bytes(p, "policy file")
        except CorruptFile as exc:
            raise PolicyFileError(str(exc)) from None
        try:
            meta = _metadata(blob)
            tensors = load(blob)
        except (SafetensorError, OSError, ValueError, RuntimeError, AttributeError,
                IndexError, UnicodeDecodeError) as exc:
            raise PolicyFileError(p, f"not a readable safetensors policy file: {exc}") from None
        return _from_file(p, meta, tensors)


def _metadata(blob: bytes) -> dict[str, Any]:
    """The JSON description in a safetensors header (its ``__metadata__.ionocraft``)."""
    if len(blob) < 8:
        raise ValueError("file shorter than a safetensors header")
    n = int.from_bytes(blob[:8], "little")
    header = json.loads(blob[8:8 + n].decode("utf-8"))
    md = header.get("__metadata__") if isinstance(header, dict) else None
    if not isinstance(md, dict) or not isinstance(md.get("ionocraft"), str):
        raise ValueError("no 'ionocraft' description in the metadata")
    meta = json.loads(md["ionocraft"])
    if not isinstance(meta, dict):
        raise ValueError("the 'ionocraft' description is not a JSON object")
    return meta


def _check_description(p: Path, meta: dict[str, Any]) -> None:
    """The description's own entries: format, version, the network kind, sizes and scalars
    of the right types and ranges (each problem a :class:`PolicyFileError` naming the key)."""
    if meta.get("format") != FORMAT:
        raise PolicyFileError(p, f"not an ionocraft onboard policy (format {meta.get('format')!r})")
    if meta.get("version") != VERSION:
        raise PolicyFileError(p, f"format version {meta.get('version')!r}; this ionocraft "
                                 f"reads version {VERSION}")
    for key, want in (("activation", "tanh"), ("output", "tanh")):
        if meta.get(key) != want:
            raise PolicyFileError(p, f"{key} is {meta.get(key)!r}; this ionocraft flies "
                                     f"{want!r} networks only")
    if meta.get("quantization") not in QUANTIZATIONS:
        raise PolicyFileError(p, f"quantization is {meta.get('quantization')!r}; one of "
                                 f"{QUANTIZATIONS}")
    k, hidden = meta.get("last_actions"), meta.get("hidden")
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise PolicyFileError(p, f"last_actions must be an integer >= 0, got {k!r}")
    if not isinstance(hidden, list) or not hidden or not all(
            isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
        raise PolicyFileError(p, f"hidden must be a list of widths >= 1, got {hidden!r}")
    if not isinstance(meta.get("heading_input", False), bool):
        raise PolicyFileError(p, f"heading_input must be true or false, got "
                                 f"{meta.get('heading_input')!r}")
    dt = meta.get("control_dt_s")
    if not isinstance(dt, int | float) or not np.isfinite(dt) or dt <= 0:
        raise PolicyFileError(p, f"control_dt_s must be a finite time > 0, got {dt!r}")


def _tensor(p: Path, t: dict[str, NDArray[Any]], name: str, dtype: Any,
            shape: tuple[int, ...]) -> NDArray[Any]:
    """Tensor ``name``, of exactly ``dtype`` and ``shape`` (else a PolicyFileError)."""
    if name not in t:
        raise PolicyFileError(p, f"missing tensor {name!r}")
    a = t[name]
    if a.dtype != np.dtype(dtype) or a.shape != shape:
        raise PolicyFileError(p, f"tensor {name!r} is {a.dtype} {a.shape}, the description "
                                 f"implies {np.dtype(dtype)} {shape}")
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise PolicyFileError(p, f"tensor {name!r} holds non-finite values")
    return a


def _from_file(p: Path, meta: dict[str, Any], t: dict[str, NDArray[Any]]) -> StudentPolicy:
    """A policy from a file's description and tensors, every tensor's presence, dtype and
    shape checked against the description, no tensor left over."""
    _check_description(p, meta)
    quant, k = meta["quantization"], int(meta["last_actions"])
    heading = bool(meta.get("heading_input", False))
    sizes = [5 + int(heading) + N_ACTIONS * k, *meta["hidden"], N_ACTIONS]
    ws, qs, ss, bs = [], [], [], []
    seen = {"obs_mean", "obs_std"}
    for j, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
        if quant == "none":
            ws.append(_tensor(p, t, f"layers.{j}.weight", np.float32, (n_out, n_in)))
            seen.add(f"layers.{j}.weight")
        else:
            q = _tensor(p, t, f"layers.{j}.weight_q", np.int8, (n_out, n_in))
            sc = _tensor(p, t, f"layers.{j}.weight_scale", np.float32, (n_out,))
            if not (sc > 0).all():
                raise PolicyFileError(p, f"tensor 'layers.{j}.weight_scale' must be > 0")
            qs.append(q)
            ss.append(sc)
            ws.append(q.astype(np.float32) * sc[:, None])
            seen |= {f"layers.{j}.weight_q", f"layers.{j}.weight_scale"}
        bs.append(_tensor(p, t, f"layers.{j}.bias", np.float32, (n_out,)))
        seen.add(f"layers.{j}.bias")
    extra = sorted(set(t) - seen)
    if extra:
        raise PolicyFileError(p, f"tensors the description does not name: {extra}")
    try:
        lo, hi = meta["force_range_N"]
        pol = StudentPolicy(ws, bs, _tensor(p, t, "obs_mean", np.float32, (sizes[0],)),
                            _tensor(p, t, "obs_std", np.float32, (sizes[0],)),
                            last_actions=k, scale=ActionScale(lo, hi),
                            control_dt_s=float(meta["control_dt_s"]), quantization=quant,
                            weight_q=qs or None, weight_scale=ss or None,
                            provenance=meta.get("provenance", {}), heading_input=heading)
    except KeyError as exc:
        raise PolicyFileError(p, f"missing entry {exc}") from None
    except (TypeError, ValueError) as exc:
        raise PolicyFileError(p, f"does not describe a valid student: {exc}") from None
    if list(pol.observation_names) != list(meta.get("observation", [])):
        raise PolicyFileError(p, "its observation names do not match its last_actions and "
                                 "heading_input")
    for key, value in (("macs_per_step", pol.macs_per_step()),
                       ("weight_bytes", pol.weight_bytes())):
        if meta.get(key) != value:
            raise PolicyFileError(p, f"{key} is {meta.get(key)!r}, its tensors give {value}")
    return pol
