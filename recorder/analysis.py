"""One session's log -> episode table, metrics, the game's end-of-session statistics, agent diagnostics."""
from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional

from pong_game_node.game import Episode
from recorder.episodes import episodes_from_events, event_record, in_tick_order, stamp_ns
from recorder.mcap_io import file_is_complete, read_messages
from recorder.metrics import session_metrics
from rig_interfaces import contract as c


@dataclass
class SessionLog:
    path: str
    complete_file: bool
    episodes: List[Episode]
    counts: Dict[str, int]
    end_stats: Optional[Dict[str, float]]  # the game's 'end' event, None if the session did not finish
    config: Dict[str, object]
    diagnostics_per_episode: List[Dict[str, float]] = field(default_factory=list)

    def metrics(self, timing: str = "simulated", aggregation: str = "per-rally") -> dict:
        return session_metrics(self.episodes, timing, aggregation)


def read_session_log(path: str) -> SessionLog:
    """Single pass over the file; decodes events and diagnostics, counts everything."""
    from mcap.reader import make_reader

    counts: Dict[str, int] = {t: 0 for t in c.TOPIC_TYPES}
    events, end_stats = [], None
    diagnostics = []  # (stamp ns of the frame answered, values)
    for rec in read_messages(path):
        counts[rec.topic] = counts.get(rec.topic, 0) + 1
        if rec.topic == c.EVENT_TOPIC:
            events.append(event_record(rec.message))
            if events[-1][0] == c.EventName.END:
                end_stats = events[-1][1]
        elif rec.topic == c.DIAGNOSTICS_TOPIC:
            diagnostics.append((stamp_ns(rec.message), dict(zip(rec.message.name, rec.message.position))))
    complete = file_is_complete(path)
    config: Dict[str, object] = {}
    if complete:
        with open(path, "rb") as f:
            for meta in make_reader(f).iter_metadata():
                if meta.name == "session":
                    config = {k: _json_or_str(v) for k, v in meta.metadata.items()}
    episodes = episodes_from_events(in_tick_order(events))
    return SessionLog(path, complete, episodes, counts, end_stats, config,
                      diagnostics_at_episode_ends(diagnostics, episodes))


def diagnostics_at_episode_ends(diagnostics, episodes: List[Episode]) -> List[Dict[str, float]]:
    """The agent's diagnostics at the last act of each rally (what the in-process loop records too)."""
    diagnostics.sort(key=lambda d: d[0])
    stamps = [d[0] for d in diagnostics]
    out = []
    for e in episodes:
        i = bisect.bisect_right(stamps, round(e.end_s * 1e9)) - 1
        out.append(dict(diagnostics[i][1]) if i >= 0 else {})
    return out


def _json_or_str(v: str):
    try:
        return json.loads(v)
    except (TypeError, ValueError):
        return v


def format_metrics(metrics: dict) -> str:
    """A small fixed-width table of the window metrics."""
    lines = [f"{'window (min)':<14}{'rallies':>8}{'avg rally':>11}{'% aces':>9}{'% long':>9}"]
    for window, s in metrics["windows"].items():
        def f(x):
            return "    n/a" if isinstance(x, float) and math.isnan(x) else f"{x:7.2f}"
        lines.append(f"{window:<14}{s['rallies']:>8}{f(s['average_rally_length']):>11}"
                     f"{f(s['percent_aces']):>9}{f(s['percent_long_rallies']):>9}")
    return "\n".join(lines)
