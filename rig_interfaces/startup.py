"""A node process stopped while it is still starting ends quietly.

Between `python -m <node>` and `spin_node` a node imports rclpy, numpy and scipy: up to seconds on a busy machine.
A session that ends in that time (a bridge that refuses to configure, Ctrl-C) sends the node SIGINT, and Python's
default handler would raise KeyboardInterrupt inside some import and print its traceback into the node's log,
where it reads as a crash. Each node's module imports this module first; when that node module is the process's
main module (`python -m <node>`), importing it installs a handler that exits with the signal's status instead.
Imported anywhere else (a test, the orchestrator) it changes nothing. `spin_node` replaces the handler with the
node's own (rig_interfaces.stopping) before the node exists.
"""
from __future__ import annotations

import signal
import sys


def _exit_with_signal_status(signum, _frame) -> None:
    sys.exit(128 + signum)  # SystemExit: no traceback; the shell's convention for "ended by signal N"


def exit_quietly_until_spinning() -> None:
    signal.signal(signal.SIGINT, _exit_with_signal_status)


def started_as_node_process() -> bool:
    """Whether the process's main module is a node's module (`python -m <package>.node`)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    return spec is not None and spec.name.endswith(".node")


if started_as_node_process():
    exit_quietly_until_spinning()
