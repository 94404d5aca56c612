"""CPU scheduling of a REALTIME session's node processes: the loop first, the recorder out of its way.

In REALTIME the game ticks every 60 ms and a command must come back within the tick; on a small machine the
three loop processes (game, encoder, agent) wake from sleep each tick and queue behind whatever else is
runnable, the session's own recorder included (issue 12: p99 5.9 ms with default scheduling, 4.0 ms with the
loop under SCHED_FIFO). So, when the orchestrator asks for it (environment variable RIG_SCHEDULING):

    fifo:<priority>   the process's main thread goes to SCHED_FIFO before rclpy starts; every thread it
                      creates later (the DDS receive and event threads, the timer) inherits the policy
    nice:<n>          the process runs at nice n (the recorder: 19), so it yields the cores to the loop and
                      still makes progress (SCHED_IDLE could starve it for as long as anything else is busy)

Where the process may not use SCHED_FIFO (no CAP_SYS_NICE, RLIMIT_RTPRIO 0, a container that forbids it) it
runs at normal priority and says so in one line; `thread_policies` lets the orchestrator read back what every
thread of a node actually got (from /proc), so metrics.json reports the fact, not the request. The kernel's
real-time throttling (sched_rt_runtime_us, 95 % by default) still leaves the other processes some CPU should a
loop thread ever spin.
"""
from __future__ import annotations

import os
from typing import Dict, List, Optional

ENV = "RIG_SCHEDULING"
LOOP_PRIORITY = 10  # SCHED_FIFO priority of the loop processes: above every normal thread, far below the kernel's
RECORDER_NICE = 19
POLICY_NAMES = {getattr(os, n): n for n in ("SCHED_OTHER", "SCHED_BATCH", "SCHED_IDLE", "SCHED_FIFO", "SCHED_RR")
                if hasattr(os, n)}


class SchedulingError(ValueError):
    """A RIG_SCHEDULING value that is not 'fifo:<1..99>' or 'nice:<0..19>'."""


def parse(text: str):
    """'fifo:10' -> ('fifo', 10); 'nice:19' -> ('nice', 19)."""
    kind, _, value = text.partition(":")
    try:
        n = int(value)
    except ValueError:
        n = None
    if kind == "fifo" and n is not None and 1 <= n <= 99:
        return kind, n
    if kind == "nice" and n is not None and 0 <= n <= 19:
        return kind, n
    raise SchedulingError(f"{ENV} must be 'fifo:<1..99>' or 'nice:<0..19>', got {text!r}")


def apply(text: str) -> str:
    """Put this process under the policy `text` names; returns the one line that says what it got."""
    kind, n = parse(text)
    if kind == "nice":
        try:
            os.setpriority(os.PRIO_PROCESS, 0, n)
        except OSError as exc:
            return f"scheduling: nice {n} refused ({exc.strerror}); running at nice {os.getpriority(os.PRIO_PROCESS, 0)}"
        return f"scheduling: nice {n}"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(n))
    except (OSError, AttributeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        return (f"scheduling: SCHED_FIFO {n} not permitted here ({why}); running under normal scheduling, so "
                f"REALTIME latency shares the cores with every other process")
    # threads that already exist (numpy's BLAS workers, started at import) do not inherit: move them too
    for tid in _thread_ids(os.getpid()):
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(n))
        except OSError:
            pass  # the thread ended meanwhile
    return f"scheduling: SCHED_FIFO priority {n} (threads started from now on inherit it)"


def apply_from_env(environ=os.environ) -> Optional[str]:
    """Apply RIG_SCHEDULING if it is set (the orchestrator sets it per node); the note, or None."""
    text = environ.get(ENV)
    return apply(text) if text else None


def thread_policies(pid: int) -> Optional[Dict[str, int]]:
    """How many threads of process `pid` run under each policy, e.g. {'SCHED_FIFO': 9}; None if the process
    is gone or /proc is not readable."""
    tids = _thread_ids(pid)
    if tids is None:
        return None
    counts: Dict[str, int] = {}
    for tid in tids:
        try:
            name = POLICY_NAMES.get(os.sched_getscheduler(tid), "other")
        except OSError:
            continue  # the thread ended meanwhile
        counts[name] = counts.get(name, 0) + 1
    return counts


def _thread_ids(pid: int) -> Optional[List[int]]:
    try:
        return [int(t) for t in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return None
