"""MCAP files of the ros2 profile: schemas from the installed .msg files, a flushing writer, a tolerant reader.

Writer: schema encoding ros2msg (the type's .msg text followed by each dependency as rosbag2 writes it),
message encoding cdr (raw bytes straight from the subscription), zstd-compressed chunks, offered QoS in the
channel metadata. `flush()` closes the open chunk and writes it out, so a file cut off by SIGKILL reads back up
to its last flushed chunk.

Reader: decodes with mcap_ros2. A finished file is read through its index; a file without a footer (the
writer was killed) is read record by record up to where it stops.
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Dict, Iterator, List, NamedTuple, Optional

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80


def share_dirs() -> List[Path]:
    """Where installed interface packages keep msg/*.msg: the ament prefixes, else this Python's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    return [Path(p) / "share" for p in prefixes]


def msg_file(type_name: str) -> Path:
    pkg, _, name = type_name.replace("/msg/", "/").partition("/")
    for share in share_dirs():
        path = share / pkg / "msg" / f"{name}.msg"
        if path.is_file():
            return path
    raise FileNotFoundError(f"no .msg definition for {type_name} under {[str(s) for s in share_dirs()]}")


def _dependencies(pkg: str, text: str) -> List[str]:
    deps = []
    for line in text.splitlines():
        parts = line.split("#", 1)[0].split()
        if len(parts) < 2 or "=" in parts[1]:  # blank, or a constant definition
            continue
        base = re.sub(r"(<=\d+)?(\[.*\])?$", "", parts[0])  # drop bounds and array brackets
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        deps.append(base if "/" in base else f"{pkg}/{base}")
    return deps


def ros2msg_schema(type_name: str) -> str:
    """The full ros2msg definition of `pkg/msg/Name`, dependencies appended depth-first, each once."""
    pkg = type_name.split("/")[0]
    root = msg_file(type_name).read_text()
    parts, seen = [root.rstrip("\n")], set()
    stack = list(reversed(_dependencies(pkg, root)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        text = msg_file(dep).read_text()
        parts.append(f"{SEPARATOR}\nMSG: {dep.replace('/msg/', '/')}\n{text.rstrip(chr(10))}")
        stack.extend(reversed(_dependencies(dep.split("/")[0], text)))
    return "\n".join(parts) + "\n"


class McapRos2Writer:
    """One MCAP file of ros2-profile messages. Not thread-safe: call from one executor thread."""

    def __init__(self, path: str, metadata: Optional[Dict[str, str]] = None) -> None:
        from mcap.writer import CompressionType, Writer

        self._file = open(path, "wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, chunk_size=4 * 1024 * 1024)
        self._writer.start(profile="ros2", library="dishbrain-rig")
        if metadata:
            self._writer.add_metadata("session", {k: str(v) for k, v in metadata.items()})
        self._channels: Dict[str, int] = {}
        self._sequence: Dict[str, int] = {}
        self.counts: Dict[str, int] = {}
        self.closed = False

    def add_channel(self, topic: str, type_name: str, qos_yaml: str) -> None:
        schema_id = self._writer.register_schema(name=type_name.replace("/msg/", "/"), encoding="ros2msg",
                                                 data=ros2msg_schema(type_name).encode())
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=schema_id,
            metadata={"offered_qos_profiles": qos_yaml})
        self._sequence[topic] = 0
        self.counts[topic] = 0

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: Optional[int] = None) -> None:
        self._writer.add_message(channel_id=self._channels[topic], log_time=log_time_ns, data=data,
                                 publish_time=log_time_ns if publish_time_ns is None else publish_time_ns,
                                 sequence=self._sequence[topic])
        self._sequence[topic] += 1
        self.counts[topic] += 1

    def flush(self) -> None:
        self._writer.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if not self.closed:
            self._writer.finish()
            self._file.close()
            self.closed = True


class RecordedMessage(NamedTuple):
    topic: str
    log_time_ns: int
    publish_time_ns: int
    message: object  # decoded by mcap_ros2 (attribute access like the rclpy message)
    data: bytes  # the raw CDR


def read_messages(path: str, topics: Optional[List[str]] = None) -> Iterator[RecordedMessage]:
    """Every message in log-time order (a finished file) or file order (a cut-off file), decoded."""
    from mcap.reader import SeekingReader
    from mcap_ros2.decoder import DecoderFactory

    factory = [DecoderFactory()]
    with open(path, "rb") as f:
        reader = SeekingReader(f, decoder_factories=factory)
        if file_is_complete(path):
            for schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics):
                yield RecordedMessage(channel.topic, message.log_time, message.publish_time, decoded, message.data)
            return
    yield from _read_truncated(path, topics, factory)


def _read_truncated(path: str, topics, factory) -> Iterator[RecordedMessage]:
    from mcap.reader import NonSeekingReader

    with open(path, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=factory, record_size_limit=None)
        it = reader.iter_decoded_messages(topics=topics, log_time_order=False)  # yield as read, stop at the cut
        while True:
            try:
                schema, channel, message, decoded = next(it)
            except StopIteration:
                return
            except Exception:  # the cut-off end of the file: everything before it has been yielded
                return
            yield RecordedMessage(channel.topic, message.log_time, message.publish_time, decoded, message.data)


def file_is_complete(path: str) -> bool:
    from mcap.reader import SeekingReader

    with open(path, "rb") as f:
        try:
            return SeekingReader(f).get_summary() is not None
        except Exception:
            return False
