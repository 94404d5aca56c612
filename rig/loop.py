"""The same cores as the node graph, wired directly in one process: fast sweeps and the graph's referee.

One tick, exactly as the graph does it: the encoder turns the state into frames; the agent learns from each
feedback frame and answers the sensory (or empty) frame of a RALLY tick; the game steps with that answer (in
WAIT nothing is asked and the paddle is frozen). The ROS graph must give the same episode table for the same
configuration and seed (tests/test_graph.py).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

from agent_node.agents import Agent, make_agent
from agent_node.decoding import FeedbackGate, decode
from pong_game_node.game import Action, Episode, Phase, PongGame, SessionLength
from rig.seeding import session_streams
from stim_encoder.encoding import SafetyEnvelope, StimEncoder, miss_wait_s


@dataclass(frozen=True)
class SessionConfig:
    seed: int = 0
    agent: str = "random"
    agent_params: Dict[str, float] = field(default_factory=dict)
    condition: str = "stimulus"
    episodes: Optional[int] = 70
    minutes: Optional[float] = None
    cap_minutes: float = 120.0  # a session stops here whatever happens (see SessionLength)
    tick_s: float = 0.06
    envelope: SafetyEnvelope = field(default_factory=SafetyEnvelope)

    @property
    def length(self) -> SessionLength:
        return SessionLength(self.episodes, self.minutes, self.cap_minutes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class SessionResult:
    config: SessionConfig
    episodes: List[Episode]
    ticks: int
    refused_frames: int
    diagnostics: List[Dict[str, float]]  # one row per episode: the agent's diagnostics at its last act
    actions: List[int]  # the agent's answer to every RALLY tick, in order (what /paddle/cmd carries)
    capped: bool = False  # ended on the cap_minutes safety stop, not on its protocol


def build_cores(cfg: SessionConfig, agent: Optional[Agent] = None):
    """Game, encoder and agent, reset from the session seed. `agent` replaces the configured one (e.g. a
    wrapper that instruments it); it is reset with the same agent stream."""
    game = PongGame(tick_s=cfg.tick_s, miss_wait_s=miss_wait_s(cfg.condition))
    encoder = StimEncoder(condition=cfg.condition, envelope=cfg.envelope, tick_s=cfg.tick_s)
    agent = agent if agent is not None else make_agent(cfg.agent, **cfg.agent_params)
    streams = session_streams(cfg.seed)
    game.reset(rng=streams.game)
    encoder.reset(rng=streams.encoder)
    agent.reset(streams.agent)
    return game, encoder, agent


def agent_answer(agent: Agent, gate: FeedbackGate, frames) -> Action:
    """What the agent node does with one tick's frames: learn from feedback, answer the sensory / empty frame.
    (Only RALLY ticks carry a sensory or empty frame, so only they are answered.)"""
    action = Action.STAY
    for frame in frames:
        decoded = decode(frame)
        outcome = gate.outcome(decoded)
        if outcome is not None:
            agent.learn(outcome)
        elif decoded.outcome is None:
            action = agent.act(decoded.observation)
    return action


def run_session(cfg: SessionConfig, on_episode: Optional[Callable[[int], None]] = None,
                agent: Optional[Agent] = None) -> SessionResult:
    game, encoder, agent = build_cores(cfg, agent)
    length = cfg.length
    per_episode: List[Dict[str, float]] = []
    last_diag: Dict[str, float] = {}
    actions: List[int] = []
    gate = FeedbackGate()
    state = game.state
    while True:
        action = agent_answer(agent, gate, encoder.encode(state))
        if state.phase == Phase.RALLY:
            last_diag = agent.diagnostics()
            actions.append(int(action))
        if length.over(game):
            break
        n_before = len(game.episodes)
        state = game.step(action)
        if len(game.episodes) > n_before:
            per_episode.append(dict(last_diag))
            if on_episode:
                on_episode(len(game.episodes))
    return SessionResult(cfg, list(game.episodes), game.state.tick, encoder.refused, per_episode, actions,
                         length.capped(game))
