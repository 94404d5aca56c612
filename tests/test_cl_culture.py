"""The responsive in-silico culture (cl_bridge/culture.py): pure numpy, tested without cl-sdk (Python 3.11).

What is asserted is behaviour a neuroscientist would check on a recording: rates, latencies, refractoriness, the
topography's sign, determinism, and that the simulator's block size does not change the spikes.
"""
import math

import numpy as np
import pytest

from cl_bridge.bridge import ClBridge
from cl_bridge.culture import (FRAMES_PER_SECOND, SILENT_CHANNELS, STEP_FRAMES, Culture, CultureLayout,
                               CultureParams, DirectCultureDevice, culture_config, topographic_weights)
from cl_bridge.layout import load_layout
from cl_bridge.settings import BridgeSettings
from stim_encoder.encoding import Frame, FrameKind

LAYOUT = CultureLayout.default()
SENSORY_UA, WIDTH_US = 1.125, 200  # the rig's 75 mV sensory pulse at the default 0.015 uA/mV, 200 us per phase
MS = FRAMES_PER_SECOND // 1000  # frames per millisecond


def pulse(culture, ts, channel, current=SENSORY_UA, width=WIDTH_US):
    culture.stimulate(ts, channel, (width, width), (-current, current))


def read_all(culture, start, end, chunk):
    ts, ch = [], []
    for a in range(start, end, chunk):
        t, c = culture.spikes(a, min(chunk, end - a))
        ts.append(t)
        ch.append(c)
    return np.concatenate(ts), np.concatenate(ch)


def drive(seed, schedule, end, chunk=1500, **kw):
    """Stimulate per `schedule` [(ts, channel, current)] causally (each pulse before the block that holds it, as the
    simulator does) and read [0, end) in blocks of `chunk` frames."""
    culture = Culture(LAYOUT, seed, CultureParams(**kw.pop("params", {})), **kw)
    schedule = sorted(schedule)
    i, ts, ch = 0, [], []
    for a in range(0, end, chunk):
        b = min(a + chunk, end)
        while i < len(schedule) and schedule[i][0] < b:
            pulse(culture, schedule[i][0], schedule[i][1], schedule[i][2])
            i += 1
        t, c = culture.spikes(a, b - a)
        ts.append(t)
        ch.append(c)
    return culture, np.concatenate(ts), np.concatenate(ch)


