"""The neural record (issue 19, part 6): the bridge node in this process, on cl-sdk's simulator (culture source,
LOCKSTEP), plays the real game and encoder in a closed loop while the device records; the record is then read
back with the rig's own reader (recorder/neural_record.py, h5py, no cl) and held against what the bridge
published: every spike the bridge counted is in the record at the window it was counted in, every pulse given is
a stimulation there, the rig's events are in its data stream, and a session ended by a dead device still leaves
a closed, readable file."""
import os
import signal
import subprocess
import threading
import time

import numpy as np
import pytest

from helpers import cl_sdk_skip_reason

pytest.importorskip("cl", reason=cl_sdk_skip_reason())
rclpy = pytest.importorskip("rclpy")
pytest.importorskip("h5py")

from rclpy.lifecycle import TransitionCallbackReturn  # noqa: E402

from cl_bridge.node import ClBridgeNode  # noqa: E402
from recorder.neural_record import find_neural_record, read_neural_record, read_spike_times  # noqa: E402
from rig.culture_player import action_of  # noqa: E402
from rig.orchestrator import ros_args  # noqa: E402
from rig_interfaces import contract as c  # noqa: E402
from rig_interfaces.config import SessionConfig, build_encoder, build_game, to_parameters  # noqa: E402
from pong_game_node.game import Event  # noqa: E402
from stim_encoder.encoding import FrameKind  # noqa: E402

pytestmark = pytest.mark.usefixtures("graph_ok")


class Recorded(ClBridgeNode):
    """The real bridge node; what it would publish is kept (no reader is in this process to wait for)."""

    def _publish(self, step, kind, stamp):
        self.linked = True
        self.published.append((kind, stamp.sec * 10**9 + stamp.nanosec, step))
        super()._publish(step, kind, stamp)


@pytest.fixture
def bridge(tmp_path):
    made = []

    def make(seconds=20.0, seed=3):
        cfg = SessionConfig(agent="cl", seed=seed, episodes=None, minutes=seconds / 60,
                            agent_params={"source": "culture"})
        params = dict(to_parameters(cfg, all_agent_params=True), autostart=False, mode="lockstep",
                      record_dir=str(tmp_path))
        rclpy.init(args=["cl_bridge"] + ros_args(params))
        node = Recorded()
        node.published = []
        made.append(node)
        assert node.trigger_configure() == TransitionCallbackReturn.SUCCESS
        assert node.trigger_activate() == TransitionCallbackReturn.SUCCESS
        return node, cfg

    yield make
    for node in made:
        node.close() if node.device is not None else None
        node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()


class Loop:
    """The real game and encoder in a closed loop with the node: each tick's frames to on_frame, the answer to
    the game (stay when the frame is not answered: the wait after a miss). The culture source returns nearly
    every ball, so after `hits_per_rally` hits the paddle stays and misses: the session has rallies, hits and
    misses."""

    def __init__(self, node, cfg, hits_per_rally=2):
        self.node, self.hits_per_rally = node, hits_per_rally
        self.game, self.encoder, self.clock = build_game(cfg), build_encoder(cfg), c.SimClock(cfg.tick_s)
        self.state, self.hits = self.game.state, 0

    def play(self, ticks):
        node = self.node
        for _ in range(ticks):
            before = len(node.published)
            for frame in self.encoder.encode(self.state):
                node.on_frame(c.frame_to_msg(frame, self.clock))
            motors = [s.motor for _, _, s in node.published[before:] if s.motor is not None]
            follow = motors and self.hits < self.hits_per_rally
            self.state = self.game.step(action_of(motors[-1] if follow else 0.0))
            self.hits = 0 if self.state.event == Event.SERVE else self.hits + (self.state.event == Event.HIT)


def counted_windows(published):
    """(tick, 64 counts) of every window the bridge counted (the tick from the frame's stamp)."""
    return [(round(stamp_ns / 1e9 / 0.06), np.asarray(step.spike_counts))
            for _, stamp_ns, step in published if step.spike_counts is not None]


