"""A hostile participant on the session's domain: every node stays alive, nothing it sends passes as a clean
session, over-limit stimulation is never delivered, and what it cannot corrupt stays equal to in-process.

Each attack is tests/rogue_publisher.py in one MODE, started as soon as the session's nodes are.
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from recorder.mcap_io import read_messages
from rig.loop import run_session
from rig.session import exit_code, run_graph_session
from rig_interfaces import contract as c
from rig_interfaces.config import SessionConfig
from rig_interfaces.dds import lease_domain, loopback_env
from rig_interfaces.episode_table import episode_keys, read_episodes_csv

from helpers import REFUSAL_EPISODES, python_process

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("graph_ok")


def attacked_session(tmp_path, mode, cfg):
    """The rogue is on the domain (its endpoints created) before the session's nodes start: on a loaded machine
    a rogue started beside them could join after a short session had ended, and the attack never happen."""
    rogue = {}
    with lease_domain() as lease:
        domain = lease.domain_id
        env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    try:
        rogue["proc"] = python_process(ROOT / "tests" / "rogue_publisher.py", mode, env=env,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        assert rogue["proc"].stdout.readline().strip() == "ready", "the rogue did not start"
        report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain)
    finally:
        proc = rogue.get("proc")
        if proc is not None:
            alive = proc.poll() is None
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=10)
            assert alive, f"the rogue itself failed, so the attack never happened: {err[-2000:]}"
    logs = "".join(p.read_text() for p in (tmp_path / "logs").glob("*.log"))
    assert "Traceback" not in logs
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]  # every node lived
    return report


def game_table(tmp_path):
    return episode_keys(read_episodes_csv(str(tmp_path / "game_episodes.csv")))


def assert_contaminated_by_the_rogue(report, topic):
    assert report["verdict"] == "CONTAMINATED" and exit_code(report) == 3
    assert f"/rogue on {topic}" in report["foreign_publishers"], report["foreign_publishers"]




@pytest.fixture(scope="module")
def every_attack_but_a_second_agent(tmp_path_factory):
    """One session under four attacks at once (they cannot change the table, so it must equal in-process). The
    game's own count of the flood's commands needs the rogue matched: 5 rallies (~2 s idle) were over before it
    was, on an idle machine, every time in 4 runs."""
    tmp_path = tmp_path_factory.mktemp("attacked")
    cfg = SessionConfig(seed=8, episodes=REFUSAL_EPISODES)
    return attacked_session(tmp_path, "flood,forged-events,garbage,loud-frames", cfg), tmp_path, cfg


def test_a_flood_of_malformed_input_is_refused_and_counted(every_attack_but_a_second_agent):
    report, tmp_path, cfg = every_attack_but_a_second_agent
    assert_contaminated_by_the_rogue(report, c.CMD_TOPIC)
    bad = report["bad_input"]
    assert bad["agent"]["malformed_frames"] > 0 and bad["stim_encoder"]["malformed_states"] > 0
    assert bad["pong_game"]["malformed"] > 0
    assert game_table(tmp_path) == episode_keys(run_session(cfg).episodes)


def test_forged_events_neither_stop_the_recorder_nor_pass_as_clean(every_attack_but_a_second_agent):
    report, tmp_path, cfg = every_attack_but_a_second_agent
    assert_contaminated_by_the_rogue(report, c.EVENT_TOPIC)
    recorded = [c.state_from_msg(rec.message).tick
                for rec in read_messages(str(tmp_path / "session.mcap"), topics=[c.STATE_TOPIC])]
    assert max(recorded) == run_session(cfg).ticks  # recorded to the end, not stopped by a forged `end`
    if len(recorded) < max(recorded) + 1:  # the flood starved the recorder past the writers' history: never unsaid
        assert "of the game's" in report["status"] and not report["complete"], report["status"]
    # the forged events are kept apart: the log's table is written and equals the game's own
    assert report["log_matches_game_counters"] is True and report["log_authenticated"] is True
    assert report["unauthentic_messages"][c.EVENT_TOPIC] > 0
    assert episode_keys(read_episodes_csv(str(tmp_path / "episodes.csv"))) == game_table(tmp_path)
    assert report["bad_input"]["recorder"]["unsigned:/pong/event"] > 0


def test_garbage_bytes_kill_no_node_and_the_log_keeps_them(every_attack_but_a_second_agent):
    report, tmp_path, cfg = every_attack_but_a_second_agent
    assert_contaminated_by_the_rogue(report, c.CLOCK_TOPIC)
    assert report["bad_input"]["recorder"].get("undecodable_clock", 0) > 0


def test_frames_over_the_envelope_are_refused_and_never_answered(every_attack_but_a_second_agent):
    report, tmp_path, cfg = every_attack_but_a_second_agent
    assert_contaminated_by_the_rogue(report, c.FRAME_TOPIC)
    assert report["bad_input"]["agent"]["unsigned:/stim/frame"] > 0  # refused before the envelope is asked
    # answering (or learning from) one of them would draw from the agent's stream and change the table
    assert game_table(tmp_path) == episode_keys(run_session(cfg).episodes)


def test_a_second_agent_contaminates_the_session(tmp_path):
    report = attacked_session(tmp_path, "second-agent", SessionConfig(seed=9, episodes=4))
    assert_contaminated_by_the_rogue(report, c.CMD_TOPIC)


# ---- attacks on who is who: only the session's signed messages are acted on ---------------------------------

def game_log(tmp_path):
    return (tmp_path / "logs" / "pong_game.log").read_text()[-3000:]


def assert_commands_refused_and_table_intact(report, tmp_path, cfg):
    seen = {k: report.get(k) for k in ("verdict", "status", "bad_input", "foreign_publishers", "wall_s")}
    assert report["verdict"] == "CONTAMINATED" and exit_code(report) == 3, seen
    game = report["bad_input"].get("pong_game", {})
    assert game.get("unsigned:/paddle/cmd", 0) > 0, (seen, game_log(tmp_path))
    refused = report["game_end_statistics"]["refused_commands"]
    assert refused == sum(n for k, n in game.items() if ":" in k)  # the game's own statistics say so
    # no rogue command was played: the game's table is the one the session's agent alone plays in-process
    assert game_table(tmp_path) == episode_keys(run_session(cfg).episodes)
    assert report["log_matches_game_counters"] is True


def test_a_spoofed_agent_name_plays_nothing(tmp_path):
    cfg = SessionConfig(seed=9, episodes=REFUSAL_EPISODES)
    report = attacked_session(tmp_path, "second-agent,as-agent", cfg)
    assert_commands_refused_and_table_intact(report, tmp_path, cfg)


def _udp_ports(pid):
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    with open("/proc/net/udp") as f:
        for line in f.readlines()[1:]:
            parts = line.split()
            if parts[9] in inodes:
                ports.add(int(parts[1].split(":")[1], 16))
    return ports


def _metatraffic_port(pid, domain, timeout_s=60.0):
    """The game participant's metatraffic unicast port (Fast DDS: 7400 + 250 d + 10 + 2 p)."""
    base = 7400 + 250 * domain + 10
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        found = sorted(p for p in _udp_ports(pid) if base <= p < base + 64 and (p - base) % 2 == 0)
        if found:
            return found[0]
        time.sleep(0.05)
    raise AssertionError("the game never opened its discovery port")


