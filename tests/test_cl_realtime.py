"""REALTIME timing of the CL bridge (cl_bridge.realtime, issue 19 part 3): the pure core directly, then the real
bridge core and device module on a played session against a fake device clock (no cl, no ROS)."""
import numpy as np
import pytest

from cl_bridge.bridge import ANSWERED, ClBridge
from cl_bridge.device import ClDevice
from cl_bridge.faults import ORDER_REASON
from cl_bridge.hardware import FRAME_US, FRAMES_PER_WINDOW as W
from cl_bridge.layout import load_layout
from cl_bridge.pulses import SKIP_LOST
from cl_bridge.realtime import (IntervalAccount, SessionStamp, WindowReader, WindowTiler, order_floor,
                                stim_window_start)
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import FrameKind


# -- the tiler -----------------------------------------------------------------------------------------------------
def test_the_first_window_ends_align_frames_before_the_first_frame():
    tiler = WindowTiler(align=50)
    assert tiler.due(10**6) == []  # no grid before a frame
    tiler.start(100_000)
    assert tiler.due(100_000) == [100_000 - 50 - W]
    assert tiler.next_end == 100_000 - 50 + W


def test_windows_tile_time_whatever_the_times_they_are_asked_at():
    rng = np.random.default_rng(3)
    tiler, account = WindowTiler(), IntervalAccount()
    tiler.start(5_000)
    now = 5_000
    for _ in range(2_000):
        now += int(rng.integers(0, 3 * W))  # bunched, late, early: any pace
        for s in tiler.due(now):
            assert s + W <= now  # only complete windows
            account.add(s, s + W)
    assert account.twice_frames == 0 and account.coverage() == 1.0
    assert account.span_frames >= (now - 5_000) - 2 * W  # and nothing complete was left unread


def test_a_reader_too_far_behind_skips_to_the_windows_the_device_still_has():
    tiler = WindowTiler(max_catch_up=10 * W)
    tiler.start(0)
    starts = tiler.due(100 * W)
    assert len(starts) == 10 and starts[-1] + W <= 100 * W < starts[-1] + 2 * W
    complete = (100 * W + 50 + W) // W  # windows complete by then, the first ending 50 frames before 0
    assert tiler.skipped_frames == (complete - 10) * W
    assert all(b - a == W for a, b in zip(starts, starts[1:]))


def test_the_grid_follows_the_frames_phase_by_a_gap_never_an_overlap():
    """The first frame came 40 ms before the session's phase: every later answer finds its window 40 ms old.
    After REPHASE_ANSWERS of them the grid moves later by a gap, so windows end just before frames arrive."""
    from cl_bridge.realtime import ALIGN_FRAMES, REPHASE_ANSWERS

    class Clock:
        now = 0

        def timestamp(self):
            return self.now

        def read_windows(self, starts, n):
            assert starts[-1] + n <= self.now  # only complete windows: a read never waits
            return np.zeros((len(starts), 64), dtype=np.int64)

    clock, ends = Clock(), []

    def sleep(s):  # the device's clock runs on while the answer waits
        clock.now += round(s * 25_000)

    reader = WindowReader(clock, lambda counts, end: ends.append(end), sleep=sleep)
    clock.now = 100_000
    reader.arrived(clock.now)
    for k in range(1, 40):
        clock.now = 100_000 + 1000 + k * W  # the session's frames: 1000 frames (40 ms) after the first's phase
        reader.arrived(clock.now)
        reader.answer_counts()
    assert reader.figures.rephased == 1 and reader.tiler.skipped_frames == 1000
    assert all(b - a >= W for a, b in zip(ends, ends[1:]))  # a gap, no window twice
    assert clock.now - ends[-1] == ALIGN_FRAMES and REPHASE_ANSWERS < 40


def test_an_answer_waiting_on_a_stopped_clock_gives_up_and_never_reads_ahead():
    """A dead device: its clock stands. The answer waits its bound of wall time, then decodes what exists."""
    class Stopped:
        reads = 0

        def timestamp(self):
            return 10_000

        def read_windows(self, starts, n):
            assert starts[-1] + n <= 10_000
            self.reads += 1
            return np.ones((len(starts), 64), dtype=np.int64)

    wall = [0.0]
    reader = WindowReader(Stopped(), lambda counts, end: None, sleep=lambda s: wall.__setitem__(0, wall[0] + s),
                          wall=lambda: wall[0], tiler=WindowTiler(align=0))
    reader.arrived(10_000 - W + 100)  # a frame 100 frames before the clock stopped: its next window never ends
    counts = reader.answer_counts()  # waits for the window due in 100 frames (4 ms), then decodes the one before
    assert reader.figures.waited == 1 and 0 < wall[0] < 0.01 and reader.device.reads == 1
    assert counts.sum() == 64 and reader.tiler.next_end == 10_000 + 100


