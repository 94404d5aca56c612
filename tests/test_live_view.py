"""`rig run --foxglove`: the live view, as a Foxglove client sees it.

A real LOCKSTEP graph session is served on a free loopback port, and a WebSocket client (websocket-client, speaking
Foxglove's protocol, knowing nothing of the rig) connects while it plays: the channels advertised are the topics
of the session's MCAP, every message decodes with the schema the server advertised, no topic is sent faster than
30 per second, the server listens on 127.0.0.1 alone and refuses to be published to or configured. The same
session without the view gives the same tables. The shipped Foxglove layout is checked without DDS.
"""
from __future__ import annotations

import json
import re
import socket
import struct
import threading
import time
from pathlib import Path

import pytest

from helpers import rig_main
from rig_interfaces import contract as c

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "recorder" / "foxglove_layout.json"
SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # Foxglove WebSocket: binary opcode of a message (subscription id u32, log time u64, payload)
VIEW_RATE_HZ = 30.0
FIELDS = {c.STATE_TOPIC: c.STATE_FIELDS, c.FRAME_TOPIC: c.ELECTRODES, c.DIAGNOSTICS_TOPIC: ("p_up", "p_down", "p_stay")}


# ---------------------------------------------------------------------------------------------- the shipped layout
def layout_paths(node):
    """Every message path the layout plots or shows."""
    if isinstance(node, dict):
        for key, value in node.items():
            if key in ("value", "topicPath") and isinstance(value, str) and value.startswith("/"):
                yield value
            else:
                yield from layout_paths(value)
    elif isinstance(node, list):
        for item in node:
            yield from layout_paths(item)


def test_the_shipped_layout_plots_fields_the_contract_has():
    layout = json.loads(LAYOUT.read_text())
    paths = set(layout_paths(layout))
    topics = {re.match(r"(/[a-z_/]+?)(\.|$)", p).group(1) for p in paths}
    assert topics <= set(c.TOPIC_TYPES)
    assert {c.STATE_TOPIC, c.FRAME_TOPIC, c.DIAGNOSTICS_TOPIC, c.BRIDGE_SPIKES_TOPIC} <= topics
    for path in paths:
        m = re.fullmatch(r"(/[a-z_/]+)\.position\[(\d+)\]", path)
        if m:
            assert int(m.group(2)) < len(FIELDS[m.group(1)]), path
    # the 16 electrodes, each labelled with its own name at its own index
    electrodes = {f"{c.FRAME_TOPIC}.position[{i}]" for i in range(len(c.ELECTRODES))}
    assert electrodes <= paths
    labels = {s["value"]: s.get("label") for s in _series(layout)}
    assert [labels[f"{c.FRAME_TOPIC}.position[{i}]"] for i in range(16)] == list(c.ELECTRODES)
    assert labels[f"{c.STATE_TOPIC}.position[{c.STATE_FIELDS.index('ball_x')}]"] == "ball x"
    assert labels[f"{c.STATE_TOPIC}.position[{c.STATE_FIELDS.index('rally_hits')}]"] == "hits in this rally"


def _series(node):
    if isinstance(node, dict):
        if "value" in node and "label" in node:
            yield node
        for value in node.values():
            yield from _series(value)
    elif isinstance(node, list):
        for item in node:
            yield from _series(item)


def test_the_shipped_layout_is_what_the_builder_makes():
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (the optional extra foxglove)")
    from recorder.live_layout import layout_json

    assert LAYOUT.read_text() == layout_json(), "run: python -m recorder.live_layout > recorder/foxglove_layout.json"


# ---------------------------------------------------------------------------------------------- the CLI's errors
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("args, says", [
    (["--foxglove", "0"], "must be a TCP port"),
    (["--foxglove", "http"], "is not a whole number"),
    (["--foxglove", "--in-process"], "drop --in-process"),
])
def test_a_bad_foxglove_argument_gets_one_line(tmp_path, args, says):
    r = rig_main("run", "--episodes", "1", "--out", tmp_path / "s", *args)
    assert r.returncode in (1, 2)
    assert says in r.stderr and len([ln for ln in r.stderr.splitlines() if "error" in ln]) == 1
    assert not (tmp_path / "s" / "session.mcap").exists()


