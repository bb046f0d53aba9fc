r"""Train a student on (observation, teacher action) pairs: supervised regression.

Loss: the mean squared error of the normalised actions,

.. math::

    L = \frac{1}{4n} \sum_{i=1}^{n} \lVert \pi_\theta(o_i) - a^*_i \rVert^2,
    \qquad a^* = 2 (F^* - F_{lo}) / (F_{hi} - F_{lo}) - 1 \in [-1, 1],

minimised with Adam (``lr``, ``weight_decay``) over ``epochs`` passes of shuffled minibatches
of ``batch_size``, from a seeded initialisation; the normaliser (mu, sigma_o) is the data's
own mean and standard deviation. Deterministic given the data and the generator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray

from ionocraft.distill.student import STD_FLOOR, StudentNet


def fit_student(obs: NDArray[np.float64], actions: NDArray[np.float64], hidden: Sequence[int],
                generator: torch.Generator, *, epochs: int = 60, batch_size: int = 256,
                lr: float = 3e-3, weight_decay: float = 0.0) -> tuple[StudentNet, float]:
    """A student trained on ``obs`` (n, n_obs) -> ``actions`` (n, 4) in [-1, 1]; returns it
    (eval mode) and its final training loss (the mean over the last epoch)."""
    x = torch.as_tensor(np.asarray(obs), dtype=torch.float32)
    y = torch.as_tensor(np.asarray(actions), dtype=torch.float32)
    if x.ndim != 2 or y.shape != (len(x), 4) or len(x) == 0:
        raise ValueError(f"need obs (n, n_obs) and actions (n, 4) with n >= 1, got "
                         f"{tuple(x.shape)} and {tuple(y.shape)}")
    if not (torch.isfinite(x).all() and torch.isfinite(y).all()):
        raise ValueError("the training pairs hold non-finite values")
    net = StudentNet(x.shape[1], hidden, generator)
    with torch.no_grad():
        net.obs_mean.copy_(x.mean(0))
        net.obs_std.copy_(x.std(0, unbiased=False).clamp_min(STD_FLOOR))
    opt = torch.optim.Adam(net.parameters(), lr=lr, weight_decay=weight_decay)
    n = len(x)
    last = float("nan")
    for _ in range(int(epochs)):
        order = torch.randperm(n, generator=generator)
        total = 0.0
        for start in range(0, n, batch_size):
            rows = order[start:start + batch_size]
            loss = torch.mean((net(x[rows]) - y[rows]) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(rows)
        last = total / n
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    return net, last