def test_bad_tiler_bounds_are_refused():
    with pytest.raises(ValueError):
        WindowTiler(window=0)
    with pytest.raises(ValueError):
        WindowTiler(max_catch_up=10)


# -- the account -----------------------------------------------------------------------------------------------
def test_the_account_counts_gaps_and_frames_read_twice():
    account = IntervalAccount()
    account.add(0, 1500)
    account.add(1000, 2500)  # 500 frames again
    account.add(3000, 4500)  # a gap of 500
    assert account.span_frames == 4500 and account.twice_frames == 500
    assert account.coverage() == pytest.approx(4000 / 4500) and account.doubled() == pytest.approx(500 / 4500)
    with pytest.raises(ValueError):
        account.add(10, 10)


# -- the stimulated window --------------------------------------------------------------------------------------
def test_a_stimulated_window_starts_after_lead_and_margin_and_its_pulses_after_the_last_plan():
    assert stim_window_start(1000, 2, margin=50) == 1052
    assert order_floor(None, 2) is None
    assert order_floor(2000, 2) == 2003  # a pulse there runs at 2001 (2002 - 1 for the 20 us grid) > 2000


def test_session_stamps_follow_the_device_clock_from_the_first_frame():
    stamp = SessionStamp()
    with pytest.raises(ValueError):
        stamp.stamp_ns(0)
    stamp.set_anchor(6_000_000_000, 150_000)  # tick 100 arrived at device frame 150,000
    stamp.set_anchor(1, 1)  # only the first anchors
    assert stamp.stamp_ns(150_000 + 1500) == 6_060_000_000 and stamp.stamp_ns(0) == 0


# -- a played session against a fake device clock ---------------------------------------------------------------
class RunTimestampOrderError(RuntimeError):
    """Named as cl-sdk's (cl/error.py): cl_bridge.faults classifies by name."""


