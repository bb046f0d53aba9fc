"""Gymnasium registration of the ionocraft envs, without importing the simulator.

``import ionocraft`` registers ``ionocraft/Ionocraft-v0`` and the goal-conditioned
``ionocraft/IonocraftHeading-v0`` through this module; the envs, the simulator and its Numba
kernels load only when an env is made.
"""

from __future__ import annotations

ENV_ID = "ionocraft/Ionocraft-v0"
HEADING_ENV_ID = "ionocraft/IonocraftHeading-v0"
"""The commanded-heading goal env, :class:`ionocraft.env.IonocraftHeadingEnv`."""
REGISTERED_MAX_EPISODE_STEPS = 1000
"""``max_episode_steps`` of the registration: 1000 control steps = 10 s at 100 Hz."""
REGISTERED_KWARGS: dict[str, object] = {
    "normalize_actions": True,
    "obs_dtype": "float32",
    "bounded_obs": True,
    "reward": "sliding_alive",
}
"""The RL defaults of ``ionocraft/Ionocraft-v0`` (Gymnasium's and SB3's conventions), the
registration's ``kwargs``: ``gym.make`` and ``gym.make_vec`` (every vectorization mode) pass
them to the env, and any keyword given there overrides them. Actions in Box(-1, 1, (4,),
float32) mapped onto the thrusters' range; float32 observations in a finite box
(:mod:`ionocraft.env.observation`, so ``observation_space.sample()`` works); the
``sliding_alive`` reward, whose crash costs (:func:`ionocraft.rewards.sliding_alive_reward`).
The classes ``IonocraftEnv(...)`` / ``IonocraftVectorEnv(...)`` keep their own defaults (SI
actions, float64 observations in an unbounded box, the paper's ``sliding`` reward), which the
MBRL pipeline and the committed results use; ``SI_KWARGS`` restores them under ``gym.make``."""
SI_KWARGS: dict[str, object] = {
    "normalize_actions": False,
    "obs_dtype": "float64",
    "bounded_obs": False,
    "reward": "sliding",
}
"""``gym.make(ENV_ID, **SI_KWARGS)``: the classes' defaults (thruster forces in N, float64
observations in Box(-max, max), the paper's ``sliding`` reward) under the registered id."""


def register() -> None:
    """Register ``ionocraft/Ionocraft-v0`` (single and vector entry points, with the RL
    defaults of :data:`REGISTERED_KWARGS`) and ``ionocraft/IonocraftHeading-v0`` (single)
    with Gymnasium.

    ``max_episode_steps=1000`` (10 s): ``gym.make`` wraps the env in ``TimeLimit``, which
    owns the episode length (``gym.make(ENV_ID, max_episode_steps=N)`` changes it, ``-1``
    removes it); ``gym.make_vec`` passes it to :class:`ionocraft.env.IonocraftVectorEnv`.
    """
    import gymnasium as gym

    if HEADING_ENV_ID not in gym.registry:
        gym.register(
            id=HEADING_ENV_ID,
            entry_point="ionocraft.env:make_registered_heading_env",
            max_episode_steps=REGISTERED_MAX_EPISODE_STEPS,
        )
    if ENV_ID in gym.registry:
        return
    gym.register(
        id=ENV_ID,
        entry_point="ionocraft.env:make_registered_env",
        vector_entry_point="ionocraft.env:IonocraftVectorEnv",
        max_episode_steps=REGISTERED_MAX_EPISODE_STEPS,
        kwargs=dict(REGISTERED_KWARGS),
    )
