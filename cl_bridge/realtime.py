"""REALTIME timing, pure: read windows that tile the device's clock, stimulation windows that keep plans in
order, and the figures a REALTIME session reports (docs/cl_bridge.md, "REALTIME timing").

All times are the device's: 25 kHz CL frames (40 us each). Nothing here imports cl or ROS; only WindowReader
calls a device (any object with timestamp() and read_windows(), cl_bridge.device.ClDevice or a test's).

    WindowTiler        consecutive read windows [o + k W, o + (k + 1) W): every frame of device time read once,
                       none twice, from the first frame on. Its grid is laid so that a window ends `align` frames
                       before the first frame arrived: frames come once a tick, so each one finds the window that
                       ended just before it complete (the freshest data an answer can have without waiting)
    IntervalAccount    what was actually read, kept apart from the tiler: coverage and frames read twice
    stim_window_start  the window a frame stimulates: far enough ahead that its first pulse can still be placed
    order_floor        the earliest onset a new pulse may have: after the last plan already run, so plans run in
                       strictly increasing timestamp order (cl-sdk raises RunTimestampOrderError otherwise)
    LandingAccount     the pulses the SDK records as given (a read's stims) against the onsets planned: one given
                       at another time (late: a plan in the past runs "now") is counted, not assumed away
    SessionStamp       device time -> the session's stamp (ns), anchored at the first frame: the stamp of a read
                       window that no frame asked for (the wait after a miss)
    RealtimeFigures    frame -> first pulse, window end -> command, windows re-used, per minute of device time
    WindowReader       the tiler driven on a device: every window read once and handed on (published) once; an
                       answer decodes the latest complete window, waiting up to FRESH_WAIT for one about to end

Why not cl-sdk's own `neurons.loop()`: measured and stated in docs/cl_bridge.md ("REALTIME timing"). In short,
the loop is the program's main loop in the SDK's model: while it runs, every stimulation command from any thread
is stamped at the loop's tick time, up to a tick behind the device's present (cl/neurons.py
`_stim_command_timestamp`), and the bridge's stimulation comes from ROS callbacks, not from a loop body. Manual
reads with `from_timestamp` = the previous window's end tile device time exactly as the loop does.
"""
from __future__ import annotations

import math
import time

import numpy as np
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional, Tuple

from cl_bridge.hardware import FRAMES_PER_SECOND, FRAMES_PER_WINDOW

NS_PER_FRAME = 1_000_000_000 // FRAMES_PER_SECOND  # 40,000 ns
ALIGN_FRAMES = 50  # 2 ms: a read window ends this long before the first frame arrived (frames' jitter is ~ms)
FRESH_WAIT_FRAMES = 250  # 10 ms: an answer waits this long at most for the window about to end
MARGIN_FRAMES = 100  # 4 ms: a stimulated window starts this far past the earliest placeable start (the planning
#                      between the choice and the SDK call must not make the first pulse late; 2 ms gave 8-36
#                      refused-late pulses a minute at load 6 on 2 cores)
REPHASE_ANSWERS = 16  # answers whose staleness decides a re-phase of the read grid
REPHASE_SLACK_FRAMES = 200  # 8 ms: re-phase when every one of them found its window older than align + this
RUN_GUARD_FRAMES = 3  # 120 us: a plan must run at least this far after the device's now, measured just before
#                      plan.run (the SDK compares again when it takes it, and runs a past one "now": off its plan)
POLL_S = 0.0005  # how often a waiting answer looks at the device's clock
MAX_CATCH_UP_FRAMES = 75_000  # 3 s: cl-sdk keeps ~5.2 s; a reader further behind skips ahead (counted)


