"""stim_encoder: /pong/state -> /stim/frame, the rig's stimulation (see encoding.py for the codes).

A state that breaks the contract is counted and logged, never fatal. A frame outside the safety envelope is
refused (counted, logged) and replaced by an empty frame, so the closed loop never stalls on a refusal.
"""
from __future__ import annotations

from rclpy.node import Node
from rclpy.task import Future

from rig_interfaces import contract as c
from rig_interfaces.runtime import counted_warning, drain, spin_node
from rig_interfaces.seeding import session_streams
from stim_encoder.encoding import SafetyEnvelope, StimEncoder


class StimEncoderNode(Node):
    def __init__(self) -> None:
        super().__init__("stim_encoder")
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("seed", 0), ("tick_s", 0.06), ("condition", "stimulus"), ("max_amplitude_mv", 150.0),
            ("max_rate_hz", 100.0), ("max_pulse_width_us", 200.0), ("miss_amplitude_mv", 150.0),
            ("sensory_amplitude_mv", 75.0))}
        envelope = SafetyEnvelope(p["max_amplitude_mv"], p["max_rate_hz"], p["max_pulse_width_us"])
        self.encoder = StimEncoder(condition=p["condition"], envelope=envelope, tick_s=p["tick_s"],
                                   miss_amplitude_mv=p["miss_amplitude_mv"],
                                   sensory_amplitude_mv=p["sensory_amplitude_mv"])
        self.encoder.reset(rng=session_streams(p["seed"]).encoder)
        self.clock_ = c.SimClock(p["tick_s"])
        self.finished = Future()  # never completes: the orchestrator stops this node
        self.bad_input = {}
        qos = c.rig_qos()
        self.frame_pub = self.create_publisher(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, qos)
        self.create_subscription(c.import_type(c.STATE_TOPIC), c.STATE_TOPIC, self.on_state, qos)

    def on_state(self, msg) -> None:
        try:
            state = c.state_from_msg(msg)
        except c.MalformedMessage as exc:
            counted_warning(self, self.bad_input, "malformed_states", f"ignored game state: {exc}")
            return
        refused_before = self.encoder.refused
        for frame in self.encoder.encode(state):
            self.frame_pub.publish(c.frame_to_msg(frame, self.clock_))
        if self.encoder.refused > refused_before:
            counted_warning(self, self.bad_input, "refused_frames", self.encoder.last_refusal, every=1000)

    def close(self) -> None:
        drain((self.frame_pub,))
        self.get_logger().info(f"encoder done: refused {self.encoder.refused} frames; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(StimEncoderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
