"""Controllers that fly a heading command: a planner whose heading reward follows psi*(t),
and any controller flown in the command's frame.

:class:`HeadingController` wraps a planner whose reward is a
:class:`~ionocraft.rewards.HeadingReward` (``heading@DEG``). Before the plan of control step
k (time t_k = k dt, k counted from the flight's ``reset``) it sets the reward's target to the
command one step ahead,

    psi*_plan = psi*(t_k + dt)                                                       (rad)

(the first state the plan's reward scores; its rate d psi* / dt goes with it, for planners
that feed it forward), held over the horizon: over the 5-10 step
horizons the planners use (50-100 ms), a ramp at the window's yaw limit moves psi* by
1-3 deg, inside the 5 deg tolerance the metrics use. All robots of a flight share the command
and the clock (the rollout engine steps them together), so one target serves every plan.

:class:`CommandFrame` flies any controller in the command's frame: it hands on the states
with the yaw replaced by the error to the command one step ahead,

    psi_frame = wrap(psi - psi*(t_k + dt))                                           (rad)

(the attitude dynamics do not depend on psi, so a law of the state that holds psi = 0 in this
frame follows psi* in the world). A learned student that sees psi_frame
(:mod:`ionocraft.distill.student`, ``heading_input``) is taught by a teacher that holds 0 in
the same frame: a law of the heading error alone, whatever the command.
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
        self.planner.reward.target_rate_rad_s = float(np.radians(self.command.rate_deg_s(
            (self.step_count + 1) * self.control_dt_s)))
        self.step_count += 1
        return np.asarray(self.planner.plan(states, index), dtype=float)

    def choices(self) -> NDArray[np.int64] | None:
        return getattr(self.planner, "last_choice", None)

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        record = getattr(self.planner, "flight_record", None)
        return dict(record()) if callable(record) else {}


class CommandFrame:
    """Flies ``ctrl`` (the rollout's Policy protocol) in the frame of ``command`` (module
    docstring); ``name``, ``choices``, ``flight_record`` and ``applied`` pass through."""

    def __init__(self, ctrl: Any, command: HeadingCommand | str, control_dt_s: float) -> None:
        if not control_dt_s > 0:
            raise ValueError(f"control_dt_s must be > 0, got {control_dt_s!r}")
        self.ctrl = ctrl
        self.command = HeadingCommand.parse(command)
        self.control_dt_s = float(control_dt_s)
        self.name = getattr(ctrl, "name", "controller")
        self.step_count = 0

    def reset(self, index: NDArray[np.int64] | None = None) -> None:
        self.ctrl.reset(index)
        self.step_count = 0

    def act(self, states: NDArray[np.float64], index: NDArray[np.int64]) -> (
        NDArray[np.float64]
    ):
        from ionocraft.params import PSI
        from ionocraft.rewards import wrap_angle

        x = np.array(states, dtype=float, copy=True)
        target = float(self.command.at((self.step_count + 1) * self.control_dt_s))
        x[:, PSI] = wrap_angle(x[:, PSI] - target)
        self.step_count += 1
        return np.asarray(self.ctrl.act(x, index), dtype=float)

    def choices(self) -> NDArray[np.int64] | None:
        choices = getattr(self.ctrl, "choices", None)
        return choices() if callable(choices) else None

    def flight_record(self) -> dict[str, NDArray[np.float64]]:
        record = getattr(self.ctrl, "flight_record", None)
        return dict(record()) if callable(record) else {}

    def applied(self, forces: Any, index: Any) -> None:
        hook = getattr(self.ctrl, "applied", None)
        if callable(hook):
            hook(forces, index)


__all__ = ["CommandFrame", "HeadingController"]
