"""The authors' session metrics as switches: which minute a rally is in, where minutes 0-5 end, how rallies
are averaged (rig_interfaces/profile.py: minute_clock, half_split, aggregation; docs/fidelity.md).

Defaults are the rig's (recorder.metrics): a rally is in the window its START falls in, on the simulated
clock (waits included), and a window's value is the mean over its rallies. The authors' code
(github.com/aswinpaul/pong_ai_2023 @ e276551, main/pong_trials/trial_clmethod.py:164-185 and
data_n_plot_cl/plotting.py:108-120):
  * minute_clock=rally-ticks: only rally steps count (their loop has no wait); a rally's minute is
    int(20 x the cumulative step count at its END / the session's total);
  * half_split=authors: sep = int(total / 4); the rallies before the LAST one whose end is <= sep are half 0
    and that rally is already half 1 (at least one rally in half 0; trial_dpefe.py:180-184 also covers "none");
  * aggregation=per-minute-mean: the mean of each (half, minute), then the mean of those minute means.
Pure: a list of (hits, start_tick, end_tick, start_s) in, numbers out.
"""
from __future__ import annotations

from typing import Mapping, Sequence, Tuple

import numpy as np

from rig_interfaces import profile

EARLY_MINUTES = 5.0


def session_windows(episodes: Sequence, switches: Mapping[str, str] = {}) -> Tuple[float, float]:
    """(minutes 0-5, minutes 5-20) hits per rally of one session's episodes (objects with hits, start_tick,
    end_tick, start_s), under the timing switches; NaN for an empty window."""
    if not episodes:
        return float("nan"), float("nan")
    hits = np.array([e.hits for e in episodes], dtype=float)
    steps = np.array([e.end_tick - e.start_tick for e in episodes], dtype=float)
    cumulative = np.cumsum(steps)
    total = cumulative[-1]
    if profile.value(switches, "minute_clock") == "rally-ticks":
        minute = (cumulative / total * 20.0).astype(int)
    else:
        minute = np.array([e.start_s for e in episodes]) / 60.0
    if profile.value(switches, "half_split") == "authors":
        ended = np.flatnonzero(cumulative <= int(total / 4))
        sep = int(ended[-1]) if ended.size else 0
        sep = 1 if sep == 0 else sep
        half = np.r_[np.zeros(sep), np.ones(len(episodes) - sep)]
    elif profile.value(switches, "minute_clock") == "rally-ticks":
        start_minute = np.r_[0.0, cumulative[:-1]] / total * 20.0
        half = (start_minute >= EARLY_MINUTES).astype(float)
    else:
        half = (minute >= EARLY_MINUTES).astype(float)
    per_minute = profile.value(switches, "aggregation") == "per-minute-mean"
    out = []
    for h in (0.0, 1.0):
        sel = half == h
        if not sel.any():
            out.append(float("nan"))
            continue
        if per_minute:
            bins = np.floor(minute[sel]).astype(int)
            out.append(float(np.mean([hits[sel][bins == b].mean() for b in np.unique(bins)])))
        else:
            out.append(float(hits[sel].mean()))
    return out[0], out[1]
