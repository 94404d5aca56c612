"""What a culture did during a session: its spikes as a raster, its network bursts and their rate, and how its
input -> motor mapping changed; and the two figures of them beside the game (docs/culture.md, "What the
culture does, shown").

Spikes come as two arrays, times (s, on the session's clock) and units (a neuron or a channel index), through
one function, `activity_from_spikes`, whatever their source: the in-process culture's own record (spikes.npz,
`load_activity`) or the CL SDK's recording behind cl-sdk (a reader of it hands its spike times and channels to
`activity_from_spikes`).

Network bursts (`detect_network_bursts`) are found on the array's view, the recording channels, by a
population-rate threshold on the array-wide spike count (the array-wide spike detection rate of Wagenaar, Pine
& Potter 2006, BMC Neurosci 7:11), with a recruitment condition; `BurstCriterion` states every number.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Mapping, NamedTuple, Optional, Sequence

import numpy as np

NEURON, CHANNEL = "neuron", "channel"
SPIKES_FILE, MAPPING_FILE = "spikes.npz", "culture_mapping.json"  # in a session folder (rig/session.py)


@dataclass(frozen=True)
class CultureActivity:
    """Spikes of one session: times_s (session clock, sorted) and units; what a unit is ('neuron' or 'channel');
    channel_of[unit] = the recording channel of each unit (-1: recorded by none); n_excitatory: units below it
    are excitatory (neurons; for channels, every unit); duration_s: the span the record covers."""

    times_s: np.ndarray
    units: np.ndarray
    unit: str
    channel_of: np.ndarray
    n_excitatory: int
    duration_s: float

    @property
    def n_units(self) -> int:
        return int(self.channel_of.size)


def activity_from_spikes(times_s: Sequence[float], units: Sequence[int], unit: str = CHANNEL,
                         channel_of: Optional[Sequence[int]] = None, n_units: Optional[int] = None,
                         n_excitatory: Optional[int] = None, duration_s: Optional[float] = None) -> CultureActivity:
    """The one way in: spike times (s) and their units (channels 0-63 by default, or neurons with their
    `channel_of`). Sorted by time here; a spike with a negative, non-finite time or an unknown unit is an error."""
    times = np.asarray(times_s, dtype=float).ravel()
    ids = np.asarray(units).ravel()
    if times.shape != ids.shape:
        raise ValueError(f"spike times ({times.size}) and units ({ids.size}) differ in length")
    if ids.size and not np.issubdtype(ids.dtype, np.integer):
        raise ValueError("spike units must be integers")
    if unit not in (NEURON, CHANNEL):
        raise ValueError(f"a unit is a {NEURON} or a {CHANNEL}, got {unit!r}")
    if channel_of is None:
        count = int(n_units) if n_units is not None else (64 if unit == CHANNEL else int(ids.max(initial=-1)) + 1)
        channel_of = np.arange(count) if unit == CHANNEL else np.full(count, -1)
    channel_of = np.asarray(channel_of, dtype=np.int64)
    if times.size and (not np.all(np.isfinite(times)) or times.min() < 0):
        raise ValueError("spike times must be finite and >= 0")
    if ids.size and (ids.min() < 0 or ids.max() >= channel_of.size):
        raise ValueError(f"spike units must be in [0, {channel_of.size})")
    order = np.argsort(times, kind="stable")
    last = float(times.max()) if times.size else 0.0
    return CultureActivity(times[order], ids[order].astype(np.int64), unit, channel_of,
                           channel_of.size if n_excitatory is None else int(n_excitatory),
                           max(float(duration_s) if duration_s is not None else 0.0, last))


def load_activity(folder: Path, duration_s: Optional[float] = None) -> Optional[CultureActivity]:
    """The culture's spikes in a session folder: the in-process model's own (spikes.npz), else the CL device's
    neural record (a bridged session: recorder/neural_record.py, per channel), or None where there is neither."""
    path = Path(folder) / SPIKES_FILE
    if not path.is_file():
        return _activity_from_neural_record(folder, duration_s)
    with np.load(path, allow_pickle=False) as data:
        to_session = float(data["tick_s"]) / float(data["culture_window_s"])  # the culture's clock -> the game's
        return activity_from_spikes(data["times_ms"].astype(float) / 1000.0 * to_session, data["units"],
                                    str(data["unit"]), data["channel_of"], n_excitatory=int(data["n_excitatory"]),
                                    duration_s=duration_s)


def _activity_from_neural_record(folder: Path, duration_s: Optional[float]) -> Optional[CultureActivity]:
    from recorder.neural_record import NeuralRecordUnavailable, find_neural_record, read_spike_times

    found = find_neural_record(folder)
    if found is None:
        return None
    try:
        times_s, channels = read_spike_times(found)
    except NeuralRecordUnavailable:  # no h5py: `rig analyze` has said so once already, for the neural figure
        return None
    kept = times_s >= 0  # spikes the device recorded before the session's first frame are not the session's
    return activity_from_spikes(times_s[kept], channels[kept].astype(np.int64), CHANNEL, duration_s=duration_s)


def channel_spikes(activity: CultureActivity):
    """(times_s, channels) of the spikes a recording channel saw (the array's view)."""
    ch = activity.channel_of[activity.units]
    seen = ch >= 0
    return activity.times_s[seen], ch[seen]


# ------------------------------------------------------------------------------------------------ bursts
@dataclass(frozen=True)
class BurstCriterion:
    """A network burst: a run of `bin_s` bins in which the array-wide spike count is at least
    max(`min_spikes_per_bin`, `rate_factor` x the session's mean count per bin), runs closer than `merge_gap_s`
    joined into one, kept when it recruits at least `min_channels` distinct recording channels.

    The population-rate threshold follows the array-wide spike detection rate (ASDR) in which Wagenaar, Pine &
    Potter 2006 (BMC Neurosci 7:11) show network bursts as brief array-wide peaks; the numbers are choices for
    this rig's 59 recording channels (10 channels as in docs/culture.md's earlier ">= 10 electrodes" count)."""

    bin_s: float = 0.010
    rate_factor: float = 4.0
    min_spikes_per_bin: int = 5
    merge_gap_s: float = 0.020
    min_channels: int = 10


class Burst(NamedTuple):
    start_s: float
    end_s: float
    spikes: int
    channels: int


def population_counts(times_s: np.ndarray, duration_s: float, bin_s: float) -> np.ndarray:
    """Spikes per bin of `bin_s` over [0, duration_s) (the last, partial bin included)."""
    n_bins = max(1, int(math.ceil(duration_s / bin_s)))
    idx = np.minimum((np.asarray(times_s) / bin_s).astype(np.int64), n_bins - 1)
    return np.bincount(idx, minlength=n_bins)


def burst_threshold(counts: np.ndarray, criterion: BurstCriterion) -> float:
    """The array-wide count per bin a burst's bins must reach."""
    return max(float(criterion.min_spikes_per_bin), criterion.rate_factor * float(np.mean(counts)))


def detect_network_bursts(times_s: Sequence[float], channels: Sequence[int], duration_s: Optional[float] = None,
                          criterion: BurstCriterion = BurstCriterion()) -> List[Burst]:
    """The network bursts of an array's spikes (times in s, recording channel of each), by `criterion`."""
    times, ch = np.asarray(times_s, dtype=float), np.asarray(channels, dtype=np.int64)
    if times.size == 0:
        return []
    order = np.argsort(times, kind="stable")
    times, ch = times[order], ch[order]
    duration = max(float(duration_s or 0.0), float(times[-1]) + criterion.bin_s)
    counts = population_counts(times, duration, criterion.bin_s)
    above = np.flatnonzero(counts >= burst_threshold(counts, criterion))
    if above.size == 0:
        return []
    gap_bins = int(round(criterion.merge_gap_s / criterion.bin_s))
    breaks = np.flatnonzero(np.diff(above) > gap_bins + 1)
    firsts, lasts = np.r_[above[0], above[breaks + 1]], np.r_[above[breaks], above[-1]]
    bursts = []
    for first, last in zip(firsts, lasts):
        start, end = first * criterion.bin_s, (last + 1) * criterion.bin_s
        lo, hi = np.searchsorted(times, start, "left"), np.searchsorted(times, end, "left")
        recruited = np.unique(ch[lo:hi]).size
        if recruited >= criterion.min_channels:
            bursts.append(Burst(float(start), float(end), int(hi - lo), int(recruited)))
    return bursts


def bursts_per_minute(bursts: Sequence[Burst], duration_s: float) -> np.ndarray:
    """Bursts starting in each simulated minute (minute k: [60k, 60k + 60) s); a last partial minute is scaled
    to a rate per minute if it covers at least half a minute, else left out (its bursts too)."""
    whole, rest = divmod(max(float(duration_s), 0.0), 60.0)
    minutes = int(whole) + (1 if rest >= 30.0 else 0)
    if minutes == 0:
        return np.zeros(0)
    starts = np.array([b.start_s for b in bursts], dtype=float)
    index = (starts // 60).astype(np.int64)
    counts = np.bincount(index[index < minutes], minlength=minutes).astype(float)
    covered = np.minimum(60.0, duration_s - 60.0 * np.arange(minutes))
    return counts * 60.0 / covered


def burst_summary(activity: CultureActivity, criterion: BurstCriterion = BurstCriterion()) -> Dict[str, object]:
    """What `rig analyze` prints and --json gives: the bursts' count, rate per minute, share of spikes."""
    t, ch = channel_spikes(activity)
    bursts = detect_network_bursts(t, ch, activity.duration_s, criterion)
    per_minute = bursts_per_minute(bursts, activity.duration_s)
    in_bursts = sum(b.spikes for b in bursts)
    return {"criterion": criterion.__dict__, "bursts": len(bursts),
            "bursts_per_minute": [round(float(x), 3) for x in per_minute],
            "mean_bursts_per_minute": round(len(bursts) / max(activity.duration_s / 60.0, 1e-9), 3),
            "recorded_spikes": int(t.size), "percent_spikes_in_bursts": round(100.0 * in_bursts / max(t.size, 1), 2),
            "median_burst_ms": round(1000 * float(np.median([b.end_s - b.start_s for b in bursts])), 1)
            if bursts else None, "unit": activity.unit, "units": activity.n_units, "spikes": int(activity.times_s.size)}


# ------------------------------------------------------------------------------------------------ mapping
@dataclass(frozen=True)
class MappingRecord:
    """The culture's input -> motor mapping over a session: drive[k] (inputs x regions) at minutes[k]."""

    model: str
    inputs: List[str]
    regions: List[str]
    minutes: List[float]
    drive: np.ndarray  # (snapshots, inputs, regions)

    def change(self) -> np.ndarray:
        """The end's mapping minus minute 0's."""
        return self.drive[-1] - self.drive[0]


def load_mapping(folder: Path) -> Optional[MappingRecord]:
    """culture_mapping.json of a session folder, or None where there is none."""
    path = Path(folder) / MAPPING_FILE
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    drive = np.asarray(data["drive"], dtype=float)
    if drive.ndim != 3 or drive.shape[1:] != (len(data["inputs"]), len(data["regions"])) or not len(drive):
        raise ValueError(f"{path}: drive is not snapshots x inputs x regions")
    return MappingRecord(str(data.get("model", "")), list(data["inputs"]), list(data["regions"]),
                         [float(m) for m in data["minutes"]], drive)


def follow_index(inputs: Sequence[str], drive: np.ndarray) -> float:
    """How much the mapping is 'move toward the ball': the correlation over the sensory inputs s0..s7 between an
    input's height (its index) and how much more it drives 'up' than 'down' (NaN if either is constant)."""
    rows = [i for i, name in enumerate(inputs) if name.startswith("s")]
    height = np.array([int(inputs[i][1:]) for i in rows], dtype=float)
    bias = drive[rows, 0] - drive[rows, 1]
    if height.std() == 0 or bias.std() == 0:
        return math.nan
    return float(np.corrcoef(height, bias)[0, 1])


# ------------------------------------------------------------------------------------------------ figures
def unit_order(activity: CultureActivity, regions: Mapping[str, Sequence[int]]):
    """Raster rows: the units grouped by the region of their channel (in the order of `regions`), then the
    channels no region names, then units no channel records; returns (row of each unit, [(region, first row,
    last row)])."""
    row = np.empty(activity.n_units, dtype=np.int64)
    region_of = np.full(activity.n_units, len(regions) + 1)
    for k, channels in enumerate(regions.values()):
        region_of[np.isin(activity.channel_of, list(channels)) & (region_of > len(regions))] = k
    region_of[(activity.channel_of >= 0) & (region_of > len(regions))] = len(regions)
    order = np.lexsort((np.arange(activity.n_units), activity.channel_of, region_of))
    row[order] = np.arange(activity.n_units)
    names = list(regions) + ["other channels", "not recorded"]
    bands = []
    for k, name in enumerate(names):
        rows = row[region_of == k]
        if rows.size:
            bands.append((name, int(rows.min()), int(rows.max())))
    return row, bands


def plot_culture_activity(activity: CultureActivity, episodes, path: str, regions: Mapping[str, Sequence[int]],
                          title: str = "", criterion: BurstCriterion = BurstCriterion(),
                          rate_bin_s: float = 1.0, zoom_s: float = 20.0) -> str:
    """On one simulated-minute axis: the raster (units grouped by region), the array-wide rate with the burst
    threshold and every network burst marked, bursts per minute, and the rallies (hits at each rally's start);
    below, the raster of the first and of the last `zoom_s` seconds, where single bursts and responses show."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    from recorder.metrics import start_minutes

    t, ch = channel_spikes(activity)
    bursts = detect_network_bursts(t, ch, activity.duration_s, criterion)
    duration_min = activity.duration_s / 60.0
    fig = plt.figure(figsize=(12, 12), dpi=110)
    grid = fig.add_gridspec(6, 2, height_ratios=[3, 1.4, 0.9, 1.2, 0.55, 2.2], hspace=0.12, wspace=0.08,
                            left=0.08, right=0.76, top=0.96, bottom=0.05)  # the right: labels, legends
    raster = fig.add_subplot(grid[0, :])
    rate, per_min, game = (fig.add_subplot(grid[k, :], sharex=raster) for k in (1, 2, 3))
    for ax in (raster, rate, per_min):
        ax.tick_params(labelbottom=False)
    row, bands = unit_order(activity, regions)
    raster.plot(activity.times_s / 60.0, row[activity.units], ",", color="k", rasterized=True)
    for k, (name, lo, hi) in enumerate(bands):
        raster.axhspan(lo - 0.5, hi + 0.5, color=f"C{k}", alpha=0.12, lw=0)
        raster.text(1.005, (lo + hi) / 2, name, transform=raster.get_yaxis_transform(), fontsize=7, va="center",
                    color=f"C{k}")
    raster.set_ylim(-0.5, activity.n_units - 0.5)
    raster.set_ylabel(f"{activity.unit} (by region)")
    raster.set_title(title or "the culture and the game", fontsize=10)
    # array-wide rate in rate_bin_s bins, and where the detector's threshold (set on its own bins) lies
    counts = population_counts(t, activity.duration_s, criterion.bin_s)
    threshold_hz = burst_threshold(counts, criterion) / criterion.bin_s
    coarse = population_counts(t, activity.duration_s, rate_bin_s) / rate_bin_s
    fine_peak = np.maximum.reduceat(counts, np.arange(0, counts.size, max(1, int(rate_bin_s / criterion.bin_s))))
    x = (np.arange(coarse.size) + 0.5) * rate_bin_s / 60.0
    rate.plot(x[:fine_peak.size], fine_peak / criterion.bin_s, lw=0.5, color="#999999",
              label=f"highest {criterion.bin_s * 1000:g} ms bin of each {rate_bin_s:g} s (what the threshold sees)")
    rate.plot(x, coarse, lw=0.8, color="#4c72b0", label=f"mean over {rate_bin_s:g} s")
    rate.axhline(threshold_hz, color="#c44e52", ls="--", lw=0.8, label=f"burst threshold {threshold_hz:.0f} Hz")
    if bursts:
        rate.plot([b.start_s / 60.0 for b in bursts], np.full(len(bursts), threshold_hz * 1.6), "v", ms=3,
                  color="#c44e52", label=f"network burst ({len(bursts)})")
    rate.set_yscale("symlog", linthresh=max(1.0, float(np.median(coarse)) if coarse.size else 1.0))
    rate.set_ylabel("spikes / s\n(recorded)")
    rate.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)  # beside: never over data
    per = bursts_per_minute(bursts, activity.duration_s)
    per_min.bar(np.arange(per.size) + 0.5, per, width=0.9, color="#c44e52", alpha=0.7)
    per_min.set_ylabel("bursts\nper minute")
    per_min.yaxis.set_major_locator(MaxNLocator(integer=True))
    minutes = np.array(start_minutes(episodes, "simulated")) if episodes else np.zeros(0)
    hits = np.array([e.hits for e in episodes], dtype=float)
    if hits.size:
        aces = hits == 0
        game.vlines(minutes[~aces], 0, hits[~aces], color="#4c72b0", lw=1.0)
        game.plot(minutes[~aces], hits[~aces], "o", ms=3, color="#4c72b0", label="rally (hits)")
        game.plot(minutes[aces], hits[aces], "x", ms=5, color="#c44e52", clip_on=False, label="ace")
        game.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=7, frameon=False)
    game.set_ylabel("rally length\n(hits)")
    game.yaxis.set_major_locator(MaxNLocator(integer=True))
    game.set_xlabel("simulated minutes (rallies at their start)")
    right = max(duration_min, float(minutes.max()) if minutes.size else 0.0)
    game.set_xlim(-0.01 * right, 1.01 * right)  # a rally at minute 0 stays visible
    for ax in (rate, per_min, game):
        for m in (5.0, 20.0):
            if m <= duration_min + 0.5:
                ax.axvline(m, color="grey", ls="--", lw=0.8, zorder=0)
    zoom_raster(fig, (grid[5, 0], grid[5, 1]), activity, row, bands, bursts, zoom_s)
    fig.text(0.01, 0.003, f"network burst: >= max({criterion.min_spikes_per_bin}, {criterion.rate_factor:g} x mean) "
             f"spikes per {criterion.bin_s * 1000:g} ms bin array-wide, gaps < {criterion.merge_gap_s * 1000:g} ms "
             f"joined, >= {criterion.min_channels} channels (docs/culture.md)", fontsize=7, color="grey")
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def zoom_raster(fig, cells, activity: CultureActivity, row: np.ndarray, bands, bursts: Sequence[Burst],
                zoom_s: float) -> None:
    """The raster of the session's first and last `zoom_s` seconds (seconds on the axis), bursts shaded."""
    from matplotlib.ticker import MaxNLocator

    end = activity.duration_s
    spans = ((0.0, min(zoom_s, end)), (max(0.0, end - zoom_s), end))
    for k, (cell, (lo, hi)) in enumerate(zip(cells, spans)):
        ax = fig.add_subplot(cell)
        a, z = np.searchsorted(activity.times_s, [lo, hi])
        ax.plot(activity.times_s[a:z], row[activity.units[a:z]], ".", ms=1.0, mew=0, color="k", rasterized=True)
        for b in bursts:
            if b.end_s >= lo and b.start_s <= hi:
                ax.axvspan(b.start_s, b.end_s, color="#c44e52", alpha=0.25, lw=0)
        for j, (_, first, last) in enumerate(bands):
            ax.axhspan(first - 0.5, last + 0.5, color=f"C{j}", alpha=0.12, lw=0)
        ax.set_xlim(lo, hi)
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.set_ylim(-0.5, activity.n_units - 0.5)
        ax.set_xlabel("simulated seconds")
        ax.set_title(f"{'first' if k == 0 else 'last'} {hi - lo:.0f} s (network bursts shaded)", fontsize=8)
        if k:
            ax.tick_params(labelleft=False)
        else:
            ax.set_ylabel(f"{activity.unit} (by region)")


def plot_mapping_change(mapping: MappingRecord, path: str, title: str = "") -> str:
    """Heatmaps of the input -> motor mapping at minute 0, at the end, and their difference (inputs across,
    motor regions down), each cell labelled, with the 'follow the ball' index of each; below, over every snapshot,
    that index and the summed drive of the sensory and of the proprioceptive inputs (% of minute 0's)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, last, change = mapping.drive[0], mapping.drive[-1], mapping.change()
    fig, axes = plt.subplots(4, 1, figsize=(10, 8.4), dpi=110, gridspec_kw={"height_ratios": [1, 1, 1, 1.1]})
    top = float(max(np.abs(first).max(), np.abs(last).max(), 1e-9))
    spread = float(max(np.abs(change).max(), 1e-9))
    panels = ((first, f"minute {mapping.minutes[0]:g}", "viridis", 0.0, top),
              (last, f"minute {mapping.minutes[-1]:.3g} (end)", "viridis", 0.0, top),
              (change, "end - minute 0", "RdBu_r", -spread, spread))
    for ax, (values, name, cmap, lo, hi) in zip(axes[:3], panels):
        image = ax.imshow(values.T, cmap=cmap, vmin=lo, vmax=hi, aspect="auto")
        ax.set_xticks(range(len(mapping.inputs)), mapping.inputs, fontsize=8)
        ax.set_yticks(range(len(mapping.regions)), [f"motor {r}" for r in mapping.regions], fontsize=8)
        for (i, j), v in np.ndenumerate(values):
            ax.text(i, j, f"{v:.2g}", ha="center", va="center", fontsize=6,
                    color="w" if cmap == "viridis" and v < (lo + hi) / 2 else "k")
        ax.axvline(len([n for n in mapping.inputs if n.startswith("s")]) - 0.5, color="w", lw=2)
        index = follow_index(mapping.inputs, values) if values is not change else math.nan
        ax.set_title(name + (f"   (follow-the-ball index {index:+.2f})" if index == index else ""), fontsize=9)
        fig.colorbar(image, ax=ax, fraction=0.025, pad=0.01)
    over = axes[3]
    sensory = [i for i, n in enumerate(mapping.inputs) if n.startswith("s")]
    proprio = [i for i, n in enumerate(mapping.inputs) if n.startswith("p")]
    over.plot(mapping.minutes, [follow_index(mapping.inputs, d) for d in mapping.drive], "o-", ms=3,
              color="#4c72b0", label="follow-the-ball index")
    over.set_ylim(-1.05, 1.05)
    over.axhline(0, color="k", lw=0.5)
    over.set_ylabel("follow-the-ball\nindex", fontsize=8)
    over.set_xlabel("simulated minutes (snapshots)")
    share = over.twinx()
    for rows, name, colour in ((sensory, "sensory -> motor", "#dd8452"), (proprio, "proprioceptive -> motor",
                                                                        "#55a868")):
        start = float(mapping.drive[0][rows].sum())
        if rows and start > 0:
            share.plot(mapping.minutes, [100.0 * d[rows].sum() / start for d in mapping.drive], "-", lw=1.2,
                       color=colour, label=f"{name} (% of minute 0)")
    share.set_ylabel("summed drive\n(% of minute 0)", fontsize=8)
    lines = over.get_legend_handles_labels(), share.get_legend_handles_labels()
    over.legend(lines[0][0] + lines[1][0], lines[0][1] + lines[1][1], loc="upper center",
                bbox_to_anchor=(0.5, -0.35), ncol=3, fontsize=7, frameon=False)
    over.set_title("over the session", fontsize=9)
    what = ("summed direct E -> E weight from an input electrode's neurons onto a motor region's"
            if mapping.model == "network" else "projection weight input -> motor region")
    fig.suptitle(title or "the culture's input -> motor mapping", fontsize=10)
    fig.text(0.01, 0.003, f"drive: {what} (docs/culture.md); s = sensory (ball), p = proprioceptive (paddle)",
             fontsize=7, color="grey")
    fig.tight_layout(rect=(0, 0.02, 1, 0.97))
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path
