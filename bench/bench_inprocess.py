"""In-process speed: ticks per wall second of 60-minute sessions (prints figures; not a timed test).

    .venv/bin/python bench/bench_inprocess.py                       # this tree, 3 repeats
    .venv/bin/python bench/bench_inprocess.py --before /tmp/base    # also an older tree, interleaved
        (make one with: mkdir /tmp/base && git archive <rev> | tar -x -C /tmp/base)

Each session runs in a fresh Python process (rig.loop.run_session, seed 0, --minutes 60 as `rig run
--in-process` plays it); the variants and agents are interleaved in every repeat so that a busy shared
machine slows all of them alike. Reported: the median over the repeats of ticks / wall seconds of
run_session alone (what metrics.json's ticks_per_s_wall measures), and the ticks, which must be equal
across variants (same seed, same behaviour).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

AGENTS = [("random", "random", {}), ("CFL-4", "cfl", {"memory": 4}), ("AIF-1", "aif", {})]

CHILD = r"""
import json, sys, time
from rig.loop import SessionConfig, run_session
agent, params = sys.argv[1], json.loads(sys.argv[2])
cfg = SessionConfig(seed=0, agent=agent, agent_params=params, minutes=60.0)
t0 = time.monotonic()
r = run_session(cfg)
wall = time.monotonic() - t0
print(json.dumps({"ticks": r.ticks, "wall": wall, "episodes": len(r.episodes)}))
"""


def one(src: Path, agent: str, params: dict) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", CHILD, agent, json.dumps(params)], cwd=str(src), env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--before", type=Path, help="another source tree to compare with (run interleaved)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--agents", default=",".join(a[0] for a in AGENTS), help="comma-separated labels")
    args = ap.parse_args()
    variants = ([("before", args.before.resolve())] if args.before else []) + [("after", ROOT)]
    agents = [a for a in AGENTS if a[0] in args.agents.split(",")]
    rates = {(v, a[0]): [] for v, _ in variants for a in agents}
    ticks = {}
    for rep in range(args.repeats):
        for label, agent, params in agents:
            for vname, src in (variants if rep % 2 == 0 else variants[::-1]):
                r = one(src, agent, params)
                rates[(vname, label)].append(r["ticks"] / r["wall"])
                ticks.setdefault(label, {})[vname] = r["ticks"]
    print(f"{'agent':8s} {'variant':8s} {'ticks':>7s} {'median ticks/s':>15s}  all")
    for label, _, _ in agents:
        for vname, _ in variants:
            rs = rates[(vname, label)]
            print(f"{label:8s} {vname:8s} {ticks[label][vname]:7d} {statistics.median(rs):15,.0f}  "
                  + " ".join(f"{x:,.0f}" for x in rs))
        if len(variants) == 2:
            b, a = (statistics.median(rates[(v, label)]) for v, _ in variants)
            same = ticks[label]["before"] == ticks[label]["after"]
            print(f"{label:8s} speed-up x{a / b:.2f}  (same ticks: {same})")


if __name__ == "__main__":
    main()
