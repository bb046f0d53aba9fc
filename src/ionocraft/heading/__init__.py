"""Commanded heading: psi*(t) tasks, the heading reward's controllers, metrics and the
fastest-turn yardstick.

* :mod:`~ionocraft.heading.commands`: :class:`HeadingCommand` (hold, step, staircase, ramp,
  sine), a spec string per command;
* :mod:`~ionocraft.heading.controller`: :class:`HeadingController`, a planner whose
  ``heading@DEG`` reward follows the command, and :class:`CommandFrame`, any controller
  flown on the heading error;
* :mod:`~ionocraft.heading.metrics`: time to within 5 deg, overshoot, settled RMS error,
  held, largest angle, crashes;
* :mod:`~ionocraft.heading.fastest`: the fastest turn inside a window, from the yaw limit.
"""

from ionocraft.heading.commands import KINDS, HeadingCommand
from ionocraft.heading.controller import CommandFrame, HeadingController
from ionocraft.heading.fastest import TURNS_DEG, TurnController, fastest_turn
from ionocraft.heading.metrics import (
    METRICS,
    SETTLE_S,
    TOLERANCE_DEG,
    flight_metrics,
    heading_error_deg,
    summarise,
)

__all__ = ["KINDS", "METRICS", "SETTLE_S", "TOLERANCE_DEG", "TURNS_DEG", "CommandFrame",
           "HeadingCommand",
           "HeadingController", "TurnController", "fastest_turn", "flight_metrics",
           "heading_error_deg", "summarise"]
