"""Training of batched probabilistic models: Gaussian NLL, minibatch Adam, per-member data.

:func:`fit` trains all M members of an :class:`~ionocraft.models.mlp.EnsembleMLP` at once, each
on its own dataset (robot r's transitions; with E > 1 ensemble members, a bootstrap resample of
it). Every member gets exactly what an independent training would give it: its own shuffles
(drawn from its robot's generator), ``epochs`` passes over its own data in minibatches of
``batch_size`` (last one partial), and its own Adam state and step count. The members run
together: one batched forward/backward per step, and :class:`BatchedAdam` skips members
whose epoch is already over (members with less data finish earlier). The step itself
(:data:`FIT_ENGINES`) is bounded by memory traffic: at M = 25 members of 131 k parameters and
18 rows each, the small batched matrix multiplies (each member's weights read twice and its
gradient written once per step) and Adam (p, g, m, v read, p, m, v written) dominate.

:func:`train_dynamics` goes from per-robot :class:`~ionocraft.models.data.Transitions` to a
:class:`~ionocraft.models.dynamics.LearnedDynamics` (fit normalisers, build, train from scratch).

Profiles (:data:`PROFILES`): ``published`` (``PAPER_MODEL``/``PAPER_TRAIN``, the published
implementation's model and training, the ``paper`` default) and ``full_state`` (our earlier
12-state black box). Both: Adam, lr 0.0025, batch 18, 17 epochs, 3 hidden layers of width
250, one model per robot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from functools import partial
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from ionocraft.models.data import Transitions, input_index
from ionocraft.models.dynamics import ANGLE_MODES, PROPAGATIONS, LearnedDynamics
from ionocraft.models.mlp import (
    ACTIVATIONS,
    LOG_2PI,
    EnsembleMLP,
    GradBuffers,
    MLPSpec,
    gaussian_nll,
    summed_gaussian_loss,
)
from ionocraft.models.normalize import Normalizer
from ionocraft.params import N_ACTIONS, N_STATES
from ionocraft.runtime.threads import torch_threads
from ionocraft.seeding import as_torch_generator


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser settings and the training loss.

    lr, batch_size, epochs, betas, eps, weight_decay: Adam over minibatches.
    loss: ``"mean"`` -- per-row Gaussian NLL averaged over dimensions and rows, plus
    ``logvar_reg / out_dim`` x the PETS penalty sum(max_lv) - sum(min_lv); ``"sum"`` -- the
    published loss, summed over the minibatch's rows and dimensions,
    sum [(y - mu)^2 exp(-lv) + lv] + ``logvar_reg`` x (sum(max_lv) - sum(min_lv)).
    lr_step_epochs, lr_gamma: step decay, lr_epoch = lr x gamma^(epoch // step) (torch's
    ``StepLR`` stepped once per epoch; 0 = constant lr).
    holdout: fraction of each robot's newest rows held out as its test set (0 = train on
    all; published: 0.2, the oldest 80 % train, unshuffled split).
    drop_final_transition: drop each flight's last transition from the data (published).
    bootstrap: ensemble members train on resamples of their robot's data.
    """

    lr: float = 0.0025
    batch_size: int = 18
    epochs: int = 17
    betas: tuple[float, float] = (0.9, 0.999)
    eps: float = 1e-8
    weight_decay: float = 0.0
    logvar_reg: float = 0.01
    bootstrap: bool = True
    loss: str = "mean"
    lr_step_epochs: int = 0
    lr_gamma: float = 1.0
    holdout: float = 0.0
    drop_final_transition: bool = False

    def __post_init__(self) -> None:
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be positive, got {self.lr!r}")
        if self.batch_size < 1 or self.epochs < 0:
            raise ValueError("batch_size must be >= 1 and epochs >= 0")
        if not all(0 <= b < 1 for b in self.betas):
            raise ValueError(f"betas must lie in [0, 1), got {self.betas!r}")
        if self.weight_decay < 0 or self.logvar_reg < 0:
            raise ValueError("weight_decay and logvar_reg must be >= 0")
        if self.loss not in LOSSES:
            raise ValueError(f"unknown loss {self.loss!r}; choose from {LOSSES}")
        if self.lr_step_epochs < 0 or not (0 < self.lr_gamma <= 1):
            raise ValueError("lr_step_epochs must be >= 0 and lr_gamma in (0, 1]")
        if not 0 <= self.holdout < 1:
            raise ValueError(f"holdout must lie in [0, 1), got {self.holdout!r}")

    def lr_at(self, epoch: int) -> float:
        """Learning rate of ``epoch`` (0-based) under the step schedule."""
        if self.lr_step_epochs <= 0:
            return self.lr
        return self.lr * self.lr_gamma ** (epoch // self.lr_step_epochs)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


LOSSES = ("mean", "sum")
SCALING_CHOICES = ("standard", "minmax")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture and use of the per-robot models.

    hidden, layers, activation, init: the MLP (see :mod:`ionocraft.models.mlp`).
    ensemble: E members per robot (1 = paper). inputs: states fed to the network, targets:
    states whose change it predicts (names in :data:`ionocraft.models.data.INPUT_SETS` or
    explicit indices; ``"published"`` = psi, theta, phi, omega). state_scaling,
    action_scaling, target_scaling: ``standard`` (mean/std) or ``minmax`` (range to [-1, 1]).
    init_max_logvar, init_min_logvar: initial soft log-variance bounds (learned).
    propagation: ``mean``/``random``/``fixed`` (ensembles). sample: add aleatoric noise.
    angles: ``"learned"`` (black box) or ``"kinematic"`` (Euler-angle change integrated
    from the predicted body rates; see :mod:`ionocraft.models.dynamics`).
    """

    hidden: int = 250
    layers: int = 3
    activation: str = "relu"
    ensemble: int = 1
    inputs: str | tuple[int, ...] = "all"
    propagation: str = "mean"
    sample: bool = False
    angles: str = "learned"
    targets: str | tuple[int, ...] = "all"
    init: str = "uniform"
    state_scaling: str = "standard"
    action_scaling: str = "standard"
    target_scaling: str = "standard"
    init_max_logvar: float = 0.5
    init_min_logvar: float = -10.0

    def __post_init__(self) -> None:
        if self.hidden < 1 or self.layers < 1 or self.ensemble < 1:
            raise ValueError("hidden, layers and ensemble must be >= 1")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {self.activation!r}; choose from "
                             f"{sorted(ACTIVATIONS)}")
        if self.propagation not in PROPAGATIONS:
            raise ValueError(f"unknown propagation {self.propagation!r}; choose from "
                             f"{PROPAGATIONS}")
        # any system's indices: the width they must fit is checked by indices(n_states) once
        # the data say it; here, the smallest width they fit (at least the ionocraft's)
        width = max([N_STATES] + [1 + int(i) for key in ("inputs", "targets")
                                  if not isinstance(getattr(self, key), str)
                                  for i in getattr(self, key)])
        _, targets = self.indices(width)
        if self.angles not in ANGLE_MODES:
            raise ValueError(f"unknown angles mode {self.angles!r}; choose from {ANGLE_MODES}")
        if self.angles == "kinematic" and not {9, 10, 11} <= set(targets):
            raise ValueError("angles = 'kinematic' needs the body rates (9, 10, 11) among the "
                             "targets")
        for key in ("state_scaling", "action_scaling", "target_scaling"):
            if getattr(self, key) not in SCALING_CHOICES:
                raise ValueError(f"{key} must be one of {SCALING_CHOICES}, got "
                                 f"{getattr(self, key)!r}")
        self.spec(width)  # validates init and the log-variance bounds

    @property
    def state_index(self) -> tuple[int, ...]:
        """The input states of the ionocraft (12 states); :meth:`indices` for any system."""
        return input_index(self.inputs)

    @property
    def target_index(self) -> tuple[int, ...]:
        return input_index(self.targets)

    def indices(self, n_states: int = N_STATES) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(input states, target states) of a system with ``n_states`` states."""
        return input_index(self.inputs, n_states), input_index(self.targets, n_states)

    def spec(self, n_states: int = N_STATES, n_actions: int = N_ACTIONS) -> MLPSpec:
        """The network of a system with ``n_states`` states and ``n_actions`` actions
        (default: the ionocraft's 12 and 4)."""
        sidx, tidx = self.indices(n_states)
        return MLPSpec(len(sidx) + n_actions, len(tidx), self.hidden, self.layers,
                       self.activation, self.init_max_logvar, self.init_min_logvar, self.init)

    def input_scaling(self, n_states: int = N_STATES, n_actions: int = N_ACTIONS) -> list[str]:
        """Per input column: the states' scaling, then the actions'."""
        return ([self.state_scaling] * len(self.indices(n_states)[0])
                + [self.action_scaling] * n_actions)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for key in ("inputs", "targets"):
            if isinstance(getattr(self, key), tuple):
                d[key] = list(getattr(self, key))
        return d


PUBLISHED_MODEL = ModelConfig(activation="flipped_swish", inputs="published",
                              targets="published", init="orthogonal",
                              action_scaling="minmax", target_scaling="minmax",
                              init_max_logvar=1.0, init_min_logvar=-1.0)
"""The published dynamics model: [psi, theta, phi, omega] + 4 actions in, the changes of those
six states out; 3 x 250 hidden, x sigmoid(-x), orthogonal weights; states standardised,
actions and targets min/max-scaled to [-1, 1]; log-variance bounds start at +1 / -1."""
PUBLISHED_TRAIN = TrainConfig(loss="sum", lr_step_epochs=6, lr_gamma=0.7, holdout=0.2,
                              drop_final_transition=True)
"""The published training: summed loss + 0.01 x bound penalty, Adam 0.0025, batch 18, 17
epochs, lr x 0.7 every 6 epochs, oldest 80 % of the rows train (newest 20 % test), each
flight's final transition dropped."""
FULL_STATE_MODEL = ModelConfig()
"""Our earlier black box: all 12 states in and out, ReLU, standardised everything."""
FULL_STATE_TRAIN = TrainConfig()
"""Its training: per-dimension mean NLL, constant lr, all rows."""

PROFILES: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "published": (PUBLISHED_MODEL, PUBLISHED_TRAIN),
    "full_state": (FULL_STATE_MODEL, FULL_STATE_TRAIN),
}
"""Model/training profiles by name: the pieces are data, one trainer runs them all."""
PAPER_MODEL, PAPER_TRAIN = PROFILES["published"]


