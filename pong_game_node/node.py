"""pong_game: the rig's game as a ROS 2 node.

Publishes /pong/state and /clock every tick and /pong/event on serve / hit / miss (and 'end' once, with the
session statistics); consumes /paddle/cmd. LOCKSTEP (default): tick k + 1 is computed when the command
answering tick k arrives, or after `lockstep_timeout_s` of wall time (the paddle stays, counted as a
timeout). REALTIME: a wall-clock timer ticks every `tick_s`; a command not in by then counts as stay (late).
Either way, in the post-miss WAIT no command is asked for and the game ticks on without waiting.
"""
from __future__ import annotations

import csv
import time

from rclpy.node import Node
from rclpy.task import Future

from pong_game_node.game import Action, Phase, PongGame, SessionLength
from rig_interfaces import contract as c
from rig_interfaces.runtime import counted_warning, drain, spin_node
from rig_interfaces.seeding import session_streams
from stim_encoder.encoding import miss_wait_s

EPISODE_COLUMNS = ("episode", "start_s", "end_s", "start_tick", "end_tick", "hits", "ace", "long")


def write_episodes_csv(path: str, episodes) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(EPISODE_COLUMNS)
        for e in episodes:
            w.writerow([e.episode, f"{e.start_s:.3f}", f"{e.end_s:.3f}", e.start_tick, e.end_tick, e.hits,
                        int(e.ace), int(e.long)])


