"""The bridge's per-frame core with a tiny fake device, the motor decoding and the settings, by hand."""
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cl_bridge.bridge import DEVICE_REFUSED, ClBridge
from cl_bridge.layout import ElectrodeLayout, load_layout
from cl_bridge.motor import check_spike_counts, decode_motor, motor_signal, region_counts
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import ELECTRODES, Frame, FrameKind

LAYOUT = load_layout()  # s_i -> 24 + i, p_i -> 32 + i; up 12-15, 52-55; down 8-11, 48-51
WINDOW = 1500  # CL frames (25 kHz) per 60 ms window
T0 = 10_000  # the device's origin, in CL frames


class FakeDevice:
    """Records what it is asked; 'spikes' in the motor regions echo the window's sensory pulses: each pulse on
    s4..s7 gives a spike on up channel 12, each on s0..s3 one on down channel 8 (a caricature of a culture)."""

    frames_per_window = WINDOW

    def __init__(self, deliver_less=0):
        self.calls, self.pending, self.deliver_less = [], {}, deliver_less

    def stimulate(self, pulses, window_start_ts):
        self.calls.append(("stimulate", list(pulses), window_start_ts))
        for p in pulses:
            if 24 <= p.channel < 32:
                ch = 12 if p.channel >= 28 else 8
                self.pending[window_start_ts, ch] = self.pending.get((window_start_ts, ch), 0) + 1
        return len(pulses) - self.deliver_less

    def read_spike_counts(self, from_ts, n_frames):
        self.calls.append(("read", from_ts, n_frames))
        counts = np.zeros(64, dtype=np.int64)
        for (ts, ch), n in self.pending.items():
            if ts == from_ts:
                counts[ch] += n
        return counts


def bridge(device=None, **settings):
    device = device or FakeDevice()
    return ClBridge(BridgeSettings(**settings), LAYOUT, device), device


def frame(tick, kind=FrameKind.SENSORY, **channels):
    return Frame.from_channels(tick, kind, channels)


def ts(tick):
    return T0 + tick * WINDOW


# -- the order of one frame ---------------------------------------------------------------------------------
def test_a_sensory_frame_stimulates_its_window_then_reads_it_and_decodes():
    b, dev = bridge()
    step = b.on_frame(frame(3, s6=(41, 75, 200), p2=(20, 75, 200)), ts(3))
    # s6 at 41 Hz from phase 0: 0, 24 360, 48 760 us; p2 at 20 Hz: 0, 50 000 us
    assert [(p.channel, p.at_us) for p in step.delivered] == [(30, 0), (34, 0), (30, 24_360), (30, 48_760),
                                                              (34, 50_000)]
    assert dev.calls == [("stimulate", step.delivered, ts(3)), ("read", ts(3), WINDOW)]
    assert step.spike_counts[12] == 3 and step.spike_counts.sum() == 3
    assert step.motor == 1.0  # 3 up spikes, no down spike
    assert step.refused == {} and step.skipped == {}


class FlushingDevice(FakeDevice):
    """A device that holds its plans until they are flushed (accelerated time, as ClDevice does)."""

    def flush(self):
        self.calls.append(("flush",))
        return 0


def test_the_pulses_given_are_reported_once_the_plans_run_and_before_the_window_is_read():
    b, dev = bridge(FlushingDevice())
    reported = []
    step = b.on_frame(frame(3, s6=(41, 75, 200)), ts(3),
                      before_read=lambda given: reported.append((list(given), [c[0] for c in dev.calls])))
    assert reported == [(step.delivered, ["stimulate", "flush"])]  # after the plans ran, before the read
    assert [c[0] for c in dev.calls] == ["stimulate", "flush", "read"] and step.motor == 1.0
    # a hit burst reads nothing: not reported before a read (the node reports it after)
    hit = b.on_frame(frame(4, FrameKind.PREDICTABLE, **{f"s{i}": (100, 75, 200) for i in range(8)}), ts(4),
                     before_read=lambda given: reported.append("hit"))
    assert len(reported) == 1 and len(hit.delivered) == 48
    # the next none frame gives the burst's held pulses and reads: reported; one that gives nothing is not
    rest = b.on_frame(Frame.empty(5), ts(5), before_read=lambda given: reported.append(len(given)))
    empty = b.on_frame(Frame.empty(6), ts(6), before_read=lambda given: reported.append("none"))
    assert reported[1:] == [32] and len(rest.delivered) == 32 and empty.delivered == []
    # a miss pulse reads its window: reported first
    miss = b.on_frame(frame(20, FrameKind.UNPREDICTABLE, s2=(5, 150, 200)), ts(20),
                      before_read=lambda given: reported.append(list(given)))
    assert reported[-1] == miss.delivered and dev.calls[-1][0] == "read"


