"""Stimulation frames -> the generative model's observation: (ball_x_bin, ball_y_bin, paddle_y_bin).

The inverse of stim_encoder.encoding for sensory frames. Feedback frames decode to the outcome they signal
(predictable -> hit, unpredictable -> miss), which is how an agent learns: like a culture on the rig, it is
told about hits and misses only through its stimulation.
"""
from __future__ import annotations

import enum
import math
from typing import NamedTuple, Optional

from stim_encoder.encoding import (
    ELECTRODES, MAX_RATE_HZ, MIN_RATE_HZ, N_BALL_X_BINS, N_BALL_Y_BINS, N_PADDLE_Y_BINS, N_SENSORY, Frame, FrameKind,
)

_isfinite = math.isfinite

N_STATES = N_BALL_X_BINS * N_BALL_Y_BINS * N_PADDLE_Y_BINS  # 2432


class DecodeError(ValueError):
    """A frame that no encoder of this rig could have produced."""


class Observation(NamedTuple):
    ball_x_bin: int  # 0..37, 0 nearest the paddle
    ball_y_bin: int  # 0..7, 0 at the bottom
    paddle_y_bin: int  # 0..7, 0 at the bottom

    @property
    def index(self) -> int:
        """Joint state index 0..2431 (ball-x major, paddle-y minor)."""
        return (self.ball_x_bin * N_BALL_Y_BINS + self.ball_y_bin) * N_PADDLE_Y_BINS + self.paddle_y_bin

    @staticmethod
    def from_index(index: int) -> "Observation":
        if not 0 <= index < N_STATES:
            raise ValueError(f"state index {index} outside 0..{N_STATES - 1}")
        rest, py = divmod(index, N_PADDLE_Y_BINS)
        bx, by = divmod(rest, N_BALL_Y_BINS)
        return Observation(bx, by, py)


class Outcome(str, enum.Enum):
    """How a rally attempt ended, as an agent learns it: from the feedback stimulation alone."""

    HIT = "hit"  # signalled by predictable stimulation
    MISS = "miss"  # signalled by unpredictable stimulation

    def __str__(self) -> str:  # the value, as on the wire
        return self.value


OUTCOME_OF_KIND = {FrameKind.PREDICTABLE: Outcome.HIT, FrameKind.UNPREDICTABLE: Outcome.MISS}


class Decoded(NamedTuple):
    kind: FrameKind
    observation: Optional[Observation]  # set for sensory frames only
    outcome: Optional[Outcome]  # HIT for predictable, MISS for unpredictable feedback, else None


def decode(frame: Frame) -> Decoded:
    """Decode one frame; raise DecodeError for anything malformed."""
    kind = frame.kind
    if kind.__class__ is not FrameKind:
        try:
            kind = FrameKind(kind)
        except ValueError:
            raise DecodeError(f"unknown frame kind {frame.kind!r}") from None
    n = len(ELECTRODES)
    rates = frame.rate_hz
    if not (len(rates) == len(frame.amplitude_mv) == len(frame.pulse_width_us) == n):
        raise DecodeError(f"a frame has {n} channels per field, got {len(rates)}")
    values = rates + frame.amplitude_mv + frame.pulse_width_us
    # every value checked; C-level loops for the common case, the Python scan only to name the offender
    if not (all(map(_isfinite, values)) and min(values) >= 0):
        for v in values:
            if not math.isfinite(v) or v < 0:
                raise DecodeError(f"channel value {v!r} is not a finite non-negative number")
    if kind in OUTCOME_OF_KIND:
        return Decoded(kind, None, OUTCOME_OF_KIND[kind])
    if kind == FrameKind.NONE:
        return Decoded(kind, None, None)
    sensory = [i for i, r in enumerate(rates[:N_SENSORY]) if r > 0]
    proprio = [i for i, r in enumerate(rates[N_SENSORY:]) if r > 0]
    if len(sensory) != 1 or len(proprio) != 1:
        raise DecodeError(f"a sensory frame stimulates one sensory and one proprioceptive electrode, "
                          f"got {len(sensory)} and {len(proprio)}")
    rate = frame.rate_hz[sensory[0]]
    if rate != round(rate) or not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise DecodeError(f"ball-x rate {rate!r} Hz is not one of the 38 integer rates 4-41 Hz")
    bx = int(MAX_RATE_HZ - rate)
    if not (0 <= sensory[0] < N_BALL_Y_BINS and 0 <= proprio[0] < N_PADDLE_Y_BINS):
        raise DecodeError("electrode index out of range")
    return Decoded(kind, Observation(bx, sensory[0], proprio[0]), None)


class FeedbackGate:
    """Turns feedback frames into outcomes, once per outcome: the 20 pulses of one miss sequence are one miss.

    A miss is reported on the first unpredictable frame after a sensory (or empty) frame; further pulses of
    the same sequence report nothing. Every predictable frame is one hit.
    """

    def __init__(self) -> None:
        self._in_miss = False

    def outcome(self, decoded: Decoded) -> Optional[Outcome]:
        if decoded.outcome == Outcome.MISS:
            first = not self._in_miss
            self._in_miss = True
            return Outcome.MISS if first else None
        if decoded.outcome is None:
            self._in_miss = False
        return decoded.outcome
