"""agent: /stim/frame -> /paddle/cmd (+ /agent/diagnostics). Swap this node for a hardware or neuron bridge.

Each frame goes to the agent player (player.py, the same rule the in-process loop runs): feedback frames are
learnt from; a sensory or empty frame of a RALLY tick is answered with one command whose stamp echoes the
frame's. The agent and its typed parameters come from the session configuration (`agent`, `agent.<name>`).
"""
from __future__ import annotations

import rig_interfaces.startup  # noqa: F401  first: run as a process, a stop during the imports below exits quietly
from rclpy.node import Node
from rclpy.task import Future

from agent_node.decoding import DecodeError
from agent_node.player import AgentPlayer, RefusedFrame
from rig_interfaces import contract as c
from rig_interfaces.config import build_agent
from rig_interfaces.qos import reader_qos, rig_qos
from rig_interfaces.matching import wait_until_matched
from rig_interfaces.runtime import (authentic, counted_warning, declare_session_config, drain, session_trust,
                                    spin_node, status_pipe)
from rig_interfaces.services import NODE_OPTIONS, ParameterGuard
from rig_interfaces.status import Status


class AgentNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.AGENT.value, **NODE_OPTIONS)
        self.cfg = declare_session_config(self)
        self.player = AgentPlayer(build_agent(self.cfg), self.cfg.envelope)
        self.sim_clock = c.SimClock(self.cfg.tick_s)
        self.finished = Future()  # never completes: the orchestrator stops this node
        self.bad_input = {}
        self.parameter_guard = ParameterGuard(self, self.bad_input)  # read-only: no request reconfigures it
        qos = rig_qos()
        self.cmd_pub = self.create_publisher(c.import_type(c.CMD_TOPIC), c.CMD_TOPIC, qos)
        self.diag_pub = self.create_publisher(c.import_type(c.DIAGNOSTICS_TOPIC), c.DIAGNOSTICS_TOPIC, qos)
        self.create_subscription(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, self.on_frame, reader_qos())
        self.status = status_pipe(self, self.cfg)
        self.work_done = 0  # commands sent: the heartbeat's count (rig.liveness)
        self.trust = session_trust(self)

    def on_frame(self, msg) -> None:
        try:
            frame = c.frame_from_msg(msg, self.sim_clock)
            if not authentic(self, self.trust, self.bad_input, c.FRAME_TOPIC, msg):
                return
            action = self.player.on_frame(frame)
        except RefusedFrame as exc:
            counted_warning(self, self.bad_input, "refused_frames", f"refused a stimulation frame: {exc}")
            return
        except (c.MalformedMessage, DecodeError) as exc:
            counted_warning(self, self.bad_input, "malformed_frames", f"ignored stimulation frame: {exc}")
            return
        if action is not None:
            if not self.work_done:  # the game and the recorder take the commands, the recorder the diagnostics
                wait_until_matched(self, ((self.cmd_pub, 2), (self.diag_pub, 1)))
            sign = self.trust.sign
            self.cmd_pub.publish(sign(c.CMD_TOPIC, c.cmd_to_msg(action, msg.header.stamp)))
            self.work_done += 1
            self.diag_pub.publish(sign(c.DIAGNOSTICS_TOPIC,
                                       c.diagnostics_to_msg(self.player.agent.diagnostics(), msg.header.stamp)))

    def close(self) -> None:
        self.status.send(Status.DONE, bad_input=self.bad_input)
        drain((self.cmd_pub, self.diag_pub))
        self.get_logger().info(f"agent done; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(AgentNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