def test_a_port_in_use_is_refused_before_any_node_starts(tmp_path):
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (the optional extra foxglove)")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = rig_main("run", "--episodes", "1", "--out", tmp_path / "s", "--foxglove", port)
    assert r.returncode == 1
    assert r.stderr.strip().startswith("rig run: error: --foxglove") and "not free" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "s" / "logs").exists()


# ---------------------------------------------------------------------------------------------- a live session
class Viewer:
    """A Foxglove WebSocket client in a thread: connects (retrying until the server is up or `stop` is set),
    subscribes to every channel advertised, and keeps every message frame."""

    def __init__(self, port: int) -> None:
        self.port, self.stop = port, threading.Event()
        self.server_info, self.channels, self.frames, self.statuses = None, {}, [], []
        self.listening, self.error = None, None
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _connect(self):
        import websocket

        while not self.stop.is_set():
            try:
                return websocket.create_connection(f"ws://127.0.0.1:{self.port}", subprotocols=[SUBPROTOCOL],
                                                   timeout=1.0)
            except OSError:
                time.sleep(0.1)
        return None

    def _run(self) -> None:
        import websocket

        try:
            ws = self._connect()
            if ws is None:
                return
            self.listening = listening_addresses(self.port)
            subscribed = False
            while not self.stop.is_set():
                try:
                    data = ws.recv()
                except websocket.WebSocketTimeoutException:
                    continue
                except websocket.WebSocketConnectionClosedException:
                    return
                if isinstance(data, bytes):
                    self.frames.append(data)
                    continue
                if not data:  # the server closed the connection (the session is over)
                    return
                message = json.loads(data)
                if message["op"] == "serverInfo":
                    self.server_info = message
                elif message["op"] == "advertise":
                    self.channels.update({ch["id"]: ch for ch in message["channels"]})
                    if not subscribed and len(self.channels) >= len(c.TOPIC_TYPES):
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                            {"id": ch_id, "channelId": ch_id} for ch_id in self.channels]}))
                        subscribed = True
                        self._try_to_take_part(ws)
                elif message["op"] == "status":
                    self.statuses.append(message)
            ws.close()
        except Exception as exc:  # reported by the test, not lost in the thread
            self.error = exc

    @staticmethod
    def _try_to_take_part(ws) -> None:
        """What a view-only server must refuse: advertising a channel to publish on, setting a parameter,
        calling a service."""
        ws.send(json.dumps({"op": "advertise", "channels": [{"id": 1, "topic": c.CMD_TOPIC, "encoding": "cdr",
                                                            "schemaName": c.TOPIC_TYPES[c.CMD_TOPIC][0]}]}))
        ws.send(json.dumps({"op": "setParameters", "parameters": [{"name": "seed", "value": 1}]}))
        ws.send(json.dumps({"op": "getParameters", "parameterNames": ["seed"]}))


def listening_addresses(port: int):
    """The local addresses of every listening TCP socket on `port` (IPv4 and IPv6), from /proc/net."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.rsplit(":", 1)
            if int(hex_port, 16) == port and state == "0A":  # LISTEN
                found.append(socket.inet_ntop(socket.AF_INET, bytes.fromhex(address)[::-1])
                             if len(address) == 8 else address)
    return found


def decoded_frames(viewer: Viewer):
    """(topic, log time ns, decoded message) of every message frame, decoded with the advertised schema."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    factory, decoders, out = DecoderFactory(), {}, []
    for frame in viewer.frames:
        assert frame[0] == MESSAGE_DATA
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        channel = viewer.channels[sub_id]  # subscription id = channel id (as subscribed)
        if sub_id not in decoders:
            schema = Schema(id=sub_id, name=channel["schemaName"], encoding=channel["schemaEncoding"],
                            data=channel["schema"].encode())
            decoders[sub_id] = factory.decoder_for(channel["encoding"], schema)
        out.append((channel["topic"], log_time, decoders[sub_id](frame[13:])))
    return out


