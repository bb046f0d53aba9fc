"""Distil a controller into an onboard policy (DAgger / behavioural cloning) and export it.

* :mod:`~ionocraft.distill.student`: the student network, its observation and action scale,
  its int8 variant and its file format.
"""

from ionocraft.distill.student import (
    ActionScale,
    PolicyFileError,
    StudentNet,
    StudentPolicy,
    observation_names,
    observe,
)

__all__ = ["ActionScale", "PolicyFileError", "StudentNet", "StudentPolicy",
           "observation_names", "observe"]
