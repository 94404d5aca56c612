"""ClDevice (cl_bridge/device.py): the only module that imports cl.

The spy tests run everywhere (a neurons-like spy, no cl needed): nothing over a limit reaches the SDK, and what does
reach it is placed where the design says. The tests marked `needs_cl` run a real cl-sdk 1.0.0 simulator (Python
>= 3.12 with the `cl` extra, e.g. `PYTHONPATH=$PWD /tmp/clvenv/bin/python -m pytest tests/test_cl_device.py`) and
skip, saying why, where `import cl` fails.
"""
import time

import numpy as np
import pytest

from cl_bridge.bridge import ClBridge
from cl_bridge.culture import culture_config
from cl_bridge.device import FRAME_US, FRAMES_PER_WINDOW, ClDevice, DeviceError
from cl_bridge.hardware import FORBIDDEN_CHANNELS
from cl_bridge.layout import load_layout
from cl_bridge.pulses import Pulse
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import Frame, FrameKind

from helpers import cl_sdk_skip_reason

try:
    import cl  # noqa: F401  (only whether it imports)

    HAVE_CL = True
except ImportError:
    HAVE_CL = False

needs_cl = pytest.mark.skipif(not HAVE_CL, reason="" if HAVE_CL else cl_sdk_skip_reason())

LAYOUT = load_layout(None)
S = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
P = [LAYOUT.electrodes[f"p{i}"][0] for i in range(8)]
NEAR = {c + d for c in S for d in (-9, -8, -7, -1, 0, 1, 7, 8, 9)}  # the sensory column and its neighbours


# ---------------------------------------------------------------------------------------- a spy for neurons
class SpyPlan:
    def __init__(self, spy):
        self.spy, self.ops = spy, []

    def stim(self, channel, design, lead_time_us=80):
        self.ops.append((channel, design, lead_time_us))

    def run(self, at_timestamp=None):
        for channel, design, lead in self.ops:
            self.spy.calls.append({"channel": channel, "design": tuple(design), "lead": lead, "run_at": at_timestamp})


class SpyNeurons:
    """Records every stimulation the device hands over; its clock is set by the test."""

    def __init__(self, now=0):
        self.now, self.calls, self.interrupted = now, [], []

    def timestamp(self):
        return self.now

    def create_stim_plan(self):
        return SpyPlan(self)

    def interrupt(self, channels):
        self.interrupted.append(tuple(channels))

    def read(self, n, from_ts, analysis=True):
        raise AssertionError("not used here")


def spy_device(now=0):
    spy = SpyNeurons(now)
    # designs as their (d1, c1, d2, c2) arguments, so that the spy can check them with or without cl
    return spy, ClDevice.around(spy, allowed_channels=LAYOUT.stimulable_channels, stim_design=lambda *a: a,
                                channel_set=lambda *chs: chs)


def onset_of(call):
    """Where the SDK will put a pulse run at `run_at` (25 kHz frames) with `lead` us: run_at frames + lead."""
    return call["run_at"] * FRAME_US + call["lead"]


