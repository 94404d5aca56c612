"""recorder: every rig topic, raw CDR, into one MCAP file per session.

Flushes a chunk at least once per simulated minute (/clock) and on shutdown, so a SIGKILLed recorder's file reads
back up to its last chunk. It keeps every message's bytes; with the session key it checks each tag: authentic
messages go to their topic's channel, the rest, counted, to /rig/unauthentic<topic> (recorder.mcap_io). Nothing on
a topic stops it: the orchestrator does (SIGINT) once the game is over and `recorded` has caught up; `rig record
--until-end` (`stop_on_end`) once all is quiet after an `end`. It stores the session's config (`record_config`)."""
from __future__ import annotations

import rig_interfaces.startup  # noqa: F401  first: run as a process, a stop during the imports below exits quietly
import json
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future

from recorder.mcap_io import McapRos2Writer
from rig_interfaces import contract as c
from rig_interfaces.qos import reader_qos, rig_qos, rosbag2_qos_yaml
from rig_interfaces.runtime import (counted_warning, declare_session_config, raw_checker, session_trust, spin_node,
                                    status_pipe)
from rig_interfaces.services import NODE_OPTIONS, ParameterGuard
from rig_interfaces.status import Status


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.RECORDER.value, **NODE_OPTIONS)
        self.cfg = declare_session_config(self)
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("path", "session.mcap"), ("record_config", False), ("flush_every_sim_s", 60.0),
            ("stop_on_end", False), ("end_quiet_s", 1.0))}
        self.params, metadata = p, ({k: json.dumps(v) for k, v in self.cfg.to_dict().items()}
                                    if p["record_config"] else None)
        self.trust, self.bad_input = session_trust(self), {}
        self.authentic = raw_checker(self, self.trust, self.bad_input)  # (topic, bytes) -> bool, counted if not
        self.writer = McapRos2Writer(p["path"], metadata, bag=p["record_config"], checked=self.trust.enabled)
        self.finished, self.exit_code = Future(), 0
        self.parameter_guard = ParameterGuard(self, self.bad_input)  # read-only: no request reconfigures it
        self.watch = c.ForeignPublisherWatch(self.cfg.agent_node_name)  # a declared external agent is no foreigner
        self._last_message_at, self.last_tick = time.monotonic(), 0
        self.tick_ns = c.SimClock(self.cfg.tick_s).tick_ns
        self._flushed_at = time.monotonic()
        self._next_flush_ns = int(p["flush_every_sim_s"] * 1e9)
        self._clock_type = c.import_type(c.CLOCK_TOPIC)
        offered, taken = rig_qos(), reader_qos()  # taken: a reader that keeps every sample, a burst is never dropped
        for topic, (type_name, _) in c.TOPIC_TYPES.items():
            self.writer.add_channel(topic, type_name, rosbag2_qos_yaml(offered))
            self.create_subscription(c.import_type(topic), topic, self._callback_for(topic), taken, raw=True)
        self.end_timer = None
        self.status = status_pipe(self, self.cfg)
        self.create_timer(0.2, self.on_timer)

    def _callback_for(self, topic: str):
        def on_message(data: bytes) -> None:
            if self.exit_code:
                return
            authentic = self.authentic(topic, data)
            try:
                self.writer.write(topic if authentic else self.writer.keep_apart(topic), data, time.time_ns())
            except OSError as exc:
                return self.storage_failed(exc)
            self._last_message_at = time.monotonic()
            if topic == c.CLOCK_TOPIC:
                self.on_clock(data)
            elif topic == c.EVENT_TOPIC and self.params["stop_on_end"] and authentic:
                self.on_event(data)
        return on_message

    def on_clock(self, data: bytes) -> None:
        try:
            stamp = deserialize_message(data, self._clock_type).clock
        except Exception as exc:  # garbage on /clock: recorded as is, counted, never fatal
            counted_warning(self, self.bad_input, "undecodable_clock", f"kept undecodable /clock bytes ({exc})")
            return
        ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        self.last_tick = max(self.last_tick, ns // self.tick_ns)
        # once per simulated minute, and at least every 10 s of wall time (a /clock from elsewhere cannot
        # postpone the flush that keeps a killed recorder's file readable)
        if ns >= self._next_flush_ns or time.monotonic() - self._flushed_at > 10.0:
            try:
                self.writer.flush()
            except OSError as exc:
                return self.storage_failed(exc)
            self._flushed_at = time.monotonic()
            period = int(self.params["flush_every_sim_s"] * 1e9)
            self._next_flush_ns = (ns // period + 1) * period

    def on_event(self, data: bytes) -> None:
        try:
            name = c.frame_kind(deserialize_message(data, c.import_type(c.EVENT_TOPIC)).header.frame_id)
        except Exception:
            return
        if name == c.EventName.END and self.end_timer is None:
            self.end_timer = self.create_timer(0.1, self.stop_when_quiet)

    def stop_when_quiet(self) -> None:
        """After an `end`, the other topics' last messages may still be on their way (each topic is its own
        writer): stop once nothing has arrived for end_quiet_s."""
        if time.monotonic() - self._last_message_at >= self.params["end_quiet_s"] and not self.finished.done():
            self.end_timer.cancel()
            self.finished.set_result(True)

    work_done = property(lambda self: sum(self.writer.counts.values()))  # messages written (rig.liveness)

    def report(self) -> None:
        self.status.send(Status.RECORDED, messages=self.work_done, tick=int(self.last_tick))

    def on_timer(self) -> None:
        self.report()
        self.look_for_foreign_publishers()

    def look_for_foreign_publishers(self) -> None:
        """Who publishes on each rig topic (the ROS graph: node names, one entry per publisher endpoint); any
        publisher that is not the session's own is named, once, to the orchestrator and in the log."""
        for topic in c.TOPIC_TYPES:
            endpoints = [(i.node_namespace, i.node_name, i.endpoint_gid) for i in self.get_publishers_info_by_topic(topic)]
            for name in self.watch.observe(topic, endpoints):
                self.bad_input[f"foreign publisher {name} on {topic}"] = 1
                self.get_logger().warning(f"foreign publisher {name} on {topic}: the session is contaminated")
                self.status.send(Status.FOREIGN, foreign=(name, topic))

    EXIT_STORAGE = 4  # the exit code of a recorder that could not write its file

    def storage_failed(self, exc: OSError) -> None:
        """The disk is full or gone: stop recording (what was flushed stays readable) and exit non-zero."""
        self.get_logger().error(f"cannot write {self.params['path']}: {exc.strerror}; recording stopped")
        self.exit_code = self.EXIT_STORAGE
        if not self.finished.done():
            self.finished.set_result(True)

    def close(self) -> None:
        self.status.send(Status.DONE, bad_input=self.bad_input)
        try:
            self.writer.close()
        except OSError as exc:
            self.get_logger().error(f"cannot finish {self.params['path']}: {exc.strerror}")
            self.exit_code = self.EXIT_STORAGE
        self.report()
        self.get_logger().info(f"wrote {self.params['path']}: {self.writer.counts}; bad input {self.bad_input}")


def main(args=None) -> int:
    return spin_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
