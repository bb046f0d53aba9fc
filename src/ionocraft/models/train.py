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

Profiles (:data:`PROFILES`; they, :class:`ModelConfig` and :class:`TrainConfig` live in
:mod:`ionocraft.models.profiles`, :class:`BatchedAdam` in :mod:`ionocraft.models.adam`, all
re-exported here): ``published`` (``PAPER_MODEL``/``PAPER_TRAIN``, the published
implementation's model and training, the ``paper`` default) and ``full_state`` (our earlier
12-state black box). Both: Adam, lr 0.0025, batch 18, 17 epochs, 3 hidden layers of width
250, one model per robot.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial

import numpy as np
import torch
from numpy.typing import NDArray

from ionocraft.models.adam import BatchedAdam
from ionocraft.models.data import Transitions
from ionocraft.models.dynamics import LearnedDynamics
from ionocraft.models.mlp import (
    LOG_2PI,
    EnsembleMLP,
    GradBuffers,
    gaussian_nll,
    summed_gaussian_loss,
)
from ionocraft.models.normalize import Normalizer
from ionocraft.models.profiles import (  # their home; re-exported for the trainer's readers
    FULL_STATE_MODEL,
    FULL_STATE_TRAIN,
    LOSSES,
    PAPER_MODEL,
    PAPER_TRAIN,
    PROFILES,
    PUBLISHED_MODEL,
    PUBLISHED_TRAIN,
    SCALING_CHOICES,
    ModelConfig,
    TrainConfig,
    get_profile,
)
from ionocraft.runtime.threads import torch_threads
from ionocraft.seeding import as_torch_generator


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
    rows = _member_rows(sizes, e, config.bootstrap, generators)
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
        order = _epoch_order(rows, steps_per_epoch, bs, generators, e)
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


def _member_rows(sizes: Sequence[int], e: int, bootstrap: bool,
                 generators: Sequence[torch.Generator]) -> list[torch.Tensor]:
    """rows[m]: which rows of its dataset member m trains on -- a resample with replacement
    of the dataset's n_d rows (``bootstrap`` with E > 1, from the dataset's generator), else
    all of them in order. Members are dataset-major, E per dataset."""
    rows: list[torch.Tensor] = []
    for d, n in enumerate(sizes):
        for _ in range(e):
            if e > 1 and bootstrap and n > 0:
                rows.append(torch.randint(n, (n,), generator=generators[d]))
            else:
                rows.append(torch.arange(n))
    return rows


def _epoch_order(rows: Sequence[torch.Tensor], steps: int, bs: int,
                 generators: Sequence[torch.Generator], e: int) -> torch.Tensor:
    """One epoch's minibatch rows, (M, steps, bs): each member's rows shuffled by its
    dataset's generator, padded with -1 past the member's n rows."""
    m_total = len(rows)
    order = torch.full((m_total, steps * bs), -1, dtype=torch.long)
    for m in range(m_total):
        n = len(rows[m])
        if n:
            order[m, :n] = rows[m][torch.randperm(n, generator=generators[m // e])]
    return order.reshape(m_total, steps, bs)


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


__all__ = ["FIT_ENGINES", "FIT_THREADS", "FULL_STATE_MODEL", "FULL_STATE_TRAIN", "LOSSES",
           "PAPER_MODEL", "PAPER_TRAIN", "PROFILES", "PUBLISHED_MODEL", "PUBLISHED_TRAIN",
           "SCALING_CHOICES", "BatchedAdam", "FitResult", "ModelConfig", "TrainConfig",
           "evaluate_nll", "fit", "get_profile", "train_dynamics"]
