"""Learned dynamics as planners use it: R robots' models, E ensemble members each.

:class:`LearnedDynamics` wraps an :class:`~ionocraft.models.mlp.EnsembleMLP` of M = R x E
members (member ``r * E + e`` is robot r's e-th ensemble member), the input and target
normalisers, and the choice of uncertainty propagation for ensembles. It predicts

    x_{t+1}[target_index] = x_t[target_index]
                            + denormalize(mu(normalize([x_t[state_index], u_t])))

(states outside ``target_index`` are held at their current value: the published model
predicts only the six attitude states, and no reward reads the others)

and evaluates candidate action sequences for planners (:meth:`returns`): one batched forward
per horizon step for all robots x candidates x particles, float32 on ``device`` under
``torch.inference_mode()``.

Propagation with E > 1 members (Chua et al. 2018):

* ``"mean"``: every step, the next state is the mean of the E members' predictions;
* ``"random"``: E particles per candidate; every step each particle is sent through a member
  drawn at random (a random permutation of the members over a candidate's particles, so each
  member still sees one particle per candidate; TS-1 stratified);
* ``"fixed"``: E particles per candidate, particle e always through member e (TS-inf).

Returns are averaged over particles. With E = 1 the three modes coincide.

Angles (``angles``):

* ``"learned"`` (paper: a black-box model): the network's predicted change of every state;
* ``"kinematic"`` (grey box, our extension): the network's predictions for all states except
  the Euler angles, whose change is integrated from the predicted body rates with the known
  rigid-body kinematics, Delta [psi, theta, phi] = dt W^-1(theta, phi) omega_mid,
  omega_mid = omega_t + Delta omega / 2 (W^-1 from :func:`ionocraft.dynamics.torch_rhs`, the
  simulator's own equations). The actuation, inertia and rate dynamics stay learned. Motive:
  the action's effect on yaw over a few steps is a second-order (Lie-bracket) effect, far below
  the state noise of one step, so a black box fits spurious action-dependence into Delta psi.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch

from ionocraft.models import gemm_path as gemm
from ionocraft.models.mlp import EnsembleMLP
from ionocraft.models.normalize import Normalizer
from ionocraft.params import N_STATES

PROPAGATIONS = ("mean", "random", "fixed")
ANGLE_MODES = ("learned", "kinematic")


class LearnedDynamics:
    """Predictor and candidate evaluator for R robots (see module docstring).

    Args:
        net: M = n_robots * n_ensemble members.
        input_norm, target_norm: (M, D) normalisers (members of one robot share statistics).
        state_index: state indices fed to the network (then the 4 actions).
        n_robots, n_ensemble: R and E.
        propagation: ``"mean"``, ``"random"`` or ``"fixed"``.
        sample: add the predicted aleatoric noise N(0, exp(logvar)) to each prediction.
        generators: one ``torch.Generator`` per robot, needed for ``random`` propagation and
            ``sample``.
        device: where planning runs (default CPU; CUDA devices work the same way).
        dtype: precision of the network's forward pass in planning (default float32;
            ``torch.bfloat16`` uses bf16 matrix units where the CPU has them). States, state
            updates and rewards stay float32 whatever this is.
        angles: ``"learned"`` or ``"kinematic"`` (see the module docstring).
        control_dt_s: the model's time step (for ``kinematic`` angles).
        target_index: states whose change the network predicts (default all).
        n_states: D, the system's states (default the ionocraft's 12); the actions are the
            input normaliser's columns after the states (A; the ionocraft: 4).
    """

    def __init__(self, net: EnsembleMLP, input_norm: Normalizer, target_norm: Normalizer,
                 state_index: Sequence[int], n_robots: int, n_ensemble: int = 1, *,
                 propagation: str = "mean", sample: bool = False,
                 generators: Sequence[torch.Generator] | None = None,
                 device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32,
                 angles: str = "learned", control_dt_s: float = 0.01,
                 target_index: Sequence[int] | None = None, n_states: int = N_STATES) -> None:
        if net.n_members != n_robots * n_ensemble:
            raise ValueError(f"net has {net.n_members} members, expected n_robots * n_ensemble "
                             f"= {n_robots} * {n_ensemble}")
        if input_norm.n_models != net.n_members or target_norm.n_models != net.n_members:
            raise ValueError("normalisers must hold one row per network member")
        if propagation not in PROPAGATIONS:
            raise ValueError(f"unknown propagation {propagation!r}; choose from {PROPAGATIONS}")
        if angles not in ANGLE_MODES:
            raise ValueError(f"unknown angles mode {angles!r}; choose from {ANGLE_MODES}")
        tidx = list(range(n_states)) if target_index is None else list(target_index)
        n_actions = input_norm.dim - len(state_index)
        if n_actions < 1 or target_norm.dim != len(tidx):
            raise ValueError(f"normaliser widths ({input_norm.dim}, {target_norm.dim}) do not "
                             f"match {len(state_index)} states + >= 1 action in, {len(tidx)} "
                             "targets out")
        if not all(0 <= int(i) < n_states for i in [*state_index, *tidx]):
            raise ValueError(f"state and target indices must lie in [0, {n_states})")
        if angles == "kinematic" and n_states != N_STATES:
            raise ValueError("kinematic angles are the ionocraft's (12 states)")
        if net.spec.out_dim != len(tidx):
            raise ValueError(f"network predicts {net.spec.out_dim} values, target_index names "
                             f"{len(tidx)}")
        if angles == "kinematic" and not {9, 10, 11} <= set(tidx):
            raise ValueError("kinematic angles need the body rates (9, 10, 11) as targets")
        self.target_index = torch.as_tensor(tidx, dtype=torch.long)
        self._all_targets = tidx == list(range(n_states))
        self.state_dim = int(n_states)
        self.action_dim = int(n_actions)
        self.net = net
        self.input_norm = input_norm
        self.target_norm = target_norm
        self.state_index = torch.as_tensor(list(state_index), dtype=torch.long)
        self.n_robots = int(n_robots)
        self.n_ensemble = int(n_ensemble)
        self.propagation = propagation
        self.sample = bool(sample)
        self.generators = list(generators) if generators is not None else None
        if (propagation == "random" and n_ensemble > 1 or sample) and (
                self.generators is None or len(self.generators) != n_robots):
            raise ValueError("random propagation / sampling needs one torch.Generator per robot")
        self.device = torch.device(device)
        self.dtype = dtype
        self.state_dtype = torch.float32
        self._params: dict[tuple[Any, ...], list[torch.Tensor]] = {}
        self._buffers: dict[tuple[Any, ...], torch.Tensor] = {}
        self._prepared: tuple[list[torch.Tensor], str, list[torch.Tensor]] | None = None
        self.angles = angles
        self.control_dt_s = float(control_dt_s)
        self._rhs: Any = None
        self.member_loop = True
        """Planning on the CPU: one member at a time through the whole network
        (:meth:`_delta_by_member`) instead of one batched ``baddbmm`` per layer for all
        members: the same predictions to the last bit or two (see there), and faster, as
        its weights and activations stay in cache (measured, 25 robots, N = 500, H = 5,
        published profile, 1 thread: 1.24x)."""
        self.gemm_path: str | None = None
        """``"mkl"`` or ``"onednn"`` for the CPU member loop; ``None`` (default): the one
        :mod:`ionocraft.models.gemm_path` chose for this machine, fixed at first use."""

    def __getstate__(self) -> dict[str, Any]:
        """For pickling (a model sent back from a worker process): without the planning
        caches, which are rebuilt on first use (the compiled kinematics is not picklable)."""
        state = dict(self.__dict__)
        state.update(_params={}, _buffers={}, _prepared=None, _rhs=None)
        return state

    @classmethod
    def concat(cls, parts: Sequence[LearnedDynamics]) -> LearnedDynamics:
        """One model of all the robots of ``parts``, in order (robot j of part k follows
        part k-1's robots): their members' weights and normaliser rows stacked. The parts
        must agree on everything but their robots (architecture, state and target indices,
        ensemble size, propagation, angles, time step, device and dtype), as those trained
        for disjoint robot subsets of one run do; else ``ValueError``."""
        if not parts:
            raise ValueError("concat needs at least one model")
        first = parts[0]

        def describe(d: LearnedDynamics) -> tuple[Any, ...]:
            return (d.net.spec, d.n_ensemble, d.state_index.tolist(), d.target_index.tolist(),
                    d.state_dim, d.propagation, d.sample, d.angles, d.control_dt_s,
                    d.device, d.dtype, d.generators is None)

        if any(describe(p) != describe(first) for p in parts[1:]):
            raise ValueError("concat: the models differ in more than their robots")
        # a throwaway generator: the weights are overwritten, torch's global one is left alone
        net = EnsembleMLP(first.net.spec, sum(p.net.n_members for p in parts),
                          torch.Generator())
        with torch.no_grad():
            for mine, *theirs in zip(net.parameters(), *(p.net.parameters() for p in parts),
                                     strict=True):
                mine.copy_(torch.cat([t.detach().cpu() for t in theirs]))
        net.eval().requires_grad_(False)  # as train_dynamics returns its nets

        def stack(name: str) -> Normalizer:
            norms = [getattr(p, name) for p in parts]
            return Normalizer(torch.cat([n.mean for n in norms]),
                              torch.cat([n.std for n in norms]))

        gens = None if first.generators is None else [g for p in parts
                                                      for g in (p.generators or [])]
        out = cls(net.to(first.device), stack("input_norm"), stack("target_norm"),
                  first.state_index.tolist(), sum(p.n_robots for p in parts),
                  first.n_ensemble, propagation=first.propagation, sample=first.sample,
                  generators=gens, device=first.device, dtype=first.dtype,
                  angles=first.angles, control_dt_s=first.control_dt_s,
                  target_index=first.target_index.tolist(), n_states=first.state_dim)
        out.member_loop = first.member_loop
        out.gemm_path = first.gemm_path
        return out

    # ------------------------------------------------------------------ helpers
    def members(self, index: torch.Tensor) -> torch.Tensor:
        """Member indices (len(index) * E,) of the robots in ``index``, robot-major."""
        e = torch.arange(self.n_ensemble)
        return (index.cpu()[:, None] * self.n_ensemble + e[None]).reshape(-1)

    def _member_params(self, index: torch.Tensor) -> list[torch.Tensor]:
        """Planning weights of the robots in ``index``: the input normaliser folded into the
        first layer and the target de-normaliser into the mean half of the last layer, so a
        forward pass maps raw [x, u] straight to the predicted state change (float64 fold,
        then cast to the planning dtype)."""
        key = (*index.tolist(), self.dtype)
        if key not in self._params:
            if len(self._params) > 8:
                self._params.clear()
            members = self.members(index)
            with torch.no_grad():
                full = key[:-1] == tuple(range(self.n_robots))
                ps = [p.detach().double() for p in
                      self.net.member_params(None if full else members)][:-2]
                mu_in, sd_in = self.input_norm.mean[members], self.input_norm.std[members]
                mu_out, sd_out = self.target_norm.mean[members], self.target_norm.std[members]
                w0 = ps[0] / sd_in[:, :, None]
                b0 = ps[1] - torch.bmm((mu_in / sd_in)[:, None, :], ps[0])
                out = self.net.spec.out_dim
                wl = ps[-2][..., :out] * sd_out[:, None, :]
                bl = ps[-1][..., :out] * sd_out[:, None, :] + mu_out[:, None, :]
                folded = [w0, b0, *ps[2:-2], wl, bl]  # >= 1 hidden layer, so >= 2 layers
                self._params[key] = [p.to(self.device, self.dtype).contiguous()
                                     for p in folded]
        return self._params[key]

    def _delta(self, inp: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """Predicted mean state change for raw inputs (M', K, D) (planning weights, in-place
        activations, reused buffers)."""
        params = self._member_params(index)
        h = inp.to(self.dtype)
        if self.member_loop and h.device.type == "cpu":
            return self._delta_by_member(h, params).to(self.state_dtype)
        n_layers = len(params) // 2
        act = self.net.spec.activation
        for k in range(n_layers):
            w, b = params[2 * k], params[2 * k + 1]
            buf = self._buffer(("layer", k), (h.shape[0], h.shape[1], w.shape[2]))
            torch.baddbmm(b, h, w, out=buf)
            if k < n_layers - 1:
                gemm.plan_act(act, buf, self._buffer(("aux",), buf.shape))
            h = buf
        return h.to(self.state_dtype)

    def _delta_by_member(self, h: torch.Tensor, params: list[torch.Tensor]) -> torch.Tensor:
        """:meth:`_delta` on the CPU, one member at a time through the whole network: its
        weights (250 x 250) and activations (K x 250) stay in cache from one layer's GEMM
        through its activation into the next layer, where the batched path streams all
        members' activations through memory between ops. The GEMMs and activations take
        :attr:`gemm_path` (:mod:`ionocraft.models.gemm_path`): on ``mkl`` the same kernels
        as the batched path except the output layer, multiplied by its transposed weights
        (differences in the last bit or two, relative 1e-6); ``onednn`` agrees to float32
        roundoff. On either, a robot's prediction does not depend on which other robots
        share the call nor on the thread count (``tests/test_kernel_paths.py``)."""
        path = self.planning_gemm_path()
        act = self.net.spec.activation
        m, k = h.shape[0], h.shape[1]
        out = self._buffer(("out",), (m, k, params[-1].shape[-1]))
        if self._prepared is None or self._prepared[0] is not params or (
                self._prepared[1] != path):
            self._prepared = (params, path, gemm.prepare(path, params, act))
        prepared = self._prepared[2]
        n_layers = len(params) // 2
        hidden = [self._buffer(("hidden", j), (k, params[2 * j].shape[2]))
                  for j in range(n_layers - 1)]
        aux = [self._buffer(("aux", j), t.shape) for j, t in enumerate(hidden)]
        for i in range(m):
            gemm.forward_member(path, act, prepared, i, h[i], hidden, aux, out[i])
        return out

    def planning_gemm_path(self) -> str:
        """The path of the CPU member loop: :attr:`gemm_path` if set, else
        :func:`ionocraft.models.gemm_path.chosen_path`, for float32 and for bfloat16 where
        oneDNN has bf16 kernels (:func:`~ionocraft.models.gemm_path.onednn_bf16_available`;
        the fused path gives 1.4-1.6x bfloat16's ``addmm``, measured); ``mkl`` for other
        dtypes and for bfloat16 on CPUs without bf16 instructions."""
        if not (self.dtype == torch.float32
                or (self.dtype == torch.bfloat16 and gemm.onednn_bf16_available())):
            return "mkl"
        if self.gemm_path is None:
            self.gemm_path = gemm.chosen_path()
        return self.gemm_path

    def _buffer(self, name: tuple[Any, ...], shape: tuple[int, ...]) -> torch.Tensor:
        """A reused planning buffer (device, planning dtype) by name and shape."""
        key = (*name, tuple(shape), self.dtype)
        buf = self._buffers.get(key)
        if buf is None:
            if len(self._buffers) > 32:
                self._buffers.clear()
            buf = self._buffers[key] = torch.empty(shape, device=self.device, dtype=self.dtype)
        return buf

    def _rand(self, index: torch.Tensor, shape: tuple[int, ...], normal: bool = False) -> (
        torch.Tensor
    ):
        assert self.generators is not None
        fn = torch.randn if normal else torch.rand
        out = torch.stack([fn(shape, generator=self.generators[int(i)]) for i in index])
        return out.to(self.device, self.state_dtype)

    def _step(self, x: torch.Tensor, u: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """x (R', E', K, 12), u (R', E', K, 4) with E' in {1, E}: next states, same shape."""
        r, ep, k, _ = x.shape
        e = self.n_ensemble
        if ep != e:
            x_in, u_in = x.expand(r, e, k, x.shape[-1]), u.expand(r, e, k, u.shape[-1])
        else:
            x_in, u_in = x, u
        inp = torch.cat([x_in[..., self.state_index.to(x.device)], u_in], dim=-1)
        inp = inp.reshape(r * e, k, -1)
        if self.sample:
            members = self.members(index)
            z = self.input_norm.normalize(inp, members)
            mean, logvar = self.net.apply_params(
                [p.to(self.device, self.state_dtype) for p in self.net.member_params(members)],
                z)
            n_out = mean.shape[-1]
            mean = mean + torch.exp(0.5 * logvar) * self._rand(
                index, (e, k, n_out), normal=True).reshape(r * e, k, n_out)
            delta = self.target_norm.denormalize(mean, members)
        else:
            delta = self._delta(inp, index)
        delta = self._full_delta(delta.reshape(r, e, k, -1))
        if ep == 1 and e > 1:  # "mean" propagation
            delta = delta.mean(dim=1, keepdim=True)
        if self.angles == "kinematic":
            delta = self._kinematic_angles(x, delta)
        return x + delta

    def _full_delta(self, delta: torch.Tensor) -> torch.Tensor:
        """(..., n_targets) predicted changes -> (..., 12), zero change for other states."""
        if self._all_targets:
            return delta
        full = delta.new_zeros((*delta.shape[:-1], self.state_dim))
        full[..., self.target_index.to(delta.device)] = delta
        return full

    def _kinematic_angles(self, x: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """Replace the predicted Euler-angle change by dt W^-1(theta, phi) omega_mid."""
        from ionocraft.dynamics import pack_params, torch_rhs
        from ionocraft.params import IonocraftParams

        if self._rhs is None:
            self._rhs = torch_rhs()
            # the Euler-angle rows of the rhs use no parameters; any valid pack will do
            self._pack = torch.as_tensor(pack_params(IonocraftParams())[0], dtype=x.dtype,
                                         device=x.device)
            self._u0 = torch.zeros(4, dtype=x.dtype, device=x.device)
        mid = x.expand_as(delta).clone()
        mid[..., 9:12] += 0.5 * delta[..., 9:12]
        s = mid.movedim(-1, 0)
        out = torch.empty_like(s)
        self._rhs(out, s, self._u0, self._pack)
        delta = delta.clone()
        delta[..., 3:6] = self.control_dt_s * out[3:6].movedim(0, -1)
        return delta

    # ------------------------------------------------------------------ planner API
    @torch.inference_mode()
    def predict(self, states: torch.Tensor, actions: torch.Tensor,
                index: torch.Tensor | None = None) -> torch.Tensor:
        """One step: states (R', K, 12), actions (R', K, 4) -> next states (R', K, 12); or
        one state per robot: (R', 12), (R', 4) -> (R', 12).

        Ensemble members are averaged (``mean`` propagation) regardless of the setting.
        Other shapes are a ``ValueError`` that names them.
        """
        states, actions = torch.as_tensor(states), torch.as_tensor(actions)
        d, a = self.state_dim, self.action_dim
        one = states.ndim == 2
        if one:
            states, actions = states[:, None], actions[:, None]
        if (states.ndim != 3 or states.shape[-1] != d or actions.ndim != 3
                or tuple(actions.shape) != (*states.shape[:2], a)):
            given = (tuple(states.shape[:1]) + tuple(states.shape[2:])) if one else tuple(
                states.shape)
            act = (tuple(actions.shape[:1]) + tuple(actions.shape[2:])) if one else tuple(
                actions.shape)
            raise ValueError(f"predict takes states (R', K, {d}) and actions (R', K, {a}), or "
                             f"(R', {d}) and (R', {a}) for one state per robot; got states "
                             f"{given} and actions {act}")
        index = self._index(index, states.shape[0])
        x = states.to(self.device, self.state_dtype)[:, None]
        u = actions.to(self.device, self.state_dtype)[:, None]
        out = self._step(x, u, index)[:, 0]
        return out[:, 0] if one else out

    def _index(self, index: torch.Tensor | Sequence[int] | None, n: int) -> torch.Tensor:
        if index is None:
            if n != self.n_robots:
                raise ValueError(f"{n} states given for {self.n_robots} robots; pass index")
            return torch.arange(self.n_robots)
        idx = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        if idx.numel() != n:
            raise ValueError(f"index has {idx.numel()} robots, states have {n}")
        return idx

    @torch.inference_mode()
    def returns(self, states: torch.Tensor, actions: torch.Tensor,
                reward: Callable[[Any, Any], Any],
                index: torch.Tensor | Sequence[int] | None = None) -> torch.Tensor:
        """Predicted summed reward of candidate sequences.

        Args:
            states: current states (R', 12).
            actions: candidates (R', N, H, 4) in N.
            reward: ``r(x, u)`` on torch tensors, applied to each predicted state.
            index: which of the R robots the rows are (default: all, in order).

        Returns:
            (R', N) sum over the horizon of r(x_hat_{t+i+1}, u_{t+i}), mean over particles.
        """
        rp, n, h, _ = actions.shape
        index = self._index(index, rp)
        e = self.n_ensemble
        particles = e if (self.propagation != "mean" and e > 1) else 1
        acts = actions.to(self.device, self.state_dtype)
        x = states.to(self.device, self.state_dtype)[:, None, None, :].expand(
            rp, particles, n, self.state_dim).contiguous()
        total = torch.zeros(rp, n, device=self.device, dtype=self.state_dtype)
        for t in range(h):
            u = acts[:, None, :, t, :]
            x = self._step(x, u.expand(rp, particles, n, u.shape[-1]), index)
            total += reward(x, u).mean(dim=1)
            if self.propagation == "random" and particles > 1 and t < h - 1:
                perm = torch.argsort(self._rand(index, (n, e)), dim=-1)  # (R', N, E)
                gather = perm.transpose(1, 2)[..., None].expand(rp, e, n, self.state_dim)
                x = torch.gather(x, 1, gather.to(x.device))
        return total
