"""REALTIME scheduling of the node processes (rig_interfaces.scheduling, rig.orchestrator.scheduling_requests).

The policies are applied in child processes (a policy cannot be undone by an unprivileged process, and the test
process must keep its own)."""
import os
import subprocess
import sys
import textwrap

import pytest

from rig.orchestrator import scheduling_requests
from rig_interfaces import scheduling
from rig_interfaces.contract import NodeRole

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def child(code: str, env_value: str) -> str:
    env = dict(os.environ, PYTHONPATH=ROOT, **{scheduling.ENV: env_value})
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, check=True, capture_output=True,
                          text=True, timeout=60).stdout


def test_the_requests_put_the_loop_first_and_the_recorder_last_only_in_realtime():
    rt = scheduling_requests("realtime", "realtime")
    assert rt == {NodeRole.GAME.value: "fifo:10", NodeRole.ENCODER.value: "fifo:10", NodeRole.AGENT.value: "fifo:10",
                  NodeRole.RECORDER.value: "nice:19"}
    for value in rt.values():
        scheduling.parse(value)  # every request is one the nodes accept
    assert scheduling_requests("realtime", "normal") == {}
    assert scheduling_requests("lockstep", "realtime") == {}  # a flat-out loop must not run SCHED_FIFO
    with pytest.raises(ValueError, match="scheduling must be one of"):
        scheduling_requests("realtime", "fast")


@pytest.mark.parametrize("bad", ["fifo", "fifo:0", "fifo:100", "nice:-1", "nice:20", "rr:5", "fifo:x", ""])
def test_a_bad_request_is_a_clear_error(bad):
    with pytest.raises(scheduling.SchedulingError, match="RIG_SCHEDULING must be"):
        scheduling.parse(bad)


def test_nice_is_applied_and_read_back():
    out = child("""
        import os
        from rig_interfaces import scheduling
        print(scheduling.apply_from_env())
        print(os.getpriority(os.PRIO_PROCESS, 0))
        """, "nice:19")
    note, nice = out.strip().splitlines()
    assert note == "scheduling: nice 19" and nice == "19"


def test_fifo_reaches_threads_started_before_and_after_or_says_it_is_not_permitted():
    """Threads that exist before the call (numpy's BLAS workers start at import) and threads started after it
    (DDS) both end up under SCHED_FIFO; where the system refuses, one line says so and nothing changed."""
    out = child("""
        import os, threading
        from rig_interfaces import scheduling
        stop = threading.Event()
        before = threading.Thread(target=stop.wait); before.start()
        note = scheduling.apply_from_env()
        after = threading.Thread(target=stop.wait); after.start()
        print(note)
        print(scheduling.thread_policies(os.getpid()))
        stop.set(); before.join(); after.join()
        """, "fifo:5")
    note, policies = out.strip().splitlines()
    if "not permitted" in note:
        assert "SCHED_FIFO" not in policies and "normal scheduling" in note
    else:
        assert note.startswith("scheduling: SCHED_FIFO priority 5")
        assert policies == "{'SCHED_FIFO': 3}"


def test_a_refused_fifo_request_leaves_a_one_line_note(monkeypatch):
    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    note = scheduling.apply("fifo:10")
    assert note.count("\n") == 0
    assert "not permitted here (Operation not permitted)" in note and "normal scheduling" in note


def test_thread_policies_of_a_process_that_is_gone_is_none():
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    assert scheduling.thread_policies(p.pid) is None
    assert set(scheduling.thread_policies(os.getpid())) == {"SCHED_OTHER"}  # this test process: untouched