def test_the_motor_signal_follows_the_caricature_culture():
    b, _ = bridge()
    assert b.on_frame(frame(0, s1=(30, 75, 200)), ts(0)).motor == -1.0  # only down spikes
    assert b.on_frame(frame(1, s5=(30, 75, 200)), ts(1)).motor == 1.0


def test_a_hit_frame_stimulates_without_reading_and_its_tick_is_read_once():
    b, dev = bridge()
    hit = b.on_frame(frame(7, FrameKind.PREDICTABLE, **{f"s{i}": (100, 75, 200) for i in range(8)}), ts(7))
    assert hit.motor is None and hit.spike_counts is None and len(hit.delivered) == 48
    answer = b.on_frame(frame(7, p3=(20, 75, 200)), ts(7))
    assert answer.motor is not None
    assert [c[0] for c in dev.calls] == ["stimulate", "stimulate", "read"]
    # the burst's 4 x 8 later pulses come with tick 8's frame (a none frame here), at 0..30 ms of its window
    late = b.on_frame(Frame.empty(8), ts(8))
    assert len(late.delivered) == 32 and {p.at_us for p in late.delivered} == {0, 10_000, 20_000, 30_000}
    assert dev.calls[-2][0] == "stimulate" and dev.calls[-2][2] == ts(8)


def test_a_miss_pulse_is_delivered_and_its_window_read_but_not_answered():
    b, dev = bridge()
    step = b.on_frame(frame(20, FrameKind.UNPREDICTABLE, s2=(5, 150, 200)), ts(20))
    assert step.motor is None and step.spike_counts is not None
    assert [(p.channel, p.at_us, p.current_uA) for p in step.delivered] == [(26, 0, 2.25)]
    assert dev.calls[-1] == ("read", ts(20), WINDOW)


def test_a_none_frame_calls_no_stimulation_and_answers_0_without_spikes():
    b, dev = bridge()
    step = b.on_frame(Frame.empty(2), ts(2))
    assert dev.calls == [("read", ts(2), WINDOW)] and step.motor == 0.0 and step.delivered == []


