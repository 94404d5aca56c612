"""Service requests from anyone on the session's domain: none can kill, freeze or reconfigure a node.

tests/service_prober.py calls the nodes' parameter services (and the CL bridge's lifecycle services) while a
real session runs. Every node must live, every change must be refused and counted (the session CONTAMINATED,
naming the requests), the session must still finish with its table equal to the game's own, and the one
request obeyed from anyone, the CL bridge's emergency stop, must end the session INCOMPLETE, naming it.
"""
import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from rig.session import exit_code, run_graph_session
from rig_interfaces.config import SessionConfig
from rig_interfaces.dds import lease_domain, loopback_env

from helpers import REFUSAL_EPISODES

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("graph_ok")
NODES = ("pong_game", "stim_encoder", "agent", "recorder")


def probed_session(tmp_path, cfg, what, targets, **kw):
    """A session with the prober started as soon as the session's nodes are; the prober's answers."""
    prober = {}

    def on_started(pids):
        prober["proc"] = subprocess.Popen([sys.executable, str(ROOT / "tests" / "service_prober.py"), what,
                                           ",".join(targets)], env=prober["env"], cwd=ROOT,
                                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    with lease_domain() as lease:
        domain = lease.domain_id
        prober["env"] = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain, on_started=on_started, **kw)
    out, err = prober["proc"].communicate(timeout=300)
    assert prober["proc"].returncode == 0, err[-3000:]
    logs = "".join(p.read_text() for p in (tmp_path / "logs").glob("*.log"))
    assert "Traceback" not in logs
    return report, json.loads(out)


def test_parameter_requests_are_refused_counted_and_change_nothing(tmp_path):
    # REALTIME: use_sim_time=True once froze such a session for ever (its timers waited for a /clock)
    report, answers = probed_session(tmp_path, SessionConfig(seed=8, episodes=2), "parameters", NODES,
                                     mode="realtime")
    assert report["complete"] and report["status"] == "completed", report["status"]
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]  # the type 99 lived
    assert report["log_matches_game_counters"] is True  # the table read from the log equals the game's
    assert report["verdict"] == "CONTAMINATED" and exit_code(report) == 3
    for node in NODES:
        a = answers[node]
        assert a["set"] and not any(a["set"]) and a["type_99"] == [False] and a["atomically"] is False, a
        assert a["after"] == a["before"] and a["before"][0][:2] == [1, False], a  # use_sim_time still false
        assert a["listed"] > 10  # the reads are served
        refused = report["bad_input"][node]
        assert refused["refused_request:set_parameters:use_sim_time"] == 1, refused
        assert refused["refused_request:set_parameters:seed"] == 1  # the type-99 request, named
        assert refused["refused_request:set_parameters_atomically:seed"] == 1
    game = report["bad_input"]["pong_game"]
    assert game["refused_request:set_parameters:mode"] == 1
    assert game["refused_request:set_parameters:lockstep_timeout_s"] == 1
    assert report["game_end_statistics"]["timeouts"] == 0


CL_SESSION = SessionConfig(seed=3, agent="cl", minutes=5.0)  # far longer than the prober needs


def test_invalid_lifecycle_requests_are_refused_and_a_deactivate_stops_the_session(tmp_path, cl_ok):
    report, answers = probed_session(tmp_path, CL_SESSION, "lifecycle", ["cl_bridge"], lockstep_timeout_s=60.0)
    a = answers["cl_bridge"]
    assert a["state"] == "active", a
    assert a["configure"] is False and a["bogus_label"] is False and a["bogus_id"] is False, a
    assert a["activate"] is False  # the graph never drives the lifecycle forward
    assert a["deactivate"] is True and a["state_after"] == "inactive", a
    assert not report["complete"] and "emergency stop" in report["status"], report["status"]
    assert "cl_bridge (change_state deactivate)" in report["status"]
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]  # the bridge lived
    refused = report["bad_input"]["agent"]
    for name in ("configure", "<unknown>", "activate"):
        assert refused[f"refused_request:change_state:{name}"] >= 1, refused
    assert report["verdict"] == "CONTAMINATED"  # refused requests came from outside the session


def test_the_emergency_stop_is_obeyed_from_anyone_and_ends_the_session_incomplete(tmp_path, cl_ok):
    report, answers = probed_session(tmp_path, CL_SESSION, "stop", ["cl_bridge"], lockstep_timeout_s=60.0)
    assert answers["cl_bridge"] == {"stop": True, "state_after": "inactive"}, answers
    assert report["status"] == "emergency stop of stimulation obeyed by cl_bridge (emergency_stop)", report
    assert report["verdict"] == "INCOMPLETE" and exit_code(report) == 2
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    log = (tmp_path / "logs" / "agent.log").read_text()
    assert "emergency stop (emergency_stop): stimulation stopped" in log


@pytest.mark.parametrize("kind", ["lying", "zeros"])
def test_rig_replay_refuses_a_gib_chunk_before_any_node_starts(tmp_path, kind):
    from test_mcap_bombs import MEMORY_BOUND_KB, bomb, peak_rss_kb

    path = tmp_path / f"{kind}.mcap"
    bomb(str(path), kind, 1.0)
    code, err, kb = peak_rss_kb([sys.executable, "-m", "rig.cli", "replay", str(path), "--wait", "1"])
    assert code == 1 and len(err.strip().splitlines()) == 1 and "implausible" in err, err
    assert kb < MEMORY_BOUND_KB, f"{kb} KB"


IDLE = 60  # foreign participants on the domain before the session starts (30 used to stop a session)


def test_a_session_connects_and_plays_with_60_foreign_participants_on_its_domain(tmp_path):
    """They hold participant ids 0-59 and their discovery ports, so the session's nodes get ids 60 and up: each
    must still find the others (the profile's maxInitialPeersRange), and the recorder must find the one of them
    that publishes, the highest id of all, to name it."""
    from rig.loop import run_session
    from rig_interfaces.episode_table import episode_keys, read_episodes_csv

    with lease_domain() as lease:
        domain = lease.domain_id
    env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    idle = subprocess.Popen([sys.executable, str(ROOT / "tests" / "idle_participants.py"), str(IDLE),
                             "--last-publishes"], env=env, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert idle.stdout.readline().strip() == f"ready {IDLE}"
        cfg = SessionConfig(seed=8, episodes=REFUSAL_EPISODES)  # long enough for the recorder to see idle_59
        report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain, startup_timeout_s=120.0)
    finally:
        idle.send_signal(signal.SIGINT)
        try:
            idle.wait(60)
        except subprocess.TimeoutExpired:  # the helper's own slow exit is not under test: it must not outlive it
            idle.kill()
            idle.wait(10)
    assert report["status"] == "completed", report["status"]
    assert f"/idle_{IDLE - 1} on /clock" in report["foreign_publishers"], report["foreign_publishers"]
    assert report["verdict"] == "CONTAMINATED"
    table = episode_keys(read_episodes_csv(str(tmp_path / "game_episodes.csv")))
    assert table == episode_keys(run_session(cfg).episodes)  # /clock from outside changes no rally
