"""cl-sdk's simulator waits by spinning; on a small machine the spin takes the CPU the rest of the graph needs.

In accelerated time (LOCKSTEP) cl-sdk 1.0's simulator hands each read window between two processes through
shared memory, and both sides wait for the other by polling it: the data producer, whenever it has produced
everything asked for (`cl/_sim/_data_producer.py`, the loop around `requested_timestamp`), and the reader, while
the producer makes the window (`SharedDataBuffer.wait_for_timestamp`). Each poll loop calls `time.sleep(0)`
every 64 polls, which on Linux returns at once: the loop is a busy wait. The producer polls like this for the
whole time between two reads, i.e. for most of every LOCKSTEP tick while the game, the encoder and the recorder
work, and cl-sdk runs it at nice -5, above every node of the graph. Measured on 2 shared cores (docs/cl_bridge.md,
"Speed through the graph"): the producer took ~4 ms of CPU per tick, most of it waiting.

`install(module)` gives a cl-sdk module a `time` whose `sleep(0)` really sleeps, starting short and growing
while the same wait goes on (SPIN_START_S doubling to SPIN_MAX_S; a pause of more than RESET_AFTER_S between two
such calls starts a new wait). Every other call goes to the real `time`. What is waited for, and every value the
simulator produces, is unchanged: only how the waiting process gives up its CPU. A reply is at most SPIN_MAX_S
later than with the spin, which is far below a tick's budget.

Linux lets a sleep end up to the thread's timer slack late, 50 us by default, so that wake-ups can be merged:
measured here, a 20 us or a 200 us sleep ended 82-84 us late by the median; with a slack of 1 us, 27-29 us late.
Two such waits lie on every LOCKSTEP tick's serial path (the producer noticing the read request, the reader
noticing the window), so the first polite sleep of each thread sets that thread's slack to TIMER_SLACK_NS
(prctl PR_SET_TIMERSLACK; only the waiting threads and threads they start later, only with the simulator;
where prctl is missing nothing changes).

Simulator only, and only the two modules named here (cl_bridge.device installs it in the bridge's process when it
opens the simulator; cl_bridge.culture_source in the producer, which imports it). The pin of cl-sdk (< 1.1)
covers these internals; `install` checks that the module has the `time` it replaces and otherwise does nothing.
"""
from __future__ import annotations

import math
import os
import threading
import time as _time
import types
from typing import Iterable, Optional

__all__ = ["PoliteTime", "install", "install_simulator_waits", "set_timer_slack", "SIMULATOR_WAIT_MODULES",
           "WAITS_ENV"]

# `RIG_CL_SIM_WAITS=spin` leaves cl-sdk's busy waits as they are (bench/bench_cl_bridge.py graph compares both)
WAITS_ENV = "RIG_CL_SIM_WAITS"

SPIN_START_S = 20e-6  # the first real sleep of a wait: about one scheduler wake-up
SPIN_MAX_S = 200e-6  # the longest: a reply is at most this late (a LOCKSTEP tick is milliseconds)
RESET_AFTER_S = 1e-3  # sleep(0) calls further apart than this belong to different waits
TIMER_SLACK_NS = 1_000  # a waiting thread's timer slack: how late the kernel may end its sleeps (default 50 us)
_PR_SET_TIMERSLACK = 29  # linux/prctl.h


