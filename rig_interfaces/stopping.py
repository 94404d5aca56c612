"""How a node process obeys a stop (SIGINT, SIGTERM): between two callbacks, never halfway through one.

A Python signal handler runs in the main thread at the next bytecode, wherever that is. A handler that raised
KeyboardInterrupt there (as the rig's first one did) cut whatever was running:
- rclpy's C++ take, building the Python message: pybind11 turned the KeyboardInterrupt into "RuntimeError: Unable
  to convert call argument '0' to Python object" (1 stop in 30 under a message flood), read as a crash;
- the recorder's write of an MCAP record, halfway: close() then wrote a file no reader could finish (1 full test
  run in 3, test_sigkill_of_the_orchestrator...).

So the handler only notes the stop (`stop_received()`); the spin loop looks between two callbacks and ends.
One thing a note cannot stop: a callback that never returns (the bridge waiting on a device whose clock stalled,
a configure that hangs). For that, the first stop arms a timer: if the spin loop has not ended STOP_GRACE_S
later, the main thread is interrupted where it is (`_thread.interrupt_main`, a KeyboardInterrupt there), as before.
No ROS import: the policy is tested alone (tests/test_stop_mid_callback.py runs it in real nodes).
"""
from __future__ import annotations

import _thread
import signal
import threading
from typing import Optional

# a callback of the rig's returns within milliseconds (the slowest, a bridge's frame, well under 100 ms even under
# load); one still running after this long is stuck, and is interrupted. Below the orchestrator's 10 s before
# SIGKILL, with room for close() (rig.orchestrator's stop).
STOP_GRACE_S = 2.0

class StuckCallbackStopped(KeyboardInterrupt):
    """Raised inside a callback still running STOP_GRACE_S after a stop. A callback that knows where it can be
    stuck (the bridge, in a device read) catches it and returns, so the node says so in one line of its own; one
    that does not lets it through, and the executor logs it with its stack."""


_stops: list = []  # the stop signals this process received, in order
_state = {"armed": None, "forced": False, "spinning": False}


def obey_stops_between_callbacks(signals, grace_s: Optional[float] = None) -> None:
    """From now on each of `signals` asks the spin loop to end (stop_received()); one the loop has not obeyed
    after grace_s (default STOP_GRACE_S) interrupts the main thread where it is."""
    grace_s = STOP_GRACE_S if grace_s is None else grace_s

    def on_stop(signum, _frame) -> None:
        if _state["forced"]:  # the timer's interrupt: the grace ran out; cut the stuck callback, once
            _state["forced"] = False
            if _state["spinning"]:
                raise StuckCallbackStopped(f"{signal.Signals(_stops[0]).name}: a callback still running "
                                           f"{grace_s:g} s after the stop")
            return
        _stops.append(signum)
        if _state["armed"] is None:
            timer = threading.Timer(grace_s, _interrupt_stuck_main)
            timer.daemon = True
            _state["armed"] = timer
            timer.start()

    _state["spinning"] = True
    for sig in signals:
        signal.signal(sig, on_stop)


def _interrupt_stuck_main() -> None:
    if _state["spinning"]:
        _state["forced"] = True
        _thread.interrupt_main(signal.SIGINT)  # runs on_stop in the main thread, which raises there


def stop_received() -> bool:
    """Whether a stop signal reached this process (so the loop ends, and an error raised from then on is part of
    the stop)."""
    return bool(_stops)


def done_spinning(signals) -> None:
    """The spin loop has ended: the grace timer off, and further signals ignored, so that none cuts close() short
    (SIGKILL still can)."""
    _state["spinning"] = False
    timer = _state["armed"]
    if timer is not None:
        timer.cancel()
    for sig in signals:
        signal.signal(sig, signal.SIG_IGN)
