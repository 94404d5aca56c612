"""Read the neural record (the CL side's own HDF5 recording of a bridged session, cl_bridge/neural_record.py)
without cl-sdk: spike times and channels, the stimulations, the rig's events, on the session's time axis.

The file is cl-sdk's (PyTables) layout, read with h5py (the optional extra `neural`, also pulled in by `nwb`):

    /spikes                  table: timestamp (int64, 25 kHz frames from the recording's start), channel, samples
    /stims                   table: timestamp, channel
    /samples                 int16 frames x 64 (only with record_raw=1)
    /data_stream/rig_events  index (timestamp, start_index, end_index) into data (uint8): one event per row, a
                             msgpack string holding JSON (cl_bridge.neural_record)
    root attributes          start_timestamp, frames_per_second, duration_frames, ... (scalars read; the
                             pickled ones, e.g. file_format, are never unpickled)

Times. A spike at relative frame f is at device frame start_timestamp + f. The rig's events carry anchors (a
tick k and the device frame `ts` it starts at); a device frame d maps to the session's simulated time
k x tick_s + (d - ts) / 25 kHz from the latest anchor at or before it (the first anchor for earlier frames). In
LOCKSTEP every anchor lies on one line (tick 0's read window starts at the recording's anchor), so this is exact:
the spikes of tick k's read window fall in [k x tick_s, (k + 1) x tick_s), as /bridge/spikes counts them. A record
without anchors gives seconds from the recording's start (`rig_time` False).
In REALTIME the ticks follow the wall clock, not the device's frames, so the events' anchors do not lie on one
line (each event's frame is the device's "now" when the bridge handled it). There the bridge writes one
`clock_anchor` event (the first frame's stamp and its arrival on the device), the anchor its /bridge/spikes
stamps use (cl_bridge.realtime.SessionStamp): a device frame d maps to stamp_ns / 1e9 + (d - ts) / 25 kHz, for
every frame, so each window /bridge/spikes counted holds exactly the record's spikes at [end - 60 ms, end).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, NamedTuple, Optional

import numpy as np

RECORD_GLOB = "*_neural_record.h5"  # cl_bridge.neural_record.RECORD_SUFFIX, as the SDK names the file
EVENTS_STREAM = "rig_events"
DEFAULT_FPS = 25_000
NEEDS_H5PY = "reading the neural record needs h5py: pip install 'dishbrain-rig[neural]' (or h5py)"


class NeuralRecordError(ValueError):
    """The file is not a readable neural record (one line, names the file)."""


class NeuralRecordUnavailable(NeuralRecordError):
    """h5py is not installed."""


class SpikeTimes(NamedTuple):
    """Spike (or stimulation) times in seconds and their channels, sorted by time: `times_s, channels = ...`."""

    times_s: np.ndarray
    channels: np.ndarray


@dataclass
class NeuralRecord:
    path: str
    spikes: SpikeTimes
    stims: SpikeTimes
    events: List[dict]
    rig_time: bool  # times on the session's simulated axis (else seconds from the recording's start)
    frames_per_second: int
    start_timestamp: int
    duration_s: float
    span_s: tuple  # (first, last) second the recording covers, on the same axis as the times
    raw_samples: Optional[tuple] = None  # the shape of /samples where recorded
    attributes: Dict[str, object] = field(default_factory=dict)

    def events_named(self, name: str) -> List[dict]:
        return [e for e in self.events if e.get("event") == name]


def _h5py():
    try:
        import h5py  # noqa: PLC0415 (an optional extra)
    except ImportError:
        raise NeuralRecordUnavailable(NEEDS_H5PY) from None
    return h5py


def msgpack_text(data: bytes) -> str:
    """The string a msgpack str holds (fixstr, str8, str16, str32): all the events stream contains."""
    if not data:
        raise ValueError("empty event")
    b = data[0]
    if 0xA0 <= b <= 0xBF:
        n, start = b & 0x1F, 1
    elif b in (0xD9, 0xDA, 0xDB):
        width = {0xD9: 1, 0xDA: 2, 0xDB: 4}[b]
        n, start = int.from_bytes(data[1:1 + width], "big"), 1 + width
    else:
        raise ValueError(f"not a msgpack string (first byte 0x{b:02x})")
    if start + n != len(data):
        raise ValueError("msgpack string of the wrong length")
    return data[start:start + n].decode("utf-8")


def read_events(f) -> List[dict]:
    """The rig's events of an open file (h5py), in order; an event that does not decode is skipped."""
    group = f.get(f"data_stream/{EVENTS_STREAM}")
    if group is None:
        return []
    index, data = group["index"][:], group["data"][:]
    out = []
    for row in index:
        try:
            event = json.loads(msgpack_text(bytes(data[int(row["start_index"]):int(row["end_index"])])))
        except (ValueError, UnicodeDecodeError):
            continue
        if isinstance(event, dict):
            out.append(event)
    return out


