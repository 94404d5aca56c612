"""cl_bridge.sim_waits: cl-sdk's simulator poll loops yield by sleeping, not by spinning (pure: no cl-sdk needed)."""
import sys
import threading
import time
import types

import pytest

from cl_bridge import sim_waits
from cl_bridge.sim_waits import PoliteTime, install, install_simulator_waits


class FakeClock:
    def __init__(self):
        self.now = 0.0
        self.slept = []

    def sleep(self, seconds):
        self.slept.append(seconds)
        self.now += seconds

    def __call__(self):
        return self.now


def polite(clock):
    return PoliteTime(start_s=20e-6, max_s=200e-6, reset_after_s=1e-3, sleep=clock.sleep, clock=clock,
                      timer_slack_ns=None)  # the test process's threads keep their slack


def test_a_poll_loops_yield_sleeps_for_real_growing_to_a_cap():
    clock = FakeClock()
    t = polite(clock)
    for _ in range(6):
        t.sleep(0)
    assert clock.slept == pytest.approx([20e-6, 40e-6, 80e-6, 160e-6, 200e-6, 200e-6])
    assert t.yields == 6


def test_a_new_wait_starts_short_again():
    clock = FakeClock()
    t = polite(clock)
    for _ in range(4):
        t.sleep(0)
    clock.now += 0.01  # the waiting ended: the process did other work for 10 ms
    t.sleep(0)
    assert clock.slept[-1] == pytest.approx(20e-6)


def test_other_sleeps_and_everything_else_are_the_real_time_modules():
    clock = FakeClock()
    t = polite(clock)
    t.sleep(0.01)
    assert clock.slept == [0.01] and t.yields == 0  # a real sleep is not a yield: passed through as asked
    assert t.perf_counter is time.perf_counter and t.monotonic is time.monotonic


def test_install_replaces_only_the_time_module_once():
    module = types.ModuleType("fake_sdk_module")
    module.time = time
    assert install(module) and isinstance(module.time, PoliteTime)
    first = module.time
    assert install(module) and module.time is first  # twice: still the one
    other = types.ModuleType("other")
    other.time = object()  # not the module this was written for
    assert not install(other) and not isinstance(other.time, PoliteTime)
    assert not install(types.ModuleType("no_time"))


def test_the_spin_can_be_kept_for_a_comparison(monkeypatch):
    monkeypatch.setenv(sim_waits.WAITS_ENV, "spin")
    assert install_simulator_waits(("json",)) == 0
    monkeypatch.delenv(sim_waits.WAITS_ENV)
    assert install_simulator_waits(("no_such_module_here",)) == 0  # absent (no cl-sdk): nothing to do


def test_each_waiting_thread_sets_its_timer_slack_once():
    clock, calls = FakeClock(), []
    t = PoliteTime(sleep=clock.sleep, clock=clock, timer_slack_ns=1_000,
                   set_slack=lambda ns: calls.append((threading.get_ident(), ns)))
    for _ in range(3):
        t.sleep(0)
    t.sleep(0.5)  # a real sleep: not a poll loop's yield
    worker = threading.Thread(target=lambda: [t.sleep(0) for _ in range(2)])
    worker.start()
    worker.join()
    assert [ns for _, ns in calls] == [1_000, 1_000] and calls[0][0] != calls[1][0]
    quiet = PoliteTime(sleep=clock.sleep, clock=clock, timer_slack_ns=None, set_slack=calls.append)
    quiet.sleep(0)
    assert len(calls) == 2  # None: the thread's slack is left as it is


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="timer slack is Linux's")
def test_the_timer_slack_is_set_for_the_waiting_thread_only():
    import ctypes

    prctl = ctypes.CDLL(None, use_errno=True).prctl
    get_slack, set_slack = (lambda: prctl(30, 0, 0, 0, 0)), (lambda ns: prctl(29, ns, 0, 0, 0))  # PR_GET/SET_
    before = get_slack()
    seen = {}

    def wait():
        set_slack(50_000)  # the kernel's default, whatever this thread inherited
        PoliteTime(sleep=lambda s: None).sleep(0)
        seen["waiter"] = get_slack()

    thread = threading.Thread(target=wait)
    thread.start()
    thread.join()
    assert seen["waiter"] == sim_waits.TIMER_SLACK_NS
    assert get_slack() == before  # the thread that started it keeps its own
