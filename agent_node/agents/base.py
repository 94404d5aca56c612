"""The agent interface: what every decision-maker in the rig implements.

An agent sees what a culture on the rig sees: one decoded observation per RALLY tick (or None when the frame
carried no sensory input, as in the rest condition), and the outcome of a rally only through feedback
stimulation ('hit' after predictable, 'miss' after unpredictable stimulation). The loop is

    reset(rng) once per session, then per tick:  learn(outcome) for each feedback frame,
                                                 act(observation) -> Action for each sensory / empty frame,
                                                 diagnostics() after each act.
"""
from __future__ import annotations

import abc
from typing import Dict, Optional

import numpy as np

from agent_node.decoding import Observation
from pong_game_node.game import Action

ACTIONS = (Action.UP, Action.DOWN, Action.STAY)


class Agent(abc.ABC):
    """Base class. Subclasses set `name` and implement act / learn; all randomness comes from reset's rng."""

    name: str = "agent"

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def reset(self, rng: np.random.Generator) -> None:
        """Start a session. The rng is the agent's own stream, derived from the session seed."""
        self.rng = rng

    @abc.abstractmethod
    def act(self, observation: Optional[Observation]) -> Action:
        """Choose the paddle command for this tick."""

    def learn(self, outcome: str) -> None:
        """Learn from a rally outcome signalled by feedback stimulation: 'hit' or 'miss'."""

    def diagnostics(self) -> Dict[str, float]:
        """Numbers worth logging after each act: at least p_up, p_down, p_stay. Keys must not change per step."""
        return {}
