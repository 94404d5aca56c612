"""The agent's per-frame rule, once: what the agent node and the in-process loop both do with a frame.

    feedback frame (predictable / unpredictable)  -> agent.learn(outcome), no answer
                                                     (the pulses of one miss sequence are one miss: FeedbackGate)
    sensory or empty ('none') frame               -> agent.act(observation) -> the answer to send

Only RALLY ticks carry a sensory or empty frame, so only they are answered.
"""
from __future__ import annotations

from typing import Optional

from agent_node.agents import Agent
from agent_node.decoding import FeedbackGate, decode
from pong_game_node.game import Action
from stim_encoder.encoding import Frame


class AgentPlayer:
    """An agent behind the rig's stimulation: decodes each frame, learns from feedback, answers sensory frames."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self.gate = FeedbackGate()

    def on_frame(self, frame: Frame) -> Optional[Action]:
        """The action that answers this frame, or None for feedback. Raises DecodeError for a frame no encoder
        of this rig could have produced (the caller counts it)."""
        decoded = decode(frame)
        outcome = self.gate.outcome(decoded)
        if outcome is not None:
            self.agent.learn(outcome)
        if decoded.outcome is not None:
            return None
        return self.agent.act(decoded.observation)
