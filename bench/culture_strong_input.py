"""EXPLORATORY, not a pre-registered contrast: the network culture with input electrodes that each drive tens of
neurons (docs/culture.md, "Outcome": what the model would need). Development seeds >= 1000 only.

    .venv/bin/python bench/culture_strong_input.py drive
    nice -n 10 .venv/bin/python bench/culture_strong_input.py run --out runs/culture-strong-input
    .venv/bin/python bench/culture_strong_input.py analyse runs/culture-strong-input

drive:   how many neurons one full-efficacy sensory pulse (the rig's 225 pC) fires directly, for a few stimulation
         reaches (`stim_length_um`; the frozen model has 40 um), on a quiet network (no noise). This is a property
         of the input alone; the variant's reach is chosen on it (the smallest that drives tens), not on a game
         outcome.
run:     in-process sessions (as bench/culture_contrasts.py runs them) of the variant under `stimulus` and `rest`
         (10 minutes each, STDP on) and of the frozen model under `stimulus` (5 minutes), on seeds 1000-1003;
         besides the rally windows (0-5 and 5-end), each session's steering index: over the rally ticks, the
         mean of +1 when the paddle's command moves it toward the ball, -1 when away, 0 for stay (a player blind
         to the ball scores ~0).
analyse: the table of the sessions.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

REACHES_UM = (40.0, 80.0, 120.0, 160.0)
STRONG_REACH_UM = 160.0  # the variant: chosen by `drive`, the smallest reach of REACHES_UM firing >= 20 neurons
SEEDS = (1000, 1001, 1002, 1003)
# label -> (network parameters, condition, minutes)
GROUPS = {
    "strong input, stimulus": ({"stim_length_um": STRONG_REACH_UM}, "stimulus", 10.0),
    "strong input, rest": ({"stim_length_um": STRONG_REACH_UM}, "rest", 10.0),
    "frozen model, stimulus (5 min)": ({}, "stimulus", 5.0),
}


def directly_fired(reach_um: float, seed: int) -> list:
    """Neurons fired at the kick step of each of 8 sensory pulses (1 s apart), on a network without noise."""
    from cl_bridge.culture import CultureLayout
    from cl_bridge.hardware import FRAMES_PER_SECOND
    from cl_bridge.network import STEP_FRAMES, STIM_DELAY_STEPS, NetworkCulture, NetworkParams

    layout = CultureLayout.default()
    c = NetworkCulture(layout, seed, NetworkParams(noise_rate_hz=0.0, stim_length_um=reach_um))
    out = []
    for i in range(8):
        ts = (i + 1) * FRAMES_PER_SECOND
        c.spikes(0 if i == 0 else ts - FRAMES_PER_SECOND + STEP_FRAMES * 10, FRAMES_PER_SECOND - STEP_FRAMES * 10)
        c.stimulate(ts, layout.electrodes[f"s{i}"][0], (200, 200), (-1.125, 1.125))
        kick_step = ts // STEP_FRAMES + STIM_DELAY_STEPS
        c.spikes(ts, STEP_FRAMES * 10)
        out.append(int((c._last_spike == kick_step).sum()))
    return out


def drive(args) -> int:
    import numpy as np

    for reach in REACHES_UM:
        n = [directly_fired(reach, s) for s in SEEDS]
        print(f"stim_length_um {reach:5.0f}: neurons fired directly per sensory pulse, mean {np.mean(n):.1f} "
              f"(range {np.min(n)}-{np.max(n)}; 8 electrodes x seeds {SEEDS[0]}-{SEEDS[-1]})")
    return 0


def session_row(group: str, seed: int) -> dict:
    import cl_bridge.cultures as cultures
    import rig.culture_player as culture_player
    import rig.loop as loop
    from pong_game_node.game import Action, Phase
    from recorder.metrics import window_metrics
    from rig_interfaces.config import SessionConfig

    if seed < 1000:
        raise SystemExit("exploratory runs use development seeds >= 1000 only")
    params, condition, minutes = GROUPS[group]
    culture_player.make_culture = lambda layout, seed_, _p, plasticity, model: cultures.make_culture(
        layout, seed_, params, plasticity, model)
    toward = []
    build_game = loop.build_game

    def instrumented(cfg):
        game = build_game(cfg)
        step = game.step

        def observed(action):
            s = game.state
            if s.phase == Phase.RALLY and s.ball_y != s.paddle_y:
                up = 1 if s.ball_y > s.paddle_y else -1
                toward.append(0 if action == Action.STAY else up if action == Action.UP else -up)
            return step(action)
        game.step = observed
        return game

    loop.build_game = instrumented
    cfg = SessionConfig(seed=seed, agent="cl", condition=condition, episodes=None, minutes=minutes,
                        agent_params={"source": "culture", "culture_model": "network", "plasticity": True})
    t = time.process_time()
    result = loop.run_session(cfg)
    cpu = time.process_time() - t
    w = window_metrics(result.episodes, windows=((0, 5), (5, minutes), (0, minutes)))
    return {"group": group, "seed": seed, "minutes": minutes, "condition": condition, "params": params,
            "cpu_s": round(cpu, 2), "rallies": len(result.episodes),
            "hits_0_5": w["0-5"]["average_rally_length"], "hits_5_end": w[f"5-{minutes:g}"]["average_rally_length"],
            "hits_all": w[f"0-{minutes:g}"]["average_rally_length"],
            "aces_0_5": w["0-5"]["percent_aces"], "steering": sum(toward) / len(toward) if toward else None,
            "culture_stats": dict(result.player.culture.stats)}


def run(args) -> int:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "sessions.jsonl"
    done = {(r["group"], r["seed"]) for r in map(json.loads, log.read_text().splitlines())} if log.exists() else set()
    todo = [(g, s) for s in SEEDS for g in GROUPS if (g, s) not in done]
    with ProcessPoolExecutor(max_workers=args.workers) as pool, log.open("a") as f:
        futures = {pool.submit(session_row, g, s): (g, s) for g, s in todo}
        for fut in as_completed(futures):
            row = fut.result()
            f.write(json.dumps(row) + "\n")
            f.flush()
            print(f"{row['group']:>32} seed {row['seed']}: steering {row['steering']:+.3f}, hits/rally "
                  f"{row['hits_all']} ({row['cpu_s']} CPU-s)", flush=True)
    return 0


def analyse(args) -> int:
    import math

    import numpy as np

    rows = [json.loads(line) for line in (Path(args.folder) / "sessions.jsonl").read_text().splitlines()]
    num = lambda v: math.nan if v is None else v  # noqa: E731
    print("| group (exploratory, seeds 1000-1003) | n | steering index | hits/rally, whole session | 0-5 |"
          " 5-end | rise | CPU-s |")
    print("|---|---|---|---|---|---|---|---|")
    for g in GROUPS:
        rs = sorted((r for r in rows if r["group"] == g), key=lambda r: r["seed"])
        if not rs:
            continue
        col = lambda k: np.array([num(r[k]) for r in rs], dtype=float)  # noqa: E731
        rise = col("hits_5_end") - col("hits_0_5")
        fmt = lambda x: f"{np.nanmean(x):+.3f} ({' '.join(f'{v:+.2f}' for v in x)})"  # noqa: E731
        print(f"| {g} | {len(rs)} | {fmt(col('steering'))} | {np.nanmean(col('hits_all')):.2f} | "
              f"{np.nanmean(col('hits_0_5')):.2f} | {np.nanmean(col('hits_5_end')):.2f} | "
              f"{np.nanmean(rise):+.2f} | {np.mean(col('cpu_s')):.1f} |")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    sub.add_parser("drive")
    r = sub.add_parser("run")
    r.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1))
    r.add_argument("--out", required=True)
    a = sub.add_parser("analyse")
    a.add_argument("folder")
    args = ap.parse_args(argv)
    return {"drive": drive, "run": run, "analyse": analyse}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
