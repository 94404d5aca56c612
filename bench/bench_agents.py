"""Benchmark of the agents on the 2432-state model (prints figures; not a timed test).

    .venv/bin/python bench/bench_agents.py            # all figures, ~1-2 minutes on one core

1. Per-step cost: a random-agent session is recorded once (its observation and feedback stream), then every
   agent replays that stream through the rig contract: learn(outcome) for feedback, act(obs) per tick.
   Reported per tick: act + learn (decision and learning, incl. B / C / CL updates and, for DP, any
   re-planning the cadence asks for) and diagnostics() separately. Mean and median in microseconds.
2. DP planning time: one full DPEFE plan (risk for all 3 x 2432 state-actions + T backward steps) on the
   model learned from the replayed session, for T = 2, 5, 10, 20 (median of repeats, ms).
3. Peak memory per session process: a fresh Python process runs one whole in-process session
   (rig.loop.run_session) and reports resource.getrusage(RUSAGE_SELF).ru_maxrss; the same for a process
   that only imports the rig (the floor).
"""
from __future__ import annotations

import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from agent_node.agents import make_agent  # noqa: E402
from agent_node.agents.base import Agent  # noqa: E402
from rig.loop import SessionConfig, run_session  # noqa: E402

AGENTS = [("random", {}), ("cfl", {"memory": 1}), ("cfl", {"memory": 4}), ("cfl", {"memory": 16}),
          ("aif", {}), ("aif", {"pref": "joint"}), ("dp", {"horizon": 2, "replan": "outcome"}),
          ("dp", {"horizon": 5, "replan": "outcome"}), ("dp", {"horizon": 2}), ("dp", {"horizon": 5})]


class StreamRecorder(Agent):
    """A random agent that writes down what it is shown, in order."""

    def __init__(self) -> None:
        super().__init__()
        self.inner, self.events = make_agent("random"), []

    def reset(self, rng) -> None:
        self.inner.reset(rng)

    def act(self, observation):
        self.events.append(("obs", observation))
        return self.inner.act(observation)

    def learn(self, outcome: str) -> None:
        self.events.append(("fb", outcome))


def record_stream(seed: int = 0, episodes: int = 70):
    """The (kind, payload) event stream a random agent's session produced: ('obs', Observation|None) per
    RALLY tick and ('fb', outcome) per feedback event, in the order the agent saw them."""
    recorder = StreamRecorder()
    run_session(SessionConfig(seed=seed, agent="random", episodes=episodes), agent=recorder)
    return recorder.events


def per_step_cost(name, params, events, max_ticks=None):
    agent = make_agent(name, **params)
    agent.reset(np.random.default_rng(0))
    step_ns, diag_ns, pc = [], [], time.perf_counter_ns
    pending = 0
    n = 0
    for kind, payload in events:
        if kind == "fb":
            t0 = pc()
            agent.learn(payload)
            pending += pc() - t0
            continue
        t0 = pc()
        agent.act(payload)
        t1 = pc()
        agent.diagnostics()
        t2 = pc()
        step_ns.append(t1 - t0 + pending)
        diag_ns.append(t2 - t1)
        pending = 0
        n += 1
        if max_ticks and n >= max_ticks:
            break
    return agent, np.array(step_ns) / 1e3, np.array(diag_ns) / 1e3


def plan_times(trained, horizons=(2, 5, 10, 20), repeats=7):
    out = {}
    for T in horizons:
        dp = make_agent("dp", horizon=T)
        dp.reset(np.random.default_rng(0))
        dp.B, dp.prefs = trained.B, trained.prefs
        dp.plan()  # warm-up
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            dp.plan()
            ts.append((time.perf_counter() - t0) * 1e3)
        out[T] = statistics.median(ts)
    return out


MEM_SNIPPET = """
import json, resource, sys, time
sys.path.insert(0, {root!r})
from rig.loop import SessionConfig, run_session
name, params, episodes = json.loads(sys.argv[1])
t0 = time.perf_counter()
if name is not None:
    r = run_session(SessionConfig(seed=0, agent=name, agent_params=params, episodes=episodes))
print(json.dumps({{"maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
                   "s": time.perf_counter() - t0}}))
"""


def peak_memory(name, params, episodes):
    code = MEM_SNIPPET.format(root=str(ROOT))
    res = subprocess.run([sys.executable, "-c", code, json.dumps([name, params, episodes])],
                         capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def label(name, params):
    return name + ("" if not params else " " + ",".join(f"{k}={v}" for k, v in params.items()))


def main() -> int:
    events = record_stream()
    ticks = sum(k == "obs" for k, _ in events)
    print(f"replayed stream: a 70-episode random session, {ticks} rally ticks, "
          f"{sum(k == 'fb' for k, _ in events)} feedback events")
    print(f"\n1. per-step cost (us per rally tick)")
    print(f"{'agent':<32} {'act+learn mean':>15} {'median':>8} {'p99':>8} {'diagnostics':>12}")
    trained = None
    for name, params in AGENTS:
        agent, step, diag = per_step_cost(name, params, events)
        if name == "aif" and not params:
            trained = agent
        print(f"{label(name, params):<32} {step.mean():15.1f} {np.median(step):8.1f} "
              f"{np.percentile(step, 99):8.1f} {diag.mean():12.1f}")
    print(f"\n2. DP planning time (one full plan, ms; model learned from the replayed session)")
    for T, ms in plan_times(trained).items():
        print(f"DP-{T:<3} {ms:8.2f} ms")
    print(f"\n3. peak memory per session process (ru_maxrss, MB)")
    floor = peak_memory(None, {}, 0)
    print(f"{'imports only (floor)':<32} {floor['maxrss_mb']:8.2f} MB")
    for name, params, episodes in [("random", {}, 70), ("cfl", {"memory": 4}, 70), ("aif", {}, 70),
                                   ("dp", {"horizon": 2}, 70), ("dp", {"horizon": 20, "replan": "outcome"}, 70)]:
        m = peak_memory(name, params, episodes)
        print(f"{label(name, params) + f' ({episodes} ep)':<32} {m['maxrss_mb']:8.2f} MB   "
              f"(session {m['s']:.1f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
