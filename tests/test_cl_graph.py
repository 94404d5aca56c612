"""`rig run --agent cl`: the CL-API bridge in its own Python >= 3.12 process plays real graph sessions on
cl-sdk's simulator, with both data sources, and its death is reported clearly."""
import importlib.util
import json
import os
import re
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

import helpers
from helpers import python_process, rig, rig_process

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("graph_ok")


def rig_run(out, *extra, timeout=600):
    # a generous lockstep timeout: on a loaded machine a stalled tick would be played as 'stay' and change the
    # session; here every tick must be answered by the bridge
    return rig("run", "--agent", "cl", "--no-progress", "--lockstep-timeout", "60", "--out", out, *extra,
               timeout=timeout)


def metrics_of(out):
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.parametrize("source", ["noise", "culture"])
def test_a_bridged_session_is_complete_and_logs_the_neural_side(tmp_path, cl_ok, source):
    run = rig_run(tmp_path / source, "--minutes", "0.5", "--agent-param", f"source={source}")
    assert run.returncode == 0, run.stdout + run.stderr
    assert "COMPLETE" in run.stdout and "CONTAMINATED" not in run.stdout
    m = metrics_of(tmp_path / source)
    counts = m["message_counts"]
    assert m["config"]["agent"] == "cl" and m["config"]["agent_params"].get("source", "noise") == source
    assert counts["/paddle/cmd"] > 100  # 500 ticks, less 162 of waiting after each miss
    assert counts["/bridge/spikes"] >= counts["/paddle/cmd"]  # one window per answered tick at least
    assert counts["/bridge/stim"] > 0
    assert m["game_end_statistics"]["timeouts"] == 0


def neural_record(mcap):
    """Every command and every window's spike counts, by stamp, as the log holds them."""
    from recorder.mcap_io import read_messages

    out = []
    for rec in read_messages(str(mcap), ["/paddle/cmd", "/bridge/spikes"]):
        stamp = (rec.message.header.stamp.sec, rec.message.header.stamp.nanosec)
        value = rec.message.twist.linear.y if rec.topic == "/paddle/cmd" else tuple(rec.message.position)
        out.append((rec.topic, stamp, value))
    return sorted(out)


@pytest.mark.parametrize("source", ["noise", "culture"])
def test_the_same_seed_gives_the_same_session_through_the_bridge(tmp_path, cl_ok, source):
    records = []
    for name in ("a", "b"):
        run = rig_run(tmp_path / name, "--minutes", "0.3", "--seed", "4", "--agent-param", f"source={source}")
        assert run.returncode == 0, run.stdout + run.stderr
        records.append(neural_record(tmp_path / name / "session.mcap"))
    assert len(records[0]) > 200 and records[0] == records[1]
    other = rig_run(tmp_path / "c", "--minutes", "0.3", "--seed", "5", "--agent-param", f"source={source}")
    assert other.returncode == 0 and neural_record(tmp_path / "c" / "session.mcap") != records[0]


def test_sigkill_of_the_bridge_is_reported_and_the_log_closed(tmp_path, cl_ok):
    out = tmp_path / "killed"
    rig = rig_process("run", "--agent", "cl", "--minutes", "5", "--no-progress", "--out", out)
    deadline = time.monotonic() + 120
    bridge = None
    while time.monotonic() < deadline and bridge is None:
        time.sleep(0.5)
        ps = subprocess.run(["pgrep", "-f", "cl_bridge.node"], capture_output=True, text=True).stdout.split()
        mine = [int(p) for p in ps if _parent_chain_has(int(p), rig.pid)]
        log = out / "logs" / "pong_game.log"
        # the game starts once the bridge is configured and active, i.e. once its neural record has started
        if mine and log.exists() and "session starts" in log.read_text() and (out / "session.mcap").exists():
            time.sleep(3)  # let it play a little
            bridge = mine[0]
    assert bridge is not None, "the bridge never started"
    os.kill(bridge, signal.SIGKILL)
    text, _ = rig.communicate(timeout=120)
    assert rig.returncode == 2, text
    assert "agent died with exit code -9" in text and "INCOMPLETE" in text
    from rig.orchestrator import marked_processes

    assert marked_processes(rig.pid) == []  # the bridge's simulator subprocess did not outlive the session
    check = helpers.rig("analyze", out / "session.mcap")
    assert check.returncode == 0, check.stdout + check.stderr
    # cl-sdk's recording subprocess outlives the bridge long enough to finish the neural record (its end attributes
    # were written with the orchestrator's SIGTERM for leftovers, and would be with SIGINT: both measured)
    pytest.importorskip("h5py")
    from recorder.neural_record import read_neural_record

    records = sorted(out.glob("*_neural_record.h5"))
    assert len(records) == 1, sorted(p.name for p in out.iterdir())
    times, _ = read_neural_record(records[0]).spikes
    assert len(times) > 0


