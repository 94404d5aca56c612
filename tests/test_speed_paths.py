"""The fast paths of the in-process loop decide exactly what the full, channel-by-channel checks decide."""
from __future__ import annotations

import math
from typing import Optional

import numpy as np
import pytest

from agent_node.agents import make_agent
from agent_node.decoding import DecodeError, decode
from agent_node.player import AgentPlayer, RefusedFrame
from pong_game_node.game import Event, GameState, Phase
from stim_encoder.encoding import (
    ELECTRODES, N_BALL_X_BINS, N_PADDLE_Y_BINS, N_SENSORY, Frame, FrameKind, SafetyEnvelope, StimEncoder,
    StimulusCode, rate_for_ball_x_bin,
)


def violation_reference(env: SafetyEnvelope, frame: Frame) -> Optional[str]:
    """SafetyEnvelope.violation as it was: a Python-level scan of every channel."""
    for name, limit, values in (("amplitude", env.max_amplitude_mv, frame.amplitude_mv),
                                ("rate", env.max_rate_hz, frame.rate_hz),
                                ("pulse width", env.max_pulse_width_us, frame.pulse_width_us)):
        for electrode, v in zip(ELECTRODES, values):
            if not math.isfinite(v) or v < 0:
                return f"{name} on {electrode} is {v!r}: not a finite non-negative number"
            if v > limit:
                return f"{name} on {electrode} is {v:g}, above the limit {limit:g}"
    return None


SPECIAL = [0.0, 0.0, 0.0, 1.0, 75.0, 100.0, 150.0, 200.0, 200.0000001, 1e9, -0.0, -1e-9, math.nan, math.inf,
           -math.inf]


def random_frames(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        fields = []
        for _f in range(3):
            k = len(ELECTRODES) if rng.random() < 0.9 else int(rng.integers(0, 20))
            vals = [SPECIAL[int(rng.integers(len(SPECIAL)))] if rng.random() < 0.2 else float(rng.uniform(0, 160))
                    for _ in range(k)]
            fields.append(tuple(vals))
        yield Frame(0, FrameKind(rng.choice(["sensory", "predictable", "unpredictable", "none"])), *fields)


@pytest.mark.parametrize("env", [SafetyEnvelope(), SafetyEnvelope(140.0, 90.0, 180.0)])
def test_violation_decides_and_words_exactly_as_the_channel_by_channel_scan(env):
    seen = set()
    for frame in random_frames(4000):
        got = env.violation(frame)
        assert got == violation_reference(env, frame)
        seen.add(got is None)
    assert seen == {True, False}


def test_the_direct_sensory_frame_is_the_from_channels_frame():
    enc = StimEncoder(code=StimulusCode(sensory_amplitude_mv=70, pulse_width_us=180, proprio_rate_hz=15))
    for bx in range(N_BALL_X_BINS):
        for by in range(N_SENSORY):
            for py in range(N_PADDLE_Y_BINS):
                got = enc._sensory(7, bx, by, py)
                want = Frame.from_channels(7, FrameKind.SENSORY, {
                    f"s{by}": (rate_for_ball_x_bin(bx), 70, 180), f"p{py}": (15, 70, 180)})
                assert got == want and all(type(v) is float for v in got.rate_hz + got.amplitude_mv)


def state(tick, phase, event=Event.NONE, bx=300.0):
    return GameState(tick, phase, bx, 300.0, -5.0, 1.0, 300.0, 0.0, event, 0, 0, 0)


def test_a_code_partly_outside_the_envelope_is_still_refused_frame_by_frame():
    # the miss feedback's 150 mV is over a 140 mV envelope; the sensory code (75 mV) is inside
    enc = StimEncoder(envelope=SafetyEnvelope(max_amplitude_mv=140.0))
    enc.reset(seed=1)
    assert enc._kinds_inside() == {FrameKind.SENSORY: True, FrameKind.PREDICTABLE: True,
                                   FrameKind.UNPREDICTABLE: False, FrameKind.NONE: True}
    assert [f.kind for f in enc.encode(state(0, Phase.RALLY))] == [FrameKind.SENSORY]
    assert enc.encode(state(1, Phase.WAIT, Event.MISS)) == [] and enc.refused == 1
    assert "amplitude" in enc.last_refusal and "above the limit 140" in enc.last_refusal
    # a sensory rate over the limit: the sensory kind is no longer trusted and the far bins are refused
    enc = StimEncoder(envelope=SafetyEnvelope(max_rate_hz=30.0))
    assert enc._kinds_inside()[FrameKind.SENSORY] is False
    near, far = enc.encode(state(0, Phase.RALLY, bx=10.0)), enc.encode(state(1, Phase.RALLY, bx=590.0))
    assert near == [Frame.empty(0)] and enc.refused == 1 and far[0].kind == FrameKind.SENSORY


def test_replacing_the_code_or_the_envelope_recomputes_the_verdicts():
    enc = StimEncoder()
    assert all(enc._kinds_inside().values())
    enc.envelope = SafetyEnvelope(max_rate_hz=30.0)
    assert enc._kinds_inside()[FrameKind.SENSORY] is False
    enc.envelope = SafetyEnvelope()
    enc.code = StimulusCode(sensory_amplitude_mv=160.0)
    assert enc._kinds_inside()[FrameKind.SENSORY] is False


def test_the_player_checks_every_frame_unless_the_same_envelope_already_did():
    env = SafetyEnvelope(max_amplitude_mv=100.0)
    bad = Frame.from_channels(0, FrameKind.SENSORY, {"s0": (20, 120, 200), "p0": (20, 75, 200)})
    player = AgentPlayer(make_agent("random"), env)
    player.agent.reset(np.random.default_rng(0))
    with pytest.raises(RefusedFrame):
        player.on_frame(bad)  # from a topic: checked
    with pytest.raises(RefusedFrame):
        player.on_frame(bad, checked_by=SafetyEnvelope())  # vouched for by a looser envelope: checked
    with pytest.raises(RefusedFrame):
        player.on_frame(bad, checked_by=SafetyEnvelope(max_amplitude_mv=99.0))  # another envelope: checked
    good = Frame.from_channels(0, FrameKind.SENSORY, {"s0": (20, 75, 200), "p0": (20, 75, 200)})
    assert player.on_frame(good, checked_by=SafetyEnvelope(max_amplitude_mv=100.0)) is not None


def decode_reference(frame: Frame):
    kind = FrameKind(frame.kind)
    for v in frame.rate_hz + frame.amplitude_mv + frame.pulse_width_us:
        if not math.isfinite(v) or v < 0:
            raise DecodeError(f"channel value {v!r} is not a finite non-negative number")
    return kind


def test_decode_refuses_every_non_finite_or_negative_value_with_the_same_message():
    for frame in random_frames(3000, seed=3):
        if not len(frame.rate_hz) == len(frame.amplitude_mv) == len(frame.pulse_width_us) == len(ELECTRODES):
            with pytest.raises(DecodeError):
                decode(frame)
            continue
        try:
            decode_reference(frame)
            want = None
        except DecodeError as e:
            want = str(e)
        try:
            decode(frame)
            got = None
        except DecodeError as e:
            got = str(e)
        if want is not None:
            assert got == want
        else:
            assert got is None or "finite" not in got
