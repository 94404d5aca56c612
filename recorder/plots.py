"""Figures from an episode table: rally length over the session (PNG)."""
from __future__ import annotations

from typing import Sequence

from pong_game_node.game import Episode
from recorder.metrics import start_minutes


def plot_rally_lengths(episodes: Sequence[Episode], path: str, title: str = "", timing: str = "simulated") -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    minutes = np.array(start_minutes(episodes, timing))
    hits = np.array([e.hits for e in episodes], dtype=float)
    fig, ax = plt.subplots(figsize=(8, 3.6), dpi=110)
    ax.bar(minutes, hits, width=0.15, color="#4c72b0", label="hits in the rally")
    if len(hits) >= 5:
        k = 5
        running = np.convolve(hits, np.ones(k) / k, mode="valid")
        ax.plot(minutes[k - 1:], running, color="#dd8452", lw=2, label=f"mean of the last {k} rallies")
    ax.axvline(5.0, color="grey", ls="--", lw=1)
    ax.text(5.1, ax.get_ylim()[1] * 0.92, "5 min", color="grey")
    ax.set_xlabel(f"rally start (min, {timing} time)")
    ax.set_ylabel("rally length (hits)")
    ax.set_title(title or "Rally length over the session")
    ax.legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
