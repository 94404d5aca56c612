"""Golden episode tables recorded BEFORE the issue-7 move (commit 950f944), so behaviour can be compared."""
import hashlib, json
from rig.loop import SessionConfig, run_session

CASES = [
    dict(seed=0, agent="random"),
    dict(seed=1, agent="aif"),
    dict(seed=2, agent="dp", agent_params={"horizon": 2, "replan": "outcome"}),
    dict(seed=3, agent="cfl", agent_params={"memory": 4}),
    dict(seed=4, agent="cfl", agent_params={"memory": 2}, condition="silent", episodes=20),
    dict(seed=5, agent="aif", condition="no-feedback", episodes=15),
    dict(seed=6, agent="random", condition="rest", episodes=10),
    dict(seed=7, agent="random", episodes=None, minutes=5.0),
]
out = []
for case in CASES:
    r = run_session(SessionConfig(**case))
    out.append({"config": case,
                "episodes": [[e.episode, e.start_tick, e.end_tick, e.hits] for e in r.episodes],
                "ticks": r.ticks,
                "actions_sha256": hashlib.sha256(bytes(r.actions)).hexdigest()})
    print(case, len(r.episodes), r.ticks)
json.dump({"recorded_at_commit": "950f944", "cases": out}, open("tests/golden/episode_tables.json", "w"), indent=1)
