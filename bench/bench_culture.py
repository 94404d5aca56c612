"""What a network-culture session costs in CPU (issue 20: one 20-minute session <= 30 CPU-s in-process).

    nice -n 10 .venv/bin/python bench/bench_culture.py --minutes 20 --seeds 1000
    nice -n 10 .venv/bin/python bench/bench_culture.py --minutes 5 --seeds 1000,1001 --variants reference,optimised

Each session is the in-process culture session of the preset (rig.loop.run_session: the rig's game and encoder,
the CL bridge on DirectCultureDevice with the network culture, STDP on unless --no-plasticity), timed with
process_time. Variants, run one after the other in this process:
  optimised  cl_bridge.network.NetworkCulture, the model as it runs
  reference  tests/cl_network_reference.py's plain step (the model's code as the confirmatory runs used it)
With both, the bench also checks that they gave the same session (rallies, hits, spikes, pulses, final weights).
The per-20-minute figure is the measured CPU scaled by 20 / minutes when --minutes is not 20 (labelled).
Printed beside: the network's size and time step, the CPU model and /proc/loadavg before and after.

    .venv/bin/python bench/bench_culture.py --projection

--network-only records one session's calls to the culture (its pulses and reads), then replays them into each
variant, alternating variants and keeping each one's best of --repeats: the network's own cost, less exposed to
the machine's load changing between variants than whole sessions run one after the other.

--projection instead times the first model (cl_bridge/culture.py, `culture_model=projection`) alone: a minute of
play-like stimulation (a sensory electrode at 41 Hz and a paddle electrode at 20 Hz, about 4 pulses per 60 ms
window, read in 1500-frame windows); its goal, well under a second of CPU per simulated minute, was a timed test.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from procfs import cpu_model, loadavg  # noqa: E402  bench/procfs.py (this script's folder is on sys.path)
sys.path.insert(0, str(ROOT / "tests"))

VARIANTS = ("optimised", "reference")



def session(variant: str, seed: int, minutes: float, condition: str, plasticity: bool):
    """(CPU-s, what the session gave) of one in-process culture session on the named variant of the model."""
    import cl_bridge.cultures as cultures
    from cl_bridge.network import NetworkCulture
    from rig.loop import run_session
    from rig_interfaces.config import SessionConfig

    if variant == "reference":
        from cl_network_reference import ReferenceNetworkCulture
        cultures.NetworkCulture = ReferenceNetworkCulture
    try:
        cfg = SessionConfig(seed=seed, agent="cl", condition=condition, episodes=None, minutes=minutes,
                            agent_params={"source": "culture", "culture_model": "network", "plasticity": plasticity})
        t = time.process_time()
        result = run_session(cfg)
        cpu = time.process_time() - t
    finally:
        cultures.NetworkCulture = NetworkCulture
    c = result.player.culture
    outcome = ([(e.start_tick, e.end_tick, e.hits) for e in result.episodes], result.total_hits,
               dict(c.stats), c.weights.tobytes(), c.v.tobytes())
    return cpu, outcome, c


def projection_minute(seed: int = 1) -> float:
    """CPU-s of one minute of play-like stimulation on the projection culture."""
    from cl_bridge.culture import FRAMES_PER_SECOND, Culture, CultureLayout

    layout = CultureLayout.default()
    sensory, paddle = layout.electrodes["s5"][0], layout.electrodes["p2"][0]
    end = 60 * FRAMES_PER_SECOND
    schedule = sorted([(t, sensory) for t in range(0, end, FRAMES_PER_SECOND // 41)]
                      + [(t, paddle) for t in range(FRAMES_PER_SECOND // 82, end, FRAMES_PER_SECOND // 20)])
    culture, i = Culture(layout, seed), 0
    t0 = time.process_time()
    for a in range(0, end, 1500):
        while i < len(schedule) and schedule[i][0] < a + 1500:
            culture.stimulate(schedule[i][0], schedule[i][1], (200, 200), (-1.125, 1.125))
            i += 1
        culture.spikes(a, 1500)
    return time.process_time() - t0


def network_only(seed: int, minutes: float, condition: str, plasticity: bool, variants, repeats: int) -> int:
    """Replay one session's culture calls into each variant (see the module's doc)."""
    import cl_bridge.cultures as cultures
    from cl_bridge.network import NetworkCulture
    from rig.loop import run_session
    from rig_interfaces.config import SessionConfig

    calls = []

    class Recorded(NetworkCulture):
        def stimulate(self, *a):
            calls.append((True, a))
            return super().stimulate(*a)

        def spikes(self, *a):
            calls.append((False, a))
            return super().spikes(*a)

    cultures.NetworkCulture = Recorded
    try:
        cfg = SessionConfig(seed=seed, agent="cl", condition=condition, episodes=None, minutes=minutes,
                            agent_params={"source": "culture", "culture_model": "network", "plasticity": plasticity})
        culture = run_session(cfg).player.culture
    finally:
        cultures.NetworkCulture = NetworkCulture
    from cl_network_reference import ReferenceNetworkCulture
    classes = {"optimised": NetworkCulture, "reference": ReferenceNetworkCulture}
    best, spikes = {v: math.inf for v in variants}, {}
    for _ in range(repeats):
        for v in variants:
            c = classes[v](culture.layout, culture.seed, culture.params, plasticity)
            t = time.process_time()
            got = [c.stimulate(*a) if pulse else c.spikes(*a) for pulse, a in calls]
            best[v] = min(best[v], time.process_time() - t)
            spikes[v] = b"".join(x[0].tobytes() + x[1].tobytes() for x in got if x is not None) + c.weights.tobytes()
    for v in variants:
        print(f"{v:>10}: network alone {best[v]:.2f} CPU-s for {minutes:g} simulated minutes (best of {repeats}; "
              f"= {best[v] * 20 / minutes:.1f} per 20 minutes, scaled)")
    if len(variants) > 1:
        print("same spikes and final weights across variants:",
              "yes" if all(spikes[v] == spikes[variants[0]] for v in variants) else "NO")
    print(f"network: {culture.n_e} excitatory + {culture.n - culture.n_e} inhibitory = {culture.n} neurons, 1 ms step; "
          f"the session's {sum(p for p, _ in calls)} pulses and {sum(not p for p, _ in calls)} reads")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=20.0)
    ap.add_argument("--seeds", default="1000", help="comma-separated (development seeds are >= 1000)")
    ap.add_argument("--condition", default="stimulus")
    ap.add_argument("--no-plasticity", action="store_true")
    ap.add_argument("--variants", default="optimised", help="comma-separated: " + ", ".join(VARIANTS))
    ap.add_argument("--projection", action="store_true", help="time the projection model alone (see above)")
    ap.add_argument("--network-only", action="store_true", help="replay one session into each variant (see above)")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    if args.projection:
        print(f"CPU: {cpu_model()}; loadavg before: {loadavg()}")
        cpu = min(projection_minute() for _ in range(3))
        print(f"projection culture: {cpu:.2f} CPU-s per simulated minute of play-like stimulation (best of 3; "
              f"goal: well under 1)")
        print(f"loadavg after: {loadavg()}")
        return 0
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants if v not in VARIANTS]
    if bad:
        print(f"unknown variant(s) {bad}; variants: {', '.join(VARIANTS)}", file=sys.stderr)
        return 2
    seeds = [int(s) for s in args.seeds.split(",")]
    plasticity = not args.no_plasticity
    print(f"CPU: {cpu_model()}; loadavg before: {loadavg()}")
    if args.network_only:
        network_only(seeds[0], args.minutes, args.condition, plasticity, variants, args.repeats)
        print(f"loadavg after: {loadavg()}")
        return 0
    scale = 20.0 / args.minutes
    rows, outcomes = [], {}
    for seed in seeds:
        for variant in variants:
            cpu, outcome, c = session(variant, seed, args.minutes, args.condition, plasticity)
            outcomes[(variant, seed)] = outcome
            rows.append((variant, seed, cpu))
            print(f"{variant:>10} seed {seed}: {cpu:6.2f} CPU-s for {args.minutes:g} simulated minutes"
                  + (f" (= {cpu * scale:.1f} CPU-s per 20 minutes, scaled)" if scale != 1 else "")
                  + f"; {c.stats['spikes']} spikes, {c.stats['pulses']} pulses", flush=True)
    print(f"network: {c.n_e} excitatory + {c.n - c.n_e} inhibitory = {c.n} neurons, 1 ms step (STEP_FRAMES = 25 "
          f"frames at 25 kHz); condition {args.condition}, STDP {'on' if plasticity else 'off'}")
    for variant in variants:
        cpus = [cpu for v, _, cpu in rows if v == variant]
        print(f"{variant:>10}: mean {sum(cpus) / len(cpus) * scale:.1f} CPU-s per 20-minute session "
              f"(max {max(cpus) * scale:.1f}; {len(cpus)} sessions)")
    if len(variants) > 1:
        same = all(outcomes[(variants[0], s)] == outcomes[(v, s)] for s in seeds for v in variants[1:])
        print("same sessions (rallies, hits, spike and pulse counts, final weights and potentials) across variants:",
              "yes" if same else "NO")
    print(f"loadavg after: {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
