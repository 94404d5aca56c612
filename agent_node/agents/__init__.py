"""Agents by name. Adding an agent = one module with an Agent subclass + one line in AGENTS."""
from __future__ import annotations

from typing import Callable, Dict

from agent_node.agents.base import Agent
from agent_node.agents.random_agent import RandomAgent

AGENTS: Dict[str, Callable[..., Agent]] = {
    "random": RandomAgent,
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
