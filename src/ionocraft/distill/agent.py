"""A student flying the Gymnasium env, and a student as an ``ionocraft mbrl`` reference.

In the env (``ionocraft/Ionocraft-v0`` or :class:`~ionocraft.env.IonocraftEnv`, force
actuation)::

    policy = StudentPolicy.load("dagger_2x32.policy.safetensors")
    env = gym.make("ionocraft/Ionocraft-v0", variation=True, max_episode_steps=1000)
    agent = StudentAgent(policy, env)
    obs, _ = env.reset(seed=0)
    agent.reset()
    while True:
        obs, reward, terminated, truncated, _ = env.step(agent(obs))
        if terminated or truncated:
            break

The agent takes the env's observation (the 12-state with the env's noise), keeps only what
the student sees (:func:`~ionocraft.distill.student.observe`) and returns the forces in the
env's action space: the normalised [-1, 1] of ``normalize_actions=True`` (the registered
env's default), or newtons (``IonocraftEnv(...)``'s default, or ``gym.make(...,
normalize_actions=False)``).

As a reference controller (``ionocraft mbrl --references student=PATH``, or
``reproduce``'s references): ``student=PATH`` flies the policy file at PATH on the run's
robots with their start states and noise (:func:`student_reference`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ionocraft.distill.controllers import StudentController
from ionocraft.distill.student import StudentPolicy


class StudentAgent:
    """``agent(obs) -> action`` for one env (module docstring); ``reset()`` at each
    episode start (clears the memory of applied actions)."""

    def __init__(self, policy: StudentPolicy, env: Any) -> None:
        base = env.unwrapped
        if getattr(base, "actuation", "force") != "force":
            raise ValueError(f"a student gives thruster forces; make the env with "
                             f"actuation='force' (it has {base.actuation!r})")
        check_robot(policy, base.params, (base._command_low, base._command_high), "the env")
        self.policy, self.env = policy, base
        self.ctrl = StudentController(policy, 1, base.params.hover_force_N)
        self._index = np.zeros(1, dtype=np.int64)

    def reset(self) -> None:
        self.ctrl.reset()

    def __call__(self, obs: Any) -> NDArray[Any]:
        x = np.asarray(obs, dtype=float).reshape(1, -1)
        forces = self.ctrl.act(x, self._index)[0]
        if not self.env.normalize_actions:
            return forces.astype(self.env.action_space.dtype)
        lo, hi = self.env._command_low, self.env._command_high
        return np.clip(2.0 * (forces - lo) / (hi - lo) - 1.0, -1.0, 1.0).astype(np.float32)


def reference_or_student(kind: str, config: Any, trial: int, batch: Any) -> Any:
    """:func:`ionocraft.mbrl.reference_controller`, and ``student=PATH`` a student."""
    from ionocraft.mbrl.references import is_student, reference_controller

    if is_student(kind):
        return student_reference(kind, config, len(batch))
    return reference_controller(kind, config, trial, batch)


def check_robot(policy: StudentPolicy, params: Any, force_range_N: Any, where: str) -> None:
    """Refuse a student that cannot fly here as it was trained: its control step must be
    ``where``'s and its forces inside ``where``'s range (else they would be clipped and its
    memory of applied actions would no longer hold what was applied). A student distilled on
    another preset (its provenance says which) flies with a warning: a transfer experiment."""
    import warnings

    lo, hi = (float(f) for f in force_range_N)
    if abs(policy.control_dt_s - params.control_dt_s) > 1e-12:
        raise ValueError(f"the student steps every {policy.control_dt_s:g} s, {where} every "
                         f"{params.control_dt_s:g} s")
    s = policy.scale
    if not (lo - 1e-12 <= s.low_N and s.high_N <= hi + 1e-12):
        raise ValueError(f"the student's force range ({s.low_N:g}, {s.high_N:g}) N is not "
                         f"inside {where}'s ({lo:g}, {hi:g}) N: its forces would be clipped")
    preset = policy.provenance.get("preset")
    if preset is not None and preset != params.name:
        warnings.warn(f"the student was distilled on preset {preset!r}; {where} flies "
                      f"{params.name!r}", UserWarning, stacklevel=3)


def student_reference(kind: str, config: Any, n_robots: int) -> StudentController:
    """The controller of reference ``student=PATH`` (the policy file is read and checked
    against the run's control step and the thrusters' range, :func:`check_robot`)."""
    from ionocraft.mbrl.references import STUDENT_PREFIX

    path = Path(kind[len(STUDENT_PREFIX):])
    policy = StudentPolicy.load(path)
    check_robot(policy, config.params, (0.0, config.params.max_force_N),
                f"the run ({config.preset})")
    ctrl = StudentController(policy, n_robots, config.params.hover_force_N,
                             name=f"student:{path.name.removesuffix('.safetensors')}")
    heading = getattr(config, "heading", None)
    if policy.heading_input != (heading is not None):
        raise ValueError(f"{path}: a student {'with' if policy.heading_input else 'without'} "
                         f"the heading input flies {'heading' if policy.heading_input else 'yaw'}"
                         f" runs; this run {'flies ' + heading if heading else 'has no heading'}")
    if heading is None:
        return ctrl
    from ionocraft.heading.controller import CommandFrame

    return cast(StudentController, CommandFrame(ctrl, heading, config.params.control_dt_s))
