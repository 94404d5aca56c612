"""MCAP -> the per-rally episode table: the one analysis path (the in-process loop makes the same table)."""
from __future__ import annotations

import csv
from typing import Dict, List, Tuple

from pong_game_node.game import Episode
from recorder.mcap_io import read_messages
from rig import contract as c


class LogError(ValueError):
    """The log does not hold a consistent session."""


def events_from_mcap(path: str) -> List[Tuple[str, Dict[str, float], int]]:
    """(kind, counters, stamp_ns) of every /pong/event message, in tick order."""
    events = []
    for rec in read_messages(path, topics=[c.EVENT_TOPIC]):
        m = rec.message
        values = dict(zip(m.name, m.position))
        events.append((m.header.frame_id, values, m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec))
    order = {"serve": 0, "hit": 1, "miss": 2, "end": 3}
    events.sort(key=lambda e: (e[1].get("tick", 0), order.get(e[0], 9)))
    return events


def episodes_from_events(events) -> List[Episode]:
    """Rallies from serve / hit / miss events; times from the events' simulated-time stamps."""
    episodes: List[Episode] = []
    start_tick, start_ns, hits = None, 0, 0
    for kind, values, stamp_ns in events:
        tick = int(values["tick"])
        if kind == "serve":
            start_tick, start_ns, hits = tick, stamp_ns, 0
        elif kind == "hit":
            hits += 1
        elif kind == "miss":
            if start_tick is None:
                raise LogError(f"a miss at tick {tick} without a serve before it")
            if int(values["rally_hits"]) != hits:
                raise LogError(f"rally {int(values['rally'])}: {hits} hit events but the game counted "
                               f"{int(values['rally_hits'])}")
            episodes.append(Episode(len(episodes), start_tick, tick, start_ns / 1e9, stamp_ns / 1e9, hits))
            start_tick = None
    return episodes


def episodes_from_mcap(path: str) -> List[Episode]:
    return episodes_from_events(events_from_mcap(path))


def read_episodes_csv(path: str) -> List[Episode]:
    with open(path, newline="") as f:
        return [Episode(int(r["episode"]), int(r["start_tick"]), int(r["end_tick"]), float(r["start_s"]),
                        float(r["end_s"]), int(r["hits"])) for r in csv.DictReader(f)]
