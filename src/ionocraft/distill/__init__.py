"""Distil a controller into an onboard policy (DAgger / behavioural cloning) and export it.

* :mod:`~ionocraft.distill.student`: the student network, its observation and action scale,
  its int8 variant and its file format;
* :mod:`~ionocraft.distill.config`: :class:`DistillConfig`, what decides a distillation;
* :mod:`~ionocraft.distill.teachers`: teachers built from an MBRL configuration;
* :mod:`~ionocraft.distill.controllers`: the student as a controller, DAgger's mixture;
* :mod:`~ionocraft.distill.fit`: the student's supervised training;
* :mod:`~ionocraft.distill.dagger`: the loop, :func:`distill`;
* :mod:`~ionocraft.distill.export` (and :mod:`~ionocraft.distill.c_code`): ONNX, the C99
  function, their checks against torch and the C function's time per call.
"""

from ionocraft.distill.config import DistillConfig
from ionocraft.distill.controllers import ActionMemory, MixedController, StudentController
from ionocraft.distill.dagger import Distillation, distill, size_name, summary
from ionocraft.distill.fit import fit_student
from ionocraft.distill.student import (
    ActionScale,
    PolicyFileError,
    StudentNet,
    StudentPolicy,
    observation_names,
    observe,
)

__all__ = ["ActionMemory", "ActionScale", "DistillConfig", "Distillation", "MixedController",
           "PolicyFileError", "StudentController", "StudentNet", "StudentPolicy", "distill",
           "fit_student", "observation_names", "observe", "size_name", "summary"]
