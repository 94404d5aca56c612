"""DP planning time: one DPEFE plan, the reference vs the agent's, interleaved (prints figures; not a timed test).

    .venv/bin/python bench/bench_dp_plan.py
    chrt -f 5 .venv/bin/python bench/bench_dp_plan.py     # on a shared machine: ahead of the other processes

The model is learned from a random-agent session (its observation stream, as bench/bench_agents.py
records it, replayed through a DP agent). For T = 2, 5, 10, 20 one plan is timed from the risk K (already
computed, the same for both):
    reference  dpefe_plan_reference (generic softmax over axis 0 every step) + FactorisedB.expect_next_with on
               the dense (304 x 304) ball matrix, built for the plan (as the agent did before the sparse counts,
               it refreshed only the rows that learned; building it whole is counted separately below)
    fused      dpefe_plan (fused 3-action softmax) + the same dense expect_next_with
    sparse     dpefe_plan_factorised, what DpAgent runs: the fused softmax into reused buffers, the ball
               expectation from the sparse counts FactorisedB keeps as it learns (model.BallExpectation, no
               CSR build from the dense counts), the paddle factor as one batched product; G_0 only
Repeats alternate the variants; the median per variant is reported in ms, with the largest |G_0| difference
from the reference. Then the agent's whole plan() (risk K, ball expectation, recursion) per horizon.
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
    FactorisedB, dpefe_plan, dpefe_plan_factorised, dpefe_plan_reference, risk_all_states,
)
from bench.bench_agents import record_stream  # noqa: E402


def learned_agent(horizon: int = 2):
    agent = make_agent("dp", horizon=horizon, replan="outcome")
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
    print(f"learned ball counts: {nz} non-zero of {B.ball.size} ({100 * nz / B.ball.size:.1f} %), "
          f"<= {max(len(B.ball_successors(b)[0]) for b in range(B.ball.shape[0]))} per row")

    variants = {
        "reference": lambda T: dpefe_plan_reference(K, lambda v: FactorisedB.expect_next_with(Bb, Bp, v), T)[0],
        "fused": lambda T: dpefe_plan(K, lambda v: FactorisedB.expect_next_with(Bb, Bp, v), T)[0],
        "sparse": lambda T: dpefe_plan_factorised(K, B, T),
    }
    names = list(variants)
    print(f"{'T':>3s} " + " ".join(f"{n + ' ms':>12s}" for n in names)
          + f" {'ref/sparse':>11s} {'max |dG| sparse':>16s}")
    for T in (2, 5, 10, 20):
        times = {n: [] for n in names}
        for rep in range(repeats):
            for n in (names if rep % 2 == 0 else names[::-1]):
                t0 = time.perf_counter()
                variants[n](T)
                times[n].append((time.perf_counter() - t0) * 1e3)
        med = {n: statistics.median(times[n]) for n in names}
        diff = float(np.max(np.abs(variants["reference"](T) - variants["sparse"](T))))
        print(f"{T:3d} " + " ".join(f"{med[n]:12.3f}" for n in names)
              + f" {med['reference'] / med['sparse']:10.2f}x {diff:16.2e}")
    t0 = time.perf_counter()
    for _ in range(repeats):
        B.ball_matrix()
    print(f"building the dense ball matrix once: {(time.perf_counter() - t0) / repeats * 1e3:.3f} ms")
    print("the agent's whole plan() (risk + recursion), median ms:")
    for T in (2, 5, 10, 20):
        a = learned_agent(T)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            a.plan()
            times.append((time.perf_counter() - t0) * 1e3)
        print(f"  T={T:<3d} {statistics.median(times):.3f}")


if __name__ == "__main__":
    main()
