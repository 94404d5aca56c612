"""Where a LOCKSTEP tick's wall time goes, hop by hop, read from a session's MCAP.

    .venv/bin/python bench/loop_hops.py runs/<session>/session.mcap

In LOCKSTEP a tick is one serial round: the game publishes /pong/state, the encoder answers with /stim/frame,
the agent (or the CL bridge, with the device inside) answers with /paddle/cmd, and the game steps and publishes
the next /pong/state. For every tick that had a frame and a command, the three hops are taken from the times the
recorder received each message (the MCAP's log times):

    encoder  state(k) -> its first frame         the encoder's work, and two DDS deliveries
    agent    that frame -> the tick's last command   the agent's work (the bridge: plan, gate, the SDK's stim
                                                  queue and read, the simulator's producer making the window)
    game     that command -> state(k + 1)         the game's step, and two DDS deliveries

Each hop includes the difference between the recorder's delays for its two messages, which is small when the
recorder keeps up (it is not in the loop) and grows when it is short of CPU. Ticks with no command (the
game's wait after a miss) are left out. Prints medians and 90th percentiles in microseconds.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Dict, List

HOPS = ("encoder", "agent", "game")
STATE, FRAME, CMD = "/pong/state", "/stim/frame", "/paddle/cmd"


def receive_times(path: Path) -> Dict[str, List[int]]:
    """topic -> the recorder's receive times (ns) of its messages, in order, for the loop's three topics."""
    from mcap.reader import make_reader

    times: Dict[str, List[int]] = {STATE: [], FRAME: [], CMD: []}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(times)):
            times[channel.topic].append(message.log_time)
    return {topic: sorted(t) for topic, t in times.items()}


def tick_hops(times: Dict[str, List[int]]) -> Dict[str, List[float]]:
    """hop -> its duration (us) in each tick that had a frame and a command (see the module's docstring)."""
    import bisect

    states, frames, cmds = times[STATE], times[FRAME], times[CMD]
    hops: Dict[str, List[float]] = {h: [] for h in HOPS}
    for now, nxt in zip(states, states[1:]):
        f = bisect.bisect_left(frames, now)
        c_end = bisect.bisect_left(cmds, nxt)
        if f >= len(frames) or frames[f] >= nxt or c_end == 0 or cmds[c_end - 1] < frames[f]:
            continue  # no frame, or no command, in this tick
        cmd = cmds[c_end - 1]
        hops["encoder"].append((frames[f] - now) / 1e3)
        hops["agent"].append((cmd - frames[f]) / 1e3)
        hops["game"].append((nxt - cmd) / 1e3)
    return hops


def percentile(values: List[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))] if ordered else float("nan")


def summary(path: Path) -> str:
    """One line: each hop's median (p90) in us, over the ticks counted."""
    hops = tick_hops(receive_times(path))
    n = len(hops["agent"])
    if n == 0:
        return "hops: no tick with a frame and a command"
    parts = [f"{h} {percentile(v, 0.5):5.0f} ({percentile(v, 0.9):5.0f})" for h, v in hops.items()]
    return f"hops, median (p90) us over {n} ticks: " + "  ".join(parts)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("mcap", type=Path, help="a session's session.mcap")
    args = parser.parse_args(argv)
    if not args.mcap.is_file():
        parser.error(f"no such file: {args.mcap}")
    try:
        print(summary(args.mcap))
    except Exception as exc:  # not an MCAP, or a truncated one: one line
        print(f"cannot read {args.mcap}: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
