"""ifig_bench: do RL results hold when you change the physics engine?

Importing the package registers ``ifig_bench/PuckArrangement-v0`` with gymnasium; no physics
engine is imported until an env (and so a backend) is built.
"""

import gymnasium as gym

from ifig_bench.env import ENV_ID
from tasks.spec import MAX_EPISODE_STEPS

__version__ = "0.1.0"

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="ifig_bench.env:PuckArrangementEnv", max_episode_steps=MAX_EPISODE_STEPS)

__all__ = ["ENV_ID", "__version__"]
