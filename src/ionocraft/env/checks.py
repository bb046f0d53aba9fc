"""Checks of the envs' arguments and actions: each bad value raises at once, naming it.

``TypeError`` for an action that is not real numbers; ``ValueError`` for NaN/inf actions, a
wrong shape, a NaN/negative ``noise_std``, a ``crash_angle_deg`` outside (0, 90) deg, a count
that is not an integer >= 1, an unknown ``obs_dtype`` or ``render_mode``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.params import N_ACTIONS

OBS_DTYPES = (np.dtype(np.float64), np.dtype(np.float32))
RESET_OPTIONS = ("state",)
_SHOW_ROWS = 5  # bad rows named in an error message about a batch of actions


def _positive_int(name: str, value: Any) -> int:
    """``value`` as an int >= 1; bools, floats (2.7, 5.0) and strings raise ``ValueError``."""
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an integer >= 1, got {value!r} "
                         f"({type(value).__name__})")
    if value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _flag(name: str, value: Any) -> bool:
    if not isinstance(value, bool | np.bool_):
        raise ValueError(f"{name} must be True or False, got {value!r} "
                         f"({type(value).__name__})")
    return bool(value)


def _real(name: str, value: Any) -> float:
    """``value`` as a float; bools, strings and complex numbers raise ``ValueError``."""
    real = int | float | np.integer | np.floating
    if isinstance(value, bool | np.bool_) or not isinstance(value, real):
        raise ValueError(f"{name} must be a real number, got {value!r} "
                         f"({type(value).__name__})")
    return float(value)


def _noise_std(value: Any) -> float:
    sigma = _real("noise_std", value)
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"noise_std must be a finite number >= 0 (state-noise sigma per "
                         f"control step), got {value!r}")
    return sigma


def _crash_angle_rad(value: Any) -> float:
    deg = _real("crash_angle_deg", value)
    if deg == math.inf:
        return math.inf
    if not 0 < deg < 90:  # also rejects NaN
        raise ValueError(
            "crash_angle_deg must be in (0, 90) deg (pitch cannot pass 90 deg: the Euler-angle "
            f"model is singular there), or math.inf to disable the crash check; got {value!r}")
    return math.radians(deg)


def _obs_dtype(value: Any) -> np.dtype[Any]:
    """``np.float64`` or ``np.float32`` (or their names) as a dtype, else ``ValueError``."""
    try:
        dtype = np.dtype(value)
    except TypeError:
        dtype = None
    if dtype is None or all(dtype != d for d in OBS_DTYPES):
        raise ValueError(f"obs_dtype must be np.float64 or np.float32, got {value!r}")
    return dtype


def _render_mode(value: Any, allowed: tuple[str, ...]) -> str | None:
    if value is not None and value not in allowed:
        raise ValueError(f"unknown render_mode {value!r}; choose from "
                         f"{[None, *allowed]}")
    return value  # type: ignore[no-any-return]


def _validated_actions(action: Any, shape: tuple[int, ...], what: str) -> NDArray[np.float64]:
    """``action`` as a float64 array of ``shape``, finite; raises naming ``what``.

    Only int and float dtypes are commands: strings, complex, bool and object arrays raise
    ``TypeError``. A wrong shape or NaN/inf raises ``ValueError`` (for a batch: how many rows
    and the first few of them, never the whole array).
    """
    expected = (f"({N_ACTIONS},)" if len(shape) == 1
                else f"(num_envs, {N_ACTIONS}) = {shape}")
    if type(action) is np.ndarray and action.dtype == np.float64:  # the common case, fast
        a = action
    else:
        try:
            a = np.asarray(action)
        except ValueError:  # ragged nesting
            raise ValueError(f"{what} must be an array of shape {expected}, got a ragged "
                             f"sequence") from None
        if a.dtype.kind not in "iuf":
            raise TypeError(f"{what} must be real numbers (an int or float array of shape "
                            f"{expected}), got dtype {a.dtype}")
        a = a.astype(np.float64)
    if a.shape != shape:
        raise ValueError(f"{what} must have shape {expected}, got {a.shape}")
    if not np.isfinite(a).all():
        nan = bool(np.isnan(a).any())
        inf = bool(np.isinf(a).any())
        kind = "NaN and infinite" if nan and inf else ("NaN" if nan else "infinite")
        if len(shape) == 1:
            raise ValueError(f"{what} contains {kind} values at index "
                             f"{np.flatnonzero(~np.isfinite(a)).tolist()}: {a.tolist()}")
        rows = np.flatnonzero(~np.isfinite(a).all(axis=1))
        first = rows[:_SHOW_ROWS].tolist()
        more = ", ..." if rows.size > _SHOW_ROWS else ""
        raise ValueError(f"{what} contain {kind} values in {rows.size} of {shape[0]} rows "
                         f"(first: {str(first)[:-1]}{more}])")
    return a