def test_spy_nothing_over_a_limit_reaches_the_sdk():
    spy, device = spy_device()
    ws = device.window_start(0)
    # 2.99 uA; 1.5 uA x 1000 us = 3 nC in total (the limit); a 20 us phase at the window's last frame
    good = [Pulse(S[0], 0, 200, 2.99), Pulse(S[1], 40, 1000, 1.5), Pulse(S[2], 59_960, 20, 1.0)]
    bad = [Pulse(S[3], 0, 200, 3.01),  # current
           Pulse(S[4], 0, 1020, 2.95),  # 3.009 nC per phase
           Pulse(P[0], 0, 1000, 1.6),  # 1.6 nC per phase but 3.2 nC in total
           Pulse(S[5], 20, 200, 1.0),  # time off the 40 us grid
           Pulse(S[6], 0, 210, 1.0),  # width off the 20 us grid
           Pulse(0, 0, 200, 1.0), Pulse(4, 0, 200, 1.0),  # ground, reference
           Pulse(LAYOUT.motor["up"][0], 0, 200, 1.0),  # a recording channel, not in the layout's stimulable set
           Pulse(S[0], 4960, 200, 1.0),  # 4.96 ms after the first on its channel: above 200 Hz
           Pulse(S[7], 0, 200, 1.0, lead_us=60)]  # lead below 80 us
    delivered = device.stimulate(good + bad, ws)
    device.flush()  # accelerated time holds a window's plans until it is read
    assert delivered == 3 and sum(device.refused.values()) == len(bad)
    assert {c["channel"] for c in spy.calls} == {S[0], S[1], S[2]}
    for call in spy.calls:
        d1, c1, d2, c2 = call["design"]
        assert abs(c1) <= 3.0 and abs(c1) * d1 <= 3000 and c1 < 0 < c2 and c1 * d1 + c2 * d2 == 0
        assert call["lead"] >= 80 and call["channel"] not in FORBIDDEN_CHANNELS
    # across windows too: 5 ms after the pulse at 59.96 ms of window 0 is 4.96 ms into window 1
    assert device.stimulate([Pulse(S[2], 4920, 200, 1.0)], device.window_start(1)) == 0
    assert device.stimulate([Pulse(S[2], 4960, 200, 1.0)], device.window_start(1)) == 1


def test_spy_pulses_are_placed_at_window_start_plus_at_us_even_on_a_busy_channel():
    spy, device = spy_device()
    ws = device.window_start(3)
    pulses = [Pulse(S[0], 0, 200, 1.0), Pulse(S[0], 5000, 200, 1.0), Pulse(S[0], 10_040, 200, 1.0),
              Pulse(S[1], 0, 200, 1.0), Pulse(P[2], 33_320, 100, 2.0, lead_us=120)]
    assert device.stimulate(pulses, ws) == len(pulses)
    device.flush()
    placed = sorted((onset_of(c), c["channel"]) for c in spy.calls)
    want = sorted((ws * FRAME_US + p.at_us, p.channel) for p in pulses)
    assert placed == want
    assert all(c["run_at"] >= spy.now for c in spy.calls)  # never in the SDK's past (it would run it "now")


def test_spy_a_pulse_that_can_no_longer_be_placed_is_refused_not_shifted():
    spy, device = spy_device()
    ws = device.window_start(0)
    spy.now = ws + 10  # the clock has run on (realtime): pulses before ~+0.4 ms cannot be on time
    device.accelerated = False
    assert device.stimulate([Pulse(S[0], 0, 200, 1.0), Pulse(S[1], 800, 200, 1.0)], ws) == 1
    assert device.refused["late"] == 1 and [c["channel"] for c in spy.calls] == [S[1]]


def test_spy_interrupt_all_stops_every_allowed_channel_at_once():
    spy, device = spy_device()
    device.interrupt_all()
    assert len(spy.interrupted) == 1 and set(spy.interrupted[0]) == set(LAYOUT.stimulable_channels)


def test_bad_arguments_fail_in_one_line():
    with pytest.raises(DeviceError, match="unknown data source"):
        ClDevice(0, "culturee")
    with pytest.raises(DeviceError, match="lead_us"):
        ClDevice(0, "noise", lead_us=60)
    with pytest.raises(DeviceError, match="seed"):
        ClDevice(-1)
    with pytest.raises(DeviceError, match="not open"):
        ClDevice(0).read_spike_counts(0, 1500)


# ---------------------------------------------------------------------------------------- the real simulator
QUIET = {"spont_rate_hz": 0.0, "motor_gain_hz": 0.0}  # the culture with only its direct evoked responses


def culture_device(seed=1, params=None, plasticity=False, **kw):
    return ClDevice(seed, "culture", culture_config=culture_config(LAYOUT, plasticity, params),
                    allowed_channels=LAYOUT.stimulable_channels, **kw)


