"""bench/loop_hops.py: the hops of a LOCKSTEP tick, read from a real MCAP file (the mcap writer) of real CDR
messages (rclpy's serializer), matched by their header stamps."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TICK_NS = 60_000_000


@pytest.fixture(scope="module")
def hops():
    spec = importlib.util.spec_from_file_location("loop_hops", ROOT / "bench" / "loop_hops.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def cdr(topic: str, tick: int) -> bytes:
    """A message of the topic's type stamped with tick `tick`'s time, serialized by rclpy."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import serialize_message

    from rig_interfaces.contract import import_type

    msg = import_type(topic)()
    ns = tick * TICK_NS
    msg.header.stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return serialize_message(msg)


def write_session(path: Path, received):
    """An MCAP with one message per (topic, tick, receive time in us), as the recorder logs them."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("raw", "none", b"")
        channels = {t: writer.register_channel(t, "cdr", schema) for t in {t for t, _, _ in received}}
        for topic, tick, at in received:
            writer.add_message(channels[topic], log_time=at * 1000, data=cdr(topic, tick), publish_time=at * 1000)
        writer.finish()


def test_each_tick_is_cut_into_encoder_agent_and_game_by_its_stamp(hops, tmp_path):
    S, F, C = hops.STATE, hops.FRAME, hops.CMD
    session = tmp_path / "session.mcap"
    write_session(session, [
        (S, 0, 0), (F, 0, 100), (C, 0, 1100), (S, 1, 1300),  # tick 0: encoder 100, agent 1000, game 200
        (F, 1, 1500), (C, 1, 2500), (C, 1, 3500),  # tick 1: two commands (the last one counts): agent 2000
        (F, 2, 3900), (S, 2, 3800),  # tick 1's game hop 300; tick 2 has no command (the wait after a miss)
        (S, 3, 10_000), (C, 3, 10_600), (F, 3, 10_200),  # tick 3's frame logged after its command: still tick 3
        (S, 4, 11_000),
    ])
    got = hops.tick_hops(hops.receive_times(session))
    assert got == {"encoder": [100.0, 200.0, 200.0], "agent": [1000.0, 2000.0, 400.0],
                   "game": [200.0, 300.0, 400.0]}
    assert "over 3 ticks" in hops.summary(session)


def test_a_session_with_no_answered_tick_says_so(hops, tmp_path):
    session = tmp_path / "session.mcap"
    write_session(session, [(hops.STATE, 0, 0), (hops.STATE, 1, 50)])
    assert hops.summary(session) == "hops: no tick with a frame and a command"


def test_bytes_that_cannot_hold_a_header_have_no_stamp(hops):
    assert hops.header_stamp_ns(b"\x00\x01\x00") is None
    assert hops.header_stamp_ns(b"\x07\x01" + bytes(12)) is None
    assert hops.header_stamp_ns(cdr(hops.CMD, 5)) == 5 * TICK_NS
