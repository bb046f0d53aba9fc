"""Adam over a batch of models: one fused kernel call steps every active member."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch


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
