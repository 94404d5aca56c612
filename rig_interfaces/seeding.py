"""Every random stream of a session, derived from its seed (numpy SeedSequence spawning).

The game (serves), the encoder (miss-feedback electrodes) and the agent (action sampling) each own one
stream, so changing the agent never changes the serves, and a node process can rebuild its own stream from
the seed alone.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np


class SessionStreams(NamedTuple):
    game: np.random.Generator
    encoder: np.random.Generator
    agent: np.random.Generator


def session_streams(seed: int) -> SessionStreams:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    game, encoder, agent = np.random.SeedSequence(int(seed)).spawn(3)
    return SessionStreams(*(np.random.default_rng(s) for s in (game, encoder, agent)))
