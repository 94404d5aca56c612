"""N idle DDS participants on a domain (one rclpy context and node each, in this one process): they take the
first N participant ids, and so the first N discovery ports, before a session starts.

    python idle_participants.py N [--last-publishes]    (with the rig's loopback environment)

--last-publishes: the last one (the highest participant id) publishes a /clock every 0.2 s, so a session
must have discovered it to name it. Prints "ready N" once every participant exists, then idles until SIGINT /
SIGTERM.
"""
import signal
import sys
import threading

import rclpy
from rclpy.context import Context
from rosgraph_msgs.msg import Clock

from rig_interfaces import contract as c
from rig_interfaces.qos import rig_qos


def main() -> None:
    n = int(sys.argv[1])
    contexts = []
    for i in range(n):
        context = Context()
        rclpy.init(context=context)
        # what matters is the participant (its id, its discovery ports): no parameter services or /rosout, so
        # each brings 2 endpoints to discover instead of ~15, as a bare DDS participant would (with them, the
        # recorder's discovery of the 60th took more than the whole 30-rally session, at times, under load)
        contexts.append((context, rclpy.create_node(f"idle_{i}", context=context, start_parameter_services=False,
                                                    enable_rosout=False)))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    last = contexts[-1][1]
    clock = last.create_publisher(Clock, c.CLOCK_TOPIC, rig_qos()) if "--last-publishes" in sys.argv else None
    print(f"ready {n}", flush=True)
    while not stop.wait(0.2):
        if clock is not None:
            clock.publish(Clock())
    for context, node in contexts:
        node.destroy_node()
        rclpy.shutdown(context=context)


if __name__ == "__main__":
    main()