def test_after_a_stop_the_rest_of_a_hit_burst_is_not_given():
    b, _ = bridge()
    b.on_frame(frame(7, FrameKind.PREDICTABLE, **{f"s{i}": (100, 75, 200) for i in range(8)}), ts(7))
    assert b.stop() == 32  # 4 later pulses x 8 electrodes
    late = b.on_frame(Frame.empty(8), ts(8))
    assert late.delivered == [] and b.scheduler.skipped == {"held burst pulse dropped when stimulation stopped": 32}
    assert b.stop() == 0


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_a_played_session_on_jittered_realtime_windows_has_no_refusal_and_loses_nothing():
    """REALTIME: each frame goes to the window the device offers, its processing time +- 3 ms around the tick
    and a few frames later for a second frame of one tick (seeded). Overlaps and gaps between windows must
    not make the bridge plan pulses the gate refuses, nor drop the rest of a hit burst."""
    from pong_game_node.game import Action, PongGame
    from stim_encoder.encoding import StimEncoder

    rng = np.random.default_rng(0)
    game, encoder = PongGame(), StimEncoder()
    state = game.reset(seed=1)
    encoder.reset(seed=2)
    b, _ = bridge()
    bursts = 0
    for _ in range(3000):
        now = T0 + state.tick * WINDOW + int(rng.integers(-75, 76))  # +- 75 frames = +- 3 ms
        for f in encoder.encode(state):
            now += int(rng.integers(0, 5))
            b.on_frame(f, now)
            bursts += f.kind == FrameKind.PREDICTABLE
        chase = Action.UP if state.ball_y > state.paddle_y else Action.DOWN
        state = game.step(chase if (state.tick // 200) % 2 else Action.STAY)
    assert bursts >= 3 and b.refused == {}
    assert set(b.scheduler.skipped) <= {"sensory pulse within 5 ms of a feedback pulse on its channel"}


# -- refusals -----------------------------------------------------------------------------------------------
def test_a_pulse_over_the_current_limit_never_reaches_the_device():
    # 250 mV is above the rig's envelope, but a foreign frame could carry it: 250 x 0.015 = 3.75 uA
    b, dev = bridge()
    step = b.on_frame(frame(0, s3=(4, 250, 200), p3=(20, 75, 200)), ts(0))
    assert step.refused == {"|current| above 3 uA": 1}
    stimulated = [p for call in dev.calls if call[0] == "stimulate" for p in call[1]]
    assert stimulated and all(p.current_uA <= 3.0 and p.channel != 27 for p in stimulated)
    assert b.refused == {"|current| above 3 uA": 1} and b.delivered == 2


def test_a_stricter_rate_limit_is_planned_for_not_refused():
    # at 100 Hz at most, pulses 10 ms apart: a 17 Hz pulse at 58.8 ms makes the hit burst wait until 68.8 ms
    # (8.8 ms into tick 1), and tick 1's 41 Hz pulses within 10 ms of the burst are not planned
    from cl_bridge.safety import ClLimits
    b = ClBridge(BridgeSettings(), LAYOUT, FakeDevice(), ClLimits(max_burst_hz=100.0))
    b.on_frame(frame(0, s4=(17, 75, 200)), ts(0))
    burst = b.on_frame(frame(1, FrameKind.PREDICTABLE, **{f"s{i}": (100, 75, 200) for i in range(8)}), ts(1))
    assert min(p.at_us for p in burst.delivered) == 8_800
    answer = b.on_frame(frame(1, s4=(41, 75, 200)), ts(1))
    assert b.refused == {} and answer.skipped


def test_pulses_the_device_refuses_are_counted():
    b, _ = bridge(FakeDevice(deliver_less=1))
    step = b.on_frame(frame(0, s3=(41, 75, 200)), ts(0))
    assert step.refused == {DEVICE_REFUSED: 1} and b.delivered == 2


def test_skipped_pulses_are_reported_per_frame():
    b, _ = bridge()
    step = b.on_frame(frame(0, s3=(math.nan, 75, 200)), ts(0))
    assert step.skipped == {"rate not a number in [0, 200] Hz": 1}
    assert b.on_frame(frame(1, s3=(4, 75, 200)), ts(1)).skipped == {}


def test_a_device_with_another_window_is_refused():
    class Other(FakeDevice):
        frames_per_window = 1000
    with pytest.raises(ValueError, match="1000 frames is 40000 us, not the rig's 60000 us"):
        ClBridge(BridgeSettings(), LAYOUT, Other())


def test_spike_counts_of_the_wrong_shape_from_a_device_are_an_error():
    class Broken(FakeDevice):
        def read_spike_counts(self, from_ts, n_frames):
            return np.zeros(60, dtype=np.int64)
    with pytest.raises(ValueError, match="64 integers"):
        ClBridge(BridgeSettings(), LAYOUT, Broken()).on_frame(Frame.empty(0), ts(0))


# -- motor decoding -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("up, down, signal", [(10, 0, 1.0), (0, 10, -1.0), (3, 1, 0.5), (1, 2, -1 / 3),
                                              (5, 5, 0.0), (0, 0, 0.0), (np.int64(4), 0, 1.0)])
def test_motor_signal_is_up_minus_down_over_their_sum(up, down, signal):
    assert motor_signal(up, down) == pytest.approx(signal)


@pytest.mark.parametrize("up, down", [(-1, 0), (0, math.nan), (math.inf, 1), ("3", 1)])
def test_motor_signal_refuses_counts_that_are_not_counts(up, down):
    with pytest.raises(ValueError, match="spike count must be a finite number >= 0"):
        motor_signal(up, down)


def test_decoding_counts_only_the_motor_regions():
    counts = np.zeros(64, dtype=np.int64)
    counts[[12, 13, 14, 15, 52, 53, 54, 55]] = 2  # up: 16 spikes
    counts[[8, 9, 10, 11]] = 1  # down: 4 spikes
    counts[24:40] = 50  # stimulated channels (artefacts) are not read
    assert region_counts(counts, LAYOUT) == (16, 4)
    assert decode_motor(counts, LAYOUT) == pytest.approx((16 - 4) / (16 + 4))  # 0.6


def test_regions_of_unequal_size_are_compared_per_channel():
    electrodes = {e: (24 + i,) for i, e in enumerate(ELECTRODES)}
    layout = ElectrodeLayout(electrodes, {"up": (12, 13), "down": (8,)})
    counts = np.zeros(64, dtype=np.int64)
    counts[[12, 13, 8]] = 3  # up 6 spikes on 2 channels, down 3 on 1: the same rate
    assert decode_motor(counts, layout) == 0.0