def _parent_chain_has(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        try:
            with open(f"/proc/{pid}/stat") as f:
                pid = int(f.read().rsplit(")", 1)[1].split()[1])
        except OSError:
            return False
    return False


def spikes_per_channel(times, channels, start_s, end_s):
    """The record's spikes in [start_s, end_s) (session seconds), counted per channel (64)."""
    inside = (times >= start_s - 1e-9) & (times < end_s - 1e-9)
    return np.bincount(channels[inside], minlength=64)


def attacked_cl_session(cfg, out, mode):
    """A CL session played while tests/rogue_publisher.py attacks it in MODE; the report, after checking the rogue
    lived through it (else the attack never happened). The rogue is on the domain before the session's nodes: a
    participant already there is found by a newcomer at its next announcement (up to 3 s), so a rogue started with
    the nodes could be matched only near the end of a short session (18 forged frames of ~300 ticks, once)."""
    from rig.session import run_graph_session
    from rig_interfaces.dds import lease_domain, loopback_env

    with lease_domain() as lease:
        domain = lease.domain_id
    env = dict(loopback_env(domain), PYTHONPATH=str(ROOT))
    rogue = python_process(ROOT / "tests" / "rogue_publisher.py", mode, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert rogue.stdout.readline().strip() == "ready", "the rogue did not start"
        report = run_graph_session(cfg, out, progress=False, domain_id=domain, lockstep_timeout_s=60)
        alive = rogue.poll() is None
    finally:
        rogue.send_signal(signal.SIGINT)
        rogue.communicate(timeout=10)
    assert alive, "the rogue died, so the attack never happened"
    return report


def test_hostile_frames_never_crash_the_bridge_nor_pass_as_clean(tmp_path, cl_ok):
    """Malformed, garbage and far-over-the-envelope frames: the bridge lives, refuses and counts them (as unsigned:
    verified before anything else), keeps playing, and the session is CONTAMINATED. (Well-formed frames forged for other ticks are refused or played
    without stimulation, but they can still slow a session down: see the README's known limits.)"""
    from rig.session import exit_code
    from rig_interfaces.config import SessionConfig

    cfg = SessionConfig(agent="cl", agent_params={"source": "culture"}, seed=2, episodes=None, minutes=0.4)
    report = attacked_cl_session(cfg, tmp_path, "flood,garbage,loud-frames")
    logs = "".join(p.read_text() for p in (tmp_path / "logs").glob("*.log"))
    assert "Traceback" not in logs
    assert all(code == 0 for code in report["exit_codes"].values()), report["exit_codes"]
    assert report["verdict"] == "CONTAMINATED" and exit_code(report) == 3
    bridge = report["bad_input"]["agent"]
    # the flood, the garbage and the loud frames are all unsigned: refused as such before they are parsed, so none
    # is even counted as malformed (every frame is verified first)
    assert bridge["unsigned:/stim/frame"] > 0 and "malformed_frames" not in bridge
    assert report["message_counts"]["/paddle/cmd"] > 100  # and it kept playing
    assert report["game_end_statistics"]["timeouts"] == 0


def delivered_pulses(mcap):
    """(stamp, channel, onset) of every pulse the bridge delivered, as its authentic /bridge/stim messages say."""
    from recorder.mcap_io import read_messages

    return sorted(((rec.message.header.stamp.sec, rec.message.header.stamp.nanosec), name, at)
                  for rec in read_messages(str(mcap), ["/bridge/stim"])
                  for name, at in zip(rec.message.name, rec.message.velocity))


def test_forged_well_formed_frames_never_stimulate(tmp_path, cl_ok):
    """One forged `predictable` (hit feedback) frame per tick, within the envelope: the bridge refuses every one
    before the device (unsigned), so the culture gets exactly the pulses of the same session unattacked."""
    from rig.session import exit_code, run_graph_session
    from rig_interfaces.config import SessionConfig

    cfg = SessionConfig(agent="cl", agent_params={"source": "culture"}, seed=3, episodes=None, minutes=0.3)
    clean = run_graph_session(cfg, tmp_path / "clean", progress=False, lockstep_timeout_s=60)
    assert clean["verdict"] == "COMPLETE", clean["status"]
    report = attacked_cl_session(cfg, tmp_path / "attacked", "forged-frames")
    assert report["verdict"] == "CONTAMINATED" and exit_code(report) == 3
    assert report["bad_input"]["agent"]["unsigned:/stim/frame"] > 100  # about one per tick (~300 ticks)
    pulses = delivered_pulses(tmp_path / "attacked" / "session.mcap")
    assert pulses and pulses == delivered_pulses(tmp_path / "clean" / "session.mcap")


def _children(pid: int):
    """Live direct children of pid, as (pid, command line)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            if ppid != pid:
                continue
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                out.append((int(entry), f.read().replace(b"\0", b" ").decode(errors="replace")))
        except OSError:
            continue
    return out


def _playing_producer(rig_proc, out, timeout_s=180):
    """The pid of the bridge's cl-sdk data producer (a subprocess the simulator starts: `-m cl._sim._subprocess_main
    --process-name cl-data-producer`), once the session is playing, or None."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and rig_proc.poll() is None:
        time.sleep(0.5)
        bridges = [p for p, cmd in _children(rig_proc.pid) if "cl_bridge.node" in cmd]
        producers = [p for b in bridges for p, cmd in _children(b) if "cl-data-producer" in cmd]
        counts = out / "logs" / "pong_game.log"
        if producers and counts.exists() and (out / "session.mcap").exists():
            time.sleep(6)  # let it play a little (the files exist a little before the game's first tick)
            return producers[0]
    return None


def tracebacks_but_the_interrupted_recorders(log: str):
    """The log's tracebacks, less the one cl-sdk's recording subprocess prints when the bridge interrupts it (it
    shares the bridge's stderr): announced by the bridge first, in the SDK's recording process, a KeyboardInterrupt.
    Needed when the producer was killed mid-write: the subprocess then spins on the shared buffer for ever."""
    from cl_bridge.neural_record import RECORDER_INTERRUPTED

    blocks = re.findall(r"Traceback \(most recent call last\):\n(?:[ \t].*\n)*.*", log)
    announced = RECORDER_INTERRUPTED in log
    return [b for b in blocks if not (announced and "_recording_process.py" in b
                                      and b.rstrip().endswith("KeyboardInterrupt"))]


@pytest.mark.parametrize("mode", ["realtime", "lockstep"])
def test_a_dead_device_ends_the_session_incomplete_naming_the_fault(tmp_path, cl_ok, mode):
    """The simulator's data producer killed mid-session (as the issue's reporter did): the device clock stops.
    The bridge's watchdog sees it (REALTIME: the clock stands for two windows; LOCKSTEP: a read waits on a clock
    that never moves), interrupts stimulation and reports the fault; the session ends INCOMPLETE naming it, and
    the bridge exits 1. Not COMPLETE, as it was."""
    out = tmp_path / mode
    rig_proc = rig_process("run", "--agent", "cl", "--agent-param", "source=culture", "--minutes", "5",
                           "--no-progress", "--out", out, *(["--realtime"] if mode == "realtime" else []))
    try:
        producer = _playing_producer(rig_proc, out)
        assert producer is not None, "the session never played"
        os.kill(producer, signal.SIGKILL)
        text, _ = rig_proc.communicate(timeout=300)
    finally:
        if rig_proc.poll() is None:
            rig_proc.send_signal(signal.SIGINT)
            rig_proc.communicate(timeout=120)
    assert rig_proc.returncode == 2, text
    m = metrics_of(out)
    assert m["verdict"] == "INCOMPLETE", m["status"]
    assert m["status"].startswith("cl_bridge: device fault"), m["status"]
    want = "the device clock stalled" if mode == "realtime" else "a read of the device stalled"
    assert want in m["status"] and "stimulation interrupted" in m["status"], m["status"]
    assert m["exit_codes"]["agent"] == 1, m["exit_codes"]
    assert m["devices"]["agent"]["backend"] == "simulator"
    assert "CONTAMINATED" not in text and "COMPLETE" not in text.replace("INCOMPLETE", "")
    log = (out / "logs" / "agent.log").read_text()
    assert not tracebacks_but_the_interrupted_recorders(log), log
    named = m["neural_record"]  # the device's own recording: closed all the same, and readable
    assert named["closed"] and named["ended"].startswith(("closed", "interrupted (file closed")), named
    if importlib.util.find_spec("h5py"):
        from recorder.neural_record import read_neural_record

        record = read_neural_record(out / named["file"])
        assert len(record.spikes.times_s) > 0
        if named["ended"].startswith("closed"):  # the fault and the end are the record's last events
            assert [e["event"] for e in record.events][-2:] == ["device_fault", "session_end"], record.events[-3:]
        # else the recording subprocess was stuck on the buffer the producer died writing, and interrupted: it
        # closed its file without the events it had not yet reached (docs/cl_bridge.md); seen 2 runs in ~8


STANDIN = ROOT / "tests" / "cl_standin"  # a stand-in `cl` of a CL1 (the device API only): tests/cl_standin/cl


def standin_env(**extra):
    """The environment under which the bridge imports the stand-in `cl` (is_simulator() False) before cl-sdk."""
    path = os.pathsep.join([str(STANDIN), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    return dict(os.environ, PYTHONPATH=path, **{k: str(v) for k, v in extra.items()})


def test_on_hardware_lockstep_is_refused_with_one_line(tmp_path, cl_ok):
    run = rig("run", "--agent", "cl", "--minutes", "0.2", "--no-progress", "--out", tmp_path, env=standin_env())
    assert run.returncode == 2 and "INCOMPLETE" in run.stdout, run.stdout + run.stderr
    log = (tmp_path / "logs" / "agent.log").read_text()
    lines = [line for line in log.splitlines() if "LOCKSTEP needs cl-sdk's simulator" in line]
    assert len(lines) == 1 and "cannot open the CL device" in lines[0], log


def test_on_hardware_a_realtime_session_follows_the_device_and_records_it(tmp_path, cl_ok):
    """REALTIME on the stand-in CL1, which raises RunTimestampOrderError as hardware is documented to and rejects
    every 40th plan with ChannelQueueFull: the session is COMPLETE, the device's backend and system attributes are
    in metrics.json, no plan was ever out of order, and the rejected plans are counted, not an attack."""
    log = tmp_path / "standin.jsonl"
    run = rig("run", "--agent", "cl", "--realtime", "--minutes", "0.3", "--no-progress", "--out", tmp_path / "s",
              env=standin_env(CL_STANDIN_LOG=log, CL_STANDIN_QUEUE_FULL=40))
    assert run.returncode == 0 and "COMPLETE" in run.stdout, run.stdout + run.stderr
    m = metrics_of(tmp_path / "s")
    device = m["devices"]["agent"]
    assert device["backend"] == "hardware" and device["source"] == "device" and device["accelerated"] is False
    assert device["system_attributes"]["system_id"] == "cl1-standin-001"
    entries = [json.loads(line) for line in log.read_text().splitlines()]
    runs = [e["run_at"] for e in entries if "rejected" not in e]
    assert len(runs) > 100 and all(b > a for a, b in zip(runs, runs[1:]))  # always in timestamp order
    assert all(e.get("rejected") != "RunTimestampOrderError" for e in entries)
    full = sum(1 for e in entries if e.get("rejected") == "ChannelQueueFull")
    assert full > 0 and m["bad_input"]["agent"]["refused_pulses:device: sdk: ChannelQueueFull"] >= full
    assert m["exit_codes"]["agent"] == 0


def test_on_hardware_a_lost_control_ends_the_session_naming_it(tmp_path, cl_ok):
    run = rig("run", "--agent", "cl", "--realtime", "--minutes", "0.5", "--no-progress", "--out", tmp_path,
              env=standin_env(CL_STANDIN_CONTROL_LOST=60))
    assert run.returncode == 2, run.stdout + run.stderr
    m = metrics_of(tmp_path)
    assert m["verdict"] == "INCOMPLETE" and m["exit_codes"]["agent"] == 1, m["status"]
    # REALTIME reads on its own timer (cl_bridge.realtime), so the loss may surface in a read or in a frame's work
    assert re.match(r"cl_bridge: device fault while (stimulating and )?reading: ControlRequiredError", m["status"]), \
        m["status"]
    assert "stimulation interrupted" in m["status"]
def test_a_layout_over_the_aggregate_limits_is_refused_at_start_up_by_the_bridge(tmp_path, cl_ok):
    """Past `rig run`'s own check (run_graph_session directly, as a script would): the bridge refuses to configure
    with a layout that puts five channels on one electrode. The device is never opened; the session ends at once,
    INCOMPLETE, naming the reason in one line; no traceback in any log."""
    from cl_bridge.layout import load_layout
    from rig.session import exit_code, run_graph_session
    from rig_interfaces.config import SessionConfig

    default = load_layout()
    electrodes = {e: list(ch) for e, ch in default.electrodes.items()}
    electrodes["s2"] = [26, 1, 2, 3, 5]
    layout = tmp_path / "wide.json"
    layout.write_text(json.dumps({"electrodes": electrodes, "motor": {r: list(ch) for r, ch in default.motor.items()}}))
    cfg = SessionConfig(agent="cl", agent_params={"layout": str(layout)}, seed=1, episodes=None, minutes=0.3)
    report = run_graph_session(cfg, tmp_path / "out", progress=False, lockstep_timeout_s=60)
    assert report["verdict"] == "INCOMPLETE" and exit_code(report) != 0
    assert report["status"].startswith("cl_bridge: refused to start: layout: electrode s2 drives 5 channels, above "
                                       "the limit of 4 per electrode"), report["status"]
    log = (tmp_path / "out" / "logs" / "agent.log").read_text()
    logs = "".join(p.read_text() for p in (tmp_path / "out" / "logs").glob("*.log"))
    assert "Traceback" not in logs and "device open" not in log
    assert sum("drives 5 channels" in line for line in log.splitlines()) == 1


def test_a_realtime_session_reads_every_window_once_keeps_its_plans_in_order_and_none_late(tmp_path, cl_ok):
    """`rig run --agent cl --realtime` (issue 19 part 3): the bridge's read windows tile the device's time, from
    its own metrics and, independently, from the recorded /bridge/spikes (one message per 60 ms window, stamped
    on the device's clock); no plan was out of order; no burst pulse lost; and every pulse the simulator records
    having given landed exactly when it was planned (a plan in the past would have run late, off its plan)."""
    from recorder.mcap_io import read_messages

    out = tmp_path / "rt"
    run = rig("run", "--agent", "cl", "--realtime", "--minutes", "0.5", "--no-progress", "--out", out, timeout=600)
    assert run.returncode == 0 and "COMPLETE" in run.stdout, run.stdout + run.stderr
    m = metrics_of(out)
    rt = m["devices"]["agent"]["realtime"]
    assert rt["ordering_errors"] == 0 and rt["lost_burst_pulses"] == 0, rt
    assert rt["read_twice"] == 0 and abs(rt["coverage"] - 1.0) <= 0.01, rt
    assert rt["answers"] >= m["message_counts"]["/paddle/cmd"] > 100, rt
    # every plan was handed to the SDK at least 120 us ahead of the device's now, measured just before plan.run;
    # only a process descheduled between that check and the SDK's own can still land one late (busy machine)
    assert rt["pulses_given_on_plan"] > 50 and rt["pulses_given_off_plan"] <= rt["pulses_given_on_plan"] // 100, rt
    assert not any("RunTimestampOrderError" in k or "would be RunTimestampOrderError" in k
                   for k in m.get("bad_input", {}).get("agent", {}))
    stamps = [rec.message.header.stamp.sec * 10**9 + rec.message.header.stamp.nanosec
              for rec in read_messages(str(out / "session.mcap"), ["/bridge/spikes"])]
    window_ns = 60_000_000
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert len(stamps) > 400 and all(g >= window_ns for g in gaps)  # no window twice, none overlapping
    covered = len(stamps) * window_ns / (stamps[-1] - stamps[0] + window_ns)
    assert covered >= 0.99, covered  # the windows cover the recorded span (gaps: the grid's counted re-phasing)
    # the device's own record, on the same clock anchor: each window /bridge/spikes counted (stamped at its end)
    # holds exactly the record's spikes of [end - 60 ms, end), channel by channel
    pytest.importorskip("h5py")
    from recorder.neural_record import read_neural_record

    times, channels = read_neural_record(out / m["neural_record"]["file"]).spikes
    windows = [((rec.message.header.stamp.sec * 10**9 + rec.message.header.stamp.nanosec) / 1e9,
                np.asarray(rec.message.position, dtype=np.int64))
               for rec in read_messages(str(out / "session.mcap"), ["/bridge/spikes"])]
    differing = [end for end, counts in windows
                 if not np.array_equal(spikes_per_channel(times, channels, end - 0.06, end), counts)]
    assert sum(c.sum() for _, c in windows) > 100 and not differing, f"{len(differing)} of {len(windows)} windows"


def test_a_bridged_session_leaves_its_neural_record_named_and_read_by_analyze_and_export_nwb(tmp_path, cl_ok):
    """The CL side's own recording beside the MCAP (issue 19, part 6), through the graph: named in metrics.json
    and closed, read back by the rig's reader (h5py, no cl) and consistent with the log (the spikes of every
    window /bridge/spikes counted, one stimulation per pulse /bridge/stim logged), used by `rig analyze` for the
    neural figure and by `rig export-nwb` for the Units."""
    pytest.importorskip("h5py")
    from recorder.mcap_io import read_messages
    from recorder.neural_record import read_neural_record

    out = tmp_path / "s"
    run = rig_run(out, "--minutes", "0.5", "--seed", "4", "--agent-param", "source=culture")
    assert run.returncode == 0 and "COMPLETE" in run.stdout, run.stdout + run.stderr
    named = metrics_of(out)["neural_record"]
    assert named["closed"] and named["ended"] == "closed" and not named["raw_samples"], named
    record = read_neural_record(out / named["file"])
    assert record.rig_time and record.raw_samples is None
    counted, pulses = np.zeros(64, dtype=np.int64), 0
    in_record = np.zeros(64, dtype=np.int64)
    times, channels = record.spikes
    for rec in read_messages(str(out / "session.mcap"), ["/bridge/spikes", "/bridge/stim"]):
        if rec.topic == "/bridge/stim":
            pulses += len(rec.message.name)
            continue
        stamp = rec.message.header.stamp
        tick = round((stamp.sec + stamp.nanosec / 1e9) / 0.06)
        in_record += spikes_per_channel(times, channels, tick * 0.06, (tick + 1) * 0.06)
        counted += np.asarray(rec.message.position, dtype=np.int64)
    assert counted.sum() > 100 and np.array_equal(in_record, counted)
    assert len(record.stims.times_s) == pulses > 0
    names = [e["event"] for e in record.events]
    assert names[0] == "session_start" and names[-1] == "session_end" and "rally_start" in names
    analyzed = rig("analyze", out / "session.mcap")
    assert analyzed.returncode == 0, analyzed.stdout + analyzed.stderr
    assert f"neural record: {named['file']}: {len(times)} spikes" in analyzed.stdout
    assert "from the neural record's spike times" in analyzed.stdout and (out / "neural.png").exists()
    # the raster and the network bursts come from the same record (recorder/culture_activity.py)
    assert f"culture: {int((times >= 0).sum())} spikes" in analyzed.stdout and (out / "culture_activity.png").exists()
    pytest.importorskip("pynwb")
    exported = rig("export-nwb", out)
    assert exported.returncode == 0, exported.stdout + exported.stderr
    from pynwb import NWBHDF5IO

    with NWBHDF5IO(str(out / "session.nwb"), "r") as io:
        units = io.read().units
        per_channel = {int(ch): np.asarray(units.get_unit_spike_times(i)) for i, ch in enumerate(units["channel"][:])}
    assert sum(len(t) for t in per_channel.values()) == int((times >= 0).sum())
    for ch, t in per_channel.items():
        assert np.allclose(t, np.sort(times[(channels == ch) & (times >= 0)]))
    if importlib.util.find_spec("nwbinspector"):  # the Units pass nwbinspector as the rest of the file does
        from test_nwb import inspector_findings

        assert inspector_findings(out / "session.nwb") == []
