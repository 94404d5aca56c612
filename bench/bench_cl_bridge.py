"""The CL bridge without ROS: its work per frame, accelerated sessions per minute, and the evidence of issue 9.

    PYTHONPATH=$PWD /tmp/clvenv/bin/python bench/bench_cl_bridge.py bench            # work per frame, speed
    PYTHONPATH=$PWD /tmp/clvenv/bin/python bench/bench_cl_bridge.py evidence --seeds 20 --minutes 4

Needs Python >= 3.12 with cl-sdk >= 1.0.0 (the `cl` extra). Each session is the rig's in-process loop (the game
and the encoder built by rig_interfaces.config, as rig/loop.py builds them) with the bridge in place of the
agent: every frame goes through cl_bridge.bridge.ClBridge (plan -> gate -> stimulate -> read -> decode) and a
real cl-sdk simulator (cl_bridge.device.ClDevice) in accelerated time, on the SDK's noise source or on the
responsive culture (cl_bridge.culture_source). A sensory / none frame's motor signal becomes the paddle command
by the contract's threshold (rig_interfaces.contract.CMD_THRESHOLD), exactly as the game node reads /paddle/cmd.

bench:    per frame, the bridge's own work (scheduler + gate + decode) and the device's (SDK calls and the
          simulator producing the window), in us; accelerated sessions per minute at the given length.
evidence: hits per rally over N seeds for the noise source, the culture (with and without plasticity) and the
          rig's random agent (rig.loop.run_session), with a paired comparison against random.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


from cl_bridge.bridge import ClBridge  # noqa: E402
from cl_bridge.culture import culture_config  # noqa: E402
from cl_bridge.device import ClDevice  # noqa: E402
from cl_bridge.layout import load_layout  # noqa: E402
from cl_bridge.settings import BridgeSettings  # noqa: E402
from pong_game_node.game import Action  # noqa: E402
from rig.loop import SessionConfig, run_session  # noqa: E402
from rig_interfaces.config import build_encoder, build_game  # noqa: E402
from rig_interfaces.contract import CMD_THRESHOLD  # noqa: E402
from rig_interfaces.seeding import session_streams  # noqa: E402
from stim_encoder.encoding import FrameKind  # noqa: E402


def action_for(motor: float) -> Action:
    """The game node's reading of a motor signal on /paddle/cmd (rig_interfaces.contract.action_from_cmd)."""
    if motor > CMD_THRESHOLD:
        return Action.UP
    if motor < -CMD_THRESHOLD:
        return Action.DOWN
    return Action.STAY


def device_seed(session_seed: int) -> int:
    """The device's seed from the session's agent stream (the bridge plays the agent's part)."""
    return int(session_streams(session_seed).agent.integers(2**31))


class TimedDevice:
    """Wraps a ClDevice and adds up the time spent in it, to split the bridge's work from the device's."""

    def __init__(self, device: ClDevice) -> None:
        self.device, self.seconds = device, 0.0
        self.frames_per_window = device.frames_per_window

    def stimulate(self, pulses, window_start_ts):
        t = time.perf_counter()
        try:
            return self.device.stimulate(pulses, window_start_ts)
        finally:
            self.seconds += time.perf_counter() - t

    def read_spike_counts(self, from_ts, n_frames):
        t = time.perf_counter()
        try:
            return self.device.read_spike_counts(from_ts, n_frames)
        finally:
            self.seconds += time.perf_counter() - t


@dataclass
class ClSession:
    source: str
    plasticity: bool
    seed: int
    hits: List[int]
    ticks: int
    frames: int
    answered: int
    delivered: int
    refused: Dict[str, int]
    device_refused: Dict[str, int]
    open_s: float
    run_s: float
    bridge_s: float  # inside ClBridge.on_frame, device excluded
    device_s: float  # inside the device (SDK + simulator)
    motor: List[float] = field(default_factory=list)
    total_hits: int = 0  # every hit, the unfinished rally's too
    serves: int = 0  # rallies begun, the unfinished one too

    @property
    def hits_per_rally(self) -> float:
        return statistics.fmean(self.hits) if self.hits else math.nan

    @property
    def hits_per_serve(self) -> float:
        return self.total_hits / self.serves if self.serves else math.nan


