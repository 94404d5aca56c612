"""DP planning time: one DPEFE plan, old vs new, interleaved (prints figures; not a timed test).

    .venv/bin/python bench/bench_dp_plan.py

The model is learned from a random-agent session (its observation stream, as bench/bench_agents.py
records it, replayed through a DP agent). For T = 2, 5, 10, 20 one plan is timed from the risk K (already
computed, the same for both):
    old  dpefe_plan_reference (generic softmax over axis 0 every step) + FactorisedB.expect_next_with on the
         dense (304 x 304) ball matrix
    new  dpefe_plan (fused 3-action softmax) + the same expect_next_with
(A sparse CSR product on the ball counts was tried: the product itself is ~4x faster than the dense one
here, 8 vs 30 us, but building the CSR from the dense counts costs ~0.75 ms per plan, more than it saves
up to T = 20; it would need the sparse counts kept incrementally, not done.)
Repeats alternate old and new; the median per variant is reported in ms, with the largest difference.
"""
from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from agent_node.agents import make_agent  # noqa: E402
from agent_node.agents.model import (  # noqa: E402
    FactorisedB, dpefe_plan, dpefe_plan_reference, risk_all_states,
)
from bench.bench_agents import record_stream  # noqa: E402


def learned_agent():
    agent = make_agent("dp", horizon=2, replan="outcome")
    agent.reset(np.random.default_rng(0))
    for kind, payload in record_stream(seed=0, episodes=70):
        if kind == "obs":
            agent.act(payload)
        else:
            agent.learn(payload)
    return agent


def main(repeats: int = 31) -> None:
    agent = learned_agent()
    B, prefs = agent.B, agent.prefs
    Bb, Bp = B.ball_matrix(), B.paddle_matrix()
    K = risk_all_states(B, prefs, Bb, Bp)
    nz = np.count_nonzero(B.ball)
    print(f"learned ball counts: {nz} non-zero of {B.ball.size} ({100 * nz / B.ball.size:.1f} %)")

    def old(T):
        return dpefe_plan_reference(K, lambda v: FactorisedB.expect_next_with(Bb, Bp, v), T)

    def new(T):
        return dpefe_plan(K, lambda v: FactorisedB.expect_next_with(Bb, Bp, v), T)

    print(f"{'T':>3s} {'old ms':>8s} {'new ms':>8s} {'speed-up':>9s} {'max |dG|':>10s}")
    for T in (2, 5, 10, 20):
        times = {"old": [], "new": []}
        for rep in range(repeats):
            for name, f in ((("old", old), ("new", new)) if rep % 2 == 0 else (("new", new), ("old", old))):
                t0 = time.perf_counter()
                f(T)
                times[name].append((time.perf_counter() - t0) * 1e3)
        o, n = statistics.median(times["old"]), statistics.median(times["new"])
        diff = float(np.max(np.abs(old(T)[0] - new(T)[0])))
        print(f"{T:3d} {o:8.3f} {n:8.3f} {o / n:8.2f}x {diff:10.2e}")


if __name__ == "__main__":
    main()
