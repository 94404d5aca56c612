"""Liveness through the real graph: a node that is alive but makes no progress ends the session INCOMPLETE,
named, within the stall bound; a node that stalls and resumes is neither foreign nor a contamination.

The stop comes once the first rally is played (on_progress), so the graph is connected and every node has sent
heartbeats; SIGSTOP is what a stalled process looks like from outside (alive, no progress, state T).
"""
import os
import signal
import subprocess
import threading
import time
from contextlib import contextmanager

import pytest

from recorder.mcap_io import read_messages
from rig.loop import run_session
from rig.session import run_graph_session
from rig_interfaces import contract as c
from rig_interfaces.config import SessionConfig
from rig_interfaces.episode_table import episode_keys, read_episodes_csv

pytestmark = pytest.mark.usefixtures("graph_ok")

STALL_S = 20.0  # > the 10 s lockstep timeout, as run_graph demands


def stop_after_first_rally(role, resume_after_s=None):
    """(on_started, on_progress, record): SIGSTOP `role` once the first rally is over; SIGCONT after
    resume_after_s if given."""
    record = {}

    def on_started(pids):
        record["pid"] = pids[role]

    def on_progress(rallies):
        if "stopped_at" in record:
            return
        os.kill(record["pid"], signal.SIGSTOP)
        record["stopped_at"] = time.monotonic()
        if resume_after_s is not None:
            timer = threading.Timer(resume_after_s, os.kill, (record["pid"], signal.SIGCONT))
            timer.daemon = True
            timer.start()
            record["timer"] = timer

    return on_started, on_progress, record


@pytest.mark.parametrize("role, work", [("agent", "/paddle/cmd"), ("pong_game", "/pong/state"),
                                        ("recorder", "session.mcap"), ("stim_encoder", "/stim/frame")])
def test_a_node_stopped_for_ever_ends_the_session_incomplete_naming_it(tmp_path, role, work):
    on_started, on_progress, record = stop_after_first_rally(role)
    report = run_graph_session(SessionConfig(seed=4, episodes=40), tmp_path, progress=False,
                               on_started=on_started, on_progress=on_progress, stall_timeout_s=STALL_S)
    ended_after_s = time.monotonic() - record["stopped_at"]
    assert report["verdict"] == "INCOMPLETE", report["status"]
    assert report["status"].startswith(f"{role} made no progress"), report["status"]
    assert work in report["status"] and "SIGSTOP" in report["status"]
    assert report["foreign_publishers"] == []
    # bounded: the stall bound plus the shutdown (each node gets 10 s), not 40 rallies of 10 s timeouts
    assert ended_after_s < STALL_S + 120, ended_after_s


def test_a_node_stopped_for_30_s_and_resumed_is_no_foreigner(tmp_path):
    """Its DDS participant's lease (20 s) expires while it is stopped; when it resumes, its endpoints are seen
    again without its node name: the recorder must not call that unknown name foreign. Under the default stall
    bound (60 s) the session plays on to the end, INCOMPLETE for its lockstep timeouts alone (ticks played
    without their answer while the agent was stopped), neither CONTAMINATED nor stalled."""
    on_started, on_progress, record = stop_after_first_rally("agent", resume_after_s=30.0)
    report = run_graph_session(SessionConfig(seed=4, episodes=8), tmp_path, progress=False,
                               on_started=on_started, on_progress=on_progress)
    record["timer"].join()
    assert report["foreign_publishers"] == [], report["foreign_publishers"]
    assert report["verdict"] == "INCOMPLETE" and report["status"].startswith("completed; "), report["status"]
    assert "lockstep timeout(s)" in report["status"]
    assert report["game_end_statistics"]["timeouts"] >= 1  # the stop did happen while the game waited on it
    assert report["game_end_statistics"]["episodes"] == 8  # played to the end


