"""recorder: every rig topic, raw CDR, into one MCAP file per session.

Flushes a chunk at least once per simulated minute (driven by /clock) and on shutdown, so a SIGKILLed recorder
leaves a file that reads back up to its last chunk. Ends by itself shortly after the game's `end` event.
Started by the orchestrator it also stores the session's configuration in the file (`record_config`).
"""
from __future__ import annotations

import json
import time

from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future

from recorder.mcap_io import McapRos2Writer
from rig_interfaces import contract as c
from rig_interfaces.qos import rig_qos, rosbag2_qos_yaml
from rig_interfaces.runtime import declare_session_config, spin_node, status_pipe


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__(c.NodeRole.RECORDER.value)
        self.cfg = declare_session_config(self)
        p = {name: self.declare_parameter(name, default).value for name, default in (
            ("path", "session.mcap"), ("record_config", False), ("flush_every_sim_s", 60.0),
            ("end_grace_s", 0.5))}
        self.params = p
        metadata = {k: json.dumps(v) for k, v in self.cfg.to_dict().items()} if p["record_config"] else None
        self.writer = McapRos2Writer(p["path"], metadata=metadata)
        self.finished = Future()
        self._next_flush_ns = int(p["flush_every_sim_s"] * 1e9)
        self._clock_type = c.import_type(c.CLOCK_TOPIC)
        self._event_type = c.import_type(c.EVENT_TOPIC)
        qos = rig_qos()
        for topic, (type_name, _) in c.TOPIC_TYPES.items():
            self.writer.add_channel(topic, type_name, rosbag2_qos_yaml(qos))
            self.create_subscription(c.import_type(topic), topic, self._callback_for(topic), qos, raw=True)
        self.end_timer = None
        self.status = status_pipe(self, self.cfg)

    def _callback_for(self, topic: str):
        def on_message(data: bytes) -> None:
            self.writer.write(topic, data, time.time_ns())
            if topic == c.CLOCK_TOPIC:
                self.on_clock(data)
            elif topic == c.EVENT_TOPIC:
                self.on_event(data)
        return on_message

    def on_clock(self, data: bytes) -> None:
        stamp = deserialize_message(data, self._clock_type).clock
        if stamp.sec * 1_000_000_000 + stamp.nanosec >= self._next_flush_ns:
            self.writer.flush()
            self._next_flush_ns += int(self.params["flush_every_sim_s"] * 1e9)

    def on_event(self, data: bytes) -> None:
        name = deserialize_message(data, self._event_type).header.frame_id
        if name == c.EventName.END and self.end_timer is None:
            self.end_timer = self.create_timer(self.params["end_grace_s"], self.on_end_grace)

    def on_end_grace(self) -> None:
        self.end_timer.cancel()
        if not self.finished.done():
            self.finished.set_result(True)

    def close(self) -> None:
        self.writer.close()
        self.get_logger().info(f"wrote {self.params['path']}: {self.writer.counts}")


def main(args=None) -> int:
    return spin_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
