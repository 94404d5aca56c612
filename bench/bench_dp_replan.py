"""How often the DP agent's re-planning cadence changes the action it takes, against planning on every tick
(prints figures; not a timed test). This is how the sweep's default cadence was chosen (experiment/spec.py
DP_SWEEP_REPLAN); the sweep itself then measures it on its own sessions (the agent's `audit`; `rig report`).

    .venv/bin/python bench/bench_dp_replan.py [--seeds 3] [--horizons 2,5,10,20]
                                              [--policies outcome,outcome+4,outcome+64+drift:1]

Each session is the sweep's (70 episodes, stimulus condition, in-process) with the DP agent's audit on every
rally act (audit = 1): on each act the agent also plans from its current model, as the every-tick default
('change') would, and counts the acts whose argmax action is not an argmax of that fresh plan
(agent_node/agents/dpefe.py). The audit changes nothing the session does, so the figure is the cadence's own,
on its own trajectory. Printed per horizon and policy: disagreements / audited acts pooled over the seeds, the
range over seeds, then the cadence's own cost from the same sessions played again without the audit: plans per
rally act and CPU seconds per session.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agent_node.agents import make_agent  # noqa: E402
from rig.loop import run_session  # noqa: E402
from rig_interfaces.config import SessionConfig  # noqa: E402


def audit_session(horizon: int, replan: str, seed: int, episodes: int = 70):
    """(audited acts, disagreements) of one sweep-like DP session with audit = 1, then (plans per act, CPU s) of
    the same session without the audit (it plays identically: the audit changes nothing)."""
    cfg = SessionConfig(seed=seed, agent="dp", episodes=episodes,
                        agent_params={"horizon": horizon, "replan": replan, "audit": 1})
    last = run_session(cfg).diagnostics[-1]
    plain = SessionConfig(seed=seed, agent="dp", episodes=episodes,
                          agent_params={"horizon": horizon, "replan": replan})
    agent = make_agent("dp", **plain.agent_params)
    c0 = time.process_time()
    run_session(plain, agent=agent)
    cpu = time.process_time() - c0
    return int(last["replan_audits"]), int(last["replan_disagreements"]), agent.plans / max(agent._acts, 1), cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--horizons", default="2,5,10,20")
    ap.add_argument("--policies", default="outcome,outcome+4,outcome+64+drift:1")
    ap.add_argument("--episodes", type=int, default=70)
    args = ap.parse_args()
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    print(f"{'group':>6s} {'replan':>28s} {'disagree / audited':>20s} {'rate':>7s} {'per seed':>14s} "
          f"{'plans/act':>9s} {'cpu s':>6s}")
    for T in (int(t) for t in args.horizons.split(",")):
        for policy in args.policies.split(","):
            rows = [audit_session(T, policy, s, args.episodes) for s in seeds]
            n, k = sum(r[0] for r in rows), sum(r[1] for r in rows)
            rates = [100.0 * r[1] / r[0] for r in rows]
            print(f"{'DP-' + str(T):>6s} {policy:>28s} {k:>9d} / {n:<8d} {100.0 * k / n:6.2f}% "
                  f"{min(rates):5.2f}-{max(rates):5.2f} % {sum(r[2] for r in rows) / len(rows):9.3f} "
                  f"{sum(r[3] for r in rows) / len(rows):6.2f}", flush=True)


if __name__ == "__main__":
    main()