def anchors(events: List[dict]) -> np.ndarray:
    """(tick, device frame) of every event that carries both, sorted by device frame: (n, 2) int64."""
    pairs = sorted((int(e["ts"]), int(e["tick"])) for e in events
                   if isinstance(e.get("tick"), int) and isinstance(e.get("ts"), int))
    return np.array([(t, d) for d, t in pairs], dtype=np.int64).reshape(-1, 2)


def clock_anchor(events: List[dict]) -> Optional[tuple]:
    """(seconds, device frame) of the REALTIME session's one clock anchor, or None (LOCKSTEP, an older record)."""
    for e in events:
        if e.get("event") == "clock_anchor" and isinstance(e.get("stamp_ns"), int) and isinstance(e.get("ts"), int):
            return e["stamp_ns"] / 1e9, int(e["ts"])
    return None


def session_seconds(frames: np.ndarray, marks: np.ndarray, tick_s: float, fps: int) -> np.ndarray:
    """Device frames -> the session's simulated seconds through the anchors (module docstring)."""
    frames = np.asarray(frames, dtype=np.int64)
    i = np.clip(np.searchsorted(marks[:, 1], frames, side="right") - 1, 0, len(marks) - 1)
    return marks[i, 0] * float(tick_s) + (frames - marks[i, 1]) / float(fps)


def _table(f, name: str) -> SpikeTimes:
    if name not in f:
        return SpikeTimes(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    rows = f[name].fields(["timestamp", "channel"])[:]
    order = np.argsort(rows["timestamp"], kind="stable")
    return SpikeTimes(rows["timestamp"][order].astype(np.int64), rows["channel"][order].astype(np.int64))


def _attr(f, key: str, default):
    try:
        value = f.attrs[key]
    except (KeyError, OSError, TypeError, ValueError):  # absent, or an object PyTables pickled: never unpickled
        return default
    return value.item() if hasattr(value, "item") else value


def read_neural_record(path) -> NeuralRecord:
    """The whole record (spikes, stims, events) on the session's time axis. NeuralRecordError in one line."""
    h5py = _h5py()
    path = str(path)
    if not os.path.isfile(path):
        raise NeuralRecordError(f"{path}: no such file")
    try:
        with h5py.File(path, "r") as f:
            start = int(_attr(f, "start_timestamp", 0))
            fps = int(_attr(f, "frames_per_second", DEFAULT_FPS))
            duration_frames = int(_attr(f, "duration_frames", 0))
            spikes, stims, events = _table(f, "spikes"), _table(f, "stims"), read_events(f)
            raw = tuple(f["samples"].shape) if "samples" in f else None
            attributes = {k: _attr(f, k, None) for k in ("channel_count", "sampling_frequency", "end_timestamp",
                                                         "created_utc", "ended_utc")}
    except NeuralRecordError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise NeuralRecordError(f"{path}: not a readable neural record ({type(exc).__name__}: {exc})") from None
    start_event = next((e for e in events if e.get("event") == "session_start"), {})
    tick_s = float(start_event.get("tick_s", 0.06))
    marks, clock = anchors(events), clock_anchor(events)
    last_frame = max([duration_frames] + [int(a[-1]) + 1 for a in (spikes.times_s, stims.times_s) if len(a)])

    def seconds(rel: np.ndarray) -> np.ndarray:
        if clock is not None:  # REALTIME: the one anchor the bridge's own stamps use
            return clock[0] + (np.asarray(rel, dtype=np.int64) + start - clock[1]) / float(fps)
        if len(marks):
            return session_seconds(rel + start, marks, tick_s, fps)
        return np.asarray(rel, dtype=np.float64) / fps

    span = seconds(np.array([0, last_frame], dtype=np.int64))
    return NeuralRecord(path=path, spikes=SpikeTimes(seconds(spikes.times_s), spikes.channels),
                        stims=SpikeTimes(seconds(stims.times_s), stims.channels), events=events,
                        rig_time=bool(len(marks)) or clock is not None, frames_per_second=fps, start_timestamp=start,
                        duration_s=duration_frames / fps, span_s=(float(span[0]), float(span[1])),
                        raw_samples=raw, attributes=attributes)


def read_spike_times(path) -> SpikeTimes:
    """(times_s, channels) of every spike in the record, on the session's simulated time axis where the record
    has its anchors (module docstring). NeuralRecordError (or NeuralRecordUnavailable without h5py), one line."""
    return read_neural_record(path).spikes


def find_neural_record(folder) -> Optional[Path]:
    """The neural record of the session in `folder`: the one its metrics.json names, else the newest
    *_neural_record.h5 there; None where there is none."""
    folder = Path(folder)
    try:
        named = json.loads((folder / "metrics.json").read_text()).get("neural_record") or {}
    except (OSError, ValueError, AttributeError):
        named = {}
    name = named.get("file") if isinstance(named, dict) else None
    if isinstance(name, str) and (folder / os.path.basename(name)).is_file():
        return folder / os.path.basename(name)
    found = sorted(folder.glob(RECORD_GLOB))
    return found[-1] if found else None
