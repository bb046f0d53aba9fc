"""Heading commands psi*(t) as data: steps, staircases, ramps, sinusoids, holds.

A :class:`HeadingCommand` is a frozen description with a spec string that round-trips
(``HeadingCommand.parse(c.spec) == c``), so a command can live in a config file or on the
command line. With t in s and angles in deg (the command's own unit; :meth:`HeadingCommand.at`
returns rad), t_0 = ``start_s`` and T = ``period_s``:

* ``hold``:              psi*(t) = 0
* ``step:A``:            psi*(t) = A for t >= t_0, else 0
* ``staircase:A/T``:     psi*(t) = A (1 + floor((t - t_0) / T)) for t >= t_0, else 0
* ``ramp:R``:            psi*(t) = R max(0, t - t_0)                  (R in deg/s)
* ``sine:A/T``:          psi*(t) = A sin(2 pi max(0, t - t_0) / T)

``@t0`` after any spec sets t_0 (``step:90@0.5``: the step half a second into the flight).
The heading is measured from the flight's start heading (0: the flights start level at psi =
0 up to the start-state draw); the controllers and metrics wrap the error psi - psi* to
[-180, 180) deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

KINDS = ("hold", "step", "staircase", "ramp", "sine")
_TWO = ("staircase", "sine")
MAX_DEG = 3600.0
"""Guard on amplitudes (deg) and ramp rates (deg/s): ten turns, far above any window's
limit; a larger number is a typo."""


def _num(x: float) -> str:
    """``x`` exactly (its shortest round-tripping repr), without a trailing ``.0``."""
    r = repr(float(x))
    return r[:-2] if r.endswith(".0") else r


@dataclass(frozen=True)
class HeadingCommand:
    """psi*(t) (see the module docstring). ``amplitude_deg`` is A (``ramp``: the rate R in
    deg/s), ``period_s`` T (``staircase``, ``sine``), ``start_s`` t_0."""

    kind: str = "hold"
    amplitude_deg: float = 0.0
    period_s: float = 0.0
    start_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown heading command {self.kind!r}; choose from {KINDS}")
        for key in ("amplitude_deg", "period_s", "start_s"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"heading command {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if abs(self.amplitude_deg) > MAX_DEG:
            raise ValueError(f"heading command amplitude {self.amplitude_deg:g} is beyond "
                             f"+-{MAX_DEG:g} (deg or deg/s)")
        if self.start_s < 0:
            raise ValueError(f"heading command start must be >= 0 s, got {self.start_s:g}")
        if self.kind in _TWO and not self.period_s > 0:
            raise ValueError(f"a {self.kind} command needs a period T > 0 s ({self.kind}:A/T)")
        if self.kind not in _TWO and self.period_s:
            raise ValueError(f"a {self.kind} command takes no period")
        if self.kind == "hold" and self.amplitude_deg:
            raise ValueError("a hold command takes no amplitude")

    @classmethod
    def parse(cls, spec: str | HeadingCommand) -> HeadingCommand:
        """A command from its spec (``"step:90"``, ``"ramp:12.5@1"``, ``"sine:30/4"``)."""
        if isinstance(spec, HeadingCommand):
            return spec
        if not isinstance(spec, str) or not spec.strip():
            raise ValueError(f"a heading command is a spec string such as 'step:90', got "
                             f"{spec!r}")
        body, at, start = spec.strip().partition("@")
        kind, colon, args = body.partition(":")
        kind = kind.strip()
        try:
            t0 = float(start) if at else 0.0
            parts = [float(a) for a in args.split("/")] if colon else []
        except ValueError:
            raise ValueError(f"heading command {spec!r}: numbers expected, as in 'step:90', "
                             "'staircase:45/2', 'ramp:12.5', 'sine:30/4', 'hold', "
                             "'step:90@0.5'") from None
        want = 0 if kind == "hold" else 2 if kind in _TWO else 1
        if kind in KINDS and len(parts) != want:
            form = {"hold": "hold", "step": "step:A", "staircase": "staircase:A/T",
                    "ramp": "ramp:R", "sine": "sine:A/T"}[kind]
            raise ValueError(f"heading command {spec!r}: write it as {form!r}")
        amp = parts[0] if parts else 0.0
        period = parts[1] if len(parts) > 1 else 0.0
        return cls(kind, amp, period, t0)

    @property
    def spec(self) -> str:
        """The spec string that :meth:`parse` reads back to this command (numbers written
        exactly: the shortest repr, ``90`` for 90.0)."""
        a, t = _num(self.amplitude_deg), _num(self.period_s)
        s = {"hold": "hold", "step": f"step:{a}", "ramp": f"ramp:{a}",
             "staircase": f"staircase:{a}/{t}", "sine": f"sine:{a}/{t}"}[self.kind]
        return s + (f"@{_num(self.start_s)}" if self.start_s else "")

    def at_deg(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """psi*(t) in deg for times t (s), any shape."""
        t = np.asarray(t_s, dtype=float)
        tau = np.maximum(t - self.start_s, 0.0)
        on = t >= self.start_s
        a = self.amplitude_deg
        if self.kind == "hold":
            return np.zeros_like(t)
        if self.kind == "step":
            return np.where(on, a, 0.0)
        if self.kind == "staircase":
            return np.where(on, a * (1.0 + np.floor(tau / self.period_s)), 0.0)
        if self.kind == "ramp":
            return a * tau
        return a * np.sin(2 * np.pi * tau / self.period_s)

    def rate_deg_s(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """d psi* / dt (deg/s) where it is defined: 0 for hold, steps and staircases (their
        jumps are not rates), R for a ramp after t_0, A 2 pi / T cos(...) for a sine."""
        t = np.asarray(t_s, dtype=float)
        on = t >= self.start_s
        if self.kind == "ramp":
            return np.where(on, self.amplitude_deg, 0.0)
        if self.kind == "sine":
            w = 2 * np.pi / self.period_s
            return np.where(on, self.amplitude_deg * w * np.cos(w * (t - self.start_s)), 0.0)
        return np.zeros_like(t)

    def at(self, t_s: ArrayLike) -> NDArray[np.float64]:
        """psi*(t) in rad for times t (s)."""
        return np.radians(self.at_deg(t_s))

    @property
    def settles(self) -> bool:
        """True for commands that come to rest (hold, step): overshoot and the settled error
        are measured against their final value."""
        return self.kind in ("hold", "step")

    def to_dict(self) -> dict[str, Any]:
        return {"spec": self.spec, "kind": self.kind, "amplitude_deg": self.amplitude_deg,
                "period_s": self.period_s, "start_s": self.start_s}


__all__ = ["KINDS", "HeadingCommand"]
