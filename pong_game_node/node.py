"""pong_game: the rig's game as a ROS 2 node.

Publishes /pong/state and /clock every tick and /pong/event on serve / hit / miss (and `end` once, with the
session statistics); consumes /paddle/cmd. When it steps is decided by the clockwork (clockwork.py: LOCKSTEP
or REALTIME); this node only wires it to the topics, a timer and the orchestrator's status pipe.
"""
from __future__ import annotations

import rig_interfaces.startup  # noqa: F401  first: run as a process, a stop during the imports below exits quietly
import time

from rclpy.node import Node
from rclpy.task import Future

from pong_game_node.clockwork import Clockwork, Mode
from rig_interfaces import contract as c
from rig_interfaces.config import build_game
from rig_interfaces.episode_table import write_episodes_csv
from rig_interfaces.qos import reader_qos, rig_qos
from rig_interfaces.matching import START_REPORT_S, start_blockers
from rig_interfaces.runtime import (authentic, counted_warning, declare_session_config, drain, session_trust,
                                    spin_node, status_pipe)
from rig_interfaces.services import NODE_OPTIONS, ParameterGuard
from rig_interfaces.status import Status
from rig_interfaces.trust import EXIT_UNSIGNED_BRIDGE, UNSIGNED_BRIDGE_REASON, bridge_does_not_sign, refusals


class PongGameNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.GAME.value, **NODE_OPTIONS)
        self.cfg = declare_session_config(self)
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("mode", Mode.LOCKSTEP.value), ("lockstep_timeout_s", 10.0), ("episodes_csv", ""),
            ("expect_subscribers", True), ("startup_settle_s", 0.5))}
        self.params = p
        self.sim_clock = c.SimClock(self.cfg.tick_s)
        self.clockwork = Clockwork(build_game(self.cfg), self.cfg.length, Mode(p["mode"]), self.publish_state)
        self.finished = Future()
        self.malformed = {}
        self.parameter_guard = ParameterGuard(self, self.malformed)  # read-only: no request reconfigures it
        qos = rig_qos()
        self.state_pub = self.create_publisher(c.import_type(c.STATE_TOPIC), c.STATE_TOPIC, qos)
        self.event_pub = self.create_publisher(c.import_type(c.EVENT_TOPIC), c.EVENT_TOPIC, qos)
        self.clock_pub = self.create_publisher(c.import_type(c.CLOCK_TOPIC), c.CLOCK_TOPIC, qos)
        self.cmd_sub = self.create_subscription(c.import_type(c.CMD_TOPIC), c.CMD_TOPIC, self.on_cmd, reader_qos())
        self.status = status_pipe(self, self.cfg)
        self.trust, self.exit_code = session_trust(self), 0
        self._ready_since = self._blocked_since = None
        self._episodes_reported = 0
        self.startup_timer = self.create_timer(0.05, self.wait_for_graph)
        self.tick_timer = None

    @property
    def work_done(self) -> int:
        """Ticks played: the heartbeat's count (rig.liveness)."""
        return self.clockwork.game.state.tick

    def wait_for_graph(self) -> None:
        """Start only when every role is filled (so no tick is lost to discovery), and stays so for a moment."""
        blockers = (start_blockers(self, self.state_pub, self.cmd_sub, self.cfg.agent_node_name)
                    if self.params["expect_subscribers"] else [])
        if blockers:  # said after 5 s, then every 5 s: a session that does not start shows why in this log
            self._blocked_since = self._blocked_since or time.monotonic()
            if time.monotonic() - self._blocked_since >= START_REPORT_S:
                self.get_logger().info(f"waiting to start: {'; '.join(blockers)}", throttle_duration_sec=START_REPORT_S)
            self._ready_since = None
            return
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        if now - self._ready_since < self.params["startup_settle_s"]:
            return
        self.startup_timer.cancel()
        self.get_logger().info(f"graph ready; session starts ({self.clockwork.mode.value})")
        self.status.send(Status.STARTED)
        period = self.cfg.tick_s if self.clockwork.mode == Mode.REALTIME else self.params["lockstep_timeout_s"]
        self.tick_timer = self.create_timer(period, self.on_tick_timer)
        self.clockwork.start()
        self.after_step()

    def on_cmd(self, msg) -> None:
        try:
            tick = self.sim_clock.tick(msg.header.stamp.sec, msg.header.stamp.nanosec)
            action = c.action_from_cmd(msg)
        except c.MalformedMessage as exc:
            counted_warning(self, self.malformed, "malformed", f"ignored paddle command: {exc}")
            return
        if not authentic(self, self.trust, self.malformed, c.CMD_TOPIC, msg):
            return
        if self.clockwork.on_command(tick, action):
            self.tick_timer.reset()
        self.after_step()

    def on_tick_timer(self) -> None:
        if bridge_does_not_sign(self.cfg.agent, self.trust, self.malformed):  # one line, and the session ends
            self.get_logger().error(UNSIGNED_BRIDGE_REASON)
            self.exit_code = EXIT_UNSIGNED_BRIDGE
            return self.finished.set_result(False)
        self.clockwork.on_timer()
        self.after_step()

    def publish_state(self, state, latency_ms: float) -> None:
        self.state_pub.publish(self.trust.sign(c.STATE_TOPIC, c.state_to_msg(state, self.sim_clock, latency_ms)))
        self.clock_pub.publish(c.clock_to_msg(self.sim_clock, state.tick))  # after the state: the loop waits on it
        name = c.event_name(state.event)
        if name:
            self.event_pub.publish(self.trust.sign(c.EVENT_TOPIC, c.event_to_msg(name, self.sim_clock, state.tick,
                                                                                 c.event_counters(state))))
        if self.clockwork.mode == Mode.REALTIME:
            self.status.send(Status.PROGRESS, episodes=len(self.clockwork.game.episodes), tick=state.tick)

    def after_step(self) -> None:
        game = self.clockwork.game
        if len(game.episodes) > self._episodes_reported and self.clockwork.mode == Mode.LOCKSTEP:
            self.status.send(Status.PROGRESS, episodes=len(game.episodes), tick=game.state.tick)
        self._episodes_reported = len(game.episodes)
        if self.clockwork.over and not self.finished.done():
            self.end_session()

    def end_session(self) -> None:
        game, state = self.clockwork.game, self.clockwork.game.state
        summary = dict(c.event_counters(state), episodes=len(game.episodes), ticks=state.tick,
                       malformed=self.malformed.get("malformed", 0), **self.clockwork.statistics(),
                       **refusals(self.malformed))
        self.event_pub.publish(self.trust.sign(c.EVENT_TOPIC, c.event_to_msg(c.EventName.END, self.sim_clock,
                                                                            state.tick, summary)))
        self.get_logger().info(f"session over: {len(game.episodes)} rallies, {state.total_hits} hits, "
                               f"{state.tick} ticks, {self.clockwork.counts}")
        self.status.send(Status.OVER, episodes=len(game.episodes), tick=state.tick)
        self.tick_timer.cancel()
        self.finished.set_result(True)

    def close(self) -> None:
        """On completion and on Ctrl-C alike: the table of the rallies completed so far, then a clean exit."""
        self.status.send(Status.DONE, bad_input=self.malformed)
        if self.params["episodes_csv"]:
            try:
                write_episodes_csv(self.params["episodes_csv"], self.clockwork.game.episodes)
            except OSError as exc:
                self.get_logger().error(f"cannot write {self.params['episodes_csv']}: {exc.strerror}")
        drain((self.state_pub, self.event_pub, self.clock_pub))


def main(args=None) -> int:
    return spin_node(PongGameNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
