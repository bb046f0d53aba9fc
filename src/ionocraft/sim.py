"""Batched simulator: zero-order-hold control steps over the one dynamics function.

One control step (``control_dt_s``, 10 ms) holds the thruster forces and takes
``substeps`` integrator steps of ``dynamics_dt_s`` (1 ms) with RK4 or forward Euler, then adds
Gaussian state noise N(0, sigma^2) to every state (paper: sigma = 0.01, once per control step;
drawn only from the simulator's own ``numpy.random.Generator`` objects: one for all robots, one
per robot, or one per block of consecutive robots, so a robot's numbers can be made
independent of which other robots share the batch).

Where the robot has them (:mod:`ionocraft.effects`), the thrusters' dead zone and lag act on
the forces before the step (:func:`ionocraft.thrust.apply_thruster_dynamics`; the lag's
forces start each flight at hover, m g / 4 per thruster), and the tether's random torque is
drawn once per control step, before the step and before the state noise, from the same
generators (one normal number per robot).

Backends:

* ``"numba"`` (default): SIMD kernels generated from :func:`ionocraft.dynamics.rhs_into` and
  mirroring the steppers of :mod:`ionocraft.integrators` (see :mod:`ionocraft.kernels`) --
  the same source, not a second copy -- serial for small batches, threads for large ones;
* ``"numpy"``: the same functions run on struct-of-arrays NumPy batches (reference).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ionocraft import integrators
from ionocraft.dynamics import N_PACKED, P_TETHER_TORQUE, rhs_into
from ionocraft.params import N_ACTIONS, N_STATES, THETA, IonocraftParams
from ionocraft.robots import RobotBatch
from ionocraft.thrust import action_bounds, apply_thruster_dynamics, to_force

SINGULAR_COS = 1e-3
"""cos(theta) at or below this: the pitch has reached (or was integrated through) the
singularity of the ZYX Euler angles at +-90 deg, where no trajectory of the model can pass."""

_KERNELS: list[ModuleType] = []


def kernels() -> ModuleType:
    """:mod:`ionocraft.kernels`, loaded on first use: importing ionocraft never compiles or
    writes anything; the first simulation compiles the kernels once (Numba caches them on
    disk), announced by one line on stderr when no cache exists yet."""
    if not _KERNELS:
        from ionocraft import kernels as module  # generates the kernel source; compiles nothing

        if not module.cached():
            print("ionocraft: compiling the simulator kernels (first run only; cached "
                  "afterwards, ~20-60 s)", file=sys.stderr, flush=True)
        _KERNELS.append(module)
    return _KERNELS[0]


def __getattr__(name: str) -> Any:
    if name == "PARALLEL_MIN_BATCH":  # loads the kernels (it is their SIMD width x 2)
        return parallel_min_batch()
    raise AttributeError(f"module 'ionocraft.sim' has no attribute {name!r}")


def parallel_min_batch() -> int:
    """Batches at least this large are split across Numba's threads (2 x the SIMD width)."""
    return 2 * int(kernels().LANES)


def advance(x: NDArray[np.float64], u: NDArray[np.float64], p: NDArray[np.float64], dt: float,
            n_sub: int, method: str = "rk4", backend: str = "numba") -> None:
    """Advance states ``x`` (B, 12) in place by ``n_sub`` steps of ``dt`` with forces ``u``.

    ``p`` is (B, N_PACKED) or (1, N_PACKED) shared by all robots.
    """
    if p.ndim != 2 or p.shape[1] != N_PACKED:  # the kernels do not check their bounds
        raise ValueError(f"packed parameters must have shape (B or 1, {N_PACKED}), got "
                         f"{p.shape}")
    if method not in integrators.METHODS:
        raise ValueError(f"unknown integrator {method!r}; choose from "
                         f"{sorted(integrators.METHODS)}")
    if backend == "numba":
        k = kernels()
        kernel = (k.advance_parallel if x.shape[0] >= 2 * k.LANES else k.advance_serial)
        kernel(x, u, p, dt, n_sub, method == "rk4")
    elif backend == "numpy":
        x[...] = integrators.integrate(rhs_into, x, u, p, dt, n_sub, method)
    elif backend == "torch":
        import torch

        xt = advance_torch(torch.from_numpy(x), torch.from_numpy(np.asarray(u, dtype=float)),
                           torch.from_numpy(np.asarray(p, dtype=float)), dt, n_sub, method)
        x[...] = xt.numpy()
    else:
        raise ValueError(f"unknown backend {backend!r}; choose from {BACKENDS}")


