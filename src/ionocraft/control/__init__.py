"""Analytic controllers: the open-loop Lie-bracket yaw controller and its stabilised variant.

Each controller has ``reset()`` and ``act(states (B, 12)) -> forces (B, 4)`` (N), one control
step per call.
"""

from ionocraft.control.lie_bracket import (
    DEFAULT_ORDER,
    DEFAULT_PHASE,
    PRIMITIVE_SETS,
    LieBracketController,
)
from ionocraft.control.stabilised import StabilisedLieBracketController

__all__ = ["DEFAULT_ORDER", "DEFAULT_PHASE", "PRIMITIVE_SETS", "LieBracketController",
           "StabilisedLieBracketController"]
