"""The in-silico control of the study (IS): a paddle moved uniformly at random."""
from __future__ import annotations

from typing import Dict, Optional

from agent_node.agents.base import ACTIONS, Agent
from agent_node.decoding import Observation
from pong_game_node.game import Action


class RandomAgent(Agent):
    name = "random"

    def act(self, observation: Optional[Observation]) -> Action:
        return ACTIONS[int(self.rng.integers(len(ACTIONS)))]

    def diagnostics(self) -> Dict[str, float]:
        return {"p_up": 1 / 3, "p_down": 1 / 3, "p_stay": 1 / 3}