def test_a_recorder_starved_for_8_s_loses_nothing(tmp_path):
    """What a loaded machine does to the recorder, on purpose: while it is stopped the loop plays on, and the
    writers' history (1000 samples) would drop what it has not acknowledged (54 of 3,957 states before the
    nodes bounded their backlog). Every state and every command is in the log, and the session is COMPLETE."""
    cfg = SessionConfig(seed=21, episodes=12)
    on_started, on_progress, record = stop_after_first_rally("recorder", resume_after_s=8.0)
    report = run_graph_session(cfg, tmp_path, progress=False, on_started=on_started, on_progress=on_progress)
    record["timer"].join()
    assert report["verdict"] == "COMPLETE", report["status"]
    reference = run_session(cfg)
    assert report["message_counts"][c.STATE_TOPIC] == reference.ticks + 1
    assert logged_actions(tmp_path / "session.mcap") == reference.actions


@contextmanager
def busy_processes(n=8):
    """n processes that burn CPU beside the session, ended by their own PIDs."""
    procs = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(n)]
    try:
        yield procs
    finally:
        for p in procs:
            p.kill()
            p.wait()


def logged_actions(mcap):
    commands = sorted(((r.message.header.stamp.sec, r.message.header.stamp.nanosec), int(c.action_from_cmd(r.message)))
                      for r in read_messages(str(mcap), topics=[c.CMD_TOPIC]))
    return [a for _, a in commands]


def test_a_lockstep_session_beside_8_busy_processes_is_the_idle_session(tmp_path):
    """The DP agent (the slowest to answer) on a loaded machine: the same actions in the log, the same table from
    the game and from the log, as in-process. A generous lockstep timeout, so load alone never plays a tick
    without its answer (a session that timed out would not be COMPLETE: rig.session.determinism_breaches)."""
    cfg = SessionConfig(seed=21, agent="dp", agent_params={"horizon": 2}, episodes=4)
    with busy_processes(8):
        report = run_graph_session(cfg, tmp_path, progress=False, lockstep_timeout_s=60.0)
    assert report["verdict"] == "COMPLETE", report["status"]
    reference = run_session(cfg)
    assert logged_actions(tmp_path / "session.mcap") == reference.actions
    assert episode_keys(read_episodes_csv(str(tmp_path / "game_episodes.csv"))) == episode_keys(reference.episodes)
    assert report["log_matches_game_counters"] is True


def test_rig_run_stall_timeout_sets_the_bound(tmp_path):
    """`rig run --stall-timeout 4`: an agent stopped once the game has started ends the session INCOMPLETE, naming
    it, by that bound and not the default 60 s (its status says how long the agent stood still)."""
    import json
    import re
    from pathlib import Path

    from helpers import rig_process
    from rig.liveness import STALL_TIMEOUT_S

    out = tmp_path / "s"
    proc = rig_process("run", "--episodes", "200", "--lockstep-timeout", "1", "--stall-timeout", "4",
                       "--no-progress", "--out", out)
    agent = None
    try:
        deadline = time.monotonic() + 180  # generous: a busy machine
        game_log = out / "logs" / "pong_game.log"
        while time.monotonic() < deadline and proc.poll() is None and not (
                game_log.exists() and "session starts" in game_log.read_text()):
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[0]
        mark = f"RIG_PARENT_PID={proc.pid}".encode()
        for p in Path("/proc").iterdir():
            try:
                if p.name.isdigit() and mark in (p / "environ").read_bytes().split(b"\0") and \
                        b"agent_node.node" in (p / "cmdline").read_bytes():
                    agent = int(p.name)
            except OSError:
                continue
        assert agent is not None, "no agent process"
        os.kill(agent, signal.SIGSTOP)
        output, _ = proc.communicate(timeout=300)
    finally:
        if agent is not None:
            try:
                os.kill(agent, signal.SIGCONT)
            except ProcessLookupError:
                pass
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 2, output  # INCOMPLETE
    status = json.loads((out / "metrics.json").read_text())["status"]
    m = re.match(r"agent made no progress for (\d+) s", status)
    assert m and "SIGSTOP" in status, status
    assert 4 <= int(m.group(1)) < STALL_TIMEOUT_S, status  # the bound given, not the default
