"""Game metrics of the rig from a per-rally episode table: pure functions, no file formats.

Per window of session time: average rally length (hits per rally), % aces (rallies with 0 hits), % long
rallies (>= 3 hits). Windows are minutes 0-5 and 5-20 by default, and a rally belongs to the window its
START falls in.

Timing (which clock places a rally in a window):
    simulated  the rally's simulated start time (default; what the rig would log)
    paper      the paper's time-stamping of a 70-episode session onto 20 minutes: episode i (0-based) of N is
               stamped i * 20 / N minutes, so with N = 70, episodes 0-17 fall in 0-5 and 18-69 in 5-20
Aggregation:
    per-rally       mean over the rallies of the window (default)
    per-minute-mean the paper's: mean per minute of session time, then the mean of those minute means
                    (a minute with no rally starting in it is skipped); labelled as such wherever it is used
"""
from __future__ import annotations

import math
from typing import Dict, List, Sequence, Tuple

from pong_game_node.game import Episode

WINDOWS: Tuple[Tuple[float, float], ...] = ((0.0, 5.0), (5.0, 20.0))
TIMINGS = ("simulated", "paper")
AGGREGATIONS = ("per-rally", "per-minute-mean")
PAPER_SESSION_MIN = 20.0


def start_minutes(episodes: Sequence[Episode], timing: str = "simulated") -> List[float]:
    if timing == "simulated":
        return [e.start_s / 60.0 for e in episodes]
    if timing == "paper":
        n = len(episodes)
        return [i * PAPER_SESSION_MIN / n for i in range(n)]
    raise ValueError(f"timing must be one of {TIMINGS}, got {timing!r}")


def rally_scores(hits: Sequence[int]) -> Dict[str, float]:
    n = len(hits)
    if n == 0:
        return {"rallies": 0, "average_rally_length": math.nan, "percent_aces": math.nan,
                "percent_long_rallies": math.nan}
    return {"rallies": n, "average_rally_length": sum(hits) / n,
            "percent_aces": 100.0 * sum(h == 0 for h in hits) / n,
            "percent_long_rallies": 100.0 * sum(h >= 3 for h in hits) / n}


def window_metrics(episodes: Sequence[Episode], timing: str = "simulated", aggregation: str = "per-rally",
                   windows: Sequence[Tuple[float, float]] = WINDOWS) -> Dict[str, Dict[str, float]]:
    if aggregation not in AGGREGATIONS:
        raise ValueError(f"aggregation must be one of {AGGREGATIONS}, got {aggregation!r}")
    minutes = start_minutes(episodes, timing)
    out = {}
    for lo, hi in windows:
        inside = [(m, e.hits) for m, e in zip(minutes, episodes) if lo <= m < hi]
        if aggregation == "per-rally":
            scores = rally_scores([h for _, h in inside])
        else:
            by_minute: Dict[int, List[int]] = {}
            for m, h in inside:
                by_minute.setdefault(int(math.floor(m)), []).append(h)
            per_minute = [rally_scores(v) for _, v in sorted(by_minute.items())]
            keys = ("average_rally_length", "percent_aces", "percent_long_rallies")
            scores = {"rallies": len(inside), **{
                k: (sum(s[k] for s in per_minute) / len(per_minute) if per_minute else math.nan) for k in keys}}
        out[f"{lo:g}-{hi:g}"] = scores
    return out


def session_metrics(episodes: Sequence[Episode], timing: str = "simulated",
                    aggregation: str = "per-rally") -> dict:
    minutes = start_minutes(episodes, timing)
    return {
        "timing": timing,
        "aggregation": aggregation,
        "episodes": len(episodes),
        "total_hits": sum(e.hits for e in episodes),
        "session_minutes": episodes[-1].end_s / 60.0 if episodes else 0.0,
        "rallies_after_20_min": sum(m >= PAPER_SESSION_MIN for m in minutes),
        "overall": rally_scores([e.hits for e in episodes]),
        "windows": window_metrics(episodes, timing, aggregation),
    }
