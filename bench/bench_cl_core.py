"""Benchmark of the CL bridge's pure core: the work per frame without a device (prints figures; not a test).

    .venv/bin/python bench/bench_cl_core.py            # ~10 s on one core

The frames of a played session (the real game and encoder, a paddle that follows the ball half the time, so
there are hits and misses) are fed to ClBridge with a null device (stimulate counts, read returns zeros), so
the figure is plan + gate + decode only. Reported per frame kind: frames, pulses per frame, and the median over
repeats of the mean CPU time per frame in microseconds (thread CPU time, so that other processes on a busy
machine inflate it less than wall time).
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from cl_bridge.bridge import ClBridge  # noqa: E402
from cl_bridge.layout import load_layout  # noqa: E402
from cl_bridge.settings import BridgeSettings  # noqa: E402
from pong_game_node.game import Action, PongGame  # noqa: E402
from stim_encoder.encoding import FrameKind, StimEncoder  # noqa: E402

TICKS = 20_000  # 20 minutes of rig time
REPEATS = 5
WINDOW = 1500  # CL frames per 60 ms window


class NullDevice:
    frames_per_window = WINDOW

    def stimulate(self, pulses, window_start_ts):
        return len(pulses)

    def read_spike_counts(self, from_ts, n_frames):
        return np.zeros(64, dtype=np.int64)


def session_frames():
    game, encoder = PongGame(), StimEncoder()
    state = game.reset(seed=1)
    encoder.reset(seed=2)
    frames = []
    for _ in range(TICKS):
        frames += encoder.encode(state)
        chase = Action.UP if state.ball_y > state.paddle_y else Action.DOWN
        state = game.step(chase if (state.tick // 200) % 2 else Action.STAY)
    return frames


def main() -> None:
    frames = session_frames()
    per_kind = {k: [] for k in FrameKind}
    pulses = {k: 0 for k in FrameKind}
    for repeat in range(REPEATS):
        bridge = ClBridge(BridgeSettings(), load_layout(), NullDevice())
        spent = {k: 0.0 for k in FrameKind}
        for f in frames:
            t = time.thread_time()
            step = bridge.on_frame(f, f.tick * WINDOW)
            spent[f.kind] += time.thread_time() - t
            if repeat == 0:
                pulses[f.kind] += len(step.delivered)
        for k in FrameKind:
            n = sum(1 for f in frames if f.kind == k)
            if n:
                per_kind[k].append(spent[k] / n * 1e6)
        assert not bridge.refused, bridge.refused
    print(f"{len(frames)} frames of a {TICKS}-tick session, median of {REPEATS} repeats")
    print(f"{'kind':<14}{'frames':>8}{'pulses/frame':>14}{'CPU us/frame':>14}")
    for k in FrameKind:
        n = sum(1 for f in frames if f.kind == k)
        if n:
            print(f"{k.value:<14}{n:>8}{pulses[k] / n:>14.1f}{statistics.median(per_kind[k]):>14.1f}")


if __name__ == "__main__":
    main()
