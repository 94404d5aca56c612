"""The agent's per-frame rule, once: what the agent node and the in-process loop both do with a frame.

    any frame over the safety envelope            -> refused (RefusedFrame): never decoded, learnt from or answered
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
from stim_encoder.encoding import Frame, SafetyEnvelope


class RefusedFrame(ValueError):
    """A frame outside the safety envelope: whoever sent it, it is not delivered."""


class AgentPlayer:
    """An agent behind the rig's stimulation: checks each frame against the safety envelope (wherever
    stimulation is delivered, it is checked: the encoder's own output already was), decodes it, learns from
    feedback, answers sensory frames."""

    def __init__(self, agent: Agent, envelope: SafetyEnvelope = SafetyEnvelope()) -> None:
        self.agent = agent
        self.envelope = envelope
        self.gate = FeedbackGate()

    def on_frame(self, frame: Frame, checked_by: Optional[SafetyEnvelope] = None) -> Optional[Action]:
        """The action that answers this frame, or None for feedback. Raises RefusedFrame for a frame over the
        envelope and DecodeError for one no encoder of this rig could have produced (the caller counts both).

        `checked_by`: the envelope that ALREADY checked this very frame object, given only by a caller that
        holds it straight from the encoder that checked it (the in-process loop: encoder.encode() returns
        only frames inside encoder.envelope). If that envelope equals this player's, the frame is not
        scanned again. Everyone else (the agent node: a frame off a topic, whoever published it) passes
        nothing and every frame is checked in full."""
        if checked_by is None or not (checked_by is self.envelope or checked_by == self.envelope):
            reason = self.envelope.violation(frame)
            if reason is not None:
                raise RefusedFrame(reason)
        decoded = decode(frame)
        outcome = self.gate.outcome(decoded)
        if outcome is not None:
            self.agent.learn(outcome)
        if decoded.outcome is not None:
            return None
        return self.agent.act(decoded.observation)