class HitCounter:
    """Counts from the frames a session delivers: a hit is a predictable (hit feedback) frame; a session that ends
    on a sensory frame ends inside a rally, which counts as begun. The same for the bridge and for the agents."""

    def __init__(self) -> None:
        self.hits, self.last_kind = 0, None

    def __call__(self, frame) -> None:
        kind = FrameKind(frame.kind)
        self.hits += kind == FrameKind.PREDICTABLE
        self.last_kind = kind

    def serves(self, episodes: int) -> int:
        return episodes + (self.last_kind in (FrameKind.SENSORY, FrameKind.NONE))


def play_cl(seed: int, minutes: float, source: str, plasticity: bool = False) -> ClSession:
    cfg = SessionConfig(seed=seed, agent="random", episodes=None, minutes=minutes)
    settings = BridgeSettings(source=source, plasticity=plasticity)
    layout = load_layout(settings.layout or None)
    game, encoder = build_game(cfg), build_encoder(cfg)
    length = cfg.length
    t_open = time.perf_counter()
    device = ClDevice(seed=device_seed(seed), source=source, accelerated=True,
                      culture_config=culture_config(layout, plasticity), visualisation=False,
                      allowed_channels=layout.stimulable_channels, lead_us=settings.lead_us)
    device.open()
    open_s = time.perf_counter() - t_open
    timed = TimedDevice(device)
    bridge = ClBridge(settings, layout, timed)
    frames = answered = 0
    on_frame_s = 0.0
    counter = HitCounter()
    motors: List[float] = []
    t_run = time.perf_counter()
    try:
        state = game.state
        while True:
            action = Action.STAY
            for frame in encoder.encode(state):
                counter(frame)
                t = time.perf_counter()
                step = bridge.on_frame(frame, device.window_start(frame.tick))
                on_frame_s += time.perf_counter() - t
                frames += 1
                if step.motor is not None:
                    answered += 1
                    motors.append(step.motor)
                    action = action_for(step.motor)
            if length.over(game):
                break
            state = game.step(action)
    finally:
        device_refused = dict(device.refused)
        device.close()
    run_s = time.perf_counter() - t_run
    return ClSession(source, plasticity, seed, [e.hits for e in game.episodes], game.state.tick, frames, answered,
                     bridge.delivered, dict(bridge.refused), device_refused, open_s, run_s,
                     on_frame_s - timed.seconds, timed.seconds, motors, counter.hits,
                     counter.serves(len(game.episodes)))


def play_random(seed: int, minutes: float):
    """The rig's random agent, in the rig's own in-process loop: (hits of each rally, hits per serve)."""
    counter = HitCounter()
    result = run_session(SessionConfig(seed=seed, agent="random", episodes=None, minutes=minutes), on_frame=counter)
    serves = counter.serves(len(result.episodes))
    return [e.hits for e in result.episodes], (counter.hits / serves if serves else math.nan)


def _mean(xs):
    xs = [x for x in xs if not math.isnan(x)]
    return statistics.fmean(xs) if xs else math.nan


def _sd(xs):
    xs = [x for x in xs if not math.isnan(x)]
    return statistics.stdev(xs) if len(xs) > 1 else math.nan


def bench(args) -> None:
    print(f"bench: {args.minutes:g} simulated min per session, seeds {args.seeds}, accelerated time "
          "(noisy figures: the machine is shared)")
    for source in ("noise", "culture"):
        runs = [play_cl(seed, args.minutes, source) for seed in range(args.seeds)]
        frames = sum(r.frames for r in runs)
        per_frame_bridge = sum(r.bridge_s for r in runs) / frames * 1e6
        per_frame_device = sum(r.device_s for r in runs) / frames * 1e6
        per_session = statistics.fmean(r.open_s + r.run_s for r in runs)
        print(f"  {source:8s} frames/session {frames / len(runs):7.0f}  bridge {per_frame_bridge:6.1f} us/frame"
              f"  device {per_frame_device:7.1f} us/frame  open {statistics.fmean(r.open_s for r in runs):4.2f} s"
              f"  session {per_session:5.2f} s -> {60 / per_session:5.1f} sessions/min"
              f"  ({args.minutes * 60 / statistics.fmean(r.run_s for r in runs):5.0f}x realtime)"
              f"  refused {sum(sum(r.refused.values()) for r in runs)}")


