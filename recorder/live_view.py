"""live_view: every rig topic of the running session, served on 127.0.0.1 through Foxglove's WebSocket protocol
(foxglove-sdk, the optional extra `foxglove`), for Foxglove (app or web) to draw while the session plays.

A bystander, never a participant (docs/live_view.md):
- view-only: the server advertises no capability, so a client can neither publish, call a service nor read or
  set a parameter (the SDK answers such a request with an error status); the node itself has no publisher on a
  rig topic, no parameter service and no key;
- best-effort readers: a reliable writer never waits for this node's acknowledgements (rig_interfaces.runtime's
  ack window counts only reliable readers), so a slow viewer cannot slow or starve the session's own nodes;
- at most MAX_RATE_HZ messages per topic (recorder.throttle): a LOCKSTEP session runs hundreds of ticks per wall
  second; the newest message of a burst is always sent;
- subscribed only once the session's own nodes have all published (SIGUSR1 from the orchestrator, JOIN_SIGNAL):
  the game's start condition and the nodes' hold of their first messages count subscribers ("the agent's and
  the recorder's"), and a viewer joining before would be counted in place of one of them; until then the server
  is up, its channels advertised, and nothing flows. Started by hand (no orchestrator: status_fd -1), it
  subscribes at once;
- at nice 19 (the orchestrator's RIG_SCHEDULING), outside the session's liveness watch: if it dies, the session
  plays on.

Each channel carries the raw CDR bytes with the topic's ros2msg schema, as in the session's MCAP.
"""
from __future__ import annotations

import signal
import time

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from recorder.schemas import ros2msg_schema, ros_type_name
from recorder.throttle import MAX_RATE_HZ, TopicThrottle
from rig_interfaces import contract as c
from rig_interfaces.runtime import spin_node
from rig_interfaces.services import NODE_OPTIONS
from rig_interfaces.status import Status, StatusPipe

NODE_NAME = "live_view"
HOST = "127.0.0.1"  # loopback only, never another interface
DEFAULT_PORT = 8765  # Foxglove's default WebSocket port
SERVER_NAME = "dishbrain-rig"
JOIN_SIGNAL = signal.SIGUSR1  # from the orchestrator: the session's nodes have all published; subscribe now


def viewer_qos() -> QoSProfile:
    """Best effort, the newest few samples: the view may lose a sample; the session never waits for it."""
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


def channel_schema(topic: str):
    """The topic's Foxglove schema: its ros2msg text as the MCAP holds it (recorder.schemas)."""
    import foxglove

    type_name = ros_type_name(c.TOPIC_TYPES[topic][0])
    return foxglove.Schema(name=type_name, encoding="ros2msg", data=ros2msg_schema(type_name).encode())


class LiveViewNode(Node):
    def __init__(self) -> None:
        import foxglove
        from rclpy.task import Future

        super().__init__(NODE_NAME, **NODE_OPTIONS)
        port = self.declare_parameter("port", DEFAULT_PORT).value
        rate = self.declare_parameter("max_rate_hz", MAX_RATE_HZ).value
        status_fd = self.declare_parameter("status_fd", -1).value
        self.throttle = TopicThrottle(rate)
        # one clock for the throttle and the log times it sends: the wall time at start, advanced by the monotonic
        # clock, so the spacing a viewer sees is the throttle's own (a separate time.time_ns() read after the
        # throttle's decision let a preemption in between shrink a gap below the period, under load)
        self._wall0_ns, self._mono0_ns = time.time_ns(), time.monotonic_ns()
        self.finished = Future()  # never set: the orchestrator stops the view with SIGINT
        self.server = foxglove.start_server(name=SERVER_NAME, host=HOST, port=port, capabilities=[])
        self.channels = {topic: foxglove.Channel(topic, message_encoding="cdr", schema=channel_schema(topic))
                         for topic in c.TOPIC_TYPES}
        self.forwarded = {topic: 0 for topic in c.TOPIC_TYPES}
        self.joined, self._may_join = False, status_fd < 0
        signal.signal(JOIN_SIGNAL, self._on_join_signal)  # before READY: the orchestrator signals only after it
        self.pipe = StatusPipe(status_fd, NODE_NAME)
        self.pipe.send(Status.READY, config=NODE_NAME)
        self.create_timer(self.throttle.period_s, self.send_due)
        self.get_logger().info(f"serving every rig topic on ws://{HOST}:{port} (Foxglove WebSocket, view-only, "
                               f"at most {rate:g} messages per topic per second)")

    def _on_join_signal(self, signum, frame) -> None:
        self._may_join = True  # the subscriptions are made from the spin loop (send_due), not in the handler

    def join(self) -> None:
        for topic in c.TOPIC_TYPES:
            self.create_subscription(c.import_type(topic), topic, self._callback_for(topic), viewer_qos(), raw=True)
        self.joined = True
        self.get_logger().info("subscribed to every rig topic")

    def _callback_for(self, topic: str):
        def on_message(data: bytes) -> None:
            now_ns = time.monotonic_ns()
            item = self.throttle.offer(topic, data, now_ns / 1e9)
            if item is not None:
                self.forward(topic, item, now_ns)
        return on_message

    def forward(self, topic: str, data: bytes, mono_ns: int) -> None:
        """Send data, stamped with the wall time of the throttle's decision (mono_ns, monotonic)."""
        self.channels[topic].log(bytes(data), log_time=self._wall0_ns + (mono_ns - self._mono0_ns))
        self.forwarded[topic] += 1

    def send_due(self) -> None:
        if self._may_join and not self.joined:
            self.join()
        now_ns = time.monotonic_ns()
        for topic, data in self.throttle.due(now_ns / 1e9):
            self.forward(topic, data, now_ns)

    def close(self) -> None:
        self.server.stop()
        self.get_logger().info(f"forwarded {self.forwarded}; superseded before their turn {self.throttle.dropped}")


def main(args=None) -> int:
    return spin_node(LiveViewNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
