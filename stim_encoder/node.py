"""stim_encoder: /pong/state -> /stim/frame, the rig's stimulation (see encoding.py for the codes).

A state that breaks the contract is counted and logged, never fatal. A frame outside the safety envelope is
refused (counted, logged) and replaced by an empty frame, so the closed loop never stalls on a refusal.
"""
from __future__ import annotations

import rig_interfaces.startup  # noqa: F401  first: run as a process, a stop during the imports below exits quietly
import time

from rclpy.node import Node
from rclpy.task import Future

from rig_interfaces import contract as c
from rig_interfaces.config import build_encoder
from rig_interfaces.matching import MATCH_WAIT_S, linked_writer
from rig_interfaces.qos import reader_qos, rig_qos
from rig_interfaces.runtime import (authentic, counted_warning, declare_session_config, drain, session_trust,
                                    spin_node, status_pipe)
from rig_interfaces.services import NODE_OPTIONS, ParameterGuard
from rig_interfaces.status import Status


# At the session's start only, frames wait until this many subscriptions (the agent's and the recorder's), and every
# other the graph shows, are matched (rig_interfaces.matching), or MATCH_WAIT_S passed: a frame published before
# the agent's subscription is matched on this side is lost, and in LOCKSTEP the game then waits out its timeout for
# the answer. The game starts once it is matched with every role, but under load this process can learn of the
# agent's subscription later than the game.
MATCH_SUBSCRIBERS = 2


class StimEncoderNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.ENCODER.value, **NODE_OPTIONS)
        self.cfg = declare_session_config(self)
        self.encoder = build_encoder(self.cfg)
        self.sim_clock = c.SimClock(self.cfg.tick_s)
        self.finished = Future()  # never completes: the orchestrator stops this node
        self.bad_input = {}
        self.parameter_guard = ParameterGuard(self, self.bad_input)  # read-only: no request reconfigures it
        qos = rig_qos()
        self.frame_pub = self.create_publisher(c.import_type(c.FRAME_TOPIC), c.FRAME_TOPIC, qos)
        self.create_subscription(c.import_type(c.STATE_TOPIC), c.STATE_TOPIC, self.on_state, reader_qos())
        self.status = status_pipe(self, self.cfg)
        self.work_done = 0  # frames published: the heartbeat's count (rig.liveness)
        self.trust = session_trust(self)
        self._held = []  # frame messages of the first states, until the subscriptions are matched
        self._linked = False
        self._hold_since = None
        self._flush_timer = None

    def on_state(self, msg) -> None:
        try:
            state = c.state_from_msg(msg)
        except c.MalformedMessage as exc:
            counted_warning(self, self.bad_input, "malformed_states", f"ignored game state: {exc}")
            return
        if not authentic(self, self.trust, self.bad_input, c.STATE_TOPIC, msg):
            return
        refused_before = self.encoder.refused
        for frame in self.encoder.encode(state):
            self._held.append(self.trust.sign(c.FRAME_TOPIC, c.frame_to_msg(frame, self.sim_clock)))
        self._flush()
        if self.encoder.refused > refused_before:
            counted_warning(self, self.bad_input, "refused_frames", self.encoder.last_refusal, every=1000)

    def _flush(self) -> None:
        """Publish the held frames, in order, once linked; until then re-check every 10 ms."""
        if not self._held:
            return
        if not self._linked:
            now = time.monotonic()
            self._hold_since = self._hold_since or now
            self._linked = (linked_writer(self, self.frame_pub, MATCH_SUBSCRIBERS)
                            or now - self._hold_since >= MATCH_WAIT_S)
            if not self._linked:
                if self._flush_timer is None:
                    self._flush_timer = self.create_timer(0.01, self._flush)
                return
        if self._flush_timer is not None:
            self._flush_timer.cancel()
            self._flush_timer = None
        for msg in self._held:
            self.frame_pub.publish(msg)
        self.work_done += len(self._held)
        self._held.clear()

    def close(self) -> None:
        self.status.send(Status.DONE, bad_input=self.bad_input)
        drain((self.frame_pub,))
        self.get_logger().info(f"encoder done: refused {self.encoder.refused} frames; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(StimEncoderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
