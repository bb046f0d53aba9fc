"""ionocraft: simulator, nonholonomic analysis and model-based RL for the ionocraft robot.

Quick start::

    import gymnasium as gym
    import ionocraft  # registers "ionocraft/Ionocraft-v0"

    env = gym.make("ionocraft/Ionocraft-v0", preset="paper")
    obs, info = env.reset(seed=0)
"""

from ionocraft.dynamics import state_derivative
from ionocraft.env import ENV_ID, IonocraftEnv, IonocraftVectorEnv, register
from ionocraft.params import PAPER, PHYSICAL, PRESETS, IonocraftParams, get_preset
from ionocraft.robots import RobotBatch, initial_states
from ionocraft.sim import BatchSimulator, SimulationError

register()

__version__ = "0.1.0"
__all__ = [
    "ENV_ID", "PAPER", "PHYSICAL", "PRESETS", "BatchSimulator", "IonocraftEnv",
    "IonocraftParams", "IonocraftVectorEnv", "RobotBatch", "SimulationError", "get_preset",
    "initial_states", "register", "state_derivative",
]