@pytest.mark.parametrize("counts", [np.zeros(63, dtype=np.int64), np.zeros(64), np.full(64, -1)])
def test_spike_counts_must_be_64_counts(counts):
    with pytest.raises(ValueError):
        check_spike_counts(counts)


# -- settings -----------------------------------------------------------------------------------------------
def test_default_settings():
    s = BridgeSettings()
    assert (s.layout, s.ua_per_mv, s.source, s.plasticity, s.lead_us, s.visualisation) == \
        ("", 0.015, "device", False, 80, False)
    assert 150 * s.ua_per_mv == pytest.approx(2.25)


def test_the_largest_gain_keeps_150_mV_within_3_uA():
    assert BridgeSettings(ua_per_mv=0.02).ua_per_mv == 0.02  # 150 mV -> 3.0 uA
    with pytest.raises(ValueError, match=r"ua_per_mv must be in \(0, 0.02\]"):
        BridgeSettings(ua_per_mv=0.0201)  # 150 mV -> 3.015 uA


@pytest.mark.parametrize("kwargs, field", [
    ({"ua_per_mv": 0.0}, "ua_per_mv"), ({"ua_per_mv": -0.01}, "ua_per_mv"), ({"ua_per_mv": math.nan}, "ua_per_mv"),
    ({"ua_per_mv": "0.015"}, "ua_per_mv"), ({"ua_per_mv": True}, "ua_per_mv"),
    ({"source": "hardware"}, "source"), ({"lead_us": 100}, "lead_us"), ({"lead_us": 40}, "lead_us"),
    ({"lead_us": 80.0}, "lead_us"), ({"plasticity": 1}, "plasticity"), ({"visualisation": "no"}, "visualisation"),
    ({"layout": None}, "layout"),
])
def test_bad_settings_are_one_line_errors(kwargs, field):
    with pytest.raises(ValueError, match=f"cl bridge setting {field}") as e:
        BridgeSettings(**kwargs)
    assert "\n" not in str(e.value)


def test_settings_that_are_accepted():
    s = BridgeSettings(layout="my.json", ua_per_mv=0.01, source="culture", plasticity=True, lead_us=120,
                       visualisation=True)
    assert s.lead_us == 120 and s.source == "culture"
    assert BridgeSettings(ua_per_mv=1 / 100).ua_per_mv == 0.01


# -- hostile frames: nothing over a limit reaches the device ---------------------------------------------------
hostile = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, 3.01 / 0.015, 1e9]))
hostile_channels = st.dictionaries(st.sampled_from(ELECTRODES), st.tuples(hostile, hostile, hostile), max_size=16)
hostile_ticks = st.lists(st.tuples(st.integers(0, 2), st.sampled_from(list(FrameKind)), hostile_channels,
                                   st.integers(-75, 75)),  # the window's offset (REALTIME), in CL frames
                         max_size=30)


class SpyDevice(FakeDevice):
    """Checks every pulse it is given against the limits as stated in CL_SDK.md, independently of safety.py."""

    def __init__(self):
        super().__init__()
        self.times = {}

    def stimulate(self, pulses, window_start_ts):
        for p in pulses:
            assert p.channel in range(24, 40), p
            assert math.isfinite(p.current_uA) and 0 < p.current_uA <= 3.0, p
            assert p.phase_us >= 20 and p.phase_us % 20 == 0 and 2 * p.current_uA * p.phase_us <= 3000, p
            assert p.lead_us >= 80 and 0 <= p.at_us < 60_000 and p.at_us % 40 == 0, p
            t = window_start_ts * 40 + p.at_us + p.lead_us  # when the SDK delivers it
            assert all(abs(t - u) >= 5000 for u in self.times.get(p.channel, ())), p
            self.times.setdefault(p.channel, []).append(t)
        return super().stimulate(pulses, window_start_ts)


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
@settings(max_examples=200, deadline=None)
@given(hostile_ticks)
def test_no_frame_can_make_the_bridge_give_a_pulse_over_a_limit(ticks):
    b, tick, answered = ClBridge(BridgeSettings(ua_per_mv=0.02), LAYOUT, SpyDevice()), 0, None
    for gap, kind, channels, jitter in ticks:
        tick += gap
        if kind in (FrameKind.SENSORY, FrameKind.NONE):
            if answered == tick:
                continue  # a tick is answered once (a second answer is a ValueError: tested in test_cl_pulses)
            answered = tick
        step = b.on_frame(Frame.from_channels(tick, kind, channels), ts(tick) + jitter)
        assert (step.motor is None) == (kind not in (FrameKind.SENSORY, FrameKind.NONE))