def test_the_record_holds_every_spike_counted_every_pulse_given_and_the_rigs_events(bridge, tmp_path):
    node, cfg = bridge(seconds=60.0, seed=5)
    Loop(node, cfg).play(1000)  # 60 simulated seconds: rallies, hits, misses and the waits after them
    delivered = sum(len(s.delivered) for _, _, s in node.published)
    kinds = [k for k, _, _ in node.published]
    node.close()
    path = find_neural_record(tmp_path)
    assert path is not None and path.name.endswith("_neural_record.h5")
    record = read_neural_record(path)
    assert record.rig_time and record.raw_samples is None  # raw samples only on request
    # spikes: the record's, on the session's time axis, counted per read window as the bridge counted them
    times, channels = read_spike_times(path)
    windows = counted_windows(node.published)
    assert len(windows) > 300
    counted = np.zeros(64, dtype=np.int64)
    in_record = np.zeros(64, dtype=np.int64)
    for tick, counts in windows:
        inside = (times >= tick * 0.06 - 1e-9) & (times < (tick + 1) * 0.06 - 1e-9)
        in_record += np.bincount(channels[inside], minlength=64)
        counted += counts
    assert counted.sum() > 500
    assert np.array_equal(in_record, counted)  # window by window summed, channel by channel
    assert len(times) >= counted.sum()  # and more: the waits after a miss are not read by the bridge
    # stimulations: one per pulse given, at its planned onset
    assert len(record.stims.times_s) == delivered > 0
    onsets = sorted(round(stamp_ns / 1e9 / 0.06) * 0.06 + p.at_us * 1e-6
                    for _, stamp_ns, s in node.published for p in s.delivered)
    np.testing.assert_allclose(np.sort(record.stims.times_s), onsets, atol=1e-3)  # ms (the readout lag is 80 us)
    # the rig's events, as the bridge saw them through its frames
    names = [e["event"] for e in record.events]
    assert names[0] == "session_start" and names[-1] == "session_end"
    assert names.count("hit_feedback") == kinds.count(FrameKind.PREDICTABLE) > 0
    misses = sum(1 for a, b in zip([None] + kinds, kinds) if b == FrameKind.UNPREDICTABLE and a != b)
    assert names.count("miss_feedback") == misses >= 1 and names.count("rally_start") == misses + 1
    assert record.events[0]["mode"] == "lockstep" and record.events[0]["tick"] == 0
    info = node._device_info["neural_record"]
    assert info["closed"] and info["ended"] == "closed" and info["file"] == path.name


def _producers():
    me = str(os.getpid())
    out = subprocess.run(["pgrep", "-P", me, "-f", "cl-data-producer"], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def test_a_session_ended_by_a_dead_device_leaves_a_closed_readable_record(bridge, tmp_path):
    """As in the graph (tests/test_cl_graph.py): the producer killed, the next frame's read waits on a clock that
    never moves, the watchdog ends the session, the node is closed with that read still blocked and the stop of
    the recording unable to reach the stimulation already published for it."""
    node, cfg = bridge(seconds=20.0)
    loop = Loop(node, cfg)
    loop.play(120)
    given = sum(len(s.delivered) for _, _, s in node.published)
    producers = _producers()
    assert producers, "no simulator producer to kill"
    for pid in producers:
        os.kill(pid, signal.SIGKILL)
    stalled = threading.Thread(target=loop.play, args=(5,), daemon=True)  # blocks in the device's read
    stalled.start()
    deadline = time.monotonic() + 120
    while node.fault is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert node.fault is not None and "stalled" in node.fault
    node.close()  # as the orchestrator's SIGINT makes it, with the read still blocked
    stalled.join(60)  # cl-sdk's read gives up after 30 s; then the loop's frames are dropped (the session ended)
    assert not stalled.is_alive()
    import cl.sim  # the simulator keeps one Neurons (its dead producer with it) for the next cl.open() of this
    cl.sim.clear_simulator_data_source()  # process, i.e. the next test: a new one, as a new session's bridge has
    record = read_neural_record(find_neural_record(tmp_path))
    names = [e["event"] for e in record.events]
    assert "device_fault" in names and names[-1] == "session_end" and record.events[-1]["faulted"]
    assert len(record.spikes.times_s) > 0 and given <= len(record.stims.times_s) <= given + 20
    info = node._device_info["neural_record"]
    assert info["closed"], info
