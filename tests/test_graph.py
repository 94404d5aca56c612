"""The graph as a graph: real node processes over real DDS (loopback only), real MCAP files read back.

Each test plays a short session; the in-process loop (the same cores, no middleware) is the referee.
"""
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from recorder.analysis import read_session_log
from rig_interfaces.episode_table import episode_keys, read_episodes_csv
from recorder.mcap_io import file_is_complete, read_messages
from rig_interfaces import contract as c
from rig_interfaces.dds import lease_domain, loopback_env
from rig.loop import SessionConfig, run_session
from rig.orchestrator import run_graph
from rig.session import run_graph_session

from helpers import REFUSAL_EPISODES, python_process, rig_process

pytestmark = pytest.mark.usefixtures("graph_ok")
ROOT = Path(__file__).resolve().parents[1]


def in_process(cfg):
    return episode_keys(run_session(cfg).episodes)


def test_a_session_through_the_graph_equals_the_game_counters_and_the_in_process_loop(tmp_path):
    cfg = SessionConfig(seed=11, episodes=6)
    report = run_graph_session(cfg, tmp_path, progress=False)
    assert report["complete"], report["status"]
    assert report["log_matches_game_counters"] is True
    log = read_session_log(str(tmp_path / "session.mcap"))
    assert log.complete_file
    assert episode_keys(log.episodes) == episode_keys(read_episodes_csv(str(tmp_path / "game_episodes.csv")))
    assert episode_keys(log.episodes) == in_process(cfg)
    # every tick's state and clock is in the log, and every RALLY tick was answered by exactly one command
    ticks = int(log.end_stats["ticks"])
    assert log.counts[c.STATE_TOPIC] == log.counts[c.CLOCK_TOPIC] == ticks + 1
    states = [r.message for r in read_messages(str(tmp_path / "session.mcap"), topics=[c.STATE_TOPIC])]
    rally_ticks = sum(1 for m in states if m.position[1] == 0)
    assert log.counts[c.CMD_TOPIC] == log.counts[c.DIAGNOSTICS_TOPIC] == rally_ticks
    assert log.end_stats["timeouts"] == 0 and log.end_stats["malformed"] == 0
    assert (tmp_path / "rally_length.png").stat().st_size > 1000
    assert log.config["seed"] == 11
    assert_logs_reached_rosout(tmp_path / "logs")


def assert_logs_reached_rosout(logs):
    """Every node's last lines (logged as it closes) still reach /rosout: its context is valid until then."""
    for log in logs.glob("*.log"):
        assert "Failed to publish log message to rosout" not in log.read_text(), log.name


def test_sigkill_of_the_recorder_leaves_a_file_that_reads_back_up_to_its_last_chunk(tmp_path):
    cfg = SessionConfig(seed=5, episodes=14)
    killed = {}

    def kill_recorder(pids):
        killed["pid"] = pids["recorder"]

    def on_progress(done):
        if done == 9 and "done" not in killed:  # ~3 simulated minutes: at least two flushes behind it
            os.kill(killed["pid"], signal.SIGKILL)
            killed["done"] = True

    result = run_graph(cfg, tmp_path, progress=False, on_started=kill_recorder, on_progress=on_progress)
    assert not result.complete and "recorder died with exit code -9" in result.reason
    path = str(tmp_path / "session.mcap")
    assert not file_is_complete(path)
    log = read_session_log(path)
    assert log.end_stats is None
    assert 1 <= len(log.episodes) <= 9
    assert episode_keys(log.episodes) == in_process(cfg)[:len(log.episodes)]


def test_sigkill_of_the_agent_ends_the_run_with_a_clear_report_and_a_closed_log(tmp_path):
    cfg = SessionConfig(seed=6, episodes=30)
    pids = {}

    def on_progress(done):
        if done == 2:
            os.kill(pids["agent"], signal.SIGKILL)

    report = run_graph_session(cfg, tmp_path, progress=False, on_started=pids.update, on_progress=on_progress)
    assert report["complete"] is False
    assert "agent died with exit code -9" in report["status"]
    assert report["exit_codes"]["agent"] == -9
    assert all(report["exit_codes"][n] == 0 for n in ("pong_game", "stim_encoder", "recorder"))
    log = read_session_log(str(tmp_path / "session.mcap"))
    assert log.complete_file  # the recorder was stopped cleanly and finished its file
    assert 2 <= len(log.episodes) < 30
    assert episode_keys(log.episodes) == in_process(cfg)[:len(log.episodes)]
    assert episode_keys(read_episodes_csv(str(tmp_path / "game_episodes.csv"))) == episode_keys(log.episodes)