@needs_cl
def test_pulses_land_exactly_where_planned_on_the_simulator():
    with ClDevice(3, "noise", allowed_channels=LAYOUT.stimulable_channels) as device:
        for k in range(3):
            ws = device.window_start(k)
            pulses = [Pulse(S[0], 0, 200, 1.0), Pulse(S[0], 5000, 200, 1.0), Pulse(S[3], 31_000, 160, 2.0),
                      Pulse(P[7], 59_920, 200, 1.0)]
            assert device.stimulate(pulses, ws) == 4
            device.read_spike_counts(ws, FRAMES_PER_WINDOW)
            seen = sorted(device.last_stims)
            # the read trails the window by the readout lag, so a pulse in the last 80 us shows up in the next read
            want = sorted((ws + p.at_us // FRAME_US, p.channel) for p in pulses
                          if p.at_us // FRAME_US < FRAMES_PER_WINDOW - device.readout_lag)
            assert [s for s in seen if s[0] >= ws] == want
        assert not device.refused


@needs_cl
def test_evoked_spikes_fall_in_the_same_window_in_accelerated_time():
    with culture_device(params=QUIET) as device:
        total = 0
        for k in range(20):
            ws = device.window_start(k)
            device.stimulate([Pulse(S[4], 10_000, 200, 1.125)], ws)
            counts = device.read_spike_counts(ws, FRAMES_PER_WINDOW)
            total += counts.sum()
            assert set(np.nonzero(counts)[0]) <= NEAR  # only the stimulated channel and its neighbours
        assert total > 20  # about 3 per pulse: all of them read in the window of their pulse (10 + 5..20 ms < 60)


@needs_cl
@pytest.mark.parametrize("model", ["projection", "network"])
def test_each_culture_runs_behind_the_simulator_as_it_runs_directly(model):
    """Each culture model through cl-sdk's simulator (its spikes handed to the producer as the SDK's own records,
    culture_source.spike_list): the same spikes as the same culture read directly (DirectCultureDevice) for the
    same pulses."""
    from cl_bridge.culture import CultureLayout, DirectCultureDevice
    from cl_bridge.cultures import make_culture
    from cl_bridge.device import device_seeds

    cfg = culture_config(LAYOUT, False, {}, model=model)
    pulses = [Pulse(S[4], 10_000, 200, 1.125)]
    with ClDevice(7, "culture", culture_config=cfg, allowed_channels=LAYOUT.stimulable_channels) as device:
        sim = []
        for k in range(40):
            ws = device.window_start(k)
            device.stimulate(pulses, ws)
            sim.append(device.read_spike_counts(ws, FRAMES_PER_WINDOW))
        origin, lag = device.origin, device.readout_lag
    direct = DirectCultureDevice(make_culture(CultureLayout.of(LAYOUT), device_seeds(7)[1], model=model))
    direct.origin = origin
    ref = []
    for k in range(40):
        ws = direct.window_start(k)
        direct.stimulate(pulses, ws)
        ref.append(direct.read_spike_counts(ws - lag, FRAMES_PER_WINDOW))
    sim, ref = np.array(sim), np.array(ref)
    assert sim.sum() > 40 and sim[:, S[4]].sum() > 0
    assert np.array_equal(sim[1:], ref[1:])


@needs_cl
def test_same_seed_same_spikes_on_both_sources():
    def run(source, seed):
        device = culture_device(seed) if source == "culture" else \
            ClDevice(seed, "noise", allowed_channels=LAYOUT.stimulable_channels)
        with device:
            out = []
            for k in range(60):
                ws = device.window_start(k)
                device.stimulate([Pulse(S[6], 0, 200, 1.125), Pulse(P[1], 30_000, 200, 1.125)], ws)
                out.append(device.read_spike_counts(ws, FRAMES_PER_WINDOW))
            return np.array(out)
    for source in ("culture", "noise"):
        a, b, c = run(source, 5), run(source, 5), run(source, 6)
        assert a.sum() > 0 and np.array_equal(a, b), source
        assert not np.array_equal(a, c), source


@needs_cl
def test_culture_source_answers_the_place_code_with_the_right_motor_region():
    up_ch, down_ch = list(LAYOUT.motor["up"]), list(LAYOUT.motor["down"])
    with culture_device(seed=2) as device:
        counts = []
        for k in range(60):
            ws = device.window_start(k)
            device.stimulate([Pulse(S[7], 0, 200, 1.125), Pulse(S[7], 30_000, 200, 1.125),
                              Pulse(P[0], 15_000, 200, 1.125)], ws)
            counts.append(device.read_spike_counts(ws, FRAMES_PER_WINDOW))
    c = np.array(counts)[10:]
    assert c[:, up_ch].sum() > 2 * c[:, down_ch].sum()


@needs_cl
def test_interrupt_all_cancels_queued_pulses():
    with ClDevice(1, "noise", allowed_channels=LAYOUT.stimulable_channels) as device:
        ws = device.window_start(0)
        assert device.stimulate([Pulse(S[2], 30_000, 200, 1.0), Pulse(S[5], 50_000, 200, 1.0)], ws) == 2
        device.interrupt_all()
        device.read_spike_counts(ws, FRAMES_PER_WINDOW)
        assert device.last_stims == []
        # stimulation works again afterwards
        ws = device.window_start(1)
        device.stimulate([Pulse(S[2], 1000, 200, 1.0)], ws)
        device.read_spike_counts(ws, FRAMES_PER_WINDOW)
        assert device.last_stims == [(ws + 25, S[2])]


@needs_cl
def test_reading_through_the_pause_after_a_miss_is_cheap():
    with culture_device() as device:
        device.stimulate([Pulse(S[1], 0, 200, 1.0)], device.window_start(0))
        device.read_spike_counts(device.window_start(0), FRAMES_PER_WINDOW)
        k = 1 + round(9.7 / 0.06)  # the next window after 9.7 s without frames
        t = time.perf_counter()
        device.stimulate([Pulse(S[1], 0, 200, 1.0)], device.window_start(k))
        counts = device.read_spike_counts(device.window_start(k), FRAMES_PER_WINDOW)
        assert time.perf_counter() - t < 2.0  # ~0.05 s here
        assert device.last_stims == [(device.window_start(k), S[1])] and counts.sum() >= 0


@needs_cl
def test_the_sdks_own_limits_are_never_what_stops_a_pulse():
    with ClDevice(1, "noise", allowed_channels=LAYOUT.stimulable_channels) as device:
        ws = device.window_start(0)
        n = device.stimulate([Pulse(S[0], 0, 200, 3.5), Pulse(S[1], 0, 2000, 2.0), Pulse(0, 0, 200, 1.0)], ws)
        device.read_spike_counts(ws, FRAMES_PER_WINDOW)
        assert n == 0 and device.last_stims == [] and "sdk" not in device.refused
        assert sum(device.refused.values()) == 3


@needs_cl
def test_bridge_with_the_device_on_the_culture_moves_toward_the_ball():
    settings = BridgeSettings(source="culture")
    with culture_device(seed=4) as device:
        bridge = ClBridge(settings, LAYOUT, device)
        motors = []
        for tick in range(60):
            frame = Frame.from_channels(tick, FrameKind.SENSORY, {"s6": (30.0, 75.0, 200.0),
                                                                   "p1": (20.0, 75.0, 200.0)})
            motors.append(bridge.on_frame(frame, device.window_start(tick)).motor)
        assert np.mean(motors[10:]) > 0.5 and not bridge.refused and not device.refused


@needs_cl
def test_realtime_stimulate_ahead_and_read_the_latest_window():
    with ClDevice(2, "noise", accelerated=False, allowed_channels=LAYOUT.stimulable_channels) as device:
        # 20 ms of margin, not the bridge's 1 ms: on a busy machine this process can be descheduled between
        # placing the window and queuing its pulses (a pulse then late is refused, as it should be; not this test)
        ws = device.next_window_start(margin_us=20_000)
        assert device.stimulate([Pulse(S[3], 0, 200, 1.0), Pulse(S[3], 20_000, 200, 1.0)], ws) == 2
        time.sleep(0.2)
        start = device.latest_window_start(FRAMES_PER_WINDOW)
        assert start >= ws
        device.read_spike_counts(ws, FRAMES_PER_WINDOW)
        assert sorted(device.last_stims) == [(ws, S[3]), (ws + 500, S[3])]
        assert not device.refused


@needs_cl
def test_reopening_in_the_same_process_switches_the_source():
    with culture_device(params=QUIET) as device:
        device.stimulate([Pulse(S[4], 0, 200, 1.125)], device.window_start(0))
        evoked = device.read_spike_counts(device.window_start(0), FRAMES_PER_WINDOW).sum()
    with ClDevice(1, "noise", allowed_channels=LAYOUT.stimulable_channels) as device:
        quiet = sum(device.read_spike_counts(device.window_start(k), FRAMES_PER_WINDOW).sum() for k in range(20))
        assert device.origin == device.readout_lag  # a fresh device: time starts again
    assert evoked > 0 and quiet > 0  # the noise source's ~1.4 Hz x 59 channels x 1.2 s


@needs_cl
def test_a_bad_culture_config_fails_before_the_simulator_starts():
    with pytest.raises(DeviceError, match="bad culture config: unknown culture parameter"):
        ClDevice(1, "culture", culture_config={"params": {"nonsense": 1}}).open()
    with pytest.raises(DeviceError, match="bad culture config"):
        ClDevice(1, "culture", culture_config={"layout": {"electrodes": {}}}).open()


@needs_cl
def test_the_bridge_makes_no_cyclic_garbage_per_frame_while_cl_has_gc_off():
    """cl.open() turns Python's garbage collector off for the whole process (docs/cl_bridge.md, "Garbage
    collection"): the bridge copes by making no reference cycles per frame, so nothing accumulates."""
    import gc

    from pong_game_node.game import Action
    from rig_interfaces.config import SessionConfig, build_encoder, build_game

    settings = BridgeSettings(source="culture")
    with ClDevice(5, "culture", accelerated=True, culture_config=culture_config(LAYOUT),
                  allowed_channels=LAYOUT.stimulable_channels) as device:
        assert not gc.isenabled()  # as cl.open() leaves it
        bridge = ClBridge(settings, LAYOUT, device)
        cfg = SessionConfig(seed=2, minutes=1.0, episodes=None)
        game, encoder = build_game(cfg), build_encoder(cfg)
        state, ticks = game.state, 400
        gc.collect()  # what opening left behind
        for tick in range(ticks):
            for frame in encoder.encode(state):
                bridge.on_frame(frame, device.window_start(frame.tick))
            state = game.step((Action.UP, Action.DOWN, Action.STAY)[tick % 3])
        assert bridge.delivered > 0
        unreachable = gc.collect()
    assert unreachable < ticks // 100, f"{unreachable} objects in reference cycles after {ticks} ticks"


@needs_cl
def test_the_culture_sources_spikes_are_the_sdks_records_with_one_read_only_empty_waveform():
    """culture_source.spike_list: what the producer packs as it is, each spike's frame and channel kept, the
    waveform the SDK's length, all zeros, and not writable through any spike."""
    from cl._sim._data_buffer import SPIKE_SAMPLES_TOTAL, SpikeRecord

    from cl_bridge.culture_source import spike_list

    spikes = spike_list([3, 3, 1499], [0, 63, 7])
    assert [type(s) for s in spikes] == [SpikeRecord] * 3
    assert [(s.timestamp, s.channel, s.channel_mean_sample) for s in spikes] == [(3, 0, 0.0), (3, 63, 0.0),
                                                                                  (1499, 7, 0.0)]
    with pytest.raises(ValueError):
        spikes[0].samples[0] = 1.0
    buf = bytearray(SpikeRecord.SIZE)
    spikes[2].pack_into(buf, 0)
    back = SpikeRecord.unpack_from(buf, 0)
    assert (back.timestamp, back.channel) == (1499, 7)
    assert back.samples.shape == (SPIKE_SAMPLES_TOTAL,) and not back.samples.any()


@needs_cl
def test_without_the_sdks_record_type_the_culture_source_gives_the_documented_spikes(monkeypatch):
    """Another cl-sdk without the private names: the same spikes as DataSourceSpikes with no waveform."""
    from cl.sim import DataSourceSpike

    from cl_bridge import culture_source

    monkeypatch.setattr(culture_source, "SpikeRecord", None)
    spikes = culture_source.spike_list([3, 1499], [0, 7])
    assert [type(s) for s in spikes] == [DataSourceSpike] * 2
    assert [(s.timestamp, s.channel, s.samples, s.channel_mean_sample) for s in spikes] == [(3, 0, None, 0.0),
                                                                                          (1499, 7, None, 0.0)]
