"""Stimulation frames -> current pulses: when, where, how strong, how long (docs/cl_bridge.md, "Pulses").

A frame gives, per rig electrode, a rate (Hz), an amplitude (mV) and a pulse width (us per phase) for one
60 ms tick window. The scheduler turns it into pulses:

- current = amplitude x the settings' gain (uA per mV); each pulse is biphasic, cathodic first: -I for w us,
  then +I for w us, so it is charge-balanced by construction;
- w = the frame's width rounded DOWN to the 20 us grid (190 us -> 180 us, 10 us -> 0 us, which the gate
  refuses): rounding down never gives more charge than the frame asked for;
- times are whole 40 us samples (one 25 kHz CL frame) from the window's start, rounded down, so they stay
  inside the window.

What each kind of frame becomes (stim_encoder.encoding, docs/rig.md "Sensory code", "Feedback"):

- sensory: a RATE CODE. Each stimulated electrode has a phase accumulator that advances by rate x time and
  fires a pulse each time it reaches a whole number; the phase is carried from one tick to the next, so a
  4 Hz electrode pulses every 250 ms, not once per 60 ms frame. An electrode that was not stimulated in the
  previous tick starts at phase 0 and so pulses at the start of the window: the onset of a new place is
  marked at once.
- predictable (hit): the rig's burst, `HIT_BURST_US` long at the frame's rate (100 Hz: 10 pulses) on all
  electrodes of the frame at once. Pulses beyond the window are held and given with the next tick's frame.
- unpredictable (one pulse of the miss feedback): one pulse on the frame's electrode.
- none: nothing (apart from held burst pulses that fall in its window).

Feedback starts as early as it can while every channel it uses keeps 5 ms (the 200 Hz rule) after its last
pulse; a sensory pulse that would come within 5 ms of a feedback pulse on its channel is not planned (the
burst masks the rate code) and is counted in `skipped`. Everything is deterministic: there is no randomness
here (the miss electrode is drawn by the encoder).
"""
from __future__ import annotations

import math
import numbers
from collections import Counter
from dataclasses import dataclass
from fractions import Fraction
from typing import Dict, List, Optional, Tuple

from cl_bridge.hardware import FRAME_US, MAX_BURST_HZ, MIN_LEAD_US, PHASE_GRID_US, US_PER_S, WINDOW_US
from cl_bridge.layout import ElectrodeLayout
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import ELECTRODES, Frame, FrameKind

HIT_BURST_US = 100_000  # the hit feedback lasts 100 ms (docs/rig.md, "Feedback" [2nd])
MIN_INTERVAL_US = round(1e6 / MAX_BURST_HZ)  # 5000 us between two pulses on one channel (at most 200 Hz)

SKIP_RATE = f"rate not a number in [0, {MAX_BURST_HZ:g}] Hz"
SKIP_WIDTH = "width not a finite number >= 0"
SKIP_MASKED = "sensory pulse within 5 ms of a feedback pulse on its channel"
SKIP_LOST = "held burst pulse whose window was never planned"
SKIP_STOPPED = "held burst pulse dropped when stimulation stopped"


@dataclass(frozen=True)
class Pulse:
    """One biphasic pulse on one channel: -current_uA for phase_us, then +current_uA for phase_us.

    at_us: when it starts, in us from the start of its tick's window (a multiple of 40 us, one CL frame).
    lead_us: the SDK's lead time for it (neurons.stim(..., lead_time_us=lead_us))."""

    channel: int
    at_us: int
    phase_us: int
    current_uA: float
    lead_us: int = MIN_LEAD_US

    def phases(self) -> Tuple[Tuple[int, float], Tuple[int, float]]:
        """((duration_us, signed current_uA), ...) in the order StimDesign takes them."""
        return (self.phase_us, -self.current_uA), (self.phase_us, self.current_uA)

    @property
    def charge_per_phase_pc(self) -> float:
        return self.current_uA * self.phase_us  # uA x us = pC


