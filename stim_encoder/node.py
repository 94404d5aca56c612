"""stim_encoder: /pong/state -> /stim/frame, the rig's stimulation (see encoding.py for the codes).

A state that breaks the contract is counted and logged, never fatal. A frame outside the safety envelope is
refused (counted, logged) and replaced by an empty frame, so the closed loop never stalls on a refusal.
"""
from __future__ import annotations

from rclpy.node import Node
from rclpy.task import Future

from rig_interfaces import contract as c
from rig_interfaces.config import build_encoder
from rig_interfaces.qos import rig_qos
from rig_interfaces.runtime import counted_warning, declare_session_config, drain, spin_node, status_pipe
from rig_interfaces.status import Status


class StimEncoderNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.ENCODER.value)
        self.cfg = declare_session_config(self)
        self.encoder = build_encoder(self.cfg)
        self.sim_clock = c.SimClock(self.cfg.tick_s)
        self.finished = Future()  # never completes: the orchestrator stops this node
        self.bad_input = {}
        qos = rig_qos()
        self.frame_pub = self.create_publisher(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, qos)
        self.create_subscription(c.import_type(c.STATE_TOPIC), c.STATE_TOPIC, self.on_state, qos)
        self.status = status_pipe(self, self.cfg)

    def on_state(self, msg) -> None:
        try:
            state = c.state_from_msg(msg)
        except c.MalformedMessage as exc:
            counted_warning(self, self.bad_input, "malformed_states", f"ignored game state: {exc}")
            return
        refused_before = self.encoder.refused
        for frame in self.encoder.encode(state):
            self.frame_pub.publish(c.frame_to_msg(frame, self.sim_clock))
        if self.encoder.refused > refused_before:
            counted_warning(self, self.bad_input, "refused_frames", self.encoder.last_refusal, every=1000)

    def close(self) -> None:
        self.status.send(Status.DONE, bad_input=self.bad_input)
        drain((self.frame_pub,))
        self.get_logger().info(f"encoder done: refused {self.encoder.refused} frames; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(StimEncoderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
