"""agent: /stim/frame -> /paddle/cmd (+ /agent/diagnostics). Swap this node for a hardware or neuron bridge.

Each frame is decoded (decoding.py): feedback frames become learn('hit' / 'miss'); a sensory or empty frame
of a RALLY tick is answered with one command whose stamp echoes the frame's. The agent is chosen by name
(`agent` parameter) with its numeric parameters given as `agent_params` ("key=value,key=value").
"""
from __future__ import annotations

from rclpy.node import Node
from rclpy.task import Future

from agent_node.agents import make_agent
from agent_node.decoding import DecodeError, FeedbackGate, decode
from rig_interfaces import contract as c
from rig_interfaces.runtime import counted_warning, drain, spin_node
from rig_interfaces.seeding import session_streams


def parse_agent_params(text: str) -> dict:
    """'horizon=5,precision=2.0' -> {'horizon': 5, 'precision': 2.0}; numbers only, clear error otherwise."""
    params = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"agent parameter {item!r} is not key=value")
        try:
            params[key.strip()] = int(value) if value.strip().lstrip("-").isdigit() else float(value)
        except ValueError:
            params[key.strip()] = value.strip()
    return params


class AgentNode(Node):
    def __init__(self) -> None:
        super().__init__("agent")
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("seed", 0), ("tick_s", 0.06), ("agent", "random"), ("agent_params", ""))}
        self.agent = make_agent(p["agent"], **parse_agent_params(p["agent_params"]))
        self.agent.reset(session_streams(p["seed"]).agent)
        self.clock_ = c.SimClock(p["tick_s"])
        self.finished = Future()  # never completes: the orchestrator stops this node
        self.bad_input = {}
        self.gate = FeedbackGate()
        qos = c.rig_qos()
        self.cmd_pub = self.create_publisher(c.import_type(c.CMD_TOPIC), c.CMD_TOPIC, qos)
        self.diag_pub = self.create_publisher(c.import_type(c.DIAGNOSTICS_TOPIC), c.DIAGNOSTICS_TOPIC, qos)
        self.create_subscription(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, self.on_frame, qos)

    def on_frame(self, msg) -> None:
        try:
            decoded = decode(c.frame_from_msg(msg, self.clock_))
        except (c.MalformedMessage, DecodeError) as exc:
            counted_warning(self, self.bad_input, "malformed_frames", f"ignored stimulation frame: {exc}")
            return
        outcome = self.gate.outcome(decoded)
        if outcome is not None:
            self.agent.learn(outcome)
        if decoded.outcome is not None:
            return
        action = self.agent.act(decoded.observation)
        self.cmd_pub.publish(c.cmd_to_msg(action, msg.header.stamp))
        self.diag_pub.publish(c.diagnostics_to_msg(self.agent.diagnostics(), msg.header.stamp))

    def close(self) -> None:
        drain((self.cmd_pub, self.diag_pub))
        self.get_logger().info(f"agent done; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(AgentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