BACKENDS = ("numba", "numpy", "torch")


def advance_torch(x: Any, u: Any, p: Any, dt: float, n_sub: int, method: str = "rk4") -> Any:
    """Torch path (any device, e.g. CUDA): x (B, 12), u (B, 4), p (B or 1, N_PACKED) tensors.

    The same equations (:func:`ionocraft.dynamics.torch_rhs`) and the same steppers
    (:mod:`ionocraft.integrators`) on struct-of-arrays tensors; returns the new (B, 12).
    """
    import torch

    from ionocraft.dynamics import torch_rhs

    stepper = {"euler": integrators.euler_step, "rk4": integrators.rk4_step}[method]
    rhs = torch_rhs()
    xs = x.T.contiguous().clone()
    us = u.T.contiguous()
    ps = p.T.contiguous()
    if ps.shape[1] == 1 and xs.shape[1] > 1:
        ps = ps.expand(-1, xs.shape[1])
    work = torch.empty((5, *xs.shape), dtype=xs.dtype, device=xs.device)
    for _ in range(n_sub):
        stepper(rhs, xs, us, ps, dt, work)
    return xs.T


class SimulationError(FloatingPointError):
    """The state left the model's valid domain (e.g. |theta| -> 90 deg) and became non-finite."""


def check_actions(command: ArrayLike, n: int) -> NDArray[np.float64]:
    """Validate a batch of commands: shape (n, 4) (or (4,) when n == 1), all finite."""
    a = np.asarray(command, dtype=float)
    if a.shape != (n, N_ACTIONS):
        if a.shape == (N_ACTIONS,) and n == 1:
            a = a[None]
        else:
            raise ValueError(f"action must have shape ({n}, {N_ACTIONS})"
                             f"{' or (4,)' if n == 1 else ''}, got {a.shape}")
    if not np.isfinite(a).all():
        bad = ~np.isfinite(a)
        kind = "NaN" if np.isnan(a[bad]).any() else "infinite"
        raise ValueError(f"action contains {kind} values at {np.argwhere(bad).tolist()}")
    return a


