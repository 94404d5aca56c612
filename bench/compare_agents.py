"""The 20-seed evidence: each agent against the random control on the rig's metrics (in-process loop).

    .venv/bin/python bench/compare_agents.py                       # the issue's table: 20 seeds x 70 episodes
    .venv/bin/python bench/compare_agents.py --seeds 5 --agents random aif "dp:horizon=2,replan=outcome"

Every agent plays the SAME seeds; the game's serves come from their own stream (rig_interfaces.seeding), so seed k
serves the same balls to every agent and differences are paired. Metric: average rally length (hits per
rally, per-rally mean: recorder.metrics default) in minutes 0-5 and 5-20 of simulated session time.
Printed: mean +- SEM over seeds, the paired difference to random (mean +- SEM, and how many seeds the agent
beats random on), and the within-session change 5-20 minus 0-5.
"""
from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from recorder.metrics import window_metrics  # noqa: E402
from rig.loop import SessionConfig, run_session  # noqa: E402

DEFAULT_AGENTS = ["random", "aif", "dp:horizon=2", "dp:horizon=5", "cfl:memory=1", "cfl:memory=4"]
LABELS = {"aif": "AIF-1", "dp:horizon=2": "DP-2", "dp:horizon=5": "DP-5", "cfl:memory=1": "CFL-1",
          "cfl:memory=4": "CFL-4", "random": "random"}


def parse_spec(spec: str):
    name, _, rest = spec.partition(":")
    params = {}
    for kv in filter(None, rest.split(",")):
        k, _, v = kv.partition("=")
        try:
            params[k] = int(v)
        except ValueError:
            try:
                params[k] = float(v)
            except ValueError:
                params[k] = v
    return name, params


def mean_sem(xs):
    xs = [x for x in xs if not math.isnan(x)]
    if not xs:
        return math.nan, math.nan
    m = statistics.fmean(xs)
    return m, (statistics.stdev(xs) / math.sqrt(len(xs)) if len(xs) > 1 else math.nan)


def run(spec: str, seeds, episodes: int):
    name, params = parse_spec(spec)
    early, late, gammas = [], [], []
    t0 = time.perf_counter()
    for seed in seeds:
        r = run_session(SessionConfig(seed=seed, agent=name, agent_params=params, episodes=episodes))
        w = window_metrics(r.episodes)
        early.append(w["0-5"]["average_rally_length"])
        late.append(w["5-20"]["average_rally_length"])
        if r.diagnostics and "gamma" in r.diagnostics[-1]:
            gammas.append(statistics.fmean(d["gamma"] for d in r.diagnostics))
    return {"early": early, "late": late, "gamma": gammas, "s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=70)
    ap.add_argument("--agents", nargs="+", default=DEFAULT_AGENTS)
    ap.add_argument("--json", help="also write the per-seed values to this file")
    args = ap.parse_args(argv)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    specs = args.agents if "random" in args.agents else ["random"] + args.agents
    results = {}
    for spec in specs:
        results[spec] = run(spec, seeds, args.episodes)
        print(f"# {spec}: {results[spec]['s']:.1f} s", file=sys.stderr, flush=True)
    base = results["random"]["late"]
    print(f"average rally length (hits per rally), {len(seeds)} seeds x {args.episodes} episodes, mean +- SEM")
    print(f"{'agent':<34} {'min 0-5':>14} {'min 5-20':>14} {'median 5-20':>11} {'5-20 vs random':>16} "
          f"{'beats':>6} {'5-20 minus 0-5':>16} {'mean Gamma':>10}")
    for spec, r in results.items():
        e, l = mean_sem(r["early"]), mean_sem(r["late"])
        d = mean_sem([a - b for a, b in zip(r["late"], base)])
        wins = sum(a > b for a, b in zip(r["late"], base))
        ch = mean_sem([b - a for a, b in zip(r["early"], r["late"])])
        g = f"{statistics.fmean(r['gamma']):.3f}" if r["gamma"] and not any(map(math.isnan, r["gamma"])) else "-"
        label = LABELS.get(spec, spec)
        med = statistics.median(r["late"])
        print(f"{label:<34} {e[0]:6.3f} +- {e[1]:.3f} {l[0]:6.3f} +- {l[1]:.3f} {med:11.3f} {d[0]:+7.3f} +- {d[1]:.3f} "
              f"{wins:>3}/{len(seeds):<2} {ch[0]:+7.3f} +- {ch[1]:.3f} {g:>10}")
    if args.json:
        import json
        with open(args.json, "w") as fh:
            json.dump({"seeds": seeds, "episodes": args.episodes, "results": results}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