def set_timer_slack(ns: int) -> bool:
    """The calling thread's timer slack, in ns (Linux prctl); -> whether it was set."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_TIMERSLACK, int(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):  # no libc prctl (not Linux)
        return False

# the cl-sdk 1.0 modules whose wait loops spin on time.sleep(0): the reader's and the producer's
SIMULATOR_WAIT_MODULES = ("cl._sim._data_buffer", "cl._sim._data_producer")


class PoliteTime(types.ModuleType):
    """The `time` module, except that sleep(0) (a poll loop's yield) sleeps for real, with a growing backoff.
    `sleep` and `clock` are the real ones unless a test gives its own."""

    def __init__(self, start_s: float = SPIN_START_S, max_s: float = SPIN_MAX_S,
                 reset_after_s: float = RESET_AFTER_S, sleep=_time.sleep, clock=_time.perf_counter,
                 timer_slack_ns: Optional[int] = TIMER_SLACK_NS, set_slack=set_timer_slack) -> None:
        super().__init__("time")
        self.start_s, self.max_s, self.reset_after_s = start_s, max_s, reset_after_s
        self._sleep, self._clock = sleep, clock
        self.timer_slack_ns, self._set_slack = timer_slack_ns, set_slack
        self._thread = threading.local()  # per thread: the slack is a thread's, not the process's
        self._next_s = start_s
        self._last = -math.inf
        self.yields = 0  # sleep(0) calls turned into real sleeps

    def __getattr__(self, name: str):
        return getattr(_time, name)

    def sleep(self, seconds: float) -> None:
        if seconds != 0:
            return self._sleep(seconds)
        if self.timer_slack_ns is not None and not getattr(self._thread, "slack_set", False):
            self._thread.slack_set = True
            self._set_slack(self.timer_slack_ns)
        if self._clock() - self._last > self.reset_after_s:
            self._next_s = self.start_s  # a new wait: start short again
        self.yields += 1
        self._sleep(self._next_s)
        self._next_s = min(self.max_s, self._next_s * 2)
        self._last = self._clock()


def install(module) -> bool:
    """Replace `module.time` (the time module) by a PoliteTime; -> whether it did (once per module)."""
    current = getattr(module, "time", None)
    if isinstance(current, PoliteTime):
        return True
    if current is not _time:
        return False  # not the module this was written for: leave it as it is
    module.time = PoliteTime()
    return True


def install_simulator_waits(names: Iterable[str] = SIMULATOR_WAIT_MODULES) -> int:
    """Install in each of cl-sdk's simulator modules that imports; -> how many now wait politely (0 when
    RIG_CL_SIM_WAITS=spin asks for the SDK's own spin)."""
    import importlib

    if os.environ.get(WAITS_ENV, "polite") == "spin":
        return 0
    done = 0
    for name in names:
        try:
            module = importlib.import_module(name)
        except ImportError:
            continue
        done += install(module)
    return done


# cl-sdk 1.0's neurons object runs a heartbeat thread that also publishes queued stims to the producer. While a
# queued stim is due within 2 ms of the device's time it wakes every 100 us (neurons.py, _stim_publish_wait_interval).
# In accelerated time the device's time stands still between two reads, at the start of the window the next
# tick stimulates, so between ticks that thread woke ~10,000 times a second in the bridge's process for nothing:
# in accelerated time read() itself publishes every stim up to the window's end before the producer makes it.
# While an accelerated device is open its active interval is the heartbeat's own 10 ms.
_PUBLISH_INTERVAL = "_STIM_PUBLISH_ACTIVE_INTERVAL_S"
_HEARTBEAT_INTERVAL = "_HEARTBEAT_INTERVAL_S"


def quiet_stim_publisher():
    """Accelerated time only: the heartbeat thread's stim polling at its heartbeat interval. -> a function that
    puts it back (ClDevice.close calls it), or None if cl-sdk does not have these names (nothing changed)."""
    if os.environ.get(WAITS_ENV, "polite") == "spin":
        return None
    try:
        import cl.neurons as neurons
    except ImportError:
        return None
    before, heartbeat = getattr(neurons, _PUBLISH_INTERVAL, None), getattr(neurons, _HEARTBEAT_INTERVAL, None)
    if not isinstance(before, float) or not isinstance(heartbeat, float):
        return None
    setattr(neurons, _PUBLISH_INTERVAL, heartbeat)

    def restore() -> None:
        setattr(neurons, _PUBLISH_INTERVAL, before)
    return restore
