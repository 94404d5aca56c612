"""bench/loop_hops.py: the hops of a LOCKSTEP tick, read from a real MCAP file written by the mcap writer."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def hops():
    spec = importlib.util.spec_from_file_location("loop_hops", ROOT / "bench" / "loop_hops.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_session(path: Path, times_us):
    """An MCAP with one message per (topic, receive time in us), as the recorder logs them."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema("raw", "none", b"")
        channels = {t: writer.register_channel(t, "cdr", schema) for t in {t for t, _ in times_us}}
        for topic, at in times_us:
            writer.add_message(channels[topic], log_time=at * 1000, data=b"\0", publish_time=at * 1000)
        writer.finish()


def test_each_tick_is_cut_into_encoder_agent_and_game_and_a_tick_without_a_command_is_left_out(hops, tmp_path):
    S, F, C = hops.STATE, hops.FRAME, hops.CMD
    session = tmp_path / "session.mcap"
    write_session(session, [
        (S, 0), (F, 100), (C, 1100), (S, 1300),  # tick 0: encoder 100, agent 1000, game 200
        (F, 1500), (C, 2500), (C, 3500),  # tick 1: two commands (the last one counts): agent 2000, game 300
        (S, 3800), (F, 3900),  # tick 2: a frame, no command (the wait after a miss): left out
        (S, 10_000),
    ])
    got = hops.tick_hops(hops.receive_times(session))
    assert got == {"encoder": [100.0, 200.0], "agent": [1000.0, 2000.0], "game": [200.0, 300.0]}
    assert "over 2 ticks" in hops.summary(session)


def test_a_session_with_no_answered_tick_says_so(hops, tmp_path):
    session = tmp_path / "session.mcap"
    write_session(session, [(hops.STATE, 0), (hops.STATE, 50)])
    assert hops.summary(session) == "hops: no tick with a frame and a command"
