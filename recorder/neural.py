"""The neural side of a bridged session (/bridge/spikes, /bridge/stim) -> firing rates by region, and a figure
of them beside the game.

Each /bridge/spikes message holds one frame window's spike counts per CL channel (cl_bridge, docs/cl_bridge.md);
windows are one tick long (60 ms). A region's rate is its spikes / (its channels x the seconds covered), in
bins of `bin_s` simulated seconds.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Dict, List, Mapping, Sequence, Tuple

import numpy as np

from pong_game_node.game import Episode

MIN_COVER = 0.5  # a bin of spike times needs the record over this share of it to give a rate


@dataclass
class NeuralLog:
    """Spike counts per window (stamp ns of the window's tick -> 64 counts) and the pulses delivered."""

    window_s: float
    stamps_ns: List[int] = field(default_factory=list)
    counts: List[Tuple[int, ...]] = field(default_factory=list)
    pulses_delivered: int = 0
    charge_nc: float = 0.0  # total charge of the first phases delivered (each pulse is balanced)

    @property
    def windows(self) -> int:
        return len(self.stamps_ns)


def region_rates(log: NeuralLog, regions: Mapping[str, Sequence[int]], bin_s: float = 10.0
                 ) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
    """(bin centres in minutes, region -> rate in Hz per channel). Bins without windows give NaN."""
    if not log.windows:
        return np.zeros(0), {name: np.zeros(0) for name in regions}
    t_s = np.asarray(log.stamps_ns, dtype=float) / 1e9
    counts = np.asarray(log.counts, dtype=float)
    bins = np.floor(t_s / bin_s).astype(int)
    n_bins = bins.max() + 1
    windows_per_bin = np.bincount(bins, minlength=n_bins)
    seconds = windows_per_bin * log.window_s
    rates = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, channels in regions.items():
            spikes = np.bincount(bins, weights=counts[:, list(channels)].sum(axis=1), minlength=n_bins)
            rates[name] = np.where(seconds > 0, spikes / (len(channels) * seconds), np.nan)
    centres = (np.arange(n_bins) + 0.5) * bin_s / 60.0
    return centres, rates


def region_rates_from_times(times_s: np.ndarray, channels: np.ndarray, span_s: Tuple[float, float],
                            regions: Mapping[str, Sequence[int]], bin_s: float = 10.0
                            ) -> Tuple[np.ndarray, Dict[str, np.ndarray]]:
    """From spike times (the neural record: every spike, not only those of the windows the bridge read): (bin
    centres in minutes, region -> rate in Hz per channel), bins from 0 s over the part of [start, end) = span_s
    each covers; bins the record covers for less than half their length (its first and last, e.g. the 0.1 s past
    the last tick) give NaN: a rate over a sliver of time is noise."""
    start, end = max(0.0, float(span_s[0])), float(span_s[1])
    if end <= start:
        return np.zeros(0), {name: np.zeros(0) for name in regions}
    n_bins = int(np.ceil(end / bin_s))
    edges = np.arange(n_bins + 1) * bin_s
    seconds = np.clip(np.minimum(edges[1:], end) - np.maximum(edges[:-1], start), 0.0, None)
    times_s, channels = np.asarray(times_s, dtype=float), np.asarray(channels, dtype=np.int64)
    keep = (times_s >= start) & (times_s < end)
    bins = np.floor(times_s[keep] / bin_s).astype(int)
    rates = {}
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, region in regions.items():
            mine = np.isin(channels[keep], list(region))
            spikes = np.bincount(bins[mine], minlength=n_bins)[:n_bins].astype(float)
            rates[name] = np.where(seconds >= MIN_COVER * bin_s, spikes / (len(region) * seconds), np.nan)
    return (np.arange(n_bins) + 0.5) * bin_s / 60.0, rates


def plot_bridge_activity(log: NeuralLog, regions: Mapping[str, Sequence[int]], episodes: Sequence[Episode],
                         path: str, title: str = "", bin_s: float = 10.0, spikes=None) -> str:
    """Hits per rally (top) above the firing rate of each region (bottom), on one simulated-minute axis. With
    `spikes` = (times_s, channels, span_s) from the neural record the rates are the record's (every spike),
    else the bridge's counts per window read (/bridge/spikes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if spikes is not None:
        minutes, rates = region_rates_from_times(*spikes, regions, bin_s)
    else:
        minutes, rates = region_rates(log, regions, bin_s)
    fig, (game, neural) = plt.subplots(2, 1, figsize=(9, 5.5), sharex=True, gridspec_kw={"height_ratios": [1, 1.3]})
    ends = [e.end_s / 60.0 for e in episodes]
    hits = [e.hits for e in episodes]
    if episodes:
        game.vlines(ends, 0, hits, color="tab:blue", lw=1)
        game.plot(ends, hits, "o", color="tab:blue", ms=3)
    game.set_ylabel("hits per rally")
    game.set_title(title or "the game and the culture")
    for name, rate in rates.items():
        neural.plot(minutes, rate, "-", lw=1.2, label=name)
    source = "neural record: every spike" if spikes is not None else "spike counts of the windows read"
    neural.set_ylabel(f"firing rate (Hz per channel, {bin_s:g} s bins)\n{source}", fontsize=8)
    neural.set_xlabel("simulated minutes")
    neural.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=len(rates), fontsize=8, frameon=False)
    fig.text(0.99, 0.005, f"{log.pulses_delivered} pulses delivered, {log.charge_nc:.1f} nC", ha="right",
             fontsize=7, color="grey")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
