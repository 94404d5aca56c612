"""REALTIME timing of the CL bridge through the graph (issue 19 part 3): what a `rig run --agent cl --realtime`
session measures of itself, per played minute.

    unshare -n sh -c 'ip link set lo up; nice -n 10 .venv/bin/python bench/bench_cl_realtime.py --minutes 2'

Plays `--runs` REALTIME sessions on cl-sdk's simulator (needs .venv-cl, `make setup-cl`) and prints, per run, from
its metrics.json: the bridge's own figures (`devices.agent.realtime`, cl_bridge.realtime.RealtimeFigures: frame ->
its window's start and -> its first pulse, window end -> command, refused-late pulses, lost burst pulses,
ordering errors, read coverage and frames read twice) and the game's (late ticks: rally ticks whose command was
not in by the tick). Also the CPU model and the load average before and after, since every figure is a wall-clock
one and a busy machine makes them worse. Results in docs/cl_bridge.md ("REALTIME timing").
"""
import argparse
import json
import os
import sys
from pathlib import Path
from tempfile import mkdtemp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from procfs import cpu_model, loadavg  # noqa: E402  bench/procfs.py (this script's folder is on sys.path)

from rig.session import run_graph_session  # noqa: E402
from rig_interfaces.config import SessionConfig  # noqa: E402



def one_run(minutes: float, seed: int, params: dict, scheduling: str) -> dict:
    out = Path(mkdtemp(prefix="bench-cl-realtime-"))
    cfg = SessionConfig(agent="cl", agent_params=params, seed=seed, episodes=None, minutes=minutes)
    report = run_graph_session(cfg, out, mode="realtime", progress=False, scheduling=scheduling)
    metrics = json.loads((out / "metrics.json").read_text())
    rt = metrics.get("devices", {}).get("agent", {}).get("realtime") or {}
    game = metrics.get("game_end_statistics", {})
    late, played = game.get("late", 0.0), game.get("commands_played", 0.0)
    rally_ticks = late + played
    return {"verdict": report["verdict"], "out": str(out), "rt": rt, "late_ticks": int(late),
            "rally_ticks": int(rally_ticks), "late_pct": 100.0 * late / rally_ticks if rally_ticks else float("nan"),
            "latency_p99_ms": game.get("latency_p99_ms")}


def show(run: dict) -> None:
    rt, minutes = run["rt"], run["rt"].get("played_minutes") or float("nan")
    print(f"  verdict {run['verdict']}, {minutes:.2f} played minutes, {run['out']}")
    print(f"  frame -> window start   median {rt.get('frame_to_window_start_ms_median')} ms, "
          f"p99 {rt.get('frame_to_window_start_ms_p99')} ms")
    print(f"  frame -> first pulse    median {rt.get('frame_to_first_pulse_ms_median')} ms, "
          f"p99 {rt.get('frame_to_first_pulse_ms_p99')} ms (the rate code's next pulse)")
    print(f"  window end -> command   median {rt.get('window_end_to_command_ms_median')} ms, "
          f"p99 {rt.get('window_end_to_command_ms_p99')} ms, max {rt.get('window_end_to_command_ms_max')} ms")
    print(f"  late ticks              {run['late_ticks']} of {run['rally_ticks']} rally ticks "
          f"({run['late_pct']:.2f} %), {run['late_ticks'] / minutes:.2f} per minute; game latency p99 "
          f"{run['latency_p99_ms']:.1f} ms")
    print(f"  refused-late pulses     {rt.get('refused_late_per_min')} per minute ({rt.get('refused_late')})")
    print(f"  lost burst pulses       {rt.get('lost_burst_pulses_per_min')} per minute ({rt.get('lost_burst_pulses')})")
    print(f"  ordering errors         {rt.get('ordering_errors_per_min')} per minute ({rt.get('ordering_errors')})")
    print(f"  read windows            {rt.get('read_windows')}, coverage {rt.get('coverage')}, read twice "
          f"{rt.get('read_twice')}, skipped {rt.get('skipped_frames')} frames (grid re-phased "
          f"{rt.get('read_grid_rephased')} x); answers {rt.get('answers')}, from a re-used window "
          f"{rt.get('answers_from_a_reused_window')}, that waited {rt.get('answers_that_waited')}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=2.0, help="minutes per session (default 2)")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--source", default="device", help="agent.source: device (default), noise or culture")
    ap.add_argument("--scheduling", default="realtime", choices=("realtime", "normal"))
    ap.add_argument("--records", nargs="+", default=["1"], choices=("1", "0"),
                    help="the bridge's neural record on (1, the default) and / or off (0): each run is played "
                         "once per value, alternately, so the variants share the machine's state")
    args = ap.parse_args()
    params = {} if args.source == "device" else {"source": args.source}
    print(f"cpu: {cpu_model()} x {os.cpu_count()}; nice {os.nice(0)}; load average before {loadavg()}")
    print(f"REALTIME, --agent cl, source {args.source}, {args.minutes:g} min x {args.runs}, scheduling {args.scheduling}")
    for k in range(args.runs):
        for record in args.records:
            print(f"run {k + 1} (seed {args.seed + k}), neural record {'on' if record == '1' else 'off'}:")
            show(one_run(args.minutes, args.seed + k, dict(params, record=record == "1"), args.scheduling))
    print(f"load average after {loadavg()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
