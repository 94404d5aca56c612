"""The same cores as the node graph, wired directly in one process: fast sweeps and the graph's referee.

One tick, exactly as the graph does it: the encoder turns the state into frames; the agent player learns from
each feedback frame and answers the sensory (or empty) frame of a RALLY tick; the game steps with that answer
(in WAIT nothing is asked and the paddle is frozen). The cores are built by rig_interfaces.config, as each
node builds its own, so the ROS graph gives the same episode table for the same configuration and seed
(tests/test_graph.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

from agent_node.agents import Agent
from agent_node.player import AgentPlayer
from pong_game_node.game import Action, Episode, Phase
from rig_interfaces.config import CL_AGENT, SessionConfig, build_agent, build_encoder, build_game
from stim_encoder.encoding import Frame

__all__ = ["SessionConfig", "SessionResult", "run_session"]


@dataclass
class SessionResult:
    config: SessionConfig
    episodes: List[Episode]
    ticks: int
    refused_frames: int
    diagnostics: List[Dict[str, float]]  # one row per episode: the agent's diagnostics at its last act
    actions: List[int]  # the agent's answer to every RALLY tick, in order (what /paddle/cmd carries)
    capped: bool = False  # ended on the cap_minutes safety stop, not on its protocol
    total_hits: int = 0  # the game's counter: the table's hits plus those of a rally still open at the end
    player: object = None  # who played (an AgentPlayer, or the CulturePlayer with its culture): for analysis


def run_session(cfg: SessionConfig, on_episode: Optional[Callable[[int], None]] = None,
                agent: Optional[Agent] = None, on_frame: Optional[Callable[[Frame], None]] = None,
                record_culture: bool = False) -> SessionResult:
    """Play one session. `agent` replaces the configured one (e.g. a wrapper that instruments it); it is reset
    with the session's agent stream. `on_frame` sees every frame delivered, in order. `record_culture`: a culture
    session's player keeps the culture's spikes and mapping (`result.player.record`); it changes no outcome."""
    game, encoder = build_game(cfg), build_encoder(cfg)
    player = _player(cfg, agent, record_culture)
    length = cfg.length
    per_episode: List[Dict[str, float]] = []
    last_diag: Dict[str, float] = {}
    actions: List[int] = []
    state = game.state
    while True:
        action = Action.STAY
        for frame in encoder.encode(state):
            if on_frame:
                on_frame(frame)
            # encode() returns only frames inside encoder.envelope (= cfg.envelope, the player's): the player
            # need not scan them again (agent_node/player.py); the agent node checks every frame it receives
            answer = player.on_frame(frame, checked_by=encoder.envelope)
            if answer is not None:
                action = answer
        if state.phase == Phase.RALLY:
            last_diag = player.agent.diagnostics()
            actions.append(int(action))
        if length.over(game):
            break
        n_before = len(game.episodes)
        state = game.step(action)
        if len(game.episodes) > n_before:
            per_episode.append(dict(last_diag))
            if on_episode:
                on_episode(len(game.episodes))
    result = SessionResult(cfg, list(game.episodes), game.state.tick, encoder.refused, per_episode, actions,
                         length.capped(game), game.state.total_hits)
    result.player = player
    return result


def _player(cfg: SessionConfig, agent: Optional[Agent], record_culture: bool = False):
    """The rig's agent behind the AgentPlayer, or (agent cl on the culture source) the bridge on the culture."""
    if cfg.agent == CL_AGENT and agent is None:
        from rig.culture_player import CulturePlayer

        return CulturePlayer(cfg, record=record_culture)
    return AgentPlayer(build_agent(cfg, agent), cfg.envelope)
