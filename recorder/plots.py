"""Figures from an episode table: rally length over the session (PNG)."""
from __future__ import annotations

from typing import Optional, Sequence

from pong_game_node.game import Episode
from agent_node.agents.model import nte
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


def plot_agent_diagnostics(diagnostics: Sequence[dict], episodes: Sequence[Episode], path: str,
                           title: str = "", timing: str = "simulated") -> Optional[str]:
    """The paper's explainability panels for one session: Gamma (log scale) and NTE of B, C and CL per rally.

    NTE = total entropy / its maximum over the session (the paper's max-normalisation). Panels whose series
    are all NaN (a parameter the agent does not have) are left out; returns None if nothing is left.
    """
    import math

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    minutes = start_minutes(episodes, timing)[:len(diagnostics)]

    def series(key):
        return [float(d.get(key, math.nan)) for d in diagnostics]

    def has(values):
        return any(v == v for v in values)

    gamma = series("gamma")
    te = {k: series(f"te_{k}") for k in ("b", "c", "cl")}
    te = {k: v for k, v in te.items() if has(v)}
    panels = (1 if has(gamma) else 0) + (1 if te else 0)
    if panels == 0:
        return None
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 3.4), dpi=110, squeeze=False)
    ax_iter = iter(axes[0])
    if has(gamma):
        ax = next(ax_iter)
        ax.plot(minutes, gamma, marker=".", color="#c44e52")
        # log scale as in the paper; symlog when Gamma reaches 0 (e.g. the clipped compatibility option)
        ax.set_yscale("log" if min(g for g in gamma if g == g) > 0 else "symlog", **(
            {} if min(g for g in gamma if g == g) > 0 else {"linthresh": 1e-3}))
        ax.set_xlabel(f"rally start (min, {timing} time)")
        ax.set_ylabel("Gamma (risk) at the rally's end")
        ax.set_title("CFL risk Gamma (log scale)")
    if te:
        ax = next(ax_iter)
        for k, values in te.items():
            ax.plot(minutes, nte(values), marker=".",
                    label=f"NTE({k.upper()})")
        ax.set_xlabel(f"rally start (min, {timing} time)")
        ax.set_ylabel("normalised total entropy")
        ax.set_title("NTE = TE / max over the session")
        ax.legend(fontsize=8)
    fig.suptitle(title or "Agent diagnostics")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