def width_on_grid(width_us: float) -> int:
    """The frame's pulse width rounded down to the 20 us grid (0 if below 20 us: the gate refuses it)."""
    return int(width_us // PHASE_GRID_US) * PHASE_GRID_US


def _floor_to_sample(t_us) -> int:
    return int(t_us // FRAME_US) * FRAME_US


def _ceil_to_sample(t_us) -> int:
    return -int(-t_us // FRAME_US) * FRAME_US


class PulseScheduler:
    """plan(frame) -> the pulses of that frame's window. Keeps, across frames, each electrode's rate-code
    phase, the latest pulse of each channel and the burst pulses held for later windows.

    Ticks must not go back; within one tick a feedback frame may precede its sensory (or none) frame, as the
    encoder sends them. Tick k's window starts at k x window_us. min_interval_us is the gate's shortest time
    between two pulses on a channel, which feedback waits for and sensory pulses yield to."""

    def __init__(self, layout: ElectrodeLayout, settings: BridgeSettings, window_us: int = WINDOW_US,
                 min_interval_us: float = MIN_INTERVAL_US, by_time: bool = False) -> None:
        self.layout, self.settings, self.window_us = layout, settings, window_us
        # REALTIME: held burst pulses are released by device time, whichever tick's window holds them (the
        # device picks the windows); LOCKSTEP: by tick, as the golden sessions were played
        self.by_time = bool(by_time)
        self.min_interval_us = min_interval_us  # the gate's: ClLimits.min_interval_us (5 ms at 200 Hz)
        self.skipped: Counter = Counter()  # reason -> pulses not planned, since creation
        self._phase: Dict[str, Fraction] = {}  # electrode -> rate-code phase in [0, 1) at the end of its last tick
        self._phase_tick: Dict[str, int] = {}  # electrode -> the last tick its rate code ran
        self._until: Dict[str, int] = {}  # electrode -> absolute time (us) its rate code was planned up to
        self._last_pulse: Dict[int, int] = {}  # channel -> absolute time (us) of its latest planned pulse
        self._feedback: Dict[int, List[int]] = {}  # channel -> absolute times (us) of recent feedback pulses
        self._held: List[Tuple[int, Pulse]] = []  # (absolute time us, pulse) of burst pulses for later windows
        self._held_tick = 0  # the tick of the frame whose burst they are
        self._tick: Optional[int] = None
        self._answered: Optional[int] = None  # the last tick with a sensory or none frame
        self._earliest = 0  # the plan's earliest onset: its window's start, or the REALTIME order floor

    def plan(self, frame: Frame, window_start_us: Optional[int] = None,
             floor_us: Optional[int] = None) -> List[Pulse]:
        """The pulses of `frame` for the window starting at `window_start_us` (absolute us on the device's
        clock; by default tick x window_us, as in LOCKSTEP), with at_us from that start. floor_us (REALTIME, on
        the 40 us grid): no pulse before it, so that every plan comes after the last one already given (the SDK's
        timestamp order): a train that starts, feedback and held burst pulses begin there at the earliest."""
        kind = FrameKind(frame.kind)
        tick = self._check_order(frame.tick, kind)
        start = tick * self.window_us if window_start_us is None else int(window_start_us)
        self._earliest = start if floor_us is None else max(start, int(floor_us))
        pulses = self._release_held(tick, start)
        if kind == FrameKind.SENSORY:
            pulses += self._rate_code(frame, tick, start)
        elif kind == FrameKind.PREDICTABLE:
            pulses += self._feedback_pulses(frame, start, HIT_BURST_US)
        elif kind == FrameKind.UNPREDICTABLE:
            pulses += self._feedback_pulses(frame, start, None)
        return sorted(pulses, key=lambda p: (p.at_us, p.channel))

    # -- frame order ---------------------------------------------------------------------------------------
    def _check_order(self, tick: int, kind: FrameKind) -> int:
        if isinstance(tick, bool) or not isinstance(tick, numbers.Integral) or tick < 0:
            raise ValueError(f"frame tick must be an integer >= 0, got {tick!r}")
        tick = int(tick)
        if self._tick is not None and tick < self._tick:
            raise ValueError(f"frame for tick {tick} after tick {self._tick}: ticks must not go back")
        if kind in (FrameKind.SENSORY, FrameKind.NONE):
            if self._answered == tick:
                raise ValueError(f"a second {kind} frame for tick {tick}")
            self._answered = tick
        self._tick = tick
        return tick

    # -- the pulses of one electrode -----------------------------------------------------------------------
    def _shape(self, frame: Frame, i: int) -> Optional[Tuple[float, int]]:
        """(current uA, phase width us) of electrode i, or None (counted) if its width cannot make a pulse."""
        width = frame.pulse_width_us[i]
        if not math.isfinite(width) or width < 0:
            self.skipped[SKIP_WIDTH] += 1
            return None
        return frame.amplitude_mv[i] * self.settings.ua_per_mv, width_on_grid(width)

    def _pulse(self, channel: int, t_abs: int, start: int, shape: Tuple[float, int]) -> Pulse:
        self._last_pulse[channel] = max(self._last_pulse.get(channel, t_abs), t_abs)
        return Pulse(channel, t_abs - start, shape[1], shape[0], self.settings.lead_us)

    def _active(self, frame: Frame):
        """(electrode index, name, rate) of each electrode with a rate > 0; bad rates are counted (and
        bounded, so that a hostile frame cannot make the scheduler plan millions of pulses)."""
        for i, (name, rate) in enumerate(zip(ELECTRODES, frame.rate_hz)):
            if not 0 <= rate <= MAX_BURST_HZ:  # NaN too; above 200 Hz no train could pass the gate
                self.skipped[SKIP_RATE] += 1
            elif rate > 0:
                yield i, name, rate

    # -- sensory frames: the rate code ---------------------------------------------------------------------
    def _rate_code(self, frame: Frame, tick: int, start: int) -> List[Pulse]:
        """Each electrode's train runs on from where its last window ended (`_until`). In LOCKSTEP that is where
        this window starts. In REALTIME the device picks the windows: where one overlaps the last, the train goes
        on from the last one's end (no pulse twice, no interval shortened); after a gap it resumes at this
        window's start with the phase it had (the gap lengthens one interval; no pulse is lost or squeezed)."""
        pulses, end = [], start + self.window_us
        for i, name, rate in self._active(frame):
            carried = self._phase_tick.get(name) == tick - 1
            phase = self._phase.get(name, Fraction(0)) if carried else Fraction(0)
            t_from = max(self._until.get(name, start), start) if carried else start  # where this stretch starts
            t_from = max(t_from, self._earliest)  # REALTIME: never before a pulse already given
            if self.by_time and not carried:  # REALTIME windows may overlap (frames bunched): a train that
                # starts keeps the 200 Hz rule after its channels' last pulses rather than be refused by the gate
                t_from = max([t_from] + [_ceil_to_sample(self._last_pulse[ch] + self.min_interval_us)
                                         for ch in self.layout.channels_of(name) if ch in self._last_pulse])
            self._phase_tick[name] = tick
            if t_from >= end:  # this window is already covered
                continue
            r = Fraction(rate)
            shape = self._shape(frame, i)
            # pulse n fires where phase + r (t - t_from) = n, for n = ceil(phase), ceil(phase) + 1, ...
            n = math.ceil(phase)
            while True:
                t = t_from + (n - phase) / r * US_PER_S
                if t >= end:
                    break
                n += 1
                if shape is not None:
                    for ch in self.layout.channels_of(name):
                        t_abs = start + _floor_to_sample(t - start)
                        if self._masked(ch, t_abs):
                            self.skipped[SKIP_MASKED] += 1
                        else:
                            pulses.append(self._pulse(ch, t_abs, start, shape))
            phase_end = phase + r * Fraction(end - t_from, US_PER_S)
            self._phase[name], self._until[name] = phase_end - math.floor(phase_end), end
        return pulses

    def _masked(self, channel: int, t_abs: int) -> bool:
        return any(abs(t_abs - f) < self.min_interval_us for f in self._feedback.get(channel, ()))

    # -- feedback frames: a burst, or one pulse ------------------------------------------------------------
    def _feedback_pulses(self, frame: Frame, start: int, burst_us: Optional[int]) -> List[Pulse]:
        active = [(i, name, rate) for i, name, rate in self._active(frame)]
        channels = [ch for _, name, _ in active for ch in self.layout.channels_of(name)]
        # all together, as early as the 200 Hz rule allows on every channel involved
        gap = self.min_interval_us
        t0 = max([self._earliest] + [self._last_pulse[ch] + gap for ch in channels if ch in self._last_pulse])
        t0 = _ceil_to_sample(t0)
        pulses = []
        for i, name, rate in active:
            shape = self._shape(frame, i)
            if shape is None:
                continue
            count = 1 if burst_us is None else max(1, round(rate * burst_us / US_PER_S))
            period_us = US_PER_S / Fraction(rate)
            for k in range(count):
                t_abs = t0 + _floor_to_sample(k * period_us)
                for ch in self.layout.channels_of(name):
                    self._feedback.setdefault(ch, []).append(t_abs)
                    pulse = self._pulse(ch, t_abs, start, shape)
                    if t_abs < start + self.window_us:
                        pulses.append(pulse)
                    else:
                        self._held.append((t_abs, pulse))
                        self._held_tick = self._tick
        return pulses

    def drop_held(self) -> int:
        """Forget the burst pulses held for later windows (when all stimulation stops); -> how many (counted)."""
        dropped = len(self._held)
        if dropped:
            self.skipped[SKIP_STOPPED] += dropped
        self._held = []
        return dropped

    def _release_held(self, tick: int, start: int) -> List[Pulse]:
        """Held burst pulses that fall in the window starting at `start`. By tick (LOCKSTEP) they belong to the
        tick after the burst's: if that tick never came they are lost (counted). By time (REALTIME) they wait for
        whichever window holds them. In REALTIME a window may start after the next held pulse was due: the rest
        of the burst then comes that much later, its spacing kept."""
        if self._held and tick > self._held_tick + 1 and not self.by_time:
            self.skipped[SKIP_LOST] += len(self._held)
            self._held = []
        late = self._earliest - min(t for t, _ in self._held) if self._held else 0
        if late > 0:
            self._delay_held(late)
        end = start + self.window_us
        now = [(t, p) for t, p in self._held if t < end]
        self._held = [(t, p) for t, p in self._held if t >= end]
        for ch, times in self._feedback.items():
            times[:] = [t for t in times if t > start - self.min_interval_us]
        return [Pulse(p.channel, t - start, p.phase_us, p.current_uA, p.lead_us) for t, p in now]

    def _delay_held(self, late: int) -> None:
        """Move every held pulse `late` us later, with the times sensory pulses yield to and wait for."""
        for t, p in self._held:
            times = self._feedback.get(p.channel, [])
            if t in times:
                times.remove(t)
            times.append(t + late)
            self._last_pulse[p.channel] = max(self._last_pulse.get(p.channel, t + late), t + late)
        self._held = [(t + late, p) for t, p in self._held]
