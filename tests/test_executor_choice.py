"""RIG_EXECUTOR (rig_interfaces.executor_choice): which rclpy executor spins every node. The default is rclpy's
EventsExecutor; `classic` is rclpy's SingleThreadedExecutor; anything else is refused in one line before a node
starts. That both executors play the same session is tested through the graph below; their speed is a benchmark
(bench/bench_cl_bridge.py graph --executors classic events)."""
import json
import os

import pytest

from helpers import rig, rig_main
from rig_interfaces.executor_choice import EXECUTOR_ENV, executor_name


def test_the_default_is_the_events_executor_and_classic_can_be_chosen():
    assert executor_name({}) == "events" and executor_name({EXECUTOR_ENV: ""}) == "events"
    assert executor_name({EXECUTOR_ENV: "classic"}) == "classic"


def test_an_unknown_executor_is_refused_naming_the_choices():
    with pytest.raises(ValueError, match="RIG_EXECUTOR must be one of events, classic, got 'multi'"):
        executor_name({EXECUTOR_ENV: "multi"})


def test_rig_run_with_an_unknown_executor_fails_in_one_line_before_anything_starts(tmp_path, monkeypatch):
    monkeypatch.setenv(EXECUTOR_ENV, "multi")
    done = rig_main("run", "--episodes", "1", "--no-progress", "--out", tmp_path / "s")
    assert done.returncode != 0 and "Traceback" not in done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "RIG_EXECUTOR must be one of" in lines[0], done.stderr
    assert not (tmp_path / "s").exists()


@pytest.mark.usefixtures("graph_ok")
def test_both_executors_play_the_same_session_through_the_graph_and_say_which(tmp_path):
    tables = {}
    for name in ("events", "classic"):
        out = tmp_path / name
        done = rig("run", "--episodes", "3", "--seed", "5", "--no-progress", "--out", out,
                   env=dict(os.environ, **{EXECUTOR_ENV: name}))
        assert done.returncode == 0 and "COMPLETE" in done.stdout, done.stdout + done.stderr
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["executor"] == name
        tables[name] = ((out / "episodes.csv").read_text(), metrics["metrics"])
    assert tables["events"] == tables["classic"]