def mcap_topics(path: Path):
    from mcap.reader import make_reader

    from recorder.mcap_io import UNAUTHENTIC_PREFIX

    with open(path, "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
    return {ch.topic for ch in channels if not ch.topic.startswith(UNAUTHENTIC_PREFIX)}


def test_a_live_view_serves_every_topic_decimated_view_only_on_loopback_and_changes_nothing(tmp_path, graph_ok):
    pytest.importorskip("foxglove", reason="foxglove-sdk is not installed (the optional extra foxglove)")
    pytest.importorskip("websocket", reason="websocket-client is not installed (in the test extra)")
    from rig.session import run_graph_session
    from rig_interfaces.config import SessionConfig

    # 12 rallies: the live view runs at nice 19, and with four busy processes beside it a 4-rally session was over
    # before it had forwarded a single /stim/frame
    cfg, port = SessionConfig(seed=7, episodes=12), free_port()
    viewer = Viewer(port)
    try:
        viewed = run_graph_session(cfg, tmp_path / "viewed", progress=False, live_view_port=port)
    finally:
        viewer.stop.set()
        viewer.thread.join(10)
    assert viewer.error is None, viewer.error
    assert viewed["complete"] and not viewed["contaminated"], viewed["status"]

    # served on loopback alone, advertising no capability: no publishing, no services, no parameters
    assert viewer.listening == ["127.0.0.1"]
    assert viewer.server_info["capabilities"] == []
    refusals = " ".join(s["message"] for s in viewer.statuses)
    assert "clientPublish" in refusals and "parameters" in refusals
    # the channels are the session's topics, as its own log holds them
    advertised = {ch["topic"]: ch for ch in viewer.channels.values()}
    assert set(advertised) == mcap_topics(tmp_path / "viewed" / "session.mcap") == set(c.TOPIC_TYPES)
    for topic, ch in advertised.items():
        assert ch["encoding"] == "cdr" and ch["schemaEncoding"] == "ros2msg"
        assert ch["schemaName"] == c.TOPIC_TYPES[topic][0]
    # every message decodes with the schema advertised; each topic at most 30 per second
    messages = decoded_frames(viewer)
    seen = {topic for topic, _, _ in messages}
    assert {c.STATE_TOPIC, c.FRAME_TOPIC, c.CMD_TOPIC, c.DIAGNOSTICS_TOPIC, c.CLOCK_TOPIC} <= seen
    assert all(tuple(m.name) == c.STATE_FIELDS for topic, _, m in messages if topic == c.STATE_TOPIC)
    assert all(tuple(m.name) == c.ELECTRODES for topic, _, m in messages if topic == c.FRAME_TOPIC)
    for topic in seen:
        times = [t for name, t, _ in messages if name == topic]
        gaps_s = [(b - a) / 1e9 for a, b in zip(times, times[1:])]
        assert all(g >= 1 / VIEW_RATE_HZ - 0.002 for g in gaps_s), (topic, min(gaps_s))
    log = (tmp_path / "viewed" / "logs" / "live_view.log").read_text()
    assert "forwarded" in log  # it shut down cleanly, saying what it sent

    # the same session without the view: the same tables
    plain = run_graph_session(cfg, tmp_path / "plain", progress=False)
    assert plain["complete"], plain["status"]
    for table in ("episodes.csv", "game_episodes.csv"):
        assert (tmp_path / "viewed" / table).read_text() == (tmp_path / "plain" / table).read_text()
    assert not (tmp_path / "plain" / "logs" / "live_view.log").exists()