class BatchSimulator:
    """B robots advanced together, one control step per :meth:`step`.

    Args:
        params: model and simulation parameters.
        robots: per-robot physical parameters (default: one nominal robot).
        actuation: ``"force"`` (N, default), ``"current"`` (A) or ``"voltage"`` (V).
        noise_std: state-noise sigma per control step; ``None`` uses ``params.noise_std``.
        rng: the noise's generator(s) (required when sigma > 0): one ``Generator`` for all
            robots, or a sequence of generators, one per block of ``noise_blocks``.
        noise_blocks: sizes of consecutive robot blocks, one per generator in ``rng``
            (default with a sequence: one robot each). Each step, every block with a robot
            being stepped draws an (n_block, 12) normal sample from its own generator, so a
            block's noise does not depend on the other blocks.
        backend: ``"numba"`` (default), ``"numpy"`` or ``"torch"``.

    Commands outside ``[low, high]`` of the actuation space are clipped (``step`` reports
    nothing; the Gymnasium env documents it). Non-finite or wrongly shaped commands raise
    ``ValueError``.
    """

    def __init__(self, params: IonocraftParams, robots: RobotBatch | None = None, *,
                 actuation: str = "force", noise_std: float | ArrayLike | None = None,
                 rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
                 noise_blocks: Sequence[int] | None = None,
                 backend: str = "numba") -> None:
        self.params = params
        self.robots = robots if robots is not None else RobotBatch.nominal(params, 1)
        self.actuation = actuation
        self.low, self.high = action_bounds(actuation, params)
        sigma = params.noise_std if noise_std is None else noise_std
        self.noise_std = np.broadcast_to(np.asarray(sigma, dtype=float), (N_STATES,)).copy()
        if np.any(self.noise_std < 0):
            raise ValueError("noise_std must be >= 0")
        self._tether_noise = params.tether_torque_std_N_m > 0
        if (self.noise_std.any() or self._tether_noise) and rng is None:
            raise ValueError("state noise needs an explicit rng (numpy.random.Generator)")
        self.rng = rng
        self._noise = self._noise_sources(rng, noise_blocks, len(self.robots))
        if backend not in BACKENDS:
            raise ValueError(f"unknown backend {backend!r}; choose from {BACKENDS}")
        self.backend = backend
        self.set_robots(self.robots)
        self.state = np.zeros((len(self.robots), N_STATES))
        self.last_forces = np.zeros((len(self.robots), N_ACTIONS))
        """Forces (N) the robots made during the last step, after clipping, beta and the
        thrusters' dead zone and lag (the lag's mean force over the step)."""
        self._lagged: NDArray[np.float64] | None = None  # the lag's forces, set by reset
        self.steps = 0
        self._any_noise = bool(self.noise_std.any())

    @staticmethod
    def _noise_sources(rng: Any, blocks: Sequence[int] | None, n: int) -> (
        list[tuple[np.random.Generator, int, int]]
    ):
        """[(generator, first robot, end)] covering the batch."""
        if rng is None:
            return []
        if isinstance(rng, np.random.Generator):
            if blocks is not None:
                raise ValueError("noise_blocks needs one generator per block in rng")
            return [(rng, 0, n)]
        gens = list(rng)
        sizes = [1] * len(gens) if blocks is None else [int(b) for b in blocks]
        if not all(isinstance(g, np.random.Generator) for g in gens):
            raise ValueError("rng must be a numpy.random.Generator or a sequence of them")
        if len(sizes) != len(gens) or sum(sizes) != n or min(sizes, default=1) < 1:
            raise ValueError(f"need one generator per noise block and blocks covering the "
                             f"{n} robots; got {len(gens)} generators, blocks {sizes}")
        out, start = [], 0
        for g, size in zip(gens, sizes, strict=True):
            out.append((g, start, start + size))
            start += size
        return out

    def set_robots(self, robots: RobotBatch) -> None:
        """Swap in new per-robot parameters (same number of robots)."""
        if hasattr(self, "state") and len(robots) != self.n:
            raise ValueError(f"expected {self.n} robots, got {len(robots)}")
        self.robots = robots
        self._packed = np.ascontiguousarray(robots.packed)
        if self._tether_noise:  # a private per-robot copy: each step writes its tau_r draw
            self._packed = np.repeat(self._packed, len(robots) // self._packed.shape[0], axis=0)
        self._nominal_beta = bool(np.all(robots.beta == np.asarray(self.params.beta)))

    @property
    def n(self) -> int:
        return len(self.robots)

    def reset(self, states: ArrayLike) -> NDArray[np.float64]:
        s = np.array(states, dtype=float).reshape(self.n, N_STATES)
        if not np.isfinite(s).all():
            raise ValueError("initial states must be finite")
        out = np.flatnonzero(np.cos(s[:, THETA]) <= SINGULAR_COS)
        if out.size:
            raise ValueError(
                f"initial state of robot(s) {out.tolist()[:10]}: pitch "
                f"{np.degrees(s[out[0], THETA]):.6g} deg is outside the model's domain "
                f"|pitch| < {np.degrees(np.arccos(SINGULAR_COS)):.2f} deg (the Euler-angle "
                "model is singular at 90 deg)")
        self.state = s
        self.steps = 0
        if self.params.thruster_lag_s > 0:
            self._lagged = np.full((self.n, N_ACTIONS), self.params.hover_force_N)
        return self.state

    def restart(self, index: NDArray[np.int64], states: ArrayLike) -> None:
        """Start the robots ``index`` anew from ``states`` (len(index), 12): their thrusters'
        lagged forces back at hover, as at :meth:`reset` (an env's autoreset)."""
        self.state[index] = states
        if self._lagged is not None:
            self._lagged[index] = self.params.hover_force_N

    def forces(self, command: ArrayLike,
               index: NDArray[np.int64] | None = None) -> NDArray[np.float64]:
        """Validated, clipped commands converted to the forces the robots make, (B, 4) (or
        (len(index), 4) for the robots ``index``)."""
        n = self.n if index is None else len(index)
        a = check_actions(command, n).clip(self.low, self.high)
        if self.actuation == "force" and self._nominal_beta:
            return a  # the forces asked for are the forces made
        beta = self.robots.beta if index is None else self.robots.beta[index]
        return np.ascontiguousarray(to_force(a, self.actuation, beta, self.params))

    def _normals(self, k: int, index: NDArray[np.int64] | None) -> NDArray[np.float64]:
        """(stepped robots, k) standard normals: each noise block with a stepped robot draws
        (n_block, k) from its own generator and its stepped robots take their rows."""
        if index is None:
            if len(self._noise) == 1:
                gen, lo, hi = self._noise[0]
                return gen.normal(size=(hi - lo, k))
            return np.concatenate([g.normal(size=(hi - lo, k)) for g, lo, hi in self._noise])
        out = np.empty((len(index), k))
        for gen, lo, hi in self._noise:
            rows = np.flatnonzero((index >= lo) & (index < hi))
            if rows.size:
                out[rows] = gen.normal(size=(hi - lo, k))[index[rows] - lo]
        return out

    def _add_noise(self, x: NDArray[np.float64], index: NDArray[np.int64] | None) -> None:
        """Each noise block with a stepped robot draws (n_block, 12); x: the stepped rows."""
        x += self._normals(N_STATES, index) * self.noise_std

    def _thruster_dynamics(self, u: NDArray[np.float64],
                           idx: NDArray[np.int64] | None) -> NDArray[np.float64]:
        """The dead zone and lag on this step's forces; advances the lag's forces."""
        start = None
        if self._lagged is not None:
            start = self._lagged if idx is None else self._lagged[idx]
        u, end = apply_thruster_dynamics(u, start, self.params)
        if end is not None:
            if self._lagged is None:
                self._lagged = np.full((self.n, N_ACTIONS), self.params.hover_force_N)
            if idx is None:
                self._lagged = end
            else:
                self._lagged[idx] = end
        return u

    def step(self, command: ArrayLike, index: ArrayLike | None = None, *,
             on_invalid: str = "raise") -> NDArray[np.float64]:
        """One control step; returns the new states (B, 12) (a view of ``state``).

        ``index``: step only these robots (the others keep their state; the result is then
        their (len(index), 12) new states, a copy). ``on_invalid``: a robot that left the
        model's valid domain (non-finite, or pitch at the Euler singularity) raises
        :class:`SimulationError` (``"raise"``), or (``"mask"``) is reported in
        :attr:`last_valid` (False) and the step completes for the others.
        """
        if on_invalid not in ("raise", "mask"):
            raise ValueError(f"on_invalid must be 'raise' or 'mask', got {on_invalid!r}")
        idx = None if index is None else np.asarray(index, dtype=np.int64).reshape(-1)
        u = self.forces(command, idx)
        p = self.params
        if p.has_thruster_dynamics:
            u = self._thruster_dynamics(u, idx)
        if self._tether_noise:
            tau = self._normals(1, idx)[:, 0] * p.tether_torque_std_N_m
            if idx is None:
                self._packed[:, P_TETHER_TORQUE] = tau
            else:
                self._packed[idx, P_TETHER_TORQUE] = tau
        if idx is None:
            self.last_forces = u
            x = self.state
            packed = self._packed
        else:
            self.last_forces = self.last_forces.copy()
            self.last_forces[idx] = u
            x = np.ascontiguousarray(self.state[idx])
            packed = (self._packed if self._packed.shape[0] == 1
                      else np.ascontiguousarray(self._packed[idx]))
        advance(x, u, packed, p.dynamics_dt_s, p.substeps, p.integrator, self.backend)
        valid = _in_domain(x)  # the integrator's result, before noise can hide a blow-up
        if self._any_noise:
            self._add_noise(x, idx)
            valid &= _in_domain(x)
        if idx is not None:
            self.state[idx] = x
        self.last_valid = valid
        if not valid.all() and on_invalid == "raise":
            bad = (np.flatnonzero(~valid) if idx is None else idx[~valid]).tolist()
            raise SimulationError(
                f"state of robot(s) {bad} left the valid domain (non-finite, or pitch at or "
                f"beyond +-{np.degrees(np.arccos(SINGULAR_COS)):.2f} deg) at "
                f"control step {self.steps + 1}: the Euler-angle model is singular at "
                "|pitch| = 90 deg"
            )
        self.steps += 1
        return self.state if idx is None else x


def _in_domain(x: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Per robot: finite state with pitch inside the model's domain (:data:`SINGULAR_COS`)."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(x).all(axis=1) & (np.cos(x[:, THETA]) > SINGULAR_COS)


def numba_threads() -> int:
    """Threads the parallel kernel uses (NUMBA_NUM_THREADS, default: all cores)."""
    import numba as nb

    # numba.config sets NUMBA_NUM_THREADS at import via globals(), invisible to mypy
    return int(nb.config.NUMBA_NUM_THREADS)  # type: ignore[attr-defined]


def warmup(params: Any = None) -> None:
    """Compile the kernels once (cached on disk afterwards)."""
    from ionocraft.params import PHYSICAL

    params = params or PHYSICAL
    x = np.zeros((1, N_STATES))
    u = np.zeros((1, N_ACTIONS))
    packed = RobotBatch.nominal(params, 1).packed
    for method in ("rk4", "euler"):
        advance(x, u, packed, 1e-3, 1, method)
        n = parallel_min_batch()
        advance(np.zeros((n, N_STATES)), np.zeros((n, 4)), packed, 1e-3, 1, method)