def place_code_schedule(ball_bin, paddle_bin, seconds, rate_hz=20.0):
    s = LAYOUT.electrodes[f"s{ball_bin}"][0]
    p = LAYOUT.electrodes[f"p{paddle_bin}"][0]
    period = int(FRAMES_PER_SECOND / rate_hz)
    end = int(seconds * FRAMES_PER_SECOND)
    return [(t, s, SENSORY_UA) for t in range(0, end, period)] + \
           [(t, p, SENSORY_UA) for t in range(period // 2, end, int(FRAMES_PER_SECOND / 20))], end


def motor_counts(ch):
    return int(np.isin(ch, LAYOUT.motor["up"]).sum()), int(np.isin(ch, LAYOUT.motor["down"]).sum())


# ---------------------------------------------------------------------------------------- determinism
def test_same_seed_same_spikes_and_another_seed_other_spikes():
    schedule, end = place_code_schedule(5, 2, 3.0)
    _, t1, c1 = drive(7, schedule, end)
    _, t2, c2 = drive(7, schedule, end)
    _, t3, c3 = drive(8, schedule, end)
    assert t1.size > 100
    assert np.array_equal(t1, t2) and np.array_equal(c1, c2)
    assert not (t1.size == t3.size and np.array_equal(t1, t3) and np.array_equal(c1, c3))


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
@pytest.mark.parametrize("chunk", [1, 97, 1024, 1500, 7000])
def test_spikes_do_not_depend_on_the_simulators_block_size(chunk):
    schedule, end = place_code_schedule(6, 1, 1.2)
    _, t_ref, c_ref = drive(3, schedule, end, chunk=1500)
    _, t, c = drive(3, schedule, end, chunk=chunk)
    assert np.array_equal(t, t_ref) and np.array_equal(c, c_ref)


def test_spikes_are_in_range_sorted_and_channels_valid():
    schedule, end = place_code_schedule(3, 3, 1.0)
    culture = Culture(LAYOUT, 1)
    for ts, ch, cur in sorted(schedule):
        pulse(culture, ts, ch, cur)
    t, c = culture.spikes(0, 700)
    assert t.size == 0 or (t.min() >= 0 and t.max() < 700)
    t, c = culture.spikes(700, end - 700)
    assert np.all(np.diff(t) >= 0) and np.all((t >= 700) & (t < end))
    assert np.all((c >= 0) & (c < 64))


# ---------------------------------------------------------------------------------------- spontaneous activity
def test_spontaneous_rate_is_about_one_hertz_and_ground_and_reference_are_silent():
    seconds = 60
    culture = Culture(LAYOUT, 11)
    t, c = read_all(culture, 0, seconds * FRAMES_PER_SECOND, 25_000)
    counts = np.bincount(c, minlength=64)
    assert counts[list(SILENT_CHANNELS)].sum() == 0
    live = np.setdiff1d(np.arange(64), SILENT_CHANNELS)
    rate = counts[live].sum() / live.size / seconds
    assert 0.85 < rate < 1.15, rate  # Poisson: 59 channels x 60 s x 1 Hz = 3540 spikes, sd ~ 1.7 %
    # ... and spread over channels as a Poisson process would be (no channel far off)
    assert counts[live].max() < 60 * 1.0 + 6 * math.sqrt(60)


# ---------------------------------------------------------------------------------------- evoked responses
def test_a_pulse_evokes_spikes_on_its_channel_and_neighbours_5_to_20_ms_later():
    ch = LAYOUT.electrodes["s3"][0]  # column 3, row 3: all 8 neighbours are recording channels
    col, row = divmod(ch, 8)
    near = {ch} | {(col + dc) * 8 + row + dr for dc in (-1, 0, 1) for dr in (-1, 0, 1)}
    params = {"spont_rate_hz": 0.0, "motor_gain_hz": 0.0}
    gap = FRAMES_PER_SECOND  # 1 s apart: fully recovered each time
    schedule = [(k * gap, ch, SENSORY_UA) for k in range(200)]
    _, t, c = drive(5, schedule, 200 * gap, params=params)
    assert set(c.tolist()) <= near and ch in set(c.tolist())
    latency_ms = (t % gap) / MS
    assert latency_ms.min() >= 5 and latency_ms.max() <= 20
    # per pulse: the stimulated channel answers with p ~ 0.8 x efficacy (~0.985 at 225 pC)
    own = np.sum(c == ch) / 200
    assert 0.65 < own < 0.92, own


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_weak_pulses_evoke_almost_nothing_and_strong_ones_more():
    ch = LAYOUT.electrodes["s4"][0]
    params = {"spont_rate_hz": 0.0, "motor_gain_hz": 0.0}
    gap = FRAMES_PER_SECOND // 2
    weak = [(k * gap, ch, 0.1) for k in range(200)]  # 0.1 uA x 200 us = 20 pC, far below the 100 pC midpoint
    strong = [(k * gap, ch, 2.25) for k in range(200)]
    _, t_weak, _ = drive(2, weak, 200 * gap, params=params)
    _, t_strong, _ = drive(2, strong, 200 * gap, params=params)
    assert t_weak.size < 0.12 * t_strong.size  # the logistic curve: 0.07 of the efficacy at 20 pC vs 1.0 at 450 pC
    assert t_strong.size > 200 * 2  # several channels per pulse


def test_refractoriness_no_two_spikes_on_a_channel_closer_than_the_refractory_period():
    # the strongest drive the rig makes: 100 Hz bursts on all sensory electrodes, and motor drive at its cap
    sensory = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
    schedule = [(k * 250, ch, 2.25) for k in range(400) for ch in sensory]
    params = {"spont_rate_hz": 50.0}
    _, t, c = drive(4, schedule, 400 * 250 + 25_000, params=params)
    refractory = math.ceil(CultureParams().refractory_us / 40)
    for ch in np.unique(c):
        times = t[c == ch]
        assert times.size < 2 or np.diff(times).min() >= refractory


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_evoked_response_recovers_after_a_previous_evoked_spike():
    """Pulses 6 ms apart find the channel still recovering: fewer answers per pulse than pulses 1 s apart."""
    ch = LAYOUT.electrodes["s5"][0]
    params = {"spont_rate_hz": 0.0, "motor_gain_hz": 0.0}
    fast = [(k * 150, ch, SENSORY_UA) for k in range(300)]
    slow = [(k * FRAMES_PER_SECOND, ch, SENSORY_UA) for k in range(300)]
    _, t_fast, c_fast = drive(9, fast, 300 * 150 + 1000, params=params)
    _, t_slow, c_slow = drive(9, slow, 300 * FRAMES_PER_SECOND, params=params)
    assert np.sum(c_fast == ch) < 0.8 * np.sum(c_slow == ch)


# ---------------------------------------------------------------------------------------- topography
@pytest.mark.parametrize("ball,paddle", [(7, 0), (5, 2), (6, 4), (2, 6), (0, 7), (1, 3)])
def test_motor_regions_favour_moving_toward_the_ball(ball, paddle):
    schedule, end = place_code_schedule(ball, paddle, 4.0)
    _, _, c = drive(1, schedule, end)
    up, down = motor_counts(c)
    favoured, other = (up, down) if ball > paddle else (down, up)
    # the default projection is partial (topography 0.3): a clear majority two bins apart, most of it far apart
    assert favoured > (2.0 if abs(ball - paddle) >= 5 else 1.3) * other + 10, (up, down)


def test_level_ball_and_paddle_drive_both_regions_alike():
    schedule, end = place_code_schedule(4, 4, 6.0)
    _, _, c = drive(1, schedule, end)
    up, down = motor_counts(c)
    assert abs(up - down) < 0.25 * (up + down), (up, down)


def test_without_topography_the_ball_does_not_choose_the_region():
    schedule, end = place_code_schedule(7, 0, 6.0)
    _, _, c = drive(1, schedule, end, params={"topography": 0.0})
    up, down = motor_counts(c)
    assert abs(up - down) < 0.25 * (up + down), (up, down)


def test_depression_makes_the_drive_nearly_independent_of_the_rate_code():
    """4 Hz vs 41 Hz on the same electrode: a 10x rate, far less than 10x the motor drive (Tsodyks-Markram)."""
    def up_count(rate):
        s = LAYOUT.electrodes["s7"][0]
        end = 6 * FRAMES_PER_SECOND
        period = int(FRAMES_PER_SECOND / rate)
        _, _, c = drive(1, [(t, s, SENSORY_UA) for t in range(0, end, period)], end)
        return motor_counts(c)[0]
    slow, fast = up_count(4.0), up_count(41.0)
    assert fast > slow and fast < 2.5 * slow, (slow, fast)


def test_weights_are_the_documented_projection():
    w = topographic_weights(1.0)
    assert w[7, 0] == 1.0 and w[7, 1] == 0.0 and w[0, 0] == 0.0  # s7 -> up, s0 -> down
    assert w[8, 0] == 1.0 and w[15, 1] == 1.0  # p0 -> up, p7 -> down
    assert np.allclose(w.sum(axis=1), 1.0)
    assert np.allclose(topographic_weights(0.0), 0.5)
    assert np.allclose(topographic_weights(0.3), 0.3 * w + 0.35)


# ---------------------------------------------------------------------------------------- through the bridge
def test_bridge_on_the_direct_culture_moves_the_paddle_toward_the_ball():
    layout = load_layout(None)
    culture = Culture(CultureLayout.of(layout), 3)
    device = DirectCultureDevice(culture)
    bridge = ClBridge(BridgeSettings(source="culture"), layout, device)
    motors = {}
    for tick in range(100):  # 6 s: the ball high (s6), the paddle low (p1), then reversed
        ball, paddle = (6, 1) if tick < 50 else (1, 6)
        frame = Frame.from_channels(tick, FrameKind.SENSORY, {f"s{ball}": (30.0, 75.0, 200.0),
                                                               f"p{paddle}": (20.0, 75.0, 200.0)})
        step = bridge.on_frame(frame, device.window_start(tick))
        motors[tick] = step.motor
    first = [motors[t] for t in range(10, 50)]
    second = [motors[t] for t in range(60, 100)]
    assert np.mean(first) > 0.5 and np.mean(second) < -0.5, (np.mean(first), np.mean(second))
    assert not bridge.refused


# ---------------------------------------------------------------------------------------- plasticity
def _feedback_run(plasticity, feedback):
    """1 s of play with the ball high and the paddle low (up fires), then a feedback."""
    sensory = [LAYOUT.electrodes[f"s{i}"][0] for i in range(8)]
    schedule, end = place_code_schedule(6, 1, 1.0)
    if feedback == "predictable":  # the rig's hit burst: all 8 together, 100 Hz for 100 ms
        schedule += [(end + k * 250, ch, SENSORY_UA) for k in range(10) for ch in sensory]
    else:  # the rig's miss feedback: lone 150 mV pulses at 5 Hz on random sensory electrodes, no proprioception
        rng = np.random.default_rng(0)
        schedule += [(end + 5000 + k * 5000, sensory[rng.integers(8)], 2.25) for k in range(5)]
    culture, _, _ = drive(2, schedule, end + 30_000, plasticity=plasticity)
    return culture


def test_predictable_feedback_strengthens_the_pairings_just_used():
    before = topographic_weights(CultureParams().topography)
    grown = _feedback_run(True, "predictable")
    assert grown.stats["predictable"] == 1
    s6 = 6  # input index of s6; column 0 = up
    assert grown.weights[s6, 0] > before[s6, 0]
    assert np.allclose(grown.weights.sum(axis=1), 1.0)
    still = _feedback_run(False, "predictable")
    assert still.stats["predictable"] == 1 and np.array_equal(still.weights, before)


def test_unpredictable_feedback_weakens_them_and_counts_a_train_once():
    before = topographic_weights(CultureParams().topography)
    shrunk = _feedback_run(True, "unpredictable")
    assert shrunk.stats["unpredictable"] == 1  # five lone pulses 200 ms apart are one unpredictable event
    assert shrunk.weights[6, 0] < before[6, 0]


def test_sensory_pulses_during_play_are_not_feedback():
    schedule, end = place_code_schedule(3, 5, 3.0)
    culture, _, _ = drive(2, schedule, end, plasticity=True)
    assert culture.stats["predictable"] == culture.stats["unpredictable"] == 0
    assert np.array_equal(culture.weights, topographic_weights(CultureParams().topography))


# ---------------------------------------------------------------------------------------- configuration
def test_config_round_trip_and_bad_values_fail_in_one_line():
    cfg = culture_config(load_layout(None), plasticity=True, params={"motor_gain_hz": 100.0})
    assert CultureLayout.from_dict(cfg["layout"]) == LAYOUT
    assert cfg["plasticity"] is True and CultureParams.from_dict(cfg["params"]).motor_gain_hz == 100.0
    for bad, match in (({"spont_rate_hz": -1}, "spont_rate_hz"), ({"p_adjacent": 1.5}, "p_adjacent"),
                       ({"nonsense": 1}, "unknown culture parameter"), ({"stim_to_network_us": 100}, "two network"),
                       ({"latency_min_us": 30000.0}, "latency_max_us")):
        with pytest.raises(ValueError, match=match) as err:
            CultureParams.from_dict(bad)
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="both"):
        CultureLayout.from_dict({"electrodes": {**cfg["layout"]["electrodes"], "s0": [12]},
                                 "motor": cfg["layout"]["motor"]})
    with pytest.raises(ValueError, match="seed"):
        Culture(LAYOUT, -1)


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_a_minute_of_dense_play_like_stimulation_is_taken_whole():
    """About 4 pulses per 60 ms window for a minute, as accelerated sessions give: every pulse is counted, the
    stimulated electrode answers above its spontaneous rate in every 10 s of the minute (not only at the start),
    and the spikes stay in order and in range. What this costs in CPU is a benchmark, not a test:
    bench/bench_culture.py --projection."""
    schedule, end = place_code_schedule(5, 2, 60.0, rate_hz=41.0)
    culture, t, c = drive(1, schedule, end)
    assert culture.stats["pulses"] == len(schedule)
    stimulated = LAYOUT.electrodes["s5"][0]
    per_10_s = np.bincount(t[c == stimulated] // (10 * FRAMES_PER_SECOND), minlength=6)
    assert per_10_s.size == 6 and (per_10_s > 2 * 10 * 1.0).all(), per_10_s  # > twice 10 s x 1 Hz spontaneous
    assert np.all(np.diff(t) >= 0) and t.min() >= 0 and t.max() < end
    assert STEP_FRAMES == 25


# ---------------------------------------------------------------------------------------- whole sessions
def _direct_session(seed, minutes, **params):
    """The rig's game and encoder (built as rig/loop.py builds them) with the bridge on the direct culture."""
    from pong_game_node.game import Action
    from rig.loop import SessionConfig
    from rig_interfaces.config import build_encoder, build_game
    from rig_interfaces.contract import CMD_THRESHOLD

    cfg = SessionConfig(seed=seed, agent="random", episodes=None, minutes=minutes)
    layout = load_layout(None)
    game, encoder = build_game(cfg), build_encoder(cfg)
    device = DirectCultureDevice(Culture(CultureLayout.of(layout), 100 + seed, CultureParams(**params)))
    bridge = ClBridge(BridgeSettings(source="culture"), layout, device)
    state = game.state
    while True:
        action = Action.STAY
        for frame in encoder.encode(state):
            motor = bridge.on_frame(frame, device.window_start(frame.tick)).motor
            if motor is not None:
                action = Action.UP if motor > CMD_THRESHOLD else Action.DOWN if motor < -CMD_THRESHOLD else Action.STAY
        if cfg.length.over(game):
            break
        state = game.step(action)
    return game.state.total_hits / (len(game.episodes) + 1)


def _random_session(seed, minutes):
    from rig.loop import SessionConfig, run_session

    result = run_session(SessionConfig(seed=seed, agent="random", episodes=None, minutes=minutes))
    return sum(e.hits for e in result.episodes) / (len(result.episodes) + 1)


@pytest.mark.slow  # out of the fast tier: seconds of CPU (issue 17's measurement)
def test_the_culture_plays_above_the_random_agent_and_not_without_its_projection():
    seeds, minutes = range(3), 1.5  # here: culture 3.0, flat 0.49, random 0.56 hits per serve
    culture = np.mean([_direct_session(s, minutes) for s in seeds])
    flat = np.mean([_direct_session(s, minutes, topography=0.0) for s in seeds])
    rand = np.mean([_random_session(s, minutes) for s in seeds])
    assert culture > 2 * rand + 0.5, (culture, rand)
    assert flat < culture / 2, (flat, culture)