def paired(a: List[float], b: List[float]):
    """Mean difference a - b over seeds, its standard error and the sign-test count."""
    d = [x - y for x, y in zip(a, b) if not (math.isnan(x) or math.isnan(y))]
    if len(d) < 2:
        return math.nan, math.nan, 0, len(d)
    return statistics.fmean(d), statistics.stdev(d) / math.sqrt(len(d)), sum(1 for x in d if x > 0), len(d)


def evidence(args) -> None:
    t0 = time.perf_counter()
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    names = ["random", "noise", "culture"] + (["culture+plasticity"] if args.plasticity else [])
    per_rally: Dict[str, List[float]] = {k: [] for k in names}
    per_serve: Dict[str, List[float]] = {k: [] for k in names}
    rallies: Dict[str, int] = {k: 0 for k in names}
    detail = []
    for seed in seeds:
        hits, hps = play_random(seed, args.minutes)
        per_rally["random"].append(_mean(hits))
        per_serve["random"].append(hps)
        rallies["random"] += len(hits)
        line = {"seed": seed, "random": [round(per_rally["random"][-1], 3), round(hps, 3), len(hits)]}
        for name, source, plastic in (("noise", "noise", False), ("culture", "culture", False),
                                      ("culture+plasticity", "culture", True)):
            if name not in names:
                continue
            s = play_cl(seed, args.minutes, source, plastic)
            per_rally[name].append(s.hits_per_rally)
            per_serve[name].append(s.hits_per_serve)
            rallies[name] += len(s.hits)
            line[name] = [round(s.hits_per_rally, 3), round(s.hits_per_serve, 3), len(s.hits)]
            line[name + "_refused"] = sum(s.refused.values()) + sum(s.device_refused.values())
        detail.append(line)
        print("  " + json.dumps(line), flush=True)
    print(f"evidence: {len(seeds)} seeds x {args.minutes:g} simulated min, {time.perf_counter() - t0:.0f} s wall")
    print("  per seed: [hits per completed rally, hits per serve (unfinished rally included), completed rallies]")
    for label, table in (("hits per rally", per_rally), ("hits per serve", per_serve)):
        print(f"  {label} (mean over seeds +- sd over seeds):")
        for name in names:
            print(f"    {name:20s} {_mean(table[name]):6.3f} +- {_sd(table[name]):6.3f}"
                  + (f"   {rallies[name]} completed rallies" if table is per_rally else ""))
        for name in names[1:]:
            m, se, wins, n = paired(table[name], table["random"])
            print(f"    {name:20s} - random: {m:+.3f} +- {se:.3f} (s.e., paired over seeds), "
                  f"above on {wins}/{n} seeds")
    if args.json:
        Path(args.json).write_text(json.dumps({"seeds": seeds, "minutes": args.minutes, "per_rally": per_rally,
                                               "per_serve": per_serve, "detail": detail}, indent=1))


def main(argv: Optional[List[str]] = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="what", required=True)
    b = sub.add_parser("bench")
    b.add_argument("--minutes", type=float, default=2.0)
    b.add_argument("--seeds", type=int, default=3)
    e = sub.add_parser("evidence")
    e.add_argument("--minutes", type=float, default=4.0)
    e.add_argument("--seeds", type=int, default=20)
    e.add_argument("--first-seed", type=int, default=0)
    e.add_argument("--plasticity", action="store_true")
    e.add_argument("--json", default="")
    args = parser.parse_args(argv)
    bench(args) if args.what == "bench" else evidence(args)


if __name__ == "__main__":
    main()
