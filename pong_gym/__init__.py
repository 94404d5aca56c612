"""The DishBrain Pong rig as a Gymnasium environment (docs/gym.md).

Importing the package registers `DishBrainPong-v0`, so both of these work:

    import gymnasium, pong_gym
    env = gymnasium.make("DishBrainPong-v0")
    env = gymnasium.make("pong_gym:DishBrainPong-v0")    # imports pong_gym itself

pyproject.toml also names `register_envs` under the `gymnasium.envs` entry-point group, the plugin hook of
Gymnasium 0.26-0.29; Gymnasium 1.x no longer reads that group, hence the registration on import.
"""
from __future__ import annotations

import gymnasium

from pong_gym.env import DishBrainPongEnv

ENV_ID = "DishBrainPong-v0"


def register_envs() -> None:
    """Register DishBrainPong-v0 (once: a second call, e.g. from the entry point, changes nothing)."""
    if ENV_ID not in gymnasium.registry:
        # No max_episode_steps: a session ends on its own length or on its cap (terminated / truncated).
        gymnasium.register(id=ENV_ID, entry_point="pong_gym.env:DishBrainPongEnv")


register_envs()

__all__ = ["DishBrainPongEnv", "ENV_ID", "register_envs"]