class FakeNeurons:
    """A device clock the test moves, plans that land as hardware is documented to (an order error for a plan not
    newer than one queued), reads that give a few spikes at known times. Each timestamp() call costs `cost`
    frames: the bridge's own work takes time."""

    def __init__(self, now, cost=4):
        self.now, self.cost = now, cost
        self.runs, self.reads, self.last = [], [], None

    def timestamp(self):
        self.now += self.cost
        return self.now

    def create_stim_plan(self):
        neurons, stims = self, []

        class Plan:
            def stim(self, channel, design, lead_time_us):
                stims.append((channel, lead_time_us))

            def run(self, at_timestamp):
                if neurons.last is not None and at_timestamp <= neurons.last:
                    raise RunTimestampOrderError(f"{at_timestamp} after {neurons.last}")
                neurons.runs.append((at_timestamp, neurons.now, list(stims)))
                neurons.last = at_timestamp

        return Plan()

    def read(self, n, start, analysis=True):
        assert start + n <= self.now, "a read of frames that do not exist yet would block (a dead clock: forever)"
        self.reads.append((start, start + n))

        class Spike:
            def __init__(self, ts, channel):
                self.timestamp, self.channel = ts, channel

        class Result:
            spikes = [Spike(start + k * 700, 12) for k in range(n // 700)]
            stims = []

        return Result()

    def interrupt(self, channels):
        pass


def played_session(ticks=4000, jitter=75, seed=0, stall_every=0):
    from pong_game_node.game import Action, PongGame
    from stim_encoder.encoding import StimEncoder

    rng = np.random.default_rng(seed)
    layout = load_layout()
    settings = BridgeSettings()
    neurons = FakeNeurons(now=10_000_000)
    device = ClDevice.around(neurons, accelerated=False, allowed_channels=layout.stimulable_channels)
    bridge = ClBridge(settings, layout, device, realtime=True)
    published = []
    def sleep(s):  # the device's clock runs on while an answer waits for its window
        neurons.now += round(s * 25_000)

    reader = WindowReader(device, lambda counts, end: published.append((end, int(counts.sum()))), sleep=sleep)
    game, encoder = PongGame(), StimEncoder()
    state = game.reset(seed=1)
    encoder.reset(seed=2)
    t0, bursts, answers, first_pulse_late = neurons.now, 0, 0, []
    for _ in range(ticks):
        # the frame arrives on the tick +- jitter (the game's timer and the pipeline), never before the clock
        neurons.now = max(neurons.now, t0 + state.tick * W + int(rng.integers(-jitter, jitter + 1)))
        if stall_every and state.tick % stall_every == 0:
            neurons.now += 7500  # the bridge descheduled for 300 ms: the next frames come late, then bunched
        for f in encoder.encode(state):
            neurons.now += int(rng.integers(0, 25))  # a second frame of a tick follows within a millisecond
            arrival = device.timestamp()
            reader.arrived(arrival)
            ws, floor = device.ordered_window_start()
            step = bridge.on_frame(f, ws, read=reader.answer_counts, floor_ts=floor)
            bursts += f.kind == FrameKind.PREDICTABLE
            answers += FrameKind(f.kind) in ANSWERED
            first_pulse_late.append(ws - arrival)
        if rng.random() < 0.5:
            reader.catch_up()  # the node's timer
        chase = Action.UP if state.ball_y > state.paddle_y else Action.DOWN
        state = game.step(chase if (state.tick // 200) % 2 else Action.STAY)
    return dict(neurons=neurons, device=device, bridge=bridge, reader=reader, published=published, bursts=bursts,
                answers=answers, first_pulse=first_pulse_late)


@pytest.mark.slow  # seconds of CPU
@pytest.mark.parametrize("stall_every", [0, 97])
def test_a_played_realtime_session_keeps_every_plan_in_order_on_time_and_every_window_once(stall_every):
    s = played_session(stall_every=stall_every)
    neurons, device, bridge, reader = s["neurons"], s["device"], s["bridge"], s["reader"]
    runs = [r[0] for r in neurons.runs]
    assert s["bursts"] >= 3 and len(runs) > 2000
    assert all(b > a for a, b in zip(runs, runs[1:]))  # strictly increasing: never an order error
    assert all(run_at >= now for run_at, now, _ in neurons.runs)  # none in the past
    assert ORDER_REASON not in device.refused and not any(r.startswith("sdk") for r in device.refused)
    assert device.refused.get("late", 0) == 0 and bridge.refused == {}
    assert bridge.scheduler.skipped.get(SKIP_LOST, 0) == 0  # every held burst pulse given
    account = device.read_account
    assert account.twice_frames == 0 and account.coverage() >= 0.99
    # every frame of the span read once, or counted as skipped where the grid moved to follow the frames' phase
    assert account.covered_frames + reader.tiler.skipped_frames == account.span_frames
    assert account.span_frames >= 3990 * W  # the whole session, the wait after each miss included
    ends = [end for end, _ in s["published"]]
    assert all(b - a >= W for a, b in zip(ends, ends[1:]))  # each window published once, in order
    assert sum(b - a - W for a, b in zip(ends, ends[1:])) == reader.tiler.skipped_frames
    assert reader.figures.answers == s["answers"]
    # a frame's window starts lead + margin (4 ms) after it, or after the last pulse given (a hit's burst)
    delays = np.asarray(s["first_pulse"]) * FRAME_US / 1000
    assert np.max(delays) < 5  # always: the window is never pushed back by the plans before it (nothing accumulates)


def test_held_burst_pulses_are_released_by_time_not_by_tick_in_realtime():
    """A hit's burst (100 ms) outlasts its window. If the tick after it never stimulates (its frame lost, say),
    by tick (LOCKSTEP) the rest of the burst is lost; by time (REALTIME) the next window that holds it gives it."""
    from cl_bridge.pulses import PulseScheduler
    from stim_encoder.encoding import Frame

    layout, settings = load_layout(), BridgeSettings()
    hit = Frame.from_channels(7, FrameKind.PREDICTABLE, {f"s{i}": (100, 75, 200) for i in range(8)})
    given = {}
    for by_time in (False, True):
        scheduler = PulseScheduler(layout, settings, by_time=by_time)
        first = scheduler.plan(hit, 7 * 60_000)
        later = scheduler.plan(Frame.empty(9), 7 * 60_000 + 70_000)  # tick 8 never came; a window 70 ms on
        given[by_time] = (len(first), later, scheduler.skipped.get(SKIP_LOST, 0))
    assert given[False][0] == given[True][0] == 48  # 6 of the 10 pulses in the first window, on 8 electrodes
    assert given[False][1] == [] and given[False][2] == 32
    assert len(given[True][1]) == 32 and given[True][2] == 0
    assert all(0 <= p.at_us < 60_000 for p in given[True][1])
