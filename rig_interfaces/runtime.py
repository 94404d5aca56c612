"""What every node process does around its Node: its session configuration and status pipe, init, spin until
done or Ctrl-C, shut down cleanly."""
from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
from typing import Callable

from rig_interfaces import contract as c
from rig_interfaces import scheduling
from rig_interfaces.config import SessionConfig, from_parameters, parameter_defaults
from rig_interfaces.executor_choice import executor_name
from rig_interfaces.status import HEARTBEAT_S, Status, StatusPipe, die_with_parent
from rig_interfaces.stopping import done_spinning, obey_stops_between_callbacks, stop_received


def declare_session_config(node) -> SessionConfig:
    """Declare every session parameter on the node, typed by its default (rig_interfaces.config), and rebuild
    the configuration from the values the node was started with."""
    agent = node.declare_parameter("agent", "random").value
    values = {"agent": agent}
    for name, default in parameter_defaults(agent).items():
        if name != "agent":
            values[name] = node.declare_parameter(name, default).value
    return from_parameters(values)


def status_pipe(node, cfg: SessionConfig) -> StatusPipe:
    """The node's pipe to the orchestrator (parameter status_fd); tells it at once that the node is ready and
    which configuration it runs."""
    pipe = StatusPipe(node.declare_parameter("status_fd", -1).value, node.get_name())
    pipe.send(Status.READY, config=cfg.digest())
    return pipe


def session_trust(node):
    """The node's signer and verifier, from the session key the orchestrator handed it on an inherited fd
    (parameter key_fd, -1 = none: a node started by hand signs nothing and accepts everything). The fd is read
    once and closed (rig_interfaces.trust)."""
    from rig_interfaces.trust import SessionTrust, read_key_fd

    fd = node.declare_parameter("key_fd", -1).value
    return SessionTrust(read_key_fd(fd) if fd >= 0 else None)


def raw_checker(node, trust, counter: dict):
    """For a raw subscriber: (topic, serialized message) -> whether it is authentic (trust.check_raw; /clock is
    unsigned, and without a key everything is); if not, counted as `<why>:<topic>` in counter and logged."""
    from rclpy.serialization import deserialize_message

    types = {topic: c.import_type(topic) for topic in c.TOPIC_TYPES}

    def is_authentic(topic: str, data: bytes) -> bool:
        if topic == c.CLOCK_TOPIC or not trust.enabled:
            return True
        verdict = trust.check_raw(topic, data, lambda d: deserialize_message(d, types[topic]))
        if verdict != "authentic":
            counted_warning(node, counter, f"{verdict}:{topic}", f"kept a {verdict} message on {topic} apart")
        return verdict == "authentic"
    return is_authentic


def authentic(node, trust, counter: dict, topic: str, msg) -> bool:
    """Whether msg on topic comes from the session (trust.check); if not, counted as `<why>:<topic>` (unsigned,
    forged, replayed) in the node's bad input, which makes the session CONTAMINATED, and logged."""
    verdict = trust.check(topic, msg)
    if verdict == "authentic":
        return True
    counted_warning(node, counter, f"{verdict}:{topic}", f"refused a {verdict} message on {topic}")
    return False


def spin_node(make_node: Callable[[], "object"], args=None) -> int:
    """Create the node, spin until its `finished` future completes (or SIGINT / SIGTERM), call its `close()`."""
    import rclpy

    die_with_parent()
    try:
        executor_kind = executor_name()
    except ValueError as exc:  # one line, before anything starts
        print(exc, file=sys.stderr)
        return 2
    # before rclpy starts any thread, so every thread of the node inherits the policy (rig_interfaces.scheduling)
    note = scheduling.apply_from_env()
    if note:
        print(note, flush=True)
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    # rclpy's own handlers would shut the context down at the signal, before close() runs, and every line
    # close() logs would then fail to reach /rosout ("publisher's context is invalid" at the end of each log)
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    node = executor = None
    code = 0
    try:
        obey_stops_between_callbacks(STOP_SIGNALS)  # a stop ends the loop between two callbacks (stopping)
        node = make_node()
        executor = make_executor(executor_kind)
        executor.add_node(node)
        beat, window = Heartbeat(node), AckWindow(node)
        # spin_once in a loop, not spin_until_future_complete: in rclpy 7.1 the latter adds a done-callback
        # to the future on every callback it runs, so a node's memory grew with every message it handled
        # (~150 B each: the recorder gained ~110 MB over 120 simulated minutes; bench/bench_recorder_memory.py)
        while rclpy.ok() and not node.finished.done() and not stop_received():
            executor.spin_once(timeout_sec=0.1)
            if stop_received():
                break
            beat.maybe_send()
            window.maybe_wait()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if not rclpy.ok():
            pass  # a callback cut off by SIGINT / SIGTERM mid-publish: the shutdown the signal asked for
        elif stop_received():
            # the stop's interrupt of a stuck callback landed inside rclpy's C++ take: pybind11 turns the
            # KeyboardInterrupt into "Unable to convert call argument '0'" (rig_interfaces.stopping). The stop
            # was asked for, so it is one, said in one line.
            print(f"stopped inside a callback ({type(exc).__name__}: {str(exc)[:80]})", file=sys.stderr)
        else:  # a real crash is reported with its cause, and the node still closes
            print(f"{type(exc).__name__}: {exc}", file=sys.stderr)
            code = 1
            raise
    finally:
        done_spinning(STOP_SIGNALS)  # a second signal must not cut close() short; SIGKILL still can
        # ... and nothing may keep it from ending: a close that hangs (seen once: a recorder whose orchestrator
        # was SIGKILLed stayed asleep in a futex for 14 min) prints every thread's stack and exits 1
        faulthandler.dump_traceback_later(CLOSE_LIMIT_S, exit=True)
        if node is not None:
            node.close()
            node.destroy_node()
            code = code or getattr(node, "exit_code", 0)  # a node that stopped itself on an error says so
        if executor is not None:  # its guard conditions destroyed now: left to its __del__, after the context
            executor.shutdown(timeout_sec=0)  # is gone, rclpy prints "Exception ignored ... InvalidHandle"
        if rclpy.ok():
            rclpy.shutdown()
        faulthandler.cancel_dump_traceback_later()
    return code