def test_a_participant_that_announces_itself_only_to_the_game_plays_nothing(tmp_path):
    """Its Fast DDS profile lists only the game's port as initial peer: the recorder never discovers it, so only
    the game's refusals show it; its commands are not played. The rogue has imported rclpy before the game's
    port is known, so it joins within moments of the game (a short session on an idle machine lasts ~2 s)."""
    cfg = SessionConfig(seed=10, episodes=REFUSAL_EPISODES)
    profile = tmp_path / "hidden_profile.xml"
    with lease_domain() as lease:
        domain = lease.domain_id
    env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    rogue = python_process(ROOT / "tests" / "rogue_publisher.py", "second-agent,hidden-profile", env=env,
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    joined = []

    def join_hidden(game_pid):
        port = _metatraffic_port(game_pid, domain)
        text = (ROOT / "rig_interfaces" / "fastdds_loopback.xml").read_text()
        peer = "<initialPeersList>\n            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>"
        assert peer in text
        profile.write_text(text.replace(peer, "<initialPeersList>\n            <locator><udpv4><address>127.0.0.1"
                                              f"</address><port>{port}</port></udpv4></locator>"))
        rogue.stdin.write(f"{profile}\n")
        rogue.stdin.flush()
        joined.append(port)

    def on_started(pids):
        threading.Thread(target=join_hidden, args=(pids["pong_game"],), daemon=True).start()

    try:
        assert rogue.stdout.readline().strip() == "imported", "the hidden rogue did not start"
        report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain, on_started=on_started)
    finally:
        alive = rogue.poll() is None
        rogue.send_signal(signal.SIGINT)
        _, err = rogue.communicate(timeout=10)
        assert alive, f"the rogue itself failed: {err[-2000:]}"
    assert joined, "the hidden rogue was never given the game's port"
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    assert_commands_refused_and_table_intact(report, tmp_path, cfg)


def test_short_lived_publishers_get_no_command_played(tmp_path):
    """Publishers of ~90 ms life (one after another, up to 20), 5 commands each once the game's reader is matched:
    none is played (so none is played that the log lacks)."""
    cfg = SessionConfig(seed=11, episodes=REFUSAL_EPISODES)
    bursts, stop = [], threading.Event()
    with lease_domain() as lease:
        domain = lease.domain_id
    env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))

    def burst_loop():
        while not stop.is_set() and len(bursts) < 20:
            p = subprocess.Popen([sys.executable, str(ROOT / "tests" / "rogue_publisher.py"), "burst"], env=env,
                                 cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
            bursts.append(p.wait(60))

    thread = threading.Thread(target=burst_loop, daemon=True)
    try:
        report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain,
                                   on_started=lambda pids: thread.start())
    finally:
        stop.set()
        thread.join(120)
    assert bursts and all(code == 0 for code in bursts), bursts
    assert_commands_refused_and_table_intact(report, tmp_path, cfg)
