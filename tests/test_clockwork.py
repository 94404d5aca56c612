"""The game node's clockwork, without DDS: when the game steps, what counts as timeout / late / stale, latency."""
import math

import pytest

from pong_game_node.clockwork import Clockwork, LatencyStats, Mode
from pong_game_node.game import Action, Phase, PongGame, SessionLength


class FakeClock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def make(mode, episodes=2, miss_wait_s=0.3, tick_s=0.1):
    game = PongGame(tick_s=tick_s, miss_wait_s=miss_wait_s)
    game.reset(seed=3)
    published = []
    clock = FakeClock()
    cw = Clockwork(game, SessionLength(episodes=episodes), mode, lambda s, lat: published.append((s, lat)), clock)
    return cw, published, clock


def test_nothing_is_published_or_played_before_start():
    cw, published, _ = make(Mode.LOCKSTEP)
    assert not cw.on_command(0, Action.UP) and published == []
    cw.on_timer()
    assert published == [] and cw.counts == {"timeouts": 0, "late": 0, "stale": 1}


def test_lockstep_steps_on_each_answer_and_measures_its_latency():
    cw, published, clock = make(Mode.LOCKSTEP)
    cw.start()
    assert [s.tick for s, _ in published] == [0] and math.isnan(published[0][1])
    clock.t += 0.004
    assert cw.on_command(0, Action.UP)
    assert [s.tick for s, _ in published] == [0, 1] and published[1][1] == pytest.approx(4.0)
    assert published[1][0].paddle_y > published[0][0].paddle_y  # UP was played
    assert cw.latency.samples == [pytest.approx(4.0)]


def test_answers_to_other_ticks_second_answers_and_wait_ticks_are_stale():
    cw, published, _ = make(Mode.REALTIME)
    cw.start()
    assert not cw.on_command(5, Action.UP)  # a tick never asked for
    assert not cw.on_command(0, Action.UP)  # the real answer: held for the timer in REALTIME
    assert not cw.on_command(0, Action.DOWN)  # a second answer to the same tick
    assert cw.counts["stale"] == 2
    cw.on_timer()
    assert [s.tick for s, _ in published] == [0, 1] and published[1][0].paddle_v == 10.0  # UP, not DOWN
    assert not cw.on_command(0, Action.UP)  # too late: tick 0 is played
    assert cw.counts["stale"] == 3 and cw.counts["late"] == 0


def test_a_missing_answer_is_a_timeout_in_lockstep_and_late_in_realtime():
    for mode, key in ((Mode.LOCKSTEP, "timeouts"), (Mode.REALTIME, "late")):
        cw, published, _ = make(mode)
        cw.start()
        cw.on_timer()
        assert cw.counts[key] == 1 and published[-1][0].paddle_v == 0.0  # the paddle stayed
        assert math.isnan(published[-1][1])


def play_to_first_miss(cw):
    while not cw.game.episodes and not cw.over:
        cw.on_command(cw.game.state.tick, Action.STAY)


def test_lockstep_plays_the_post_miss_wait_at_once_and_realtime_one_tick_per_timer():
    cw, published, _ = make(Mode.LOCKSTEP, miss_wait_s=0.3, tick_s=0.1)  # 3 wait ticks
    cw.start()
    play_to_first_miss(cw)
    assert cw.game.state.phase == Phase.RALLY  # the serve came right after the wait, in the same call
    assert cw.game.state.tick == cw.game.episodes[0].end_tick + 3
    waits = [s for s, _ in published if s.phase == Phase.WAIT]
    assert len(waits) == 3 and cw.counts["timeouts"] == 0

    cw, published, _ = make(Mode.REALTIME, miss_wait_s=0.3, tick_s=0.1)
    cw.start()
    while cw.game.state.phase == Phase.RALLY:
        cw.on_command(cw.game.state.tick, Action.STAY)
        cw.on_timer()
    n = len(published)
    cw.on_timer()
    assert len(published) == n + 1 and cw.counts["late"] == 0  # a WAIT tick asks for nothing, so is never late


def test_the_session_ends_on_its_length_and_nothing_plays_after():
    cw, published, _ = make(Mode.LOCKSTEP, episodes=1)
    cw.start()
    play_to_first_miss(cw)
    assert cw.over and len(cw.game.episodes) == 1
    n = len(published)
    cw.on_timer()
    assert not cw.on_command(cw.game.state.tick, Action.UP)
    assert len(published) == n
    stats = cw.statistics()
    assert stats["capped"] == 0.0 and stats["timeouts"] == 0 and stats["latency_median_ms"] == 0.0


def test_latency_statistics_by_hand():
    stats = LatencyStats()
    for v in (5.0, 1.0, math.nan, 3.0, 2.0, 4.0):
        stats.add(v)
    s = stats.summary()
    assert s == {"latency_median_ms": 3.0, "latency_p99_ms": 5.0, "latency_max_ms": 5.0}
    many = LatencyStats()
    for v in range(1, 201):
        many.add(float(v))
    assert many.summary()["latency_p99_ms"] == 199.0  # nearest rank: index int(0.99 * 200) = 198
    assert math.isnan(LatencyStats().summary()["latency_p99_ms"])