def get_profile(name: str) -> tuple[ModelConfig, TrainConfig]:
    """(ModelConfig, TrainConfig) of a profile in :data:`PROFILES`."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown model profile {name!r}; choose from {sorted(PROFILES)}"
                         ) from None


class BatchedAdam:
    """Adam over parameters with a leading member axis; inactive members are left untouched.

    Identical, member by member, to ``torch.optim.Adam`` run on each member separately (own
    step count and bias correction; L2 ``weight_decay`` folded into the gradient): each
    member's slice is handed to torch's fused Adam kernel as a parameter of its own, so one
    kernel call updates all active members and skips the others.

    The kernel is called directly (``torch._fused_adam_``, what ``torch.optim.adam`` calls
    after regrouping its lists every step), with one step count per member
    (``step_count``, (M,) float32, shared by all of that member's slices), the parameter and
    state slice lists kept per active set and the gradient slices for the last gradient
    list: per step this costs one kernel call and one (M,) add besides the kernel's own
    work (reading p, g, m, v and writing p, m, v: memory-bound at M = 25 x 131 k floats).
    """

    _CACHE = 16  # active sets whose slice lists are kept

    def __init__(self, params: Sequence[torch.Tensor], n_members: int, lr: float,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 weight_decay: float = 0.0, *, reference: bool = False) -> None:
        """``reference``: step through ``torch.optim.adam.adam`` with one step tensor per
        slice instead (the plain, slower call; same numbers)."""
        self.params = list(params)
        for p in self.params:
            if p.shape[0] != n_members:
                raise ValueError("every parameter needs a leading member axis of size "
                                 f"{n_members}; got shape {tuple(p.shape)}")
        self.n_members = int(n_members)
        self.lr, self.betas, self.eps, self.weight_decay = lr, betas, eps, weight_decay
        self.m = [torch.zeros_like(p) for p in self.params]
        self.v = [torch.zeros_like(p) for p in self.params]
        self.step_count = torch.zeros(n_members, dtype=torch.float32)
        """Adam steps taken by each member (float32, as torch.optim.Adam keeps them)."""
        self._views = [(p.detach().unbind(0), m.unbind(0), v.unbind(0))
                       for p, m, v in zip(self.params, self.m, self.v, strict=True)]
        self._step_views = self.step_count.unbind(0)
        self._lists: dict[tuple[int, ...], tuple[Any, ...]] = {}
        self._grad_slices: tuple[Any, ...] | None = None
        self._reference_steps = ([[torch.zeros((), dtype=torch.float32)
                                   for _ in range(n_members)] for _ in self.params]
                                 if reference else None)

    def _slices(self, grads: Sequence[torch.Tensor], members: list[int]) -> tuple[Any, ...]:
        """(params, grads, exp_avgs, exp_avg_sqs, steps): member slices, parameter-major.

        The parameter/state slices are kept per active set; the gradient slices for the last
        gradient list (fit() passes the same preallocated buffers every step)."""
        key = tuple(members)
        state = self._lists.get(key)
        if state is None:
            ps, ms, vs, ss = [], [], [], []
            for pv, mv, vv in self._views:
                ps += [pv[k] for k in members]
                ms += [mv[k] for k in members]
                vs += [vv[k] for k in members]
                ss += [self._step_views[k] for k in members]
            if len(self._lists) >= self._CACHE:
                self._lists.clear()
            state = self._lists[key] = (ps, ms, vs, ss)
        last = self._grad_slices
        if (last is None or last[0] != key or len(last[1]) != len(grads)
                or not all(a is b for a, b in zip(last[1], grads, strict=True))):
            gs = [gv[k] for gv in (g.unbind(0) for g in grads) for k in members]
            last = self._grad_slices = (key, list(grads), gs)
        ps, ms, vs, ss = state
        return ps, last[2], ms, vs, ss

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor], active: torch.Tensor) -> None:
        """One Adam step for the members where ``active`` (M,) is True."""
        members = torch.nonzero(active).reshape(-1).tolist()
        if not members:
            return
        self.step_count.add_(active)  # before the kernel, which reads the new counts
        if self._reference_steps is not None:
            self._step_reference(grads, members)
            return
        ps, gs, ms, vs, ss = self._slices(grads, members)
        torch._fused_adam_(ps, gs, ms, vs, [], ss, lr=self.lr, beta1=self.betas[0],
                           beta2=self.betas[1], weight_decay=self.weight_decay, eps=self.eps,
                           amsgrad=False, maximize=False)

    def _step_reference(self, grads: Sequence[torch.Tensor], members: list[int]) -> None:
        """The plain call: fresh slice lists through ``torch.optim.adam.adam``."""
        from torch.optim.adam import adam

        ps, gs, ms, vs, ss = [], [], [], [], []
        for (pv, mv, vv), g, st in zip(self._views, grads, self._reference_steps or [],
                                       strict=True):
            gv = g.unbind(0)
            for k in members:
                ps.append(pv[k])
                gs.append(gv[k])
                ms.append(mv[k])
                vs.append(vv[k])
                ss.append(st[k])
        adam(ps, gs, ms, vs, [], ss, foreach=False, fused=True, capturable=False,
             differentiable=False, grad_scale=None, found_inf=None, has_complex=False,
             amsgrad=False, beta1=self.betas[0], beta2=self.betas[1], lr=self.lr,
             weight_decay=self.weight_decay, eps=self.eps, maximize=False)


@dataclass
class FitResult:
    """Per-epoch mean training NLL of each member (nats per target dimension, whatever the
    training loss), (epochs, M) (NaN where a member had no data), the number of optimiser
    steps, and the held-out NLL."""

    epoch_nll: NDArray[np.float64]
    steps: int
    member_rows: list[int] = field(default_factory=list)
    holdout_nll: NDArray[np.float64] | None = None
    """Per robot: mean NLL on its held-out newest rows (``TrainConfig.holdout`` > 0)."""


def _pad(arrays: Sequence[NDArray[np.float64]], width: int) -> torch.Tensor:
    n = max([len(a) for a in arrays] + [1])
    out = torch.zeros(len(arrays), n, width, dtype=torch.float32)
    for i, a in enumerate(arrays):
        if len(a):
            out[i, : len(a)] = torch.as_tensor(a, dtype=torch.float32)
    return out


FIT_THREADS = 1
"""torch threads that :func:`fit` and :func:`evaluate_nll` run on, whatever the process has.

With one thread a model's result does not depend on how many models share the batched
call: MKL's batched GEMM on one thread gives each member the bits of a GEMM of its own,
where with two it splits a single model's first-layer gradient (10 x 18 @ 18 x 250) across
threads in another order than a batch of them (measured; ``tests/test_kernel_paths.py``
pins both facts). So a robot's model is the same trained alone in a robot worker, in a
group, or among all R robots, on any thread count. What it costs a two-thread process is
measured in ``docs/reproducibility.md``."""

FIT_ENGINES = ("fast", "autograd")
"""How :func:`fit` computes each step (bit-identical results): ``fast`` -- one gather per
epoch, the hidden layers differentiated by hand into preallocated buffers
(:meth:`EnsembleMLP.loss_grads`), Adam kernel called with cached slice lists; ``autograd``
-- the plain loop (gather, forward, ``torch.autograd.grad``, ``torch.optim`` Adam wrapper
every step), kept as the reference the fast engine is tested and benchmarked against. The
per-epoch gather holds M x steps x batch x (in + out) float32 (a few MB at the paper's
sizes)."""


def fit(net: EnsembleMLP, inputs: Sequence[NDArray[np.float64]],
        targets: Sequence[NDArray[np.float64]], config: TrainConfig,
        generators: Sequence[torch.Generator], *, members_per_dataset: int = 1,
        engine: str = "fast") -> FitResult:
    """Train ``net`` in place on normalised data.

    Args:
        net: M = len(inputs) * members_per_dataset members (dataset-major).
        inputs, targets: per dataset, (n_d, in_dim) and (n_d, out_dim), already normalised.
        config: optimiser settings.
        generators: one per dataset; all randomness of its members (bootstrap, shuffles).
        members_per_dataset: E; with E > 1 and ``config.bootstrap`` each member trains on
            its own resample (with replacement) of the dataset.
        engine: one of :data:`FIT_ENGINES`; both give bit-identical parameters and losses.
    """
    if engine not in FIT_ENGINES:
        raise ValueError(f"unknown engine {engine!r}; choose from {FIT_ENGINES}")
    with torch_threads(FIT_THREADS):
        return _fit(net, inputs, targets, config, generators, members_per_dataset, engine)


def _fit(net: EnsembleMLP, inputs: Sequence[NDArray[np.float64]],
         targets: Sequence[NDArray[np.float64]], config: TrainConfig,
         generators: Sequence[torch.Generator], members_per_dataset: int,
         engine: str) -> FitResult:
    """:func:`fit`'s body, on :data:`FIT_THREADS` threads."""
    n_sets, e = len(inputs), int(members_per_dataset)
    if len(targets) != n_sets or len(generators) != n_sets:
        raise ValueError("inputs, targets and generators must have one entry per dataset")
    if net.n_members != n_sets * e:
        raise ValueError(f"net has {net.n_members} members; expected {n_sets} x {e}")
    x_all = _pad(inputs, net.spec.in_dim)
    y_all = _pad(targets, net.spec.out_dim)
    sizes = [len(a) for a in inputs]
    # rows[m]: which rows of its dataset member m trains on (bootstrap or identity)
    rows: list[torch.Tensor] = []
    for d in range(n_sets):
        for _ in range(e):
            n = sizes[d]
            if e > 1 and config.bootstrap and n > 0:
                rows.append(torch.randint(n, (n,), generator=generators[d]))
            else:
                rows.append(torch.arange(n))
    m_total = n_sets * e
    dataset_of = torch.arange(n_sets).repeat_interleave(e)
    bs = config.batch_size
    steps_per_epoch = max(1, math.ceil(max(sizes + [0]) / bs))
    params = list(net.parameters())
    opt = BatchedAdam(params, m_total, config.lr, config.betas, config.eps,
                      config.weight_decay, reference=engine == "autograd")
    buffers = GradBuffers(net, bs) if engine == "fast" else None
    grad_list = list(buffers) if buffers is not None else []
    history = np.full((config.epochs, m_total), np.nan)
    n_steps = 0
    out_dim = net.spec.out_dim
    summed = config.loss == "sum"
    reg_scale = config.logvar_reg if summed else config.logvar_reg / out_dim

    def batch_loss(mean: torch.Tensor, logvar: torch.Tensor, yb: torch.Tensor,
                   valid: torch.Tensor, cnt: torch.Tensor, active: torch.Tensor) -> (
                       tuple[torch.Tensor, torch.Tensor]):
        """Training loss of one step (scalar; members summed) and the per-row NLL (M, B)."""
        if summed:
            row = summed_gaussian_loss(mean, logvar, yb) * valid
            data_loss = row.sum(dim=1)
            nll = (0.5 * (row / out_dim + LOG_2PI) * valid).detach()
        else:
            nll = gaussian_nll(mean, logvar, yb) * valid
            data_loss = nll.sum(dim=1) / cnt.clamp(min=1)
        loss_m = data_loss + reg_scale * net.logvar_bound_penalty()
        return (loss_m * active).sum(), nll.detach()

    for epoch in range(config.epochs):
        opt.lr = config.lr_at(epoch)
        order = torch.full((m_total, steps_per_epoch * bs), -1, dtype=torch.long)
        for m in range(m_total):
            n = len(rows[m])
            if n:
                order[m, :n] = rows[m][torch.randperm(n, generator=generators[m // e])]
        order = order.reshape(m_total, steps_per_epoch, bs)
        sums = torch.zeros(m_total, dtype=torch.float64)
        counts = torch.zeros(m_total, dtype=torch.float64)
        if buffers is not None:  # the epoch's minibatches, step-major: (S, M, B, ...)
            idx_all = order.transpose(0, 1).contiguous()
            valid_all = idx_all >= 0
            cnt_all = valid_all.sum(dim=2)
            any_active = (cnt_all > 0).any(dim=1).tolist()
            x_ep = x_all[dataset_of[None, :, None], idx_all.clamp(min=0)]
            y_ep = y_all[dataset_of[None, :, None], idx_all.clamp(min=0)]
        for s in range(steps_per_epoch):
            if buffers is not None:
                if not any_active[s]:
                    break
                valid, cnt, yb = valid_all[s], cnt_all[s], y_ep[s]
                active = cnt > 0
                nll = net.loss_grads(x_ep[s], partial(batch_loss, yb=yb, valid=valid, cnt=cnt,
                                                      active=active), buffers)
                opt.step(grad_list, active)
            else:
                idx = order[:, s]
                valid = idx >= 0
                cnt = valid.sum(dim=1)
                active = cnt > 0
                if not active.any():
                    break
                xb = x_all[dataset_of[:, None], idx.clamp(min=0)]
                yb = y_all[dataset_of[:, None], idx.clamp(min=0)]
                mean, logvar = net(xb)
                loss, nll = batch_loss(mean, logvar, yb, valid, cnt, active)
                opt.step(torch.autograd.grad(loss, params), active)
            n_steps += 1
            sums += nll.sum(dim=1).double()
            counts += cnt.double()
        with np.errstate(invalid="ignore", divide="ignore"):
            history[epoch] = (sums / counts).numpy()
    return FitResult(history, n_steps, [len(r) for r in rows])


_generator = as_torch_generator
"""A robot's generator, given or from a seed (:func:`ionocraft.seeding.as_torch_generator`)."""


def train_dynamics(data: Sequence[Transitions], model: ModelConfig = PAPER_MODEL,
                   train: TrainConfig = PAPER_TRAIN,
                   generators: Sequence[torch.Generator | int] | None = None, *,
                   device: str = "cpu", control_dt_s: float = 0.01,
                   engine: str = "fast") -> tuple[LearnedDynamics, FitResult]:
    """Fit one model (E members) per robot on that robot's transitions, from scratch.

    Args:
        data: R datasets (each at least one transition).
        model, train: architecture and optimiser settings.
        generators: one ``torch.Generator`` (or seed) per robot: initial weights, bootstrap,
            shuffles and (for ``random`` propagation) planning-time draws.
        device: where the returned dynamics plans (training runs on CPU).
        control_dt_s: time step of the transitions (for ``kinematic`` angles).
        engine: :func:`fit`'s step implementation (:data:`FIT_ENGINES`; same results).
    """
    r = len(data)
    if r < 1:
        raise ValueError("need data for at least one robot")
    for i, d in enumerate(data):
        if len(d) < 1:
            raise ValueError(f"robot {i} has no transitions to train on")
    n_states, n_actions = data[0].state_dim, data[0].action_dim
    if any((d.state_dim, d.action_dim) != (n_states, n_actions) for d in data):
        raise ValueError("every robot's transitions need the same state and action widths")
    gens = [_generator(g) for g in (generators if generators is not None else range(r))]
    if len(gens) != r:
        raise ValueError(f"need {r} generators, got {len(gens)}")
    sidx, tidx = model.indices(n_states)
    if train.holdout > 0:
        splits = [d.split_oldest(train.holdout) for d in data]
        fit_data = [tr if len(tr) else d for (tr, _), d in zip(splits, data, strict=True)]
        held = [te for _, te in splits]
    else:
        fit_data, held = list(data), []
    # normalisers from all of a robot's rows (the published preprocessing scales the whole
    # dataset before splitting it)
    in_norm = Normalizer.fit([d.inputs(sidx) for d in data],
                             model.input_scaling(n_states, n_actions))
    out_norm = Normalizer.fit([d.targets(tidx) for d in data], model.target_scaling)
    inputs = [d.inputs(sidx) for d in fit_data]
    targets = [d.targets(tidx) for d in fit_data]
    e = model.ensemble
    z_in = [((a - in_norm.mean[i].numpy()) / in_norm.std[i].numpy()) for i, a in
            enumerate(inputs)]
    z_out = [((a - out_norm.mean[i].numpy()) / out_norm.std[i].numpy()) for i, a in
             enumerate(targets)]
    member_gens = [g for g in gens for _ in range(e)]
    net = EnsembleMLP(model.spec(n_states, n_actions), r * e, member_gens)
    result = fit(net, z_in, z_out, train, gens, members_per_dataset=e, engine=engine)
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    dyn = LearnedDynamics(net, in_norm.repeat_interleave(e), out_norm.repeat_interleave(e),
                          sidx, r, e, propagation=model.propagation, sample=model.sample,
                          generators=gens, device=device, angles=model.angles,
                          control_dt_s=control_dt_s, target_index=tidx, n_states=n_states)
    if held:
        result.holdout_nll = evaluate_nll(dyn, held)
    return dyn, result


@torch.no_grad()
def evaluate_nll(dynamics: LearnedDynamics, data: Sequence[Transitions],
                 index: Sequence[int] | None = None, chunk: int = 8192) -> NDArray[np.float64]:
    """Mean Gaussian NLL (nats per target dimension, normalised targets) of each robot's
    model on ``data[i]`` (robot ``index[i]``); averaged over its ensemble members. NaN for an
    empty dataset. Runs on :data:`FIT_THREADS` threads."""
    with torch_threads(FIT_THREADS):
        return _evaluate_nll(dynamics, data, index, chunk)


def _evaluate_nll(dynamics: LearnedDynamics, data: Sequence[Transitions],
                  index: Sequence[int] | None, chunk: int) -> NDArray[np.float64]:
    index = list(range(len(data))) if index is None else list(index)
    out = np.full(len(data), np.nan)
    e = dynamics.n_ensemble
    sidx = list(dynamics.state_index.tolist())
    tidx = list(dynamics.target_index.tolist())
    for i, (r, d) in enumerate(zip(index, data, strict=True)):
        if len(d) == 0:
            continue
        members = dynamics.members(torch.tensor([r]))
        total = 0.0
        for start in range(0, len(d), chunk):
            part = Transitions(d.states[start:start + chunk], d.actions[start:start + chunk],
                               d.next_states[start:start + chunk])
            x = torch.as_tensor(part.inputs(sidx), dtype=torch.float32)[None].expand(e, -1, -1)
            y = torch.as_tensor(part.targets(tidx), dtype=torch.float32)[None].expand(e, -1, -1)
            z = dynamics.input_norm.normalize(x, members)
            zy = dynamics.target_norm.normalize(y, members)
            mean, logvar = dynamics.net(z, members)
            total += float(gaussian_nll(mean, logvar, zy).sum()) / e
        out[i] = total / len(d)
    return out
