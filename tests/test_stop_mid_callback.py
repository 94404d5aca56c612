"""A stop (SIGINT, SIGTERM) is obeyed between two callbacks, never halfway through one; a callback that never
returns is still stopped; an error raised by the stop's interrupt is a stop, not a crash (rig_interfaces.stopping,
rig_interfaces.runtime.spin_node). Real rclpy nodes in their own processes, under both executors.

Why: a handler that raised KeyboardInterrupt at once cut whatever ran. Inside rclpy's C++ take pybind11 turned it
into `RuntimeError: Unable to convert call argument '0' to Python object` (1 stop in 30 under a message flood);
halfway through the recorder's write of an MCAP record it left a file no reader could finish (1 full run in 3).
And a close() that never returns is ended, with every thread's stack in the log."""
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.usefixtures("graph_ok")
ROOT = Path(__file__).resolve().parents[1]

NODE = """
import os, signal, sys, time
from rclpy.node import Node
from rclpy.task import Future
from rig_interfaces import runtime, stopping
from rig_interfaces.runtime import spin_node
runtime.CLOSE_LIMIT_S = 2.0
stopping.STOP_GRACE_S = 3.0  # "long" takes 0.2 s: a 15x margin for a busy machine

class Stopped(Node):
    def __init__(self):
        super().__init__("stopped_mid_callback")
        self.finished = Future()
        self.create_timer(0.05, self.on_timer)

    def on_timer(self):
        mode = sys.argv[1]
        if mode == "hangs":
            self.finished.set_result(True)
            return
        if mode == "crashed":
            raise RuntimeError("a real defect in a callback")
        os.kill(os.getpid(), signal.SIGTERM if mode == "long" else signal.SIGINT)  # the orchestrator's stop
        if mode == "stopped":  # what pybind11 makes of a KeyboardInterrupt inside a take
            raise RuntimeError("Unable to convert call argument '0' to Python object")
        for step in range(5):  # "long": a callback's work (a record being written), in many bytecodes
            time.sleep(0.05)
            print(f"step {step}", flush=True)
        while mode == "stuck":  # a callback waiting on something that never comes (a stalled device read)
            time.sleep(0.05)
        try:
            while mode == "stuck-knowing":  # the same, in a callback that knows it can be stuck there (the bridge)
                time.sleep(0.05)
        except stopping.StuckCallbackStopped as cut:
            print(f"stopped while waiting ({cut})", flush=True)
            return
        print("callback finished", flush=True)

    def close(self):
        print("closed", flush=True)
        while sys.argv[1] == "hangs":  # a close waiting on something that never comes
            time.sleep(0.5)

raise SystemExit(spin_node(Stopped, []))
"""


def run_node(mode: str, executor: str = "events") -> subprocess.CompletedProcess:
    from rig_interfaces.dds import lease_domain, loopback_env

    with lease_domain() as lease:
        env = dict(loopback_env(lease.domain_id), PYTHONPATH=str(ROOT), RIG_EXECUTOR=executor)
        return subprocess.run([sys.executable, "-c", NODE, mode], capture_output=True, text=True, timeout=120,
                              env=env, cwd=ROOT)


EXECUTORS = pytest.mark.parametrize("executor", ["events", "classic"])


@EXECUTORS
def test_an_error_raised_by_the_stop_inside_a_take_ends_the_node_as_a_stop(executor):
    done = run_node("stopped", executor)
    assert done.returncode == 0, done
    assert "Traceback" not in done.stderr, done.stderr
    assert "stopped inside a callback (RuntimeError" in done.stderr and "closed" in done.stdout, done


@EXECUTORS
def test_the_same_error_without_a_stop_is_still_a_crash(executor):  # the test above can fail: the crash path is intact
    done = run_node("crashed", executor)
    assert done.returncode == 1 and "Traceback" in done.stderr, done
    assert "a real defect in a callback" in done.stderr and "closed" in done.stdout, done


@EXECUTORS
def test_a_stop_never_cuts_a_callback_short(executor):
    done = run_node("long", executor)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done
    # every step of the callback ran after the signal, then the node closed: the stop waited for the callback
    assert done.stdout.split() == [w for k in range(5) for w in ("step", str(k))] + ["callback", "finished",
                                                                                          "closed"], done


@EXECUTORS
def test_a_callback_that_never_returns_is_still_stopped(executor):
    done = run_node("stuck", executor)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done
    assert "closed" in done.stdout and "callback finished" not in done.stdout, done


@EXECUTORS
def test_a_stuck_callback_that_catches_the_cut_says_so_itself_and_the_executor_logs_nothing(executor):
    knowing, plain = run_node("stuck-knowing", executor), run_node("stuck", executor)
    assert knowing.returncode == 0 and "closed" in knowing.stdout, knowing
    assert "stopped while waiting (SIGINT: a callback still running 3 s after the stop)" in knowing.stdout, knowing
    assert "Exception in" not in knowing.stdout + knowing.stderr, knowing
    if executor == "events":  # the C++ executor logs a callback's escaping exception as FATAL, with its stack
        assert "Exception in" in plain.stdout + plain.stderr, plain


def test_a_close_that_hangs_is_ended_with_its_stack_in_the_log():
    done = run_node("hangs")
    assert done.returncode == 1 and "closed" in done.stdout, done
    assert "Timeout" in done.stderr and "in close" in done.stderr, done.stderr
