"""Figures from an episode table: rally length over the session and the agent's diagnostics (PNG).

Read at a glance: every rally is a stem with its hit count on top, aces (0-hit rallies) are red crosses on the
zero line, dashed lines mark minutes 5 and 20 (the paper's windows 0-5 and 5-20), hit axes have whole-number
ticks, legends sit below the axes (never over the data) and the title names the session (`session_title`).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, NamedTuple, Optional, Sequence, Tuple

from pong_game_node.game import Episode
from agent_node.agents.maths import nte
from recorder.metrics import start_minutes

WINDOW_MARKS = (5.0, 20.0)  # the ends of the paper's windows 0-5 and 5-20
SESSION_LOG_STEM = "session"  # `rig run` writes session.mcap: its figures take the plain names


class FigurePaths(NamedTuple):
    rally_length: Path
    agent_diagnostics: Path
    neural: Path
    culture_activity: Path  # a culture session's raster, bursts and rallies (recorder/culture_activity.py)
    culture_mapping: Path  # its input -> motor mapping at minute 0, at the end, and the change


def figure_paths(log: Path) -> FigurePaths:
    """Where the figures of a log go, beside it: rally_length.png, agent_diagnostics.png, neural.png,
    culture_activity.png and culture_mapping.png for a session folder's session.mcap (what `rig run` and
    `rig analyze` both write), <stem>_rally_length.png ... for any other log, so two logs of one folder never
    overwrite each other's figures."""
    log = Path(log)
    prefix = "" if log.stem == SESSION_LOG_STEM else f"{log.stem}_"
    return FigurePaths(*(log.with_name(f"{prefix}{name}.png") for name in FigurePaths._fields))


def session_title(config: Optional[Mapping[str, object]], *, via: str = "", mode: str = "", timing: str = "",
                  fallback: str = "") -> str:
    """'cfl (memory=3), seed 3, stimulus [in-process, lockstep; paper timing]' from a session's configuration
    (SessionConfig.to_dict() or a log's session metadata); `fallback` (e.g. the file name) when it has no agent."""
    config = config or {}
    extra = ", ".join(x for x in (via, mode, f"{timing} timing" if timing else "") if x)
    if not config.get("agent"):
        return " ".join(x for x in (fallback or "session", f"[{extra}]" if extra else "") if x)
    params = config.get("agent_params") or {}
    if isinstance(params, Mapping):
        params = ", ".join(f"{k}={v}" for k, v in sorted(params.items()))
    head = f"{config['agent']}" + (f" ({params})" if params else "")
    parts = [head]
    if config.get("seed") is not None:
        parts.append(f"seed {config['seed']}")
    if config.get("condition"):
        parts.append(str(config["condition"]))
    return ", ".join(parts) + (f" [{extra}]" if extra else "")


def _mark_windows(ax, minutes) -> None:
    """Dashed lines at minutes 5 and 20 (those within or near the data), labelled at the top of the axes."""
    from matplotlib.transforms import blended_transform_factory

    right = max(minutes) if len(minutes) else 0.0
    trans = blended_transform_factory(ax.transData, ax.transAxes)
    for m in WINDOW_MARKS:
        if m <= right + 0.5 or m == WINDOW_MARKS[0]:
            ax.axvline(m, color="grey", ls="--", lw=1, zorder=0)
            ax.text(m, 1.01, f"{m:g} min", transform=trans, color="grey", ha="center", va="bottom", fontsize=8)


def _legend_below(ax, ncol: int = 3) -> None:
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=ncol, fontsize=8, frameon=False)


