"""A planner flying a heading command: the target of its heading reward follows psi*(t).

:class:`HeadingController` wraps a planner whose reward is a
:class:`~ionocraft.rewards.HeadingReward` (``heading@DEG``). Before the plan of control step
k (time t_k = k dt, k counted from the flight's ``reset``) it sets the reward's target to the
command one step ahead,

    psi*_plan = psi*(t_k + dt)                                                       (rad)

(the first state the plan's reward scores), held over the horizon: over the 5-10 step
horizons the planners use (50-100 ms), a ramp at the window's yaw limit moves psi* by
1-3 deg, inside the 5 deg tolerance the metrics use. All robots of a flight share the command
and the clock (the rollout engine steps them together), so one target serves every plan.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from ionocraft.heading.commands import HeadingCommand
from ionocraft.rewards import HeadingReward


class HeadingController:
    """Flies ``command`` with ``planner`` (any planner of :mod:`ionocraft.planners` whose
    ``reward`` is a :class:`HeadingReward`), ``control_dt_s`` apart."""

    name = "mpc"
    """The name the MBRL records give planner controllers (a heading controller is one)."""

    def __init__(self, planner: Any, command: HeadingCommand | str,
                 control_dt_s: float) -> None:
        if not isinstance(getattr(planner, "reward", None), HeadingReward):
            raise ValueError("a heading controller needs a planner with the heading reward "
                             f"('heading@DEG'), got reward {getattr(planner, 'reward', None)!r}")
        if not control_dt_s > 0:
            raise ValueError(f"control_dt_s must be > 0, got {control_dt_s!r}")
        self.planner = planner
        self.command = HeadingCommand.parse(command)
        self.control_dt_s = float(control_dt_s)
        self.step_count = 0

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.planner.reset()
        self.step_count = 0

    def target_rad(self) -> float:
        """psi* (rad) the next plan aims at (see the module docstring)."""
        return float(self.command.at((self.step_count + 1) * self.control_dt_s))

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        self.planner.reward.target_rad = self.target_rad()
        self.step_count += 1
        return np.asarray(self.planner.plan(states, index), dtype=float)

    def choices(self) -> NDArray[np.int64] | None:
        return getattr(self.planner, "last_choice", None)

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        record = getattr(self.planner, "flight_record", None)
        return dict(record()) if callable(record) else {}


__all__ = ["HeadingController"]
