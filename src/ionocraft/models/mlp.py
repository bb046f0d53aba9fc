"""Probabilistic MLPs: M independent Gaussian networks evaluated as one batched module.

Each of the M members maps inputs (B, D_in) to a Gaussian over outputs (B, D_out): a mean and
a log-variance. The hidden layers are shared in shape, not in weights: layer k's weight is a
(M, d_k, d_{k+1}) tensor and one ``torch.baddbmm`` evaluates every member, so an ensemble of
E members, or R robots' independent models (or R x E of both), costs one call per layer, not
a Python loop over members.

Log-variance soft bounds (Chua et al. 2018, PETS), learned per member and output:

    logvar = max_lv - softplus(max_lv - raw),   logvar = min_lv + softplus(logvar - min_lv)

Gaussian negative log-likelihood per row, averaged over output dimensions (nats):

    nll = 0.5 * mean_j[(y_j - mu_j)^2 exp(-logvar_j) + logvar_j + log(2 pi)]

and the published training loss, summed over rows and dimensions (twice the NLL, without its
constant; :func:`summed_gaussian_loss`):

    loss = sum_rows sum_j [(y_j - mu_j)^2 exp(-logvar_j) + logvar_j]

Every elementwise op is lane-invariant (see the comment below :mod:`torch`'s import): a
member's outputs do not depend on the other members in the call, nor on the thread count.

Activations: ``relu``, ``swish`` (x sigmoid(x)), ``tanh`` and ``flipped_swish``
(x sigmoid(-x) = x / (1 + e^x): the published implementation's "Swish" with beta = 1).
Initialisation (``init``): ``uniform`` (like ``nn.Linear``: weights and biases
U(+-1/sqrt(fan_in))) or ``orthogonal`` (weights orthogonal as ``nn.init.orthogonal_`` on the
(out, in) weight, biases as ``nn.Linear``).

The published implementation uses 3 hidden layers of width 250 (the paper's text says two).

Training (:meth:`EnsembleMLP.loss_grads`) backpropagates through the hidden layers by hand,
into preallocated gradient buffers (:class:`GradBuffers`), with the same kernels and in the
same order as autograd would use: the gradients are bit-for-bit those of
``torch.autograd.grad`` on the same loss, without its per-step allocations (fresh
(M, 250, 250) weight gradients cost page faults every step) and graph bookkeeping. Autograd
still differentiates the small output head (log-variance bounds and the loss).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

# ----------------------------------------------------------------- lane-invariant kernels
# ATen evaluates an elementwise op on a SIMD vector of 8 (AVX2) or 16 (AVX-512) floats at a
# time and the elements left over at the end of a contiguous run (or of a thread's share of
# it) one by one. For ``sigmoid``, ``silu`` and ``softplus`` the one-by-one path is another
# formula (measured on an AVX2 host: 4 % of float32 inputs of sigmoid and 10 % of softplus
# round differently), so a member's value depended on where its block fell in the batch:
# on how many models share the call (robot workers, shards), on the thread count, on the
# CPU. The functions below use only ops whose result does not depend on the element's
# position: exp and log1p (vectorised also on the leftover elements, as a partial vector)
# and IEEE add, mul, div and reciprocal (correctly rounded either way). Tested in
# ``tests/test_kernel_paths.py``.


def sigmoid_values(z: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """sigmoid(z) = 1 / (1 + exp(-z)), the same bits for an element wherever it sits in the
    tensor (``out`` may be ``z``'s own storage)."""
    out = torch.neg(z, out=out) if out is not None else torch.neg(z)
    return torch.exp(out, out=out).add_(1).reciprocal_()


class _Sigmoid(torch.autograd.Function):
    """:func:`sigmoid_values` with torch's own sigmoid gradient, g s (1 - s)
    (``sigmoid_backward``: plain arithmetic, lane-invariant)."""

    @staticmethod
    def forward(ctx: Any, z: torch.Tensor) -> torch.Tensor:
        s = sigmoid_values(z)
        ctx.save_for_backward(s)
        return s

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        (s,) = ctx.saved_tensors
        return torch.ops.aten.sigmoid_backward(grad, s)


def sigmoid(z: torch.Tensor) -> torch.Tensor:
    """Lane-invariant sigmoid with torch's gradient (autograd through :class:`_Sigmoid`)."""
    if z.requires_grad and torch.is_grad_enabled():
        return _Sigmoid.apply(z)
    return sigmoid_values(z)


def softplus(x: torch.Tensor) -> torch.Tensor:
    """softplus(x) = log(1 + e^x), x itself above 20 (torch's threshold), lane-invariant;
    differentiable by autograd (every op's gradient is plain arithmetic)."""
    return torch.where(x > 20.0, x, torch.log1p(torch.exp(x.clamp(max=20.0))))


def flipped_swish(x: torch.Tensor) -> torch.Tensor:
    """x * sigmoid(-x) = x / (1 + exp(x)) (the published model's activation)."""
    if x.requires_grad and torch.is_grad_enabled():
        return x * sigmoid(-x)
    return x * torch.exp(x).add_(1).reciprocal_()  # sigmoid(-x): the same bits, one op less


def swish(x: torch.Tensor) -> torch.Tensor:
    """x * sigmoid(x) (SiLU)."""
    return x * sigmoid(x)


ACTIVATIONS = {"relu": torch.relu, "swish": swish, "tanh": torch.tanh,
               "flipped_swish": flipped_swish}
"""Hidden activations by name; every one lane-invariant (``relu`` is a comparison, ``tanh``
is vectorised on the leftover elements too)."""


def _act_forward(name: str, z: torch.Tensor, y: torch.Tensor, aux: torch.Tensor) -> (
    tuple[torch.Tensor, ...]
):
    """Activation ``name`` of z (M, B, d) into y; returns what its backward needs.

    The ops of :data:`ACTIVATIONS` (``relu`` is ``clamp_min(0)`` in ATen), written into
    preallocated buffers (``aux``: the sigmoid), so the same values."""
    if name == "flipped_swish":
        torch.mul(z, torch.exp(z, out=aux).add_(1).reciprocal_(), out=y)  # z sigmoid(-z)
        return z, aux
    if name == "swish":
        torch.mul(z, sigmoid_values(z, out=aux), out=y)
        return z, aux
    if name == "relu":
        torch.clamp_min(z, 0, out=y)
        return (y,)
    if name == "tanh":
        torch.tanh(z, out=y)
        return (y,)
    raise ValueError(f"no backward for activation {name!r}")


def _act_backward(name: str, grad: torch.Tensor, saved: tuple[torch.Tensor, ...],
                  scratch: torch.Tensor) -> torch.Tensor:
    """Gradient w.r.t. the activation's input, overwriting ``grad`` (d loss / d y).

    Autograd's formulas and kernels, so bit-identical to ``torch.autograd.grad`` through
    :data:`ACTIVATIONS`: y = z s with s = sigmoid(+-z) gives grad s +- sigmoid_backward(grad
    z, s) (flipped swish: minus, the inner negation's gradient)."""
    if name in ("flipped_swish", "swish"):
        z, s = saved
        torch.ops.aten.sigmoid_backward.grad_input(torch.mul(grad, z, out=scratch), s,
                                                   grad_input=scratch)
        grad.mul_(s)
        return grad.sub_(scratch) if name == "flipped_swish" else grad.add_(scratch)
    if name == "relu":
        return torch.ops.aten.threshold_backward.grad_input(grad, saved[0], 0, grad_input=grad)
    if name == "tanh":
        return torch.ops.aten.tanh_backward.grad_input(grad, saved[0], grad_input=grad)
    raise ValueError(f"no backward for activation {name!r}")


INITS = ("uniform", "orthogonal")
LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class MLPSpec:
    """Architecture of one member (all members share it).

    in_dim, out_dim: input / output widths. hidden: width of each hidden layer.
    layers: number of hidden layers. activation: a name in :data:`ACTIVATIONS`.
    init_max_logvar, init_min_logvar: initial soft bounds on the log-variance (in
    normalised-target units). init: weight initialisation, ``uniform`` or ``orthogonal``.
    """

    in_dim: int
    out_dim: int
    hidden: int = 250
    layers: int = 3
    activation: str = "relu"
    init_max_logvar: float = 0.5
    init_min_logvar: float = -10.0
    init: str = "uniform"

    def __post_init__(self) -> None:
        for key in ("in_dim", "out_dim", "hidden", "layers"):
            if int(getattr(self, key)) < 1:
                raise ValueError(f"MLPSpec.{key} must be >= 1, got {getattr(self, key)!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; choose from "
                             f"{sorted(ACTIVATIONS)}")
        if self.init not in INITS:
            raise ValueError(f"unknown init {self.init!r}; choose from {INITS}")
        if not self.init_min_logvar < self.init_max_logvar:
            raise ValueError("init_min_logvar must be below init_max_logvar")

    @property
    def widths(self) -> list[int]:
        return [self.in_dim] + [self.hidden] * self.layers + [2 * self.out_dim]

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class EnsembleMLP(nn.Module):
    """M probabilistic MLP members in one module.

    Args:
        spec: architecture of each member.
        n_members: M.
        generators: one ``torch.Generator`` per member for the initial weights (so member m's
            weights do not depend on M), or one generator for all, or None (torch's default
            generator -- avoid where results must be seeded).

    Parameters: ``weights[k]`` (M, d_k, d_{k+1}), ``biases[k]`` (M, 1, d_{k+1}),
    ``max_logvar``, ``min_logvar`` (M, 1, out_dim).
    """

    def __init__(self, spec: MLPSpec, n_members: int = 1,
                 generators: Sequence[torch.Generator] | torch.Generator | None = None) -> None:
        super().__init__()
        if n_members < 1:
            raise ValueError(f"n_members must be >= 1, got {n_members}")
        self.spec = spec
        self.n_members = int(n_members)
        w = spec.widths
        self.weights = nn.ParameterList(
            [nn.Parameter(torch.empty(n_members, w[k], w[k + 1])) for k in range(len(w) - 1)])
        self.biases = nn.ParameterList(
            [nn.Parameter(torch.empty(n_members, 1, w[k + 1])) for k in range(len(w) - 1)])
        self.max_logvar = nn.Parameter(torch.full((n_members, 1, spec.out_dim),
                                                  spec.init_max_logvar))
        self.min_logvar = nn.Parameter(torch.full((n_members, 1, spec.out_dim),
                                                  spec.init_min_logvar))
        self._act = ACTIVATIONS[spec.activation]
        self.reset_parameters(generators)

    @torch.no_grad()
    def reset_parameters(self, generators: Sequence[torch.Generator] | torch.Generator | None
                         = None) -> None:
        """Re-initialise: biases (and, with ``init="uniform"``, weights) like ``nn.Linear``,
        U(+-1/sqrt(fan_in)); with ``init="orthogonal"`` each member's (out, in) weight is an
        orthogonal matrix drawn from its generator (``nn.init.orthogonal_``)."""
        if generators is None or isinstance(generators, torch.Generator):
            gens: list[torch.Generator | None] = [generators] * self.n_members
        else:
            gens = list(generators)
            if len(gens) != self.n_members:
                raise ValueError(f"need {self.n_members} generators, got {len(gens)}")
        for m, g in enumerate(gens):
            for wt, b in zip(self.weights, self.biases, strict=True):
                bound = 1.0 / math.sqrt(wt.shape[1])
                if self.spec.init == "orthogonal":
                    w_out_in = torch.empty(wt.shape[2], wt.shape[1], dtype=torch.float64)
                    nn.init.orthogonal_(w_out_in, generator=g)
                    wt[m].copy_(w_out_in.T)
                else:
                    wt[m].copy_(torch.rand(wt.shape[1:], generator=g, dtype=torch.float64)
                                .mul_(2 * bound).sub_(bound))
                b[m].copy_(torch.rand(b.shape[1:], generator=g, dtype=torch.float64)
                           .mul_(2 * bound).sub_(bound))
        self.max_logvar.fill_(self.spec.init_max_logvar)
        self.min_logvar.fill_(self.spec.init_min_logvar)

    def forward(self, x: torch.Tensor, members: torch.Tensor | None = None) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        """x (M', B, in_dim) -> mean, logvar (M', B, out_dim); ``members`` picks M' members."""
        params = self.member_params(members)
        return self.apply_params(params, x)

    def member_params(self, members: torch.Tensor | None = None) -> list[torch.Tensor]:
        """Flat list [W_0, b_0, ..., W_L, b_L, max_logvar, min_logvar] for some members."""
        out: list[torch.Tensor] = []
        for wt, b in zip(self.weights, self.biases, strict=True):
            out += [wt, b] if members is None else [wt[members], b[members]]
        lv = [self.max_logvar, self.min_logvar]
        out += lv if members is None else [t[members] for t in lv]
        return out

    def apply_params(self, params: Sequence[torch.Tensor], x: torch.Tensor) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        """Forward pass with explicit parameters (see :meth:`member_params`)."""
        n_layers = (len(params) - 2) // 2
        h = x
        for k in range(n_layers):
            h = torch.baddbmm(params[2 * k + 1], h, params[2 * k])
            if k < n_layers - 1:
                h = self._act(h)
        return self._head(h, params[-2], params[-1])

    def _head(self, h: torch.Tensor, max_lv: torch.Tensor, min_lv: torch.Tensor) -> (
        tuple[torch.Tensor, torch.Tensor]
    ):
        """Last layer's output h (M, B, 2 out_dim) -> mean, soft-bounded logvar (M, B,
        out_dim)."""
        out_dim = self.spec.out_dim
        mean, raw = h[..., :out_dim], h[..., out_dim:]
        logvar = max_lv - softplus(max_lv - raw)
        logvar = min_lv + softplus(logvar - min_lv)
        return mean, logvar

    def loss_grads(self, x: torch.Tensor,
                   head_loss: Callable[[torch.Tensor, torch.Tensor], tuple[torch.Tensor, Any]],
                   grads: GradBuffers) -> Any:
        """Gradients of a scalar loss of all M members' predictions on x, into ``grads``.

        Args:
            x: (M, B, in_dim) inputs, one minibatch per member.
            head_loss: (mean, logvar), each (M, B, out_dim) -> (scalar loss, anything); it
                may also use ``max_logvar`` / ``min_logvar`` directly (the bound penalty).
            grads: buffers shaped like :meth:`parameters`, overwritten with d loss / d p.

        Returns the second item of ``head_loss``. Bit-identical to ``torch.autograd.grad``
        of the same loss through :meth:`forward` (same kernels, same order); the hidden
        layers are differentiated by hand, the head by autograd.
        """
        if x.shape != (self.n_members, grads.batch, self.spec.in_dim):
            raise ValueError(f"x must be ({self.n_members}, {grads.batch}, "
                             f"{self.spec.in_dim}) for these buffers; got {tuple(x.shape)}")
        n = len(self.weights)
        act = self.spec.activation
        with torch.no_grad():
            inputs, saved = [x], []
            h = x
            for k in range(n):
                h = torch.baddbmm(self.biases[k], h, self.weights[k], out=grads.z[k])
                if k < n - 1:
                    saved.append(_act_forward(act, h, grads.y[k], grads.aux[k]))
                    h = grads.y[k]
                    inputs.append(h)
        out = h.detach().requires_grad_(True)
        mean, logvar = self._head(out, self.max_logvar, self.min_logvar)
        loss, aux = head_loss(mean, logvar)
        g, g_max, g_min = torch.autograd.grad(loss, [out, self.max_logvar, self.min_logvar])
        with torch.no_grad():
            grads.max_logvar.copy_(g_max)
            grads.min_logvar.copy_(g_min)
            for k in reversed(range(n)):  # BaddbmmBackward0, bias summed to its (M, 1, d)
                torch.bmm(inputs[k].transpose(1, 2), g, out=grads.weights[k])
                torch.sum(g, dim=1, keepdim=True, out=grads.biases[k])
                if k > 0:
                    gh = torch.bmm(g, self.weights[k].transpose(1, 2), out=grads.gh[k - 1])
                    g = _act_backward(act, gh, saved[k - 1], grads.aux2[k - 1])
        return aux

    def logvar_bound_penalty(self) -> torch.Tensor:
        """Per member (M,): sum(max_logvar) - sum(min_logvar) (PETS regulariser)."""
        return (self.max_logvar.sum(dim=(1, 2)) - self.min_logvar.sum(dim=(1, 2)))


class GradBuffers:
    """Preallocated gradients of an :class:`EnsembleMLP`: ``weights[k]``, ``biases[k]``,
    ``max_logvar``, ``min_logvar`` shaped like the parameters (``list(buffers)`` is in
    :meth:`~torch.nn.Module.parameters` order), plus the activations of one step for one
    batch size: per layer k the pre-activation ``z[k]`` (M, batch, d_{k+1}), per hidden
    layer its output ``y[k]``, gradient ``gh[k]`` and two scratch tensors, same shape.
    """

    def __init__(self, net: EnsembleMLP, batch: int) -> None:
        self._all = {name: torch.zeros_like(p, requires_grad=False)
                     for name, p in net.named_parameters()}
        self.weights = [self._all[f"weights.{k}"] for k in range(len(net.weights))]
        self.biases = [self._all[f"biases.{k}"] for k in range(len(net.biases))]
        self.max_logvar = self._all["max_logvar"]
        self.min_logvar = self._all["min_logvar"]
        self.batch = int(batch)
        shapes = [(net.n_members, batch, w.shape[2]) for w in net.weights]
        self.z = [torch.empty(sh) for sh in shapes]
        self.y, self.gh, self.aux, self.aux2 = ([torch.empty(sh) for sh in shapes[:-1]]
                                                for _ in range(4))

    def __iter__(self) -> Iterator[torch.Tensor]:
        return iter(self._all.values())


def gaussian_nll(mean: torch.Tensor, logvar: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Per-row Gaussian NLL (nats per output dimension), shape ``mean.shape[:-1]``."""
    sq = (target - mean) ** 2
    return 0.5 * (sq * torch.exp(-logvar) + logvar + LOG_2PI).mean(dim=-1)


def summed_gaussian_loss(mean: torch.Tensor, logvar: torch.Tensor,
                         target: torch.Tensor) -> torch.Tensor:
    """Per-row published loss sum_j [(y_j - mu_j)^2 exp(-logvar_j) + logvar_j], shape
    ``mean.shape[:-1]`` (= 2 x the summed NLL minus its constant; sum it over rows)."""
    return ((target - mean) ** 2 * torch.exp(-logvar) + logvar).sum(dim=-1)
