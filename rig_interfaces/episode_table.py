"""The per-rally episode table as CSV: what the game node, the in-process loop and the analysis of a log all
write, and what the tests compare (one row per rally; times in simulated seconds)."""
from __future__ import annotations

import csv
from typing import Iterable, List

from pong_game_node.game import Episode

EPISODE_COLUMNS = ("episode", "start_s", "end_s", "start_tick", "end_tick", "hits", "ace", "long")


def write_episodes_csv(path: str, episodes: Iterable[Episode]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(EPISODE_COLUMNS)
        for e in episodes:
            w.writerow([e.episode, f"{e.start_s:.3f}", f"{e.end_s:.3f}", e.start_tick, e.end_tick, e.hits,
                        int(e.ace), int(e.long)])


def read_episodes_csv(path: str) -> List[Episode]:
    with open(path, newline="") as f:
        return [Episode(int(r["episode"]), int(r["start_tick"]), int(r["end_tick"]), float(r["start_s"]),
                        float(r["end_s"]), int(r["hits"])) for r in csv.DictReader(f)]


def episode_keys(episodes: Iterable[Episode]):
    """What two tables must agree on to be the same session (times follow from the ticks)."""
    return [(e.episode, e.start_tick, e.end_tick, e.hits) for e in episodes]