def plot_rally_lengths(episodes: Sequence[Episode], path: str, title: str = "", timing: str = "simulated") -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.ticker import MaxNLocator

    minutes = np.array(start_minutes(episodes, timing))
    hits = np.array([e.hits for e in episodes], dtype=float)
    aces = hits == 0
    fig, ax = plt.subplots(figsize=(8, 4.0), dpi=110)
    ax.vlines(minutes[~aces], 0, hits[~aces], color="#4c72b0", lw=1.2)
    ax.plot(minutes[~aces], hits[~aces], "o", ms=4, color="#4c72b0",
            label=f"rally with hits ({int((~aces).sum())})")
    ax.plot(minutes[aces], hits[aces], "x", ms=6, mew=1.5, color="#c44e52", clip_on=False, zorder=3,
            label=f"ace, 0 hits ({int(aces.sum())})")
    if len(hits) >= 5:
        k = 5
        running = np.convolve(hits, np.ones(k) / k, mode="valid")
        ax.plot(minutes[k - 1:], running, color="#dd8452", lw=2, alpha=0.85, label=f"mean of the last {k} rallies")
    top = max(1.0, float(hits.max()) if len(hits) else 1.0)
    ax.set_ylim(-0.35, top * 1.08 + 0.2)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.axhline(0, color="k", lw=0.5, zorder=0)
    _mark_windows(ax, minutes)
    ax.set_xlabel(f"rally start (min, {timing} time)")
    ax.set_ylabel("rally length (hits)")
    ax.set_title(title or "Rally length over the session", pad=16, fontsize=10)
    _legend_below(ax)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def gamma_scale(gamma: Sequence[float]) -> str:
    """'log' (the paper's axis) when every Gamma is > 0, else 'linear': a log axis cannot show 0, and a symlog
    axis that does would still be called a log scale."""
    finite = [g for g in gamma if g == g]
    return "log" if finite and min(finite) > 0 else "linear"


def nte_range(values: Sequence[float]) -> Tuple[float, float]:
    """The NTE axis: from 0 when the curves fall below half their maximum, else zoomed to what they span.

    NTE is max-normalised, so its maximum is 1 by construction; what it says is how far below 1 it falls and
    when. A CFL agent's state-action entropy falls by ~1 % over a session (2672 -> 2645 nats): on a 0-1 axis
    that is a flat line at 1, zoomed it is the agent's learning curve. The axis ticks show the zoom."""
    finite = [v for v in values if v == v]
    low = min(finite) if finite else 0.0
    if low < 0.5:
        return -0.05, 1.1
    span = max(1.0 - low, 1e-3)
    return low - 0.1 * span, 1.0 + 0.15 * span


def plot_agent_diagnostics(diagnostics: Sequence[dict], episodes: Sequence[Episode], path: str,
                           title: str = "", timing: str = "simulated") -> Optional[str]:
    """The paper's explainability panels for one session: Gamma (log scale; linear where it reaches 0) and NTE of
    B, C and CL per rally (the axis zoomed where NTE stays near 1: nte_range).

    NTE = total entropy / its maximum over the session (the paper's max-normalisation). Panels whose series
    are all NaN (a parameter the agent does not have) are left out; returns None if nothing is left.
    """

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
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 3.8), dpi=110, squeeze=False)
    ax_iter = iter(axes[0])
    if has(gamma):
        ax = next(ax_iter)
        ax.plot(minutes, gamma, marker=".", color="#c44e52", label="Gamma")
        scale = gamma_scale(gamma)
        ax.set_yscale(scale)
        _mark_windows(ax, minutes)
        ax.set_xlabel(f"rally start (min, {timing} time)")
        ax.set_ylabel("Gamma (risk) at the rally's end")
        ax.set_title("CFL risk Gamma (log scale, as in the paper)" if scale == "log" else
                     "CFL risk Gamma (linear scale: it reaches 0,\nwhich a log axis cannot show)", pad=14, fontsize=9)
    if te:
        ax = next(ax_iter)
        curves = {k: nte(values) for k, values in te.items()}
        for k, curve in curves.items():
            low = min((v for v in curve if v == v), default=math.nan)
            ax.plot(minutes, curve, marker=".", label=f"NTE({k.upper()}), lowest {low:.3g}")
        bottom, top = nte_range([v for curve in curves.values() for v in curve])
        ax.set_ylim(bottom, top)
        _mark_windows(ax, minutes)
        ax.set_xlabel(f"rally start (min, {timing} time)")
        ax.set_ylabel("normalised total entropy" + (" (axis from 0)" if bottom < 0 else " (axis zoomed)"))
        ax.set_title("NTE = TE / max over the session", pad=14, fontsize=9)
        _legend_below(ax)
    fig.suptitle(title or "Agent diagnostics", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
