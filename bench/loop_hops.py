"""Where a LOCKSTEP tick's wall time goes, hop by hop, read from a session's MCAP.

    .venv/bin/python bench/loop_hops.py runs/<session>/session.mcap

In LOCKSTEP a tick is one serial round: the game publishes /pong/state, the encoder answers with /stim/frame,
the agent (or the CL bridge, with the device inside) answers with /paddle/cmd, and the game steps and publishes
the next /pong/state. The messages of one tick carry its stamp (the state's, which the frame and the command
copy), so each tick's messages are found by stamp, whatever order they reached the recorder in. For every tick
that had a frame and a command, the three hops are the differences between the times the recorder received
them (the MCAP's log times):

    encoder  state(k) -> its first frame            the encoder's work, and two DDS deliveries
    agent    that frame -> the tick's last command  the agent's work (the bridge: plan, gate, the SDK's stim
                                                    queue and read, the simulator's producer making the window)
    game     that command -> the next state         the game's step, and two DDS deliveries

Each hop includes the difference between the recorder's delays for its two messages, which is small when the
recorder keeps up (it is not in the loop) and grows when it is short of CPU (a hop can then even come out
negative). Ticks with no command (the game's wait after a miss) are left out. Prints medians and 90th
percentiles in microseconds.
"""
from __future__ import annotations

import argparse
import struct
import sys
from pathlib import Path
from typing import Dict, List, Optional, Tuple

HOPS = ("encoder", "agent", "game")
STATE, FRAME, CMD = "/pong/state", "/stim/frame", "/paddle/cmd"


def header_stamp_ns(cdr: bytes) -> Optional[int]:
    """A stamped message's header.stamp in ns, read from its CDR (4 bytes of encapsulation, int32 sec, uint32
    nanosec, in the byte order the encapsulation names), or None if the bytes cannot hold one."""
    if len(cdr) < 12 or cdr[0] != 0 or cdr[1] not in (0, 1):
        return None
    sec, nanosec = struct.unpack_from("<iI" if cdr[1] == 1 else ">iI", cdr, 4)
    return sec * 1_000_000_000 + nanosec


def receive_times(path: Path) -> Dict[str, List[Tuple[int, int]]]:
    """topic -> (header stamp ns, the recorder's receive time ns) of each message on the loop's three topics."""
    from mcap.reader import make_reader

    times: Dict[str, List[Tuple[int, int]]] = {STATE: [], FRAME: [], CMD: []}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(times)):
            stamp = header_stamp_ns(message.data)
            if stamp is not None:
                times[channel.topic].append((stamp, message.log_time))
    return times


def tick_hops(times: Dict[str, List[Tuple[int, int]]]) -> Dict[str, List[float]]:
    """hop -> its duration (us) in each tick that had a frame and a command (see the module's docstring)."""
    state_at: Dict[int, int] = {}
    for stamp, at in times[STATE]:
        state_at.setdefault(stamp, at)
    first_frame: Dict[int, int] = {}
    for stamp, at in times[FRAME]:
        first_frame[stamp] = min(at, first_frame.get(stamp, at))
    last_cmd: Dict[int, int] = {}
    for stamp, at in times[CMD]:
        last_cmd[stamp] = max(at, last_cmd.get(stamp, at))
    stamps = sorted(state_at)
    hops: Dict[str, List[float]] = {h: [] for h in HOPS}
    for now, nxt in zip(stamps, stamps[1:]):
        if now not in first_frame or now not in last_cmd:
            continue  # no frame, or no command, in this tick
        hops["encoder"].append((first_frame[now] - state_at[now]) / 1e3)
        hops["agent"].append((last_cmd[now] - first_frame[now]) / 1e3)
        hops["game"].append((state_at[nxt] - last_cmd[now]) / 1e3)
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
