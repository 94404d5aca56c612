"""Agents by name. Adding an agent = one module with an Agent subclass + one line in AGENTS."""
from __future__ import annotations

from typing import Callable, Dict

from agent_node.agents.aif import AifAgent
from agent_node.agents.base import Agent
from agent_node.agents.cfl import CflAgent
from agent_node.agents.dpefe import DpAgent
from agent_node.agents.random_agent import RandomAgent

AGENTS: Dict[str, Callable[..., Agent]] = {
    "random": RandomAgent,
    "aif": AifAgent,
    "dp": DpAgent,
    "cfl": CflAgent,
}


def make_agent(name: str, **params) -> Agent:
    """Build a registered agent; unknown names and parameters get a clear error."""
    try:
        factory = AGENTS[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; available: {', '.join(sorted(AGENTS))}") from None
    try:
        return factory(**params)
    except TypeError as exc:
        raise ValueError(f"bad parameters for agent {name!r}: {exc}") from None


__all__ = ["AGENTS", "Agent", "make_agent"]