CLOSE_LIMIT_S = 120.0  # a node's close(): the recorder's MCAP summary and the bridge's neural record take seconds


def make_executor(name: str):
    """The executor `name` (one of EXECUTORS) names."""
    if name == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor()


# what stops a node: Ctrl-C, the orchestrator's stop, and the parent-death signal (rig_interfaces.status)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Heartbeat:
    """The node's work counter (its `work_done`: ticks played, frames sent, commands sent, messages written) to
    the orchestrator every HEARTBEAT_S, from the spin loop between two callbacks: a node that is stopped, or stuck
    inside a callback, sends none; one that is merely slow still counts up (rig.liveness)."""

    def __init__(self, node, period_s: float = HEARTBEAT_S) -> None:
        self.node, self.period_s = node, period_s
        self.pipe = getattr(node, "status", None)
        self._next = time.monotonic()

    def maybe_send(self) -> None:
        if self.pipe is None or not hasattr(self.node, "work_done"):
            return
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self.period_s
            self.pipe.send(Status.HEARTBEAT, count=int(self.node.work_done))


# A reliable writer keeps the contract's history depth (1000) of samples for its slowest reader and then drops the
# oldest: a reader starved for a moment (a recorder on a loaded machine) would lose samples for good, and the
# session's log (or, for a loop node, its table) would differ from the same session on an idle machine. So a node
# lets no rig writer run more than ACK_WINDOW units of work ahead of its readers: every ACK_WINDOW it waits until
# every sample is acknowledged, up to ACK_WAIT_S per writer (a reader that never acknowledges, e.g. a stopped
# recorder, slows the session but cannot stall it; the liveness watch names it).
ACK_WINDOW = 256  # units of the node's work_done (ticks, frames, commands); + the 162-tick post-miss burst < 1000
ACK_WAIT_S = 10.0


class AckWindow:
    """Between two callbacks: once the node's `work_done` moved ACK_WINDOW since the last wait, wait until every
    rig-topic writer of the node has all its samples acknowledged (returns at once when they have)."""

    def __init__(self, node, window: int = ACK_WINDOW, wait_s: float = ACK_WAIT_S) -> None:
        self.node, self.window, self.wait_s = node, window, wait_s
        self._acked_at = 0
        self.unacked = 0  # waits that ran out: samples may have been dropped for a reader

    def maybe_wait(self) -> None:
        done = getattr(self.node, "work_done", None)
        if done is None or done - self._acked_at < self.window:
            return
        from rclpy.duration import Duration

        from rig_interfaces.contract import TOPIC_TYPES

        self._acked_at = done
        for pub in self.node.publishers:
            if pub.topic_name in TOPIC_TYPES and not pub.wait_for_all_acked(Duration(seconds=self.wait_s)):
                self.unacked += 1
                self.node.get_logger().warning(f"{pub.topic_name}: a reader has not acknowledged within "
                                               f"{self.wait_s:g} s; it may miss samples ({self.unacked} so far)")


def counted_warning(node, counter: dict, key: str, text: str, every: int = 100) -> None:
    """Count a bad input and log it (the first time, then every `every`-th), never raise."""
    counter[key] = counter.get(key, 0) + 1
    n = counter[key]
    if n == 1 or n % every == 0:
        node.get_logger().warning(f"{text} ({key}: {n} so far)")


def drain(publishers, timeout_s: float = 1.0) -> None:
    """Give the last samples time to be acknowledged (a no-op once Ctrl-C has shut the context down)."""
    from rclpy.duration import Duration

    for pub in publishers:
        try:
            pub.wait_for_all_acked(Duration(seconds=timeout_s))
        except Exception:  # context already invalid after SIGINT: nothing more can be delivered anyway
            return
