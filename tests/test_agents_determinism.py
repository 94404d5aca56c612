"""Determinism in-process: same seed -> same actions, episodes and diagnostics; stable diagnostics keys."""
import math

import numpy as np
import pytest

from agent_node.agents import make_agent
from agent_node.decoding import Observation
from rig.loop import SessionConfig, run_session

SPECS = [("aif", {}), ("dp", {"horizon": 2}), ("dp", {"horizon": 1, "replan": "outcome"}),
         ("cfl", {"memory": 4}), ("cfl", {"memory": 1, "gamma_rule": "paper"})]


def play(seed, name, params, episodes=5):
    r = run_session(SessionConfig(seed=seed, agent=name, agent_params=params, episodes=episodes))
    diags = [{k: v for k, v in d.items() if k != "plan_ms"} for d in r.diagnostics]  # plan_ms: a clock
    return r.actions, r.episodes, diags


def same(x, y):
    return x == y or (math.isnan(x) and math.isnan(y))


@pytest.mark.parametrize("name, params", SPECS)
def test_same_seed_same_actions_in_process(name, params):
    a1, e1, d1 = play(11, name, params)
    a2, e2, d2 = play(11, name, params)
    assert a1 == a2 and e1 == e2
    assert len(d1) == len(d2) and all(d1[i].keys() == d2[i].keys() and all(same(d1[i][k], d2[i][k]) for k in d1[i])
                                      for i in range(len(d1)))
    a3, _, _ = play(12, name, params)
    assert a3 != a1


@pytest.mark.parametrize("name, params", SPECS)
def test_diagnostics_keys_are_stable(name, params):
    agent = make_agent(name, **params)
    agent.reset(np.random.default_rng(0))
    keys = None
    for o in (Observation(30, 3, 3), None, Observation(29, 3, 3)):
        agent.act(o)
        d = agent.diagnostics()
        assert {"p_up", "p_down", "p_stay", "gamma", "te_b", "te_c", "te_cl", "plan_ms"} <= set(d)
        assert keys is None or set(d) == keys
        keys = set(d)
        assert all(isinstance(v, float) for v in d.values())
        agent.learn("hit")
