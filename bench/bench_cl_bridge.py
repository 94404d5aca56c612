"""The CL bridge without ROS: its work per frame, accelerated sessions per minute, and the evidence of issue 9.

    PYTHONPATH=$PWD /tmp/clvenv/bin/python bench/bench_cl_bridge.py bench            # work per frame, speed
    PYTHONPATH=$PWD /tmp/clvenv/bin/python bench/bench_cl_bridge.py evidence --seeds 20 --minutes 4
    unshare -n sh -c 'ip link set lo up; .venv-cl/bin/python bench/bench_cl_bridge.py graph --minutes 1'

Needs Python >= 3.12 with cl-sdk >= 1.0.0 (the `cl` extra). Each session is the rig's in-process loop (the game
and the encoder built by rig_interfaces.config, as rig/loop.py builds them) with the bridge in place of the
agent: every frame goes through cl_bridge.bridge.ClBridge (plan -> gate -> stimulate -> read -> decode) and a
real cl-sdk simulator (cl_bridge.device.ClDevice) in accelerated time, on the SDK's noise source or on the
responsive culture (cl_bridge.culture_source). A sensory / none frame's motor signal becomes the paddle command
by the contract's threshold (rig_interfaces.contract.CMD_THRESHOLD), exactly as the game node reads /paddle/cmd.

bench:    per frame, the bridge's own work (scheduler + gate + decode) and the device's (SDK calls and the
          simulator producing the window), in us; accelerated sessions per minute at the given length.
graph:    ticks/s through the ROS 2 graph (`rig run --agent cl`, LOCKSTEP, culture source) for each culture
          model, each way of waiting on cl-sdk's simulator (RIG_CL_SIM_WAITS: spin = the SDK's own busy wait,
          polite = cl_bridge.sim_waits) and each rclpy executor (RIG_EXECUTOR: classic, events), with the CPU
          each process spent per tick while the game played, the CPU model and /proc/loadavg; and whether every
          variant gave the same table (DDS needs loopback: run it inside `unshare -n`, as above); and where
          a tick's wall time went, hop by hop (bench/loop_hops.py).
evidence: hits per rally over N seeds for the noise source, the culture (with and without plasticity) and the
          rig's random agent (rig.loop.run_session), with a paired comparison against random.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from loop_hops import summary as hop_summary  # noqa: E402  bench/loop_hops.py
from procfs import cpu_model, loadavg  # noqa: E402  bench/procfs.py (this script's folder is on sys.path)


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


# ------------------------------------------------------------------------------------------ through the graph
GRAPH_PROCESSES = {"cl_bridge.node": "bridge", "cl-data-producer": "producer", "pong_game_node": "game",
                   "stim_encoder": "encoder", "recorder.node": "recorder", "rig.cli": "rig"}
CLOCK_TICKS = os.sysconf("SC_CLK_TCK")



class CpuSampler(threading.Thread):
    """Samples the CPU time (user + system) of the session's processes (named by GRAPH_PROCESSES, found by their
    command line, which holds `marker`) every `period_s`: a series per process, read after the session."""

    def __init__(self, marker: str, period_s: float = 0.1) -> None:
        super().__init__(daemon=True)
        self.marker, self.period_s = marker, period_s
        self.series: Dict[str, List] = {}  # pid -> [(t, cpu_s)], its name in self.names
        self.names: Dict[str, str] = {}
        self.stop = threading.Event()

    def run(self) -> None:
        while not self.stop.wait(self.period_s):
            now = time.monotonic()
            for pid in os.listdir("/proc"):
                if not pid.isdigit():
                    continue
                try:
                    with open(f"/proc/{pid}/cmdline", "rb") as f:
                        cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
                    if self.marker not in cmd:
                        continue
                    name = next((v for k, v in GRAPH_PROCESSES.items() if k in cmd), None)
                    if name is None:
                        continue
                    with open(f"/proc/{pid}/stat") as f:
                        fields = f.read().rsplit(")", 1)[1].split()
                except OSError:
                    continue
                self.names[pid] = name
                self.series.setdefault(pid, []).append((now, (int(fields[11]) + int(fields[12])) / CLOCK_TICKS))

    def cpu_between(self, t0: float, t1: float) -> Dict[str, float]:
        """CPU seconds each named process spent in [t0, t1] (linear between samples)."""
        def at(series, t):
            if t <= series[0][0]:
                return series[0][1]
            for (ta, ca), (tb, cb) in zip(series, series[1:]):
                if ta <= t <= tb:
                    return ca + (cb - ca) * (t - ta) / (tb - ta) if tb > ta else cb
            return series[-1][1]
        out: Dict[str, float] = {}
        for pid, series in self.series.items():
            out[self.names[pid]] = out.get(self.names[pid], 0.0) + at(series, t1) - at(series, t0)
        return out

    def play_end(self) -> Optional[float]:
        """When the encoder last worked: it works only while the game plays."""
        ends = [next((t for (t, c), (_, c0) in zip(reversed(s), reversed(s[:-1])) if c > c0), None)
                for pid, s in self.series.items() if self.names[pid] == "encoder" and len(s) > 1]
        ends = [t for t in ends if t is not None]
        return max(ends) if ends else None


def play_graph(seed: int, minutes: float, model: str, waits: str, executor: str, rig_python: str,
               out: Path) -> dict:
    """One `rig run --agent cl` session through the graph; its speed, CPU per tick while playing, and table."""
    env = dict(os.environ, RIG_CL_SIM_WAITS=waits, RIG_EXECUTOR=executor)
    marker = str(out)
    cmd = [rig_python, "-m", "rig.cli", "run", "--agent", "cl", "--agent-param", "source=culture",
           "--agent-param", f"culture_model={model}", "--minutes", f"{minutes:g}", "--seed", str(seed),
           "--out", marker, "--no-progress"]
    sampler = CpuSampler(marker=str(ROOT))
    load_before = loadavg()
    sampler.start()
    t0 = time.monotonic()
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    sampler.stop.set()
    sampler.join()
    if done.returncode != 0 or not (out / "metrics.json").exists():
        raise RuntimeError(f"rig run failed ({done.returncode}): {done.stdout[-400:]} {done.stderr[-400:]}")
    metrics = json.loads((out / "metrics.json").read_text())
    end = metrics["game_end_statistics"]
    ticks, play_s = float(end["ticks"]), float(end["play_wall_s"])
    play_end = sampler.play_end()
    cpu = sampler.cpu_between(play_end - play_s, play_end) if play_end is not None else {}
    return {"seed": seed, "model": model, "waits": waits, "executor": executor, "ticks": ticks, "play_s": play_s, "wall_s": wall,
            "ticks_per_s": ticks / play_s, "ticks_per_s_wall": metrics.get("ticks_per_s_wall"),
            "cpu_ms_per_tick": {k: v / ticks * 1e3 for k, v in cpu.items()},
            "status": metrics.get("status"), "load_before": load_before, "load_after": loadavg(),
            "hops": hop_summary(out / "session.mcap"),
            "table": [metrics.get("metrics"), (out / "episodes.csv").read_text(), metrics.get("message_counts")]}


def graph(args) -> None:
    rig_python = args.rig_python or next((str(p) for p in (ROOT / ".venv/bin/python",) if p.exists()),
                                         sys.executable)
    print(f"graph: {args.minutes:g} simulated min per session, seeds {args.seeds}, LOCKSTEP, culture source; "
          f"CPU {cpu_model()} x {os.cpu_count()}; load {loadavg()} at the start")
    print("  ticks/s: the game's ticks over its playing time (play_wall_s); wall: over the whole run incl. start-up;"
          " cpu: ms of CPU per tick while the game played, per process")
    rows = []
    variants = [(w, e) for w in args.waits for e in args.executors]
    with tempfile.TemporaryDirectory(prefix="bench-cl-graph-") as tmp:
        for model in args.models:
            for seed in args.seeds:
                for waits, executor in variants:
                    r = play_graph(seed, args.minutes, model, waits, executor, rig_python,
                                   Path(tmp) / f"{model}-{seed}-{waits}-{executor}")
                    rows.append(r)
                    cpu = "  ".join(f"{k} {v:.2f}" for k, v in sorted(r["cpu_ms_per_tick"].items(),
                                                                      key=lambda kv: -kv[1]))
                    total = sum(v for k, v in r["cpu_ms_per_tick"].items() if k != "rig")
                    print(f"  {model:10s} seed {seed:2d} waits {waits:6s} {executor:7s} {r['ticks_per_s']:6.1f} ticks/s "
                          f"(wall {r['ticks_per_s_wall']:5.1f})  cpu/tick {total:5.2f} ms: {cpu}  "
                          f"load {r['load_before']} -> {r['load_after']}  {r['status']}", flush=True)
                    print(f"    {r['hops']}", flush=True)
    for model in args.models:
        for seed in args.seeds:
            tables = [r["table"] for r in rows if r["model"] == model and r["seed"] == seed]
            same = all(t == tables[0] for t in tables)
            print(f"  {model} seed {seed}: every variant gave the same table, metrics and message counts: {same}")
        for waits, executor in variants:
            speeds = [r["ticks_per_s"] for r in rows
                      if r["model"] == model and (r["waits"], r["executor"]) == (waits, executor)]
            print(f"  {model:10s} waits {waits:6s} executor {executor:7s}: mean {statistics.fmean(speeds):6.1f} "
                  f"ticks/s, range {min(speeds):.1f}-{max(speeds):.1f}, over {len(speeds)} sessions")
    print(f"  load {loadavg()} at the end")
    if args.json:
        Path(args.json).write_text(json.dumps([{k: v for k, v in r.items() if k != "table"} for r in rows], indent=1))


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
    g = sub.add_parser("graph")
    g.add_argument("--minutes", type=float, default=1.0)
    g.add_argument("--seeds", type=int, nargs="+", default=[4])
    g.add_argument("--models", nargs="+", default=["projection", "network"], choices=["projection", "network"])
    g.add_argument("--waits", nargs="+", default=["spin", "polite"], choices=["spin", "polite"])
    g.add_argument("--executors", nargs="+", default=["classic"], choices=["classic", "events"],
                   help="the rclpy executor every node spins (RIG_EXECUTOR, rig_interfaces.runtime)")
    g.add_argument("--rig-python", default="", help="the interpreter for rig (default .venv/bin/python)")
    g.add_argument("--json", default="")
    args = parser.parse_args(argv)
    {"bench": bench, "evidence": evidence, "graph": graph}[args.what](args)


if __name__ == "__main__":
    main()
