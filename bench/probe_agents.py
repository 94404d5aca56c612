"""Why an agent does (not) beat random: what the learned parameters touch, measured in real sessions.

    .venv/bin/python bench/probe_agents.py [--seeds 5]

CFL-T: how many CL columns (joint states) an update ever touched, how many updates each got, and on what
fraction of rally ticks the agent acted from a column that differs from the uniform prior; and how far the
ball was from the paddle (ball-x bin) in the updated states.
AIF-1 / DP-T: the learned paddle preference C_paddle at the end, and the fraction of rally ticks whose
action distribution was (nearly) deterministic (max p > 0.9).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from agent_node.agents import make_agent  # noqa: E402
from agent_node.agents.base import Agent  # noqa: E402
from rig.loop import SessionConfig, run_session  # noqa: E402


class Probe(Agent):
    """Wraps an agent and counts, per rally tick, whether it acted from a learned CL column (CFL) and whether
    its action distribution was nearly deterministic."""

    def __init__(self, inner: Agent) -> None:
        super().__init__()
        self.inner, self.ticks, self.learned_ticks, self.peaked = inner, 0, 0, 0

    def reset(self, rng) -> None:
        self.inner.reset(rng)

    def act(self, observation):
        if hasattr(self.inner, "CL") and observation is not None:
            self.learned_ticks += bool(np.any(self.inner.CL[:, observation.index] != self.inner.cl_prior))
        action = self.inner.act(observation)
        self.ticks += 1
        self.peaked += max(self.inner.diagnostics()[k] for k in ("p_up", "p_down", "p_stay")) > 0.9
        return action

    def learn(self, outcome: str) -> None:
        self.inner.learn(outcome)

    def diagnostics(self):
        return self.inner.diagnostics()


def play(seed, name, params, episodes=70):
    probe = Probe(make_agent(name, **params))
    result = run_session(SessionConfig(seed=seed, agent=name, agent_params=params, episodes=episodes), agent=probe)
    ticks = max(probe.ticks, 1)
    return probe.inner, result.episodes, probe.learned_ticks / ticks, probe.peaked / ticks


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args(argv)
    for spec in [("cfl", {"memory": 1}), ("cfl", {"memory": 4}), ("cfl", {"memory": 16})]:
        cols, upd, frac, bx = [], [], [], []
        for seed in range(args.seeds):
            agent, _, f, _ = play(seed, *spec)
            touched = np.any(agent.CL != agent.cl_prior, axis=0)
            cols.append(int(touched.sum()))
            frac.append(f)
            idx = np.flatnonzero(touched)
            bx.extend((idx // 64).tolist())
        print(f"CFL-{spec[1]['memory']:<3} touched columns {statistics.fmean(cols):7.1f} of 2432; "
              f"ticks acting on a learned column {100 * statistics.fmean(frac):5.1f} %; "
              f"ball-x bins of touched states: median {statistics.median(bx):.0f}, max {max(bx)}")
    for spec in [("aif", {}), ("aif", {"precision": 8}), ("dp", {"horizon": 2, "replan": "outcome"})]:
        pk, top = [], []
        for seed in range(args.seeds):
            agent, eps, _, peaked = play(seed, *spec)
            pk.append(peaked)
            cp = agent.prefs.C[2] if agent.pref == "modality" else None
            if cp is not None:
                top.append(int(np.argmax(cp)))
        print(f"{spec[0]} {spec[1]}: ticks with max p > 0.9: {100 * statistics.fmean(pk):5.1f} %; "
              f"preferred paddle bin at the end per seed: {top}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
