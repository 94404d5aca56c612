"""Which rclpy executor spins every node: the environment variable RIG_EXECUTOR, which each node inherits from the
orchestrator (no ROS import here: `rig run` checks it before any process starts).

    events   rclpy.experimental.EventsExecutor (C++; in the PyPI rclpy 7.1.5 / 7.1.6): the default. The same
             callbacks, one at a time on the spin thread, with about a third less CPU per tick than `classic`
    classic  rclpy's SingleThreadedExecutor (Python): rebuilds its wait set from every entity at each wake-up

Measured through the graph, with the same tables either way: `bench/bench_cl_bridge.py graph --executors classic
events` (docs/performance.md, "The executor").
"""
from __future__ import annotations

import os

EXECUTOR_ENV = "RIG_EXECUTOR"
EXECUTORS = ("events", "classic")


def executor_name(environ=os.environ) -> str:
    """RIG_EXECUTOR's value (default `events`); ValueError, in one line, for any other."""
    name = environ.get(EXECUTOR_ENV) or EXECUTORS[0]
    if name not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV} must be one of {', '.join(EXECUTORS)}, got {name!r}")
    return name
