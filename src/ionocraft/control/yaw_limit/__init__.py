"""The yaw limit: the highest yaw rate the robot sustains inside an attitude window.

Thrust-only robot, forces F_1..F_4 (N) held for a control step, each in the preset's force
range; find the force schedule that, flown from rest for T = 10 s, maximises
|psi_end - psi_0| / T (rad/s) subject to |theta|, |phi| <= L at every sample. The derivation,
the method and the results are in ``docs/yaw_limit.md``. The package:

* :mod:`~ionocraft.control.yaw_limit.theory`: actuation limits, the small-angle ZOH problem,
  the scaling law rate* = C(gamma) L^(3/2) alpha^(1/2);
* :mod:`~ionocraft.control.yaw_limit.torch_rollout`: forces from normalised differentials,
  the differentiable float64 rollout;
* :mod:`~ionocraft.control.yaw_limit.shooting`: the periodic-orbit optimiser (SLSQP, multiple
  shooting, Newton polish);
* :mod:`~ionocraft.control.yaw_limit.search`: the period search and :func:`yaw_limit`;
* :mod:`~ionocraft.control.yaw_limit.startup`: the start-up from rest onto the orbit;
* :mod:`~ionocraft.control.yaw_limit.verify`: the verification and robustness flights
  (through :func:`ionocraft.rollout.rollout`, one noise stream per flight).
"""

from ionocraft.control.yaw_limit.search import (
    DEFAULT_WINDOWS_DEG,
    MIN_WINDOW_DEG,
    YawLimitResult,
    candidate_periods,
    yaw_limit,
    yaw_limit_rows,
)
from ionocraft.control.yaw_limit.theory import (
    COLLECTIVES,
    ENFORCE_MODES,
    FORCE_RANGES,
    Actuation,
    actuation_for,
    continuous_constant,
    predicted_rate,
    small_angle_optimum,
    small_angle_rate,
)
from ionocraft.control.yaw_limit.torch_rollout import (
    forces_from_differentials,
    project_differentials,
    rollout_torch,
)
from ionocraft.control.yaw_limit.verify import fly_schedule, loop_stats, robustness

__all__ = ["COLLECTIVES", "DEFAULT_WINDOWS_DEG", "ENFORCE_MODES", "FORCE_RANGES",
           "MIN_WINDOW_DEG", "Actuation", "YawLimitResult",
           "actuation_for", "candidate_periods", "continuous_constant", "fly_schedule",
           "forces_from_differentials", "loop_stats", "predicted_rate", "project_differentials",
           "robustness", "rollout_torch", "small_angle_optimum", "small_angle_rate",
           "yaw_limit", "yaw_limit_rows"]
