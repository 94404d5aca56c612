"""The neural record: the CL side's own recording of a session (cl-sdk's `neurons.record()`), beside the MCAP.

The MCAP keeps the bridge's spike *counts* per 60 ms window; the device knows every spike's time and channel and
every stimulation it gave. This module starts the device's recording when the device opens and stops it at every
way the bridge ends (the session's end, a fault, cleanup, the error transition, an emergency stop), and writes the
rig's events into the recording's own data stream `rig_events`, as the bridge sees them:

    session_start   the recording's start: the session's mode, seed, tick and how device time maps to rig time
    rally_start     the first answered frame of a rally (the first after a gap in the ticks: a serve)
    hit_feedback    the hit feedback (a predictable frame) delivered
    miss_feedback   the first pulse of the miss feedback (the first unpredictable frame after a rally)
    emergency_stop  the emergency stop obeyed
    device_fault    a fatal device fault (cl_bridge.faults), named
    session_end     the recording's end, with why it ended

Each event is a JSON text (the SDK msgpacks it as a string) with `event`, the rig `tick` it belongs to (or null)
and `ts`, the device timestamp (25 kHz frames) that tick starts at, so a reader maps device time to the rig's
simulated time without cl-sdk (recorder/neural_record.py): in LOCKSTEP tick k's read window starts at device frame
origin + k x 1500 - readout_lag exactly; in REALTIME `ts` is the device clock when the bridge handled the frame.

Raw samples (64 x int16 at 25 kHz: ~3.8 GB per 20 minutes) only with `record_raw=1`.

What cl-sdk 1.0.0's simulator does, read from its source (cl/recording.py, cl/_sim/_recording_process.py) and
measured here:
- the recording is a subprocess that polls the simulator's shared ring buffer (~5.24 s) every 20 ms. In
  accelerated time nothing stops the bridge's reads from running the producer further ahead than that ring while
  the recorder is not scheduled (the SDK's own `neurons.loop()` waits for it; a manual `read()` does not), so
  `pace()` holds a read back until the recording is within half the ring of it;
- `Recording.stop()` first makes the producer reach the later of now and the last stimulation published, then
  waits for the subprocess. With the producer dead (a device fault) that wait never ends and the file is never
  closed, and a thread left waiting in the SDK's shared buffer crashed the process at exit (SIGSEGV); so after a
  fault the SDK's stop is not called: the subprocess is sent the SDK's own stop command at the frame it has
  already read (it then reads only what this process wrote: stimulations and events), and only if it does not
  finish interrupted (SIGINT: it closes its file in a `finally`). Every wait is bounded within the 10 s the
  orchestrator gives a node to exit.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any, Dict, Optional

from stim_encoder.encoding import FrameKind

_log = logging.getLogger("cl_bridge.neural_record")

RECORD_SUFFIX = "neural_record"  # the file: <the SDK's UTC date>_neural_record.h5 in the session folder
EVENTS_STREAM = "rig_events"  # the data stream the rig's events go to
# the bounds of a stop, all within the 10 s the orchestrator gives a node to exit after SIGINT (rig.orchestrator)
STOP_WAIT_S = 4.0  # the SDK's own stop: the producer reaches the last stimulation, the subprocess closes the file
CLOSE_WAIT_S = 2.0  # the subprocess told to stop at what it has read, then (if need be) interrupted
RECORDER_INTERRUPTED = ("neural record: the recording subprocess did not stop in time (the device's data, left "
                        "mid-write by a dead producer, can hold it for ever); interrupting it, so the "
                        "KeyboardInterrupt traceback it prints next is expected")
CLOSED, LEFT_OPEN = "closed", "left open"  # how a record ended (info()["ended"]), besides the fallbacks below
PACE_WAIT_S = 10.0  # at most this long a read waits for the recording to catch up; then it goes on, counted
# the frames' kinds (the encoder's): answered ones, the hit feedback, the miss feedback
_ANSWERED = (FrameKind.SENSORY.value, FrameKind.NONE.value)
_HIT, _MISS = FrameKind.PREDICTABLE.value, FrameKind.UNPREDICTABLE.value
SDK_STOPPED = "stopped"  # cl-sdk's Recording.status once stopped


class NeuralRecord:
    """One recording of one open device. Never raises into the bridge: every failure is logged and kept in
    `errors` (reported with the record's summary); a record that could not start is simply absent."""

    def __init__(self, neurons, directory: str, *, raw_samples: bool, accelerated: bool, simulator: bool,
                 anchor: Dict[str, Any], attributes: Optional[Dict[str, Any]] = None) -> None:
        self._neurons = neurons
        self.accelerated, self.simulator, self.raw_samples = bool(accelerated), bool(simulator), bool(raw_samples)
        self.errors: Dict[str, int] = {}
        self.events = 0
        self.paced_waits = 0
        self._last_event_ts: Optional[int] = None
        self._last_tick: Optional[int] = None
        self._last_kind: Optional[str] = None
        self._lock = threading.Lock()
        self.ended: Optional[str] = None  # how it was stopped and closed, once
        self.recording = neurons.record(file_location=str(directory), file_suffix=RECORD_SUFFIX,
                                        include_raw_samples=self.raw_samples, attributes=attributes or {})
        self.path = str(self.recording.file["path"])
        self.start_ts = int(self.recording.start_timestamp)
        self.stream = neurons.create_data_stream(EVENTS_STREAM, attributes={"format": "json text per event"})
        buffer = getattr(neurons, "_shared_buffer", None)  # the simulator's ring (cl-sdk 1.0.0)
        self._max_lag = buffer.buffer_duration_frames // 2 if buffer is not None else None
        self.event("session_start", **anchor)

    # ------------------------------------------------------------------ what it is
    def info(self) -> Dict[str, Any]:
        """For the session's metadata (metrics.json `neural_record`)."""
        out = {"file": os.path.basename(self.path), "path": self.path, "raw_samples": self.raw_samples,
               "events_stream": EVENTS_STREAM, "events": self.events}
        if self.ended is not None:
            out["ended"] = self.ended
            out["closed"] = self.ended != LEFT_OPEN
            try:
                out["bytes"] = os.path.getsize(self.path)
            except OSError:
                out["bytes"] = None
        if self.paced_waits:
            out["paced_reads"] = self.paced_waits
        if self.errors:
            out["errors"] = dict(self.errors)
        return out

    def _error(self, what: str, exc: BaseException) -> None:
        key = f"{what}: {type(exc).__name__}"
        self.errors[key] = self.errors.get(key, 0) + 1
        _log.warning("neural record: %s: %s: %s", what, type(exc).__name__, exc)

    # ------------------------------------------------------------------ events
    def event(self, name: str, tick: Optional[int] = None, ts: Optional[int] = None, **data) -> None:
        """One event in the data stream, at device time `ts` (default: now). The stream's own timestamps must
        rise strictly and not precede the recording, so the one written is nudged forward when needed; the
        event's `ts` keeps the true value."""
        if self.ended is not None:
            return
        with self._lock:
            try:
                if ts is None:
                    ts = int(self._neurons.timestamp())
                stamp = max(int(ts), self.start_ts)
                if self._last_event_ts is not None and stamp <= self._last_event_ts:
                    stamp = self._last_event_ts + 1
                self.stream.append(stamp, json.dumps({"event": name, "tick": tick, "ts": int(ts), **data},
                                                     sort_keys=True, default=str))
                self._last_event_ts = stamp
                self.events += 1
            except Exception as exc:  # a broken device: the event is lost, the session goes on
                self._error(f"event {name}", exc)

    def on_frame(self, kind: str, tick: int, delivered: int, ts_of) -> None:
        """Per handled frame (one call, cheap): the rally's start, a hit, a miss, as the bridge sees them.
        `ts_of(tick)` is the device timestamp the tick starts at (LOCKSTEP: its read window's first frame), asked
        only for an event."""
        if kind in _ANSWERED:
            if self._last_tick is None or tick > self._last_tick + 1:
                self.event("rally_start", tick=tick, ts=ts_of(tick))
            self._last_tick = tick
        elif kind == _HIT:
            self.event("hit_feedback", tick=tick, ts=ts_of(tick), pulses=delivered)
        elif kind == _MISS and self._last_kind != _MISS:
            self.event("miss_feedback", tick=tick, ts=ts_of(tick), pulses=delivered)
        self._last_kind = kind

    # ------------------------------------------------------------------ pacing (simulator, accelerated time)
    def pace(self, to_ts: int) -> None:
        """Before a read up to device frame `to_ts` in accelerated time: the recording must not fall more than
        half the simulator's ring behind, or the producer would overwrite frames it has not yet written. Reads
        the frames in between in steps (which makes the producer generate them) and waits for the recording.
        Cheap when nothing is behind: one comparison."""
        if self._max_lag is None or self.ended is not None:
            return
        recorded = getattr(self.recording, "_process_read_ts", None)
        if recorded is None or to_ts - recorded <= self._max_lag:
            return
        deadline = time.monotonic() + PACE_WAIT_S
        self.paced_waits += 1
        try:
            while to_ts - self.recording._process_read_ts > self._max_lag:
                process = getattr(self.recording, "_process", None)
                if process is None or not process.is_alive() or time.monotonic() > deadline:
                    self.errors["reads not paced (the recording did not keep up)"] = \
                        self.errors.get("reads not paced (the recording did not keep up)", 0) + 1
                    return
                written = int(self._neurons.timestamp())
                step_to = min(self.recording._process_read_ts + self._max_lag, to_ts - 1)
                if written < step_to:
                    self._neurons.read(step_to - written, written)  # the producer generates up to step_to
                else:
                    time.sleep(0.002)
        except Exception as exc:  # the read that follows meets the same device and reports it
            self._error("pacing", exc)

    # ------------------------------------------------------------------ the end
    def stop(self, reason: str, faulted: bool = False) -> Dict[str, Any]:
        """The session_end event, then the recording stopped and its file closed, bounded in time whatever the
        device's state. Safe to call twice. -> info()."""
        if self.ended is not None:
            return self.info()
        self.event("session_end", reason=reason, faulted=faulted)
        if faulted and getattr(self.recording, "_process", None) is not None:
            # after a fault the producer may be dead: the SDK's stop would wait on it (a thread left blocked in
            # the SDK's shared buffer crashed the process at exit), so stop at what was written
            self.ended = self._stop_at_written()
            _log.info("neural record %s: %s (%s)", self.ended, self.path, reason)
            return self.info()
        done = threading.Event()

        def sdk_stop():
            try:
                self.recording.stop()
            except Exception as exc:
                self._error("stop", exc)
            finally:
                done.set()

        threading.Thread(target=sdk_stop, name="neural-record-stop", daemon=True).start()
        if done.wait(STOP_WAIT_S) and not self._subprocess_alive():
            how = CLOSED
        else:
            how = self._stop_at_written()
        self.ended = how
        _log.info("neural record %s: %s (%s)", how, self.path, reason)
        return self.info()

    def _subprocess_alive(self) -> bool:
        process = getattr(self.recording, "_process", None)
        return process is not None and process.is_alive()

    def _stop_at_written(self) -> str:
        """Simulator only: the recording subprocess told to stop at the last frame it has read (the SDK's own stop
        command, as Recording.stop() sends it once the producer has caught up); if it does not finish, SIGINT, on
        which it closes its file (and prints its KeyboardInterrupt). -> how it ended."""
        process = getattr(self.recording, "_process", None)
        if process is None:
            return CLOSED if self.recording.has_stopped() else LEFT_OPEN
        try:
            from cl._sim._recording_process import StopCmd  # noqa: PLC0415 (simulator only; cl-sdk 1.0.0)

            # what Recording.stop() does first and last: stopped, and no longer among the device's recordings
            # (whose close would stop it again, unbounded)
            self.recording.status = SDK_STOPPED
            if self.recording in self._neurons._recordings:
                self._neurons._recordings.remove(self.recording)
            # at the frame it has already read (its last progress report), so that it reads no more of what a
            # dead producer wrote: only the stimulations and events, which this process wrote
            buffer = self._neurons._shared_buffer
            stop_ts = min(int(buffer.write_timestamp), int(self.recording._process_read_ts))
            self.recording._compute_stop_attributes(stop_ts)
            streams = {name: ds._attributes for name, ds in self._neurons._data_streams.items()}
            self.recording._send_process_command(StopCmd(stop_ts, dict(self.recording.attributes), streams,
                                                         buffer.datastream_count))
            process.join(CLOSE_WAIT_S)
        except Exception as exc:
            self._error("stop at the written data", exc)
        if not process.is_alive():
            return "closed at the data it had read (the device did not reach its last stimulation)"
        # seen: the subprocess spinning for ever on the SDK's shared-buffer seqlock, which the producer, killed
        # mid-write, left odd. Said before its traceback reaches this log (it shares the bridge's stderr), so the
        # traceback reads as what it is
        _log.warning("%s", RECORDER_INTERRUPTED)
        try:
            os.kill(process.pid, signal.SIGINT)  # the recording subprocess closes its file in a finally
            process.join(CLOSE_WAIT_S)
        except Exception as exc:
            self._error("interrupt", exc)
        return LEFT_OPEN if process.is_alive() else "interrupted (file closed by the recording subprocess)"


def start_record(neurons, directory: str, **kw) -> Optional[NeuralRecord]:
    """A NeuralRecord, or None (logged) where the device cannot record: a `cl` without `record()`, a folder
    that cannot be written, a recording that does not start."""
    if neurons is None or not callable(getattr(neurons, "record", None)):
        _log.warning("neural record off: this device has no record()")
        return None
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
        return NeuralRecord(neurons, directory, **kw)
    except Exception as exc:
        _log.error("neural record off: the recording did not start: %s: %s", type(exc).__name__, exc)
        return None
