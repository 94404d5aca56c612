"""Issue 20's pre-registered contrasts on the network culture (docs/culture.md, "Pre-registered contrasts").

    nice -n 10 .venv/bin/python bench/culture_contrasts.py run --seeds 0-9 --minutes 20 --out runs/culture-confirmatory
    .venv/bin/python bench/culture_contrasts.py analyse runs/culture-confirmatory

run:     every group x seed as an in-process session (rig.loop.run_session: the rig's game and encoder, the CL
         bridge on DirectCultureDevice with the network culture), on a process pool; one JSON line per session
         in sessions.jsonl (written as each finishes, so a cut-short run keeps what it has; a session already
         there is not run again). The culture's sensory -> motor mapping at the start and the end is kept.
analyse: the contrasts, from sessions.jsonl alone -> contrasts.json and a markdown table on stdout.

The statistic of every contrast: a session's rise = its average rally length (hits per completed rally, by the
rally's start in simulated minutes) in minutes 5-20 minus that in minutes 0-5. A session with no rally in a
window has no rise (left out of the tests, counted).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Dict, List

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# group -> (agent, condition, plasticity). Fixed before the confirmatory runs (docs/culture.md).
GROUPS: Dict[str, tuple] = {
    "stimulus": ("cl", "stimulus", True),
    "silent": ("cl", "silent", True),
    "no-feedback": ("cl", "no-feedback", True),
    "rest": ("cl", "rest", True),
    "predictable-miss": ("cl", "predictable-miss", True),
    "stimulus, no STDP": ("cl", "stimulus", False),
    "random agent": ("random", "stimulus", None),
}
MARGIN = 0.2  # hits per rally: the equivalence margin and the minimal rise
ALPHA = 0.05
MINUTE_WINDOWS = tuple((m, m + 1) for m in range(20))


def session_row(group: str, seed: int, minutes: float) -> dict:
    from cl_bridge.network import sensory_motor_mapping
    from recorder.metrics import window_metrics
    from rig.loop import run_session
    from rig_interfaces.config import SessionConfig

    agent, condition, plastic = GROUPS[group]
    params = {"source": "culture", "culture_model": "network", "plasticity": plastic} if agent == "cl" else {}
    cfg = SessionConfig(seed=seed, agent=agent, agent_params=params, condition=condition, episodes=None,
                        minutes=minutes)
    mapping = {}
    if agent == "cl":  # the mapping the culture starts with: built once more from the same seed (cheap)
        from rig.culture_player import CulturePlayer
        mapping["start"] = sensory_motor_mapping(CulturePlayer(cfg).culture).round(4).tolist()
    t = time.process_time()
    result = run_session(cfg)
    cpu = time.process_time() - t
    wins = window_metrics(result.episodes, windows=((0, 5), (5, 20)) + MINUTE_WINDOWS)
    row = {"group": group, "seed": seed, "minutes": minutes, "agent": agent, "condition": condition,
           "plasticity": plastic, "digest": cfg.digest(), "cpu_s": round(cpu, 2), "rallies": len(result.episodes),
           "total_hits": result.total_hits,
           "hits_0_5": wins["0-5"]["average_rally_length"], "hits_5_20": wins["5-20"]["average_rally_length"],
           "aces_0_5": wins["0-5"]["percent_aces"], "aces_5_20": wins["5-20"]["percent_aces"],
           "long_0_5": wins["0-5"]["percent_long_rallies"], "long_5_20": wins["5-20"]["percent_long_rallies"],
           "per_minute": [wins[f"{a}-{b}"]["average_rally_length"] for a, b in MINUTE_WINDOWS]}
    if agent == "cl":
        culture = result.player.culture
        mapping["end"] = sensory_motor_mapping(culture).round(4).tolist()
        row["mapping"] = mapping
        row["culture_stats"] = dict(culture.stats)
    return row


def _nan_to_none(x):
    return None if isinstance(x, float) and math.isnan(x) else x


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "sessions.jsonl"
    done = set()
    if log.exists():
        for line in log.read_text().splitlines():
            r = json.loads(line)
            done.add((r["group"], r["seed"]))
    lo, hi = (int(v) for v in args.seeds.split("-"))
    groups = [g.strip() for g in args.groups.split(";")] if args.groups else list(GROUPS)
    unknown = [g for g in groups if g not in GROUPS]
    if unknown:
        raise SystemExit(f"unknown group(s) {unknown}; groups: {'; '.join(GROUPS)}")
    todo = [(g, s) for g in groups for s in range(lo, hi + 1) if (g, s) not in done]
    if args.order == "seed":  # seed-major: a run cut short leaves every group with the same first seeds
        todo.sort(key=lambda gs: (gs[1], groups.index(gs[0])))
    print(f"{len(todo)} sessions to run ({len(done)} already in {log})", flush=True)
    with ProcessPoolExecutor(max_workers=args.workers) as pool, log.open("a") as f:
        futures = {pool.submit(session_row, g, s, args.minutes): (g, s) for g, s in todo}
        for fut in as_completed(futures):
            g, s = futures[fut]
            row = fut.result()
            f.write(json.dumps({k: (_nan_to_none(v) if not isinstance(v, list) else [_nan_to_none(x) for x in v])
                                for k, v in row.items()}) + "\n")
            f.flush()
            print(f"{g:>20} seed {s}: {row['hits_0_5']!s:.5} -> {row['hits_5_20']!s:.5} "
                  f"({row['rallies']} rallies, {row['cpu_s']} CPU-s)", flush=True)
    return 0


def _rises(rows: List[dict], group: str) -> List[float]:
    out = []
    for r in sorted((r for r in rows if r["group"] == group), key=lambda r: r["seed"]):
        a, b = r["hits_0_5"], r["hits_5_20"]
        out.append(math.nan if a is None or b is None else b - a)
    return out


def analyse(args) -> int:
    import numpy as np

    from experiment import stats

    path = Path(args.folder)
    rows = [json.loads(line) for line in (path / "sessions.jsonl").read_text().splitlines()]
    groups = [g for g in GROUPS if any(r["group"] == g for r in rows)]
    summary = {}
    for g in groups:
        rs = sorted((r for r in rows if r["group"] == g), key=lambda r: r["seed"])
        before = [math.nan if r["hits_0_5"] is None else r["hits_0_5"] for r in rs]
        after = [math.nan if r["hits_5_20"] is None else r["hits_5_20"] for r in rs]
        rise = _rises(rows, g)
        w = stats.wilcoxon_paired(before, after)
        e = stats.tost_mean(rise, MARGIN)
        finite = [x for x in rise if not math.isnan(x)]
        per_minute = np.array([[math.nan if v is None else v for v in r["per_minute"]] for r in rs], dtype=float)
        summary[g] = {
            "n": len(rs), "n_no_rise": sum(math.isnan(x) for x in rise), "seeds": [r["seed"] for r in rs],
            "hits_0_5": stats.mean(before), "hits_0_5_sem": stats.sem(before),
            "hits_5_20": stats.mean(after), "hits_5_20_sem": stats.sem(after),
            "aces_0_5": stats.mean([r["aces_0_5"] if r["aces_0_5"] is not None else math.nan for r in rs]),
            "aces_5_20": stats.mean([r["aces_5_20"] if r["aces_5_20"] is not None else math.nan for r in rs]),
            "rise_median": float(np.median(finite)) if finite else math.nan, "rise_mean": stats.mean(rise),
            "rises": rise, "wilcoxon_p": w.p, "wilcoxon_r": w.r, "tost_p": e.p,
            "rallies_mean": stats.mean([r["rallies"] for r in rs]),
            "cpu_s_mean": stats.mean([r["cpu_s"] for r in rs]), "cpu_s_max": max(r["cpu_s"] for r in rs),
            "per_minute_mean": [float(np.nanmean(c)) if np.isfinite(c).any() else None for c in per_minute.T],
        }
    contrasts = {}
    if "stimulus" in summary:
        s = summary["stimulus"]
        contrasts["C1 stimulus rises"] = {"median": s["rise_median"], "wilcoxon_p": s["wilcoxon_p"],
                                          "holds": bool(s["rise_median"] >= MARGIN and s["wilcoxon_p"] < ALPHA)}
        controls = [g for g in ("silent", "no-feedback", "rest") if g in summary]
        for g in controls:
            contrasts[f"C2 {g} no rise (TOST)"] = {"mean": summary[g]["rise_mean"], "tost_p": summary[g]["tost_p"],
                                                   "holds": bool(summary[g]["tost_p"] < ALPHA)}
        if controls:
            pooled = sum((_rises(rows, g) for g in controls), [])
            t = stats.permutation_difference(_rises(rows, "stimulus"), pooled, 10000, seed=0)
            contrasts["C3 interaction: stimulus vs silent+no-feedback+rest"] = {
                "difference": t.difference, "p": t.p, "holds": bool(t.p < ALPHA and t.difference > 0)}
            ps = [stats.permutation_difference(_rises(rows, "stimulus"), _rises(rows, g), 10000, seed=0)
                  for g in controls]
            for g, t, adj in zip(controls, ps, stats.holm([t.p for t in ps])):
                contrasts[f"C3 stimulus vs {g}"] = {"difference": t.difference, "p": t.p, "p_holm": adj}
        for g, label in (("predictable-miss", "C4"), ("stimulus, no STDP", "C6"), ("random agent", "C5")):
            if g not in summary:
                continue
            entry = {"mean": summary[g]["rise_mean"], "tost_p": summary[g]["tost_p"]}
            holds = summary[g]["tost_p"] < ALPHA
            if g != "random agent":  # C4 and C6 hold when both parts do: no rise here, and stimulus higher
                t = stats.permutation_difference(_rises(rows, "stimulus"), _rises(rows, g), 10000, seed=0)
                entry.update({"stimulus_minus_this": t.difference, "p": t.p})
                holds = holds and t.p < ALPHA and t.difference > 0
            entry["holds"] = bool(holds)
            contrasts[f"{label} {g}: no rise (TOST)"] = entry
    (path / "contrasts.json").write_text(json.dumps({"groups": summary, "contrasts": contrasts}, indent=1,
                                                    default=lambda x: None))
    print("| group | n | hits/rally 0-5 | 5-20 | rise median | rise mean | Wilcoxon p | TOST p | % aces 0-5 -> 5-20 |"
          " rallies | CPU-s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for g, s in summary.items():
        print(f"| {g} | {s['n']} | {s['hits_0_5']:.2f} +- {s['hits_0_5_sem']:.2f} | {s['hits_5_20']:.2f} +- "
              f"{s['hits_5_20_sem']:.2f} | {s['rise_median']:+.2f} | {s['rise_mean']:+.2f} | {s['wilcoxon_p']:.3f} | "
              f"{s['tost_p']:.3f} | {s['aces_0_5']:.0f} -> {s['aces_5_20']:.0f} | {s['rallies_mean']:.0f} | "
              f"{s['cpu_s_mean']:.1f} (max {s['cpu_s_max']:.1f}) |")
    print()
    for name, c in contrasts.items():
        print(f"- {name}: " + ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in c.items()))
    print("\nper-minute mean hits/rally (minute 0..19):")
    for g, s in summary.items():
        print(f"- {g}: " + " ".join("-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"
                                   for v in s["per_minute_mean"]))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--seeds", default="0-9")
    r.add_argument("--minutes", type=float, default=20.0)
    r.add_argument("--groups", default="", help="semicolon-separated subset of: " + "; ".join(GROUPS))
    r.add_argument("--order", choices=("group", "seed"), default="group",
                   help="submit group by group (default) or seed by seed across the groups")
    r.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    r.add_argument("--out", required=True)
    a = sub.add_parser("analyse")
    a.add_argument("folder")
    args = ap.parse_args(argv)
    return run(args) if args.cmd == "run" else analyse(args)


if __name__ == "__main__":
    sys.exit(main())