def test_malformed_nan_and_out_of_range_inputs_are_counted_and_ignored(tmp_path):
    cfg = SessionConfig(seed=8, episodes=REFUSAL_EPISODES)  # the game's own count needs the rogue matched
    with lease_domain() as lease:
        domain = lease.domain_id
    env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    # the rogue is on the domain before the session's nodes, so it floods from before the game starts to the end
    # (started beside them, it could join after a short session on an idle machine had ended)
    rogue = python_process(ROOT / "tests" / "rogue_publisher.py", "flood", env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    try:
        assert rogue.stdout.readline().strip() == "ready", "the rogue did not start"
        report = run_graph_session(cfg, tmp_path, progress=False, domain_id=domain)
    finally:
        rogue.send_signal(signal.SIGINT)
        rogue.wait(10)
    assert report["complete"] and report["verdict"] == "CONTAMINATED", report["status"]
    stats = report["game_end_statistics"]
    assert stats["malformed"] > 0
    assert episode_keys(read_session_log(str(tmp_path / "session.mcap")).episodes) == in_process(cfg)
    agent_log = (tmp_path / "logs" / "agent.log").read_text()
    encoder_log = (tmp_path / "logs" / "stim_encoder.log").read_text()
    assert "ignored stimulation frame" in agent_log and "malformed_frames" in agent_log
    assert "ignored game state" in encoder_log
    assert "Traceback" not in agent_log + encoder_log + (tmp_path / "logs" / "pong_game.log").read_text()


def _counter(iface, name):
    """Packet counters from /proc/net/dev, which belongs to this network namespace."""
    column = {"rx_packets": 1, "tx_packets": 9}[name]
    with open("/proc/net/dev") as f:
        for line in f.readlines()[2:]:
            dev, _, data = line.partition(":")
            if dev.strip() == iface:
                return int(data.split()[column])
    raise KeyError(iface)


def test_a_session_sends_zero_packets_on_a_non_loopback_interface(tmp_path):
    setup = ("ip link add rigveth0 type veth peer name rigveth1 && ip addr add 192.0.2.1/24 dev rigveth0 && "
             "ip addr add 192.0.2.2/24 dev rigveth1 && "
             "sysctl -qw net.ipv6.conf.rigveth0.disable_ipv6=1 net.ipv6.conf.rigveth1.disable_ipv6=1 && "
             "ip link set rigveth0 up && ip link set rigveth1 up")
    made = subprocess.run(["sh", "-c", setup], capture_output=True, text=True)
    if made.returncode != 0:
        subprocess.run(["ip", "link", "del", "rigveth0"], capture_output=True)
        pytest.skip(f"cannot create a veth pair here: {made.stderr.strip()}")
    try:
        before = {i: (_counter(i, "tx_packets"), _counter(i, "rx_packets")) for i in ("rigveth0", "rigveth1")}
        lo_before = _counter("lo", "tx_packets")
        report = run_graph_session(SessionConfig(seed=2, episodes=3), tmp_path, progress=False)
        after = {i: (_counter(i, "tx_packets"), _counter(i, "rx_packets")) for i in ("rigveth0", "rigveth1")}
        assert report["complete"], report["status"]
        assert after == before, f"DDS traffic left loopback: {before} -> {after}"
        assert _counter("lo", "tx_packets") - lo_before > 1000  # the session did talk, on loopback
    finally:
        subprocess.run(["ip", "link", "del", "rigveth0"], capture_output=True)


def test_realtime_mode_paces_on_the_wall_clock_and_logs_command_latency(tmp_path):
    cfg = SessionConfig(seed=3, episodes=None, minutes=0.1)  # 6 s of rig time = 100 ticks of 60 ms
    report = run_graph_session(cfg, tmp_path, mode="realtime", progress=False)
    assert report["complete"], report["status"]
    stats = report["game_end_statistics"]
    assert stats["ticks"] == 100
    assert report["wall_s"] > 100 * 0.06  # it cannot run faster than the rig's pace
    assert stats["latency_median_ms"] > 0 and stats["latency_p99_ms"] >= stats["latency_median_ms"]
    states = [r.message for r in read_messages(str(tmp_path / "session.mcap"), topics=[c.STATE_TOPIC])]
    answered = [m.position[12] for m in states if m.position[12] == m.position[12]]  # latency not NaN
    asked = sum(1 for m in states if m.position[1] == 0 and m.position[0] < stats["ticks"])  # RALLY ticks played
    assert asked > 50
    assert len(answered) + stats["late"] == asked  # each tick asked was answered in time (with latency) or late
    # the loop nodes ran under SCHED_FIFO (every thread, read back from /proc) or the report says they could
    # not; the recorder ran at nice 19
    sched = report["scheduling"]
    loop = (c.NodeRole.GAME, c.NodeRole.ENCODER, c.NodeRole.AGENT)
    assert set(sched) == {r.value for r in loop + (c.NodeRole.RECORDER,)}
    for role in loop:
        entry = sched[role.value]
        assert entry["requested"] == "fifo:10"
        assert set(entry["threads"]) == {"SCHED_FIFO"} or "asked for SCHED_FIFO" in entry["note"]
    assert sched[c.NodeRole.RECORDER.value]["nice"] == 19
    assert "SCHED_FIFO" not in sched[c.NodeRole.RECORDER.value]["threads"]


def test_realtime_with_normal_scheduling_leaves_the_nodes_alone(tmp_path):
    cfg = SessionConfig(seed=3, episodes=None, minutes=0.05)
    report = run_graph_session(cfg, tmp_path, mode="realtime", progress=False, scheduling="normal")
    assert report["complete"], report["status"]
    assert "scheduling" not in report
    for log in (tmp_path / "logs").iterdir():
        assert "scheduling:" not in log.read_text()


def test_ctrl_c_stops_every_node_and_keeps_a_readable_log(tmp_path):
    out = tmp_path / "run"
    proc = rig_process("run", "--episodes", "200", "--seed", "1", "--out", out, "--no-progress")
    mcap = out / "session.mcap"
    for _ in range(600):  # until the recorder has flushed its first simulated minute (a few rallies played)
        if mcap.exists() and mcap.stat().st_size > 100_000:
            break
        try:
            proc.wait(0.1)
            break
        except subprocess.TimeoutExpired:
            pass
    proc.send_signal(signal.SIGINT)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2, output
    assert "INCOMPLETE - interrupted" in output
    assert file_is_complete(str(out / "session.mcap"))
    assert len(read_session_log(str(out / "session.mcap")).episodes) >= 1
    assert _nodes_of(proc.pid) == [], "node processes still running"
    assert_logs_reached_rosout(out / "logs")


def _nodes_of(orchestrator_pid):
    """Live processes started by that orchestrator (it marks each node's environment with its pid)."""
    mark = f"RIG_PARENT_PID={orchestrator_pid}".encode()
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and mark in (proc / "environ").read_bytes().split(b"\0"):
                state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
                if state != "Z":
                    found.append(int(proc.name))
        except OSError:  # gone meanwhile, or not ours to read
            pass
    return found


def _start_and_wait_for_play(out, *extra):
    proc = rig_process("run", "--episodes", "200", "--seed", "2", "--out", out, "--no-progress", *extra)
    mcap = out / "session.mcap"
    for _ in range(600):
        if mcap.exists() and mcap.stat().st_size > 100_000:
            return proc
        time.sleep(0.1)
    proc.kill()
    raise AssertionError("the session never started playing")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_shut_down_like_ctrl_c(tmp_path, sig):
    out = tmp_path / "run"
    proc = _start_and_wait_for_play(out)
    assert len(_nodes_of(proc.pid)) == 4
    proc.send_signal(sig)
    output, _ = proc.communicate(timeout=60)
    assert proc.returncode == 2 and f"INCOMPLETE - interrupted ({sig.name})" in output, output
    assert file_is_complete(str(out / "session.mcap"))
    assert _nodes_of(proc.pid) == []


def test_sigkill_of_the_orchestrator_leaves_no_process_and_a_readable_log(tmp_path):
    out = tmp_path / "run"
    proc = _start_and_wait_for_play(out)
    assert len(_nodes_of(proc.pid)) == 4
    proc.kill()
    proc.wait(10)
    for _ in range(200):  # each node got SIGTERM from the kernel (parent-death signal) and shuts down cleanly
        if not _nodes_of(proc.pid):
            break
        time.sleep(0.1)
    assert _nodes_of(proc.pid) == []
    assert file_is_complete(str(out / "session.mcap"))  # the recorder closed its file on the way out
    assert len(read_session_log(str(out / "session.mcap")).episodes) >= 1


def test_a_full_disk_gives_one_line_stops_every_node_and_lists_what_was_written(tmp_path):
    """--out on a 200 KB tmpfs in a private mount namespace: the recorder fills it within seconds."""
    disk = tmp_path / "disk"
    disk.mkdir()
    probe = subprocess.run(["unshare", "-m", "sh", "-c", f"mount -t tmpfs -o size=200k none {disk}"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs in a mount namespace here: {probe.stderr.strip()}")
    script = (f"mount -t tmpfs -o size=200k none {disk} && exec {sys.executable} -m rig.cli run --episodes 200 "
              f"--no-progress --out {disk}/run")
    proc = subprocess.Popen(["unshare", "-m", "sh", "-c", script], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out, err = proc.communicate(timeout=180)
    assert proc.returncode != 0, out
    assert "Traceback" not in err + out, err
    lines = [line for line in err.splitlines() if line.startswith("rig run: error:")]
    assert len(lines) == 1 and "No space left on device" in lines[0] and "written:" in lines[0], err
    assert _nodes_of(proc.pid) == []
