"""The bridge's work for one stimulation frame, without ROS: plan -> gate -> stimulate -> read -> decode.

ClBridge.on_frame(frame, window_start_ts) plans the frame's pulses (pulses.PulseScheduler), lets through only
those that pass the CL limits (safety.PulseGate), hands them to the device for the window starting at CL
timestamp window_start_ts, then reads the window's spike counts and decodes the motor signal (motor).

Which frames read their window: a sensory or none frame is answered, so it reads its window and gives a motor
signal. An unpredictable frame (a miss pulse, in a tick with no answer) reads its window too, so the culture's
response to feedback is recorded, but gives no motor signal. A predictable frame (the hit burst) does not read:
the sensory frame of the same tick follows it and reads that window, after its own pulses are given (reading a
window first would put the sensory pulses in the past on the simulator's accelerated time).
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Protocol, Sequence

import numpy as np

from cl_bridge.hardware import FRAME_US
from cl_bridge.layout import ElectrodeLayout
from cl_bridge.motor import check_spike_counts, decode_motor
from cl_bridge.pulses import Pulse, PulseScheduler
from cl_bridge.safety import ClLimits, PulseGate
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import Frame, FrameKind

ANSWERED = (FrameKind.SENSORY, FrameKind.NONE)  # the frames the rig waits a command for
READ_WINDOW = ANSWERED + (FrameKind.UNPREDICTABLE,)
DEVICE_REFUSED = "refused by the device's own check"


class Device(Protocol):
    """What the bridge needs of a CL device (cl_bridge/device.py; a fake in the tests)."""

    frames_per_window: int

    def stimulate(self, pulses: Sequence[Pulse], window_start_ts: int) -> int: ...  # -> pulses delivered

    def read_spike_counts(self, from_ts: int, n_frames: int) -> np.ndarray: ...  # -> int64 (64,)


@dataclass(frozen=True)
class BridgeStep:
    """What one frame did. motor: the signal to send (None for feedback frames); delivered: the pulses given to
    the device; refused: pulses refused by reason; spike_counts: the window's counts per channel (None when the
    frame does not read its window); skipped: pulses the scheduler did not plan, by reason."""

    motor: Optional[float]
    delivered: List[Pulse]
    refused: Dict[str, int]
    spike_counts: Optional[np.ndarray]
    skipped: Dict[str, int] = field(default_factory=dict)


class ClBridge:
    """One session's bridge: its scheduler and gate keep their state (phases, held pulses, recent pulse times)
    from frame to frame, so frames must come in the order the encoder sends them."""

    def __init__(self, settings: BridgeSettings, layout: ElectrodeLayout, device: Device,
                 limits: Optional[ClLimits] = None, realtime: bool = False) -> None:
        limits = limits if limits is not None else ClLimits()
        window_us = device.frames_per_window * FRAME_US
        if window_us != limits.window_us:
            raise ValueError(f"the device's window of {device.frames_per_window} frames is {window_us} us, "
                             f"not the rig's {limits.window_us} us")
        self.settings, self.layout, self.device, self.limits = settings, layout, device, limits
        self.scheduler = PulseScheduler(layout, settings, window_us, limits.min_interval_us, by_time=realtime)
        self.gate = PulseGate(limits, layout.stimulable_channels)
        self.refused: Counter = Counter()  # reason -> pulses, since creation (gate and device)
        self.delivered = 0

    def stop(self) -> int:
        """All stimulation stops (the node's deactivation, after device.interrupt_all()): the rest of a hit
        burst held for later windows is dropped, so nothing planned before the stop is given after it.
        -> the number of pulses dropped."""
        return self.scheduler.drop_held()

    def on_frame(self, frame: Frame, window_start_ts: int, read_ts: Optional[int] = None,
                 read: Optional[Callable[[], np.ndarray]] = None, floor_ts: Optional[int] = None,
                 before_read: Optional[Callable[[List[Pulse]], None]] = None) -> BridgeStep:
        """read_ts: where the decoded window starts, if not at the stimulated one. read: REALTIME, where a tiling
        reader records every window (cl_bridge.realtime): an answered frame decodes read()'s counts, and no
        frame reads a window of its own (spike_counts is then None). floor_ts: REALTIME, the earliest onset that
        keeps the SDK's timestamp order (cl_bridge.realtime.order_floor). before_read: called with the pulses
        given, once the device has them (in accelerated time: its plans run) and before a frame that reads
        waits for its window, so that the caller can report them while the device makes the window; not called
        when nothing was given or the frame reads nothing."""
        skipped_before = Counter(self.scheduler.skipped)
        floor_us = None if floor_ts is None else int(floor_ts) * FRAME_US
        planned = self.scheduler.plan(frame, window_start_ts * FRAME_US, floor_us)  # the device's clock, in us
        admitted, refused = self.gate.admit(planned, window_start_ts * FRAME_US)
        delivered = self.device.stimulate(admitted, window_start_ts) if admitted else 0
        given = admitted
        if delivered < len(admitted):  # e.g. a frame for a window already past: the device refused them
            refused[DEVICE_REFUSED] = len(admitted) - delivered
            given = list(getattr(self.device, "last_delivered", []))
        self.refused.update(refused)
        self.delivered += delivered
        counts, motor = None, None
        kind = FrameKind(frame.kind)
        if before_read is not None and given and (kind in ANSWERED if read is not None else kind in READ_WINDOW):
            flush = getattr(self.device, "flush", None)
            if flush is not None:  # accelerated time: the window's plans run now rather than inside the read
                flush()
            before_read(given)
        if read is not None:
            if kind in ANSWERED:
                motor = decode_motor(check_spike_counts(read()), self.layout)
        elif kind in READ_WINDOW:
            counts = check_spike_counts(self.device.read_spike_counts(
                window_start_ts if read_ts is None else read_ts, self.device.frames_per_window))
            if kind in ANSWERED:
                motor = decode_motor(counts, self.layout)
        skipped = dict(self.scheduler.skipped - skipped_before)
        return BridgeStep(motor, given, refused, counts, skipped)

    def answer_unplanned(self, frame: Frame, read_ts: int) -> BridgeStep:
        """A frame the scheduler cannot plan (its tick is behind one already planned: a forged frame from ahead
        got there first, or a second answer frame of a tick): nothing is stimulated, but an answered frame is
        still answered from its window, so that no frame on the topic can stall the game."""
        if FrameKind(frame.kind) not in ANSWERED:
            return BridgeStep(None, [], {}, None)
        counts = check_spike_counts(self.device.read_spike_counts(read_ts, self.device.frames_per_window))
        return BridgeStep(decode_motor(counts, self.layout), [], {}, counts)


class FrameHorizon:
    """How far ahead of the session's answered frames a frame's tick may lie.

    A frame far ahead would make the device read (in LOCKSTEP: generate) the whole gap and push every later
    frame into the past, so the bridge refuses frames beyond the last answered tick + `ticks_ahead` (the longest
    silence of a session, the wait after a miss, and a second). Counted from the answered stream, not from any
    frame seen, so forged frames cannot walk the bound forward. But the game plays on while the bridge does not
    answer (inactive, or paused): in REALTIME one tick per tick_s, in LOCKSTEP one per lockstep timeout. So the
    bound also grows with the time since the last answer, at the REALTIME pace, which no game outruns: after any
    pause the session's frames are inside it again, and a forged frame can still lead the device no further
    ahead than the time that has passed. `now` is a monotonic clock in seconds (time.monotonic in the node)."""

    def __init__(self, ticks_ahead: int, tick_s: float) -> None:
        if ticks_ahead < 0 or not tick_s > 0:
            raise ValueError(f"a frame horizon needs ticks_ahead >= 0 and tick_s > 0, got {ticks_ahead}, {tick_s}")
        self.ticks_ahead, self.tick_s = int(ticks_ahead), float(tick_s)
        self.last_answered = 0
        self.answered_at: Optional[float] = None  # when the last answer (or the first activation) was

    def start(self, now: float) -> None:
        """The bridge may answer from now on (activation): the time since counts from here until a first answer."""
        if self.answered_at is None:
            self.answered_at = now

    def limit(self, now: float) -> int:
        """The furthest tick a frame may be for at time `now`."""
        waited = 0.0 if self.answered_at is None else max(0.0, now - self.answered_at)
        return self.last_answered + self.ticks_ahead + int(waited / self.tick_s)

    def admits(self, tick: int, now: float) -> bool:
        return tick <= self.limit(now)

    def answered(self, tick: int, now: float) -> None:
        if tick >= self.last_answered:
            self.last_answered, self.answered_at = tick, now
