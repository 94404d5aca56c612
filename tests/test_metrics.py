"""Game metrics from hand-made episode tables (expected values worked out by hand)."""
import math

import pytest

from pong_game_node.game import Episode
from recorder.metrics import rally_scores, session_metrics, start_minutes, window_metrics


def ep(i, start_min, hits):
    return Episode(i, 0, 0, start_min * 60.0, start_min * 60.0 + 10, hits)


def test_rally_scores_by_hand():
    s = rally_scores([0, 1, 3, 4])
    assert s["average_rally_length"] == 2.0
    assert s["percent_aces"] == 25.0 and s["percent_long_rallies"] == 50.0
    assert math.isnan(rally_scores([])["average_rally_length"])


def test_windows_use_the_rally_start_in_simulated_time():
    eps = [ep(0, 0.5, 0), ep(1, 4.99, 2), ep(2, 5.0, 3), ep(3, 19.9, 1), ep(4, 20.5, 9)]
    w = window_metrics(eps)
    assert w["0-5"]["rallies"] == 2 and w["0-5"]["average_rally_length"] == 1.0
    assert w["5-20"]["rallies"] == 2 and w["5-20"]["average_rally_length"] == 2.0  # the 20.5 min rally is out
    assert session_metrics(eps)["rallies_after_20_min"] == 1


def test_paper_timing_puts_episodes_0_to_17_of_70_in_the_first_5_minutes():
    eps = [ep(i, 0.0, 1 if i < 18 else 0) for i in range(70)]
    assert start_minutes(eps, "paper")[17] == pytest.approx(17 * 20 / 70)
    w = window_metrics(eps, timing="paper")
    assert w["0-5"]["rallies"] == 18 and w["0-5"]["average_rally_length"] == 1.0
    assert w["5-20"]["rallies"] == 52 and w["5-20"]["percent_aces"] == 100.0


def test_per_minute_mean_differs_from_per_rally_and_is_computed_per_minute():
    # minute 0: rallies with 0 and 0 hits (mean 0); minute 1: one rally with 3 hits (mean 3)
    eps = [ep(0, 0.1, 0), ep(1, 0.5, 0), ep(2, 1.2, 3)]
    per_rally = window_metrics(eps)["0-5"]["average_rally_length"]
    per_minute = window_metrics(eps, aggregation="per-minute-mean")["0-5"]["average_rally_length"]
    assert per_rally == pytest.approx(1.0) and per_minute == pytest.approx(1.5)


def test_bad_options_are_refused():
    with pytest.raises(ValueError):
        window_metrics([], timing="wall")
    with pytest.raises(ValueError):
        window_metrics([], aggregation="median")