class WindowTiler:
    """Consecutive read windows of `window` frames: `due(now)` gives the starts of every window complete by
    `now` not given before, so each frame of device time is read exactly once."""

    def __init__(self, window: int = FRAMES_PER_WINDOW, align: int = ALIGN_FRAMES,
                 max_catch_up: int = MAX_CATCH_UP_FRAMES) -> None:
        if window <= 0 or align < 0 or max_catch_up < window:
            raise ValueError(f"a tiler needs window > 0, align >= 0, max_catch_up >= window; got {window}, "
                             f"{align}, {max_catch_up}")
        self.window, self.align, self.max_catch_up = int(window), int(align), int(max_catch_up)
        self.cursor: Optional[int] = None  # the start of the next window to read
        self.skipped_frames = 0  # frames never read because the reader fell too far behind

    @property
    def started(self) -> bool:
        return self.cursor is not None

    def start(self, arrival: int) -> None:
        """The first frame arrived at device time `arrival`: the first window ends `align` frames before it."""
        self.cursor = int(arrival) - self.align - self.window

    def reset(self) -> None:
        """Forget the grid (after a pause the device has dropped the frames since): the next frame starts it."""
        self.cursor = None

    def skip(self, frames: int) -> None:
        """Move the grid `frames` later: a gap, never an overlap (those frames are never read; counted)."""
        if self.cursor is None or frames <= 0:
            return
        self.cursor += int(frames)
        self.skipped_frames += int(frames)

    @property
    def next_end(self) -> Optional[int]:
        return None if self.cursor is None else self.cursor + self.window

    def due(self, now: int) -> List[int]:
        """Starts of the windows complete by device time `now`, oldest first, taken off the grid. A reader more
        than `max_catch_up` behind skips to the latest windows (the SDK no longer has the older ones)."""
        if self.cursor is None:
            return []
        n = (int(now) - self.cursor) // self.window
        if n <= 0:
            return []
        keep = max(1, self.max_catch_up // self.window)
        if n > keep:
            self.skipped_frames += (n - keep) * self.window
            self.cursor += (n - keep) * self.window
            n = keep
        starts = [self.cursor + k * self.window for k in range(n)]
        self.cursor += n * self.window
        return starts


class IntervalAccount:
    """The frames actually read, as half-open intervals in the order they come: coverage of the span from the
    first start to the latest end, and the frames read more than once. Reads come in time order (tiling), so an
    interval overlaps at most the reads before it, which end at `_end`."""

    def __init__(self) -> None:
        self.first: Optional[int] = None
        self._end: Optional[int] = None  # the furthest end read so far
        self.read_frames = 0  # the sum of every read's length
        self.twice_frames = 0  # frames inside an earlier read
        self.reads = 0

    def add(self, start: int, end: int) -> None:
        start, end = int(start), int(end)
        if end <= start:
            raise ValueError(f"an interval needs end > start, got [{start}, {end})")
        self.reads += 1
        self.read_frames += end - start
        if self.first is None:
            self.first, self._end = start, end
            return
        if start < self.first:  # out of order: count what overlaps the known span only
            self.twice_frames += max(0, min(end, self._end) - max(start, self.first))
            self.first = start
        else:
            self.twice_frames += max(0, min(end, self._end) - start)
        self._end = max(self._end, end)

    @property
    def span_frames(self) -> int:
        return 0 if self.first is None else self._end - self.first

    @property
    def covered_frames(self) -> int:
        return self.read_frames - self.twice_frames

    def coverage(self) -> float:
        """Fraction of the span read at least once (1.0 for an exact tiling; NaN before any read)."""
        return self.covered_frames / self.span_frames if self.span_frames else math.nan

    def doubled(self) -> float:
        """Fraction of the span read more than once (0.0 for an exact tiling)."""
        return self.twice_frames / self.span_frames if self.span_frames else math.nan


def stim_window_start(now: int, lead_frames: int, margin: int = MARGIN_FRAMES) -> int:
    """The start of the window a frame stimulates: a pulse at its start runs `lead_frames` before it, so the
    window starts lead + margin after `now` (never later: a frame is stimulated at once, whatever came before)."""
    return int(now) + int(lead_frames) + int(margin)


def order_floor(last_run_at: Optional[int], lead_frames: int) -> Optional[int]:
    """The earliest onset (device frames) a new pulse may have so that its plan, run `lead_frames` before it
    (+ one for the SDK's 20 us grid), is newer than the last plan run: cl-sdk refuses a plan not newer than one
    queued (RunTimestampOrderError). Pulses of a new window are planned from here at the earliest (a train that
    starts, a hit's burst, held pulses): they wait at most for the last pulse already given, within one window;
    the window itself is not moved, so nothing accumulates. None: no plan run yet."""
    return None if last_run_at is None else int(last_run_at) + int(lead_frames) + 1


class LandingAccount:
    """Planned onsets (device time, channel) against the stimulation the device records having given."""

    def __init__(self) -> None:
        self._planned: Dict[Tuple[int, int], int] = {}
        self.on_plan = 0  # given exactly at their planned onset
        self.off_plan = 0  # recorded at a time no plan named (a pulse given late, or not ours)
        self.unseen = 0  # planned, read past, never recorded
        self.examples: List[str] = []  # the first few off-plan and unseen pulses, for the log

    def planned(self, onset: int, channel: int) -> None:
        key = (int(onset), int(channel))
        self._planned[key] = self._planned.get(key, 0) + 1

    def seen(self, onset: int, channel: int) -> None:
        key = (int(onset), int(channel))
        if self._planned.get(key, 0) > 0:
            self._planned[key] -= 1
            self.on_plan += 1
            if not self._planned[key]:
                del self._planned[key]
        else:
            self.off_plan += 1
            if len(self.examples) < 6:
                self.examples.append(f"given at {onset} on ch {channel}, planned at no such time")

    def read_up_to(self, end: int) -> None:
        """Everything before `end` has been read: plans before it that were never recorded are unseen."""
        old = [k for k in self._planned if k[0] < end]
        for key in old:
            self.unseen += self._planned.pop(key)
            if len(self.examples) < 6:
                self.examples.append(f"planned at {key[0]} on ch {key[1]}, not recorded")

    def summary(self) -> Dict[str, int]:
        return {"pulses_given_on_plan": self.on_plan, "pulses_given_off_plan": self.off_plan,
                "pulses_planned_unseen": self.unseen, "landing_examples": list(self.examples)}


class SessionStamp:
    """Device time -> the session's stamp in ns, anchored once at the first frame (its stamp and its arrival). In
    REALTIME the game's ticks follow the wall clock and the device's frames run at 25 kHz, so one anchor holds
    for a session (a CL1's clock and the host's differ by parts per million)."""

    def __init__(self) -> None:
        self.anchor: Optional[tuple] = None  # (stamp ns, device time)

    def set_anchor(self, stamp_ns: int, device_ts: int) -> None:
        if self.anchor is None:
            self.anchor = (int(stamp_ns), int(device_ts))

    def before_anchor(self, device_ts: int) -> bool:
        """Whether device_ts comes before the anchor's stamp 0 (a time before the session began)."""
        return self.anchor is not None and self.anchor[0] + (int(device_ts) - self.anchor[1]) * NS_PER_FRAME < 0

    def stamp_ns(self, device_ts: int) -> int:
        if self.anchor is None:
            raise ValueError("no anchor yet: the first frame sets it")
        stamp, ts = self.anchor
        return max(0, stamp + (int(device_ts) - ts) * NS_PER_FRAME)


def _rounded(x: float, digits: int) -> Optional[float]:
    return None if not math.isfinite(x) else round(x, digits)


def _ms(frames: float) -> Optional[float]:
    return _rounded(frames * 1000.0 / FRAMES_PER_SECOND, 2)


def _percentile(sorted_values: List[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    return sorted_values[min(len(sorted_values) - 1, int(q * len(sorted_values)))]


@dataclass
class RealtimeFigures:
    """What a REALTIME session measures of itself, in device frames; `summary()` in ms and per minute."""

    frame_to_pulse: List[int] = field(default_factory=list)  # frame's arrival -> its first pulse (the rate code's
    #                                                          next pulse: up to 1 / rate after the window's start)
    frame_to_window: List[int] = field(default_factory=list)  # frame's arrival -> its window's start (the earliest
    #                                                           any pulse of it can land: the bridge's own delay)
    window_to_command: List[int] = field(default_factory=list)  # end of the decoded window -> command sent
    answers: int = 0
    rephased: int = 0  # times the read grid was moved to follow the frames' phase
    first_arrival: Optional[int] = None
    last_arrival: Optional[int] = None
    reused_windows: int = 0  # answers decoded from a window an earlier answer had decoded (no new one yet)
    waited: int = 0  # answers that waited for the window about to end

    def summary(self, account: IntervalAccount, refused: Dict[str, int], skipped: Dict[str, int],
                order_reason: str, lost_reason: str, skipped_frames: int = 0) -> Dict[str, float]:
        """JSON-ready (None where there is nothing to measure yet)."""
        played = 0 if self.first_arrival is None else self.last_arrival - self.first_arrival
        minutes = played / FRAMES_PER_SECOND / 60.0  # from the first frame to the last
        per_min = (lambda n: round(n / minutes, 2)) if minutes > 0 else (lambda n: None)
        f2p, f2w, w2c = sorted(self.frame_to_pulse), sorted(self.frame_to_window), sorted(self.window_to_command)
        order = refused.get(order_reason, 0) + refused.get("sdk: RunTimestampOrderError", 0)
        return {
            "played_minutes": round(minutes, 3),
            "read_minutes": round(account.span_frames / FRAMES_PER_SECOND / 60.0, 3),
            "read_windows": account.reads,
            "coverage": _rounded(account.coverage(), 5),
            "read_twice": _rounded(account.doubled(), 5),
            "skipped_frames": skipped_frames,
            "frame_to_first_pulse_ms_median": _ms(_percentile(f2p, 0.5)),
            "frame_to_first_pulse_ms_p99": _ms(_percentile(f2p, 0.99)),
            "frame_to_window_start_ms_median": _ms(_percentile(f2w, 0.5)),
            "frame_to_window_start_ms_p99": _ms(_percentile(f2w, 0.99)),
            "window_end_to_command_ms_median": _ms(_percentile(w2c, 0.5)),
            "window_end_to_command_ms_p99": _ms(_percentile(w2c, 0.99)),
            "window_end_to_command_ms_max": _ms(w2c[-1] if w2c else math.nan),
            "answers": self.answers,
            "answers_from_a_reused_window": self.reused_windows,
            "answers_that_waited": self.waited,
            "read_grid_rephased": self.rephased,
            "refused_late_per_min": per_min(refused.get("late", 0)),
            "lost_burst_pulses_per_min": per_min(skipped.get(lost_reason, 0)),
            "ordering_errors_per_min": per_min(order),
            "ordering_errors": order,
            "refused_late": refused.get("late", 0),
            "lost_burst_pulses": skipped.get(lost_reason, 0),
        }


class WindowReader:
    """The tiler on a device. `publish(counts, window_end)` is called once per window, in time order.

    arrived(ts)      a frame arrived at device time ts (the first one lays the grid)
    catch_up()       read every window complete by now (the node's timer calls it: windows no frame asks for,
                     as in the wait after a miss, are read and published all the same)
    answer_counts()  the counts an answer decodes: the latest complete window, after waiting for the next one if
                     it ends within `fresh_wait` frames
    command_sent(ts) the answer went out at device time ts (window end -> command)
    """

    def __init__(self, device, publish: Callable[[np.ndarray, int], None], tiler: Optional[WindowTiler] = None,
                 fresh_wait: int = FRESH_WAIT_FRAMES, sleep: Callable[[float], None] = time.sleep,
                 wall: Callable[[], float] = time.monotonic) -> None:
        self.device, self.publish = device, publish
        self.sleep, self.wall = sleep, wall  # the wait for a window about to end polls the clock, never blocks
        #                                      in a read: a device whose clock stopped must not hang the node
        self.tiler = tiler if tiler is not None else WindowTiler()
        self.fresh_wait = int(fresh_wait)
        self.figures = RealtimeFigures()
        self.latest: Optional[Tuple[np.ndarray, int]] = None  # (counts, end) of the latest window read
        self._staleness: List[int] = []  # frames since the latest window ended, at recent answers
        self._decoded_end: Optional[int] = None  # the end of the window the last answer decoded

    def arrived(self, ts: int) -> None:
        figures = self.figures
        figures.first_arrival = ts if figures.first_arrival is None else figures.first_arrival
        figures.last_arrival = ts
        if not self.tiler.started:
            self.tiler.start(ts)
            self._staleness = []

    def reset(self) -> None:
        """After a pause: the grid is laid again by the next frame (the device dropped the frames meanwhile)."""
        self.tiler.reset()
        self.latest = None

    def catch_up(self, now: Optional[int] = None) -> int:
        """Read and publish every window complete by `now` (default: the device's now). -> windows read."""
        if not self.tiler.started:
            return 0
        starts = self.tiler.due(self.device.timestamp() if now is None else now)
        if not starts:
            return 0
        window = self.tiler.window
        counts = self.device.read_windows(starts, window)
        for start, row in zip(starts, counts):
            self.publish(row, start + window)
        self.latest = (counts[-1], starts[-1] + window)
        return len(starts)

    def answer_counts(self) -> np.ndarray:
        now = self.device.timestamp()
        self.catch_up(now)
        self._follow_phase(now)
        upcoming = self.tiler.next_end
        if upcoming is not None and (self.latest is None or upcoming - now <= self.fresh_wait):
            self.figures.waited += 1
            deadline = self.wall() + (upcoming - now) / FRAMES_PER_SECOND + POLL_S * 4
            while now < upcoming and self.wall() < deadline:
                self.sleep(POLL_S)
                now = self.device.timestamp()
            self.catch_up(now)
        if self.latest is None:
            raise ValueError("no window read yet")
        counts, end = self.latest
        self.figures.answers += 1
        if end == self._decoded_end:
            self.figures.reused_windows += 1
        self._decoded_end = end
        return counts

    def _follow_phase(self, now: int) -> None:
        """The first frame's phase may not be the session's (the game's first state goes out before its timer
        starts), and clocks drift: when all but the earliest fifth of the last REPHASE_ANSWERS answers found the
        latest window older than align + REPHASE_SLACK, the grid moves later by the age at that fifth less align
        (a gap, counted; never an overlap), so that windows end just before the frames arrive again (an earlier
        frame waits for its window, FRESH_WAIT at most, or re-uses the one before)."""
        stale = now - (self.tiler.next_end - self.tiler.window)
        self._staleness.append(stale)
        if len(self._staleness) < REPHASE_ANSWERS:
            return
        oldest_fresh = sorted(self._staleness)[REPHASE_ANSWERS // 5]  # all but the earliest few (load, bunching)
        self._staleness = []
        if oldest_fresh > self.tiler.align + REPHASE_SLACK_FRAMES:
            self.tiler.skip(oldest_fresh - self.tiler.align)
            self.figures.rephased += 1

    def command_sent(self, ts: int) -> None:
        if self._decoded_end is not None:
            self.figures.window_to_command.append(int(ts) - self._decoded_end)

    def stimulated(self, arrival: int, window_start: int, first_pulse: Optional[int]) -> None:
        """A frame that arrived at `arrival` was given the window at `window_start`, its first pulse at
        `first_pulse` (None: no pulse delivered)."""
        self.figures.frame_to_window.append(int(window_start) - int(arrival))
        if first_pulse is not None:
            self.figures.frame_to_pulse.append(int(first_pulse) - int(arrival))