class PongGameNode(Node):
    def __init__(self) -> None:
        super().__init__("pong_game")
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("seed", 0), ("episodes", 70), ("minutes", 0.0), ("cap_minutes", 120.0), ("tick_s", 0.06), ("condition", "stimulus"),
            ("mode", "lockstep"), ("lockstep_timeout_s", 10.0), ("episodes_csv", ""),
            ("expect_subscribers", True), ("startup_settle_s", 0.5))}
        if p["mode"] not in ("lockstep", "realtime"):
            raise ValueError(f"mode must be lockstep or realtime, got {p['mode']!r}")
        self.params = p
        self.clock_ = c.SimClock(p["tick_s"])
        self.length = SessionLength(p["episodes"] or None, p["minutes"] or None, p["cap_minutes"])
        self.game = PongGame(tick_s=p["tick_s"], miss_wait_s=miss_wait_s(p["condition"]))
        self.game.reset(rng=session_streams(p["seed"]).game)
        self.finished = Future()
        self.stats = {"timeouts": 0, "late": 0, "malformed": 0, "stale": 0}
        self.latencies_ms = []
        self._pending = None  # (tick, action) of the answer to the current tick
        self._published_at = 0.0
        self._started = False

        qos = c.rig_qos()
        self.state_pub = self.create_publisher(c.import_type(c.STATE_TOPIC), c.STATE_TOPIC, qos)
        self.event_pub = self.create_publisher(c.import_type(c.EVENT_TOPIC), c.EVENT_TOPIC, qos)
        self.clock_pub = self.create_publisher(c.import_type(c.CLOCK_TOPIC), c.CLOCK_TOPIC, qos)
        self.create_subscription(c.import_type(c.CMD_TOPIC), c.CMD_TOPIC, self.on_cmd, qos)
        self._ready_since = None
        self.startup_timer = self.create_timer(0.05, self.wait_for_graph)
        self.tick_timer = None

    # -------------------------------------------------------------- startup
    def wait_for_graph(self) -> None:
        """Start only when an encoder, an agent (or bridge) and a recorder are all discovered, so no tick is
        lost to discovery. Roles are recognised by what a node does, not by its name: the agent is a node
        that both takes /stim/frame and sends /paddle/cmd; the encoder takes /pong/state and sends
        /stim/frame; the recorder takes state, frames and commands. A publisher alone never counts."""
        ready = not self.params["expect_subscribers"] or self.graph_has_every_role()
        if not ready:
            self._ready_since = None
            return
        now = time.monotonic()
        self._ready_since = self._ready_since or now
        if now - self._ready_since < self.params["startup_settle_s"]:
            return
        self.startup_timer.cancel()
        self._started = True
        self._start_wall = time.monotonic()
        self.get_logger().info(f"graph ready; session starts ({self.params['mode']})")
        self.publish_state()
        period = self.params["tick_s"] if self.params["mode"] == "realtime" else self.params["lockstep_timeout_s"]
        self.tick_timer = self.create_timer(period, self.on_tick_timer)

    def graph_has_every_role(self) -> bool:
        def nodes(infos):
            return {(i.node_namespace, i.node_name) for i in infos}

        state_subs = nodes(self.get_subscriptions_info_by_topic(c.STATE_TOPIC))
        frame_pubs = nodes(self.get_publishers_info_by_topic(c.FRAME_TOPIC))
        frame_subs = nodes(self.get_subscriptions_info_by_topic(c.FRAME_TOPIC))
        cmd_pubs = nodes(self.get_publishers_info_by_topic(c.CMD_TOPIC))
        cmd_subs = nodes(self.get_subscriptions_info_by_topic(c.CMD_TOPIC))
        event_subs = nodes(self.get_subscriptions_info_by_topic(c.EVENT_TOPIC))
        agents = frame_subs & cmd_pubs
        encoders = state_subs & frame_pubs
        recorders = state_subs & frame_subs & cmd_subs & event_subs
        return bool(agents and encoders and recorders) and self.state_pub.get_subscription_count() >= 2

    # -------------------------------------------------------------- commands
    def on_cmd(self, msg) -> None:
        try:
            tick = self.clock_.tick(msg.header.stamp.sec, msg.header.stamp.nanosec)
            action = c.action_from_cmd(msg)
        except c.MalformedMessage as exc:
            counted_warning(self, self.stats, "malformed", f"ignored paddle command: {exc}")
            return
        state = self.game.state
        if self.finished.done():
            return
        if not self._started or tick != state.tick or state.phase != Phase.RALLY or self._pending is not None:
            self.stats["stale"] += 1  # an answer to a tick already played (late) or never asked for
            return
        self._pending = (tick, action, (time.monotonic() - self._published_at) * 1e3)
        if self.params["mode"] == "lockstep":
            self.advance()
            self.tick_timer.reset()

    def on_tick_timer(self) -> None:
        if self.finished.done():
            return
        if self._pending is None and self.game.state.phase == Phase.RALLY:
            self.stats["timeouts" if self.params["mode"] == "lockstep" else "late"] += 1
        self.advance()

    # -------------------------------------------------------------- the game
    def advance(self) -> None:
        """Play the pending answer (or stay), then run through any WAIT ticks (lockstep) and publish."""
        action, latency = Action.STAY, float("nan")
        if self._pending is not None:
            _, action, latency = self._pending
            self.latencies_ms.append(latency)
        self._pending = None
        n_before = len(self.game.episodes)
        self.game.step(action)
        self.publish_state(latency)
        while (self.params["mode"] == "lockstep" and not self.finished.done()
               and self.game.state.phase == Phase.WAIT):
            self.game.step(Action.STAY)
            self.publish_state()
        if len(self.game.episodes) > n_before:
            print(f"PROGRESS episodes={len(self.game.episodes)} tick={self.game.state.tick}", flush=True)

    def publish_state(self, latency_ms: float = float("nan")) -> None:
        state = self.game.state
        msg = c.state_to_msg(state, self.clock_, latency_ms)
        self._published_at = time.monotonic()  # latency is measured from just before the state goes out
        self.state_pub.publish(msg)  # first: the encoder, hence the loop, waits on it
        self.clock_pub.publish(c.clock_to_msg(self.clock_, state.tick))
        name = c.event_name(state.event)
        if name:
            self.event_pub.publish(c.event_to_msg(name, self.clock_, state.tick, c.event_counters(state)))
        if self.length.over(self.game):
            self.end_session()

    def end_session(self) -> None:
        state = self.game.state
        lat = sorted(x for x in self.latencies_ms if x == x)
        summary = dict(c.event_counters(state), episodes=len(self.game.episodes), ticks=state.tick,
                       latency_median_ms=lat[len(lat) // 2] if lat else float("nan"),
                       latency_p99_ms=lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else float("nan"),
                       play_wall_s=time.monotonic() - self._start_wall,
                       capped=float(self.length.capped(self.game)), **self.stats)
        self.event_pub.publish(c.event_to_msg("end", self.clock_, state.tick, summary))
        self.get_logger().info(f"session over: {len(self.game.episodes)} rallies, {state.total_hits} hits, "
                               f"{state.tick} ticks, {self.stats}")
        if self.tick_timer is not None:
            self.tick_timer.cancel()
        self.finished.set_result(True)

    def close(self) -> None:
        """On completion and on Ctrl-C alike: the table of the rallies completed so far, then a clean exit."""
        if self.params["episodes_csv"]:
            write_episodes_csv(self.params["episodes_csv"], self.game.episodes)
        drain((self.state_pub, self.event_pub, self.clock_pub))


def main(args=None) -> int:
    return spin_node(PongGameNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
