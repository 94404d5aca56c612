"""MCAP files of the ros2 profile: schemas from the installed .msg files, a flushing writer, a checking reader.

Writer: schema encoding ros2msg (the type's .msg text followed by each dependency as rosbag2 writes it),
message encoding cdr (raw bytes straight from the subscription), zstd-compressed chunks, offered QoS in the
channel metadata. `flush()` closes the open chunk and writes it out, so a file cut off by SIGKILL reads back up
to its last flushed chunk.

Checker: `check_file` walks the file record by record (no decoding) and classifies it:
  complete   magic, records, footer, closing magic; every chunk decompresses and passes its CRC, the summary
             passes its CRC and indexes exactly the chunks found (and the data-section CRC, if written).
  truncated  the same up to a record boundary where the file ends without a footer: a writer killed between
             its flushes. Everything in it is readable.
  corrupt    anything else after a valid start: a chunk that fails to decompress or its CRC, an unknown
             record, a record (or the closing magic) the file ends inside, bytes after the closing magic, a
             summary that fails its CRC. The reason names the record and its byte offset, and how many
             messages lie intact before it; the readers refuse the file (a damaged log is not analysed: a
             missing chunk in the middle would silently shorten a window).
  not_mcap   the first 8 bytes are not the MCAP magic;  empty: 0 bytes.

Reader: `LogReader` refuses what is not complete or truncated (LogFileError), reads a complete file through
its index in log-time order and a truncated one record by record in file order, and yields only the
contract's messages that decode: a message on a channel that is not a contract topic with its contract type
(a foreign or missing schema, another encoding) is counted in `unknown_schema[topic]`; one whose bytes
mcap_ros2 cannot parse as its schema in `undecodable[topic]`. Neither stops the reading.

Memory: the checker holds one decompressed chunk at a time; the reader holds mcap's queue of the chunks whose
time ranges overlap the message being read (one chunk for this writer's time-ordered chunks) and never sorts
a whole file in memory (a complete file without chunk indexes is read in file order instead).
"""
from __future__ import annotations

import io
import os
import re
import struct
import sys
import zlib
from pathlib import Path
from typing import Dict, Iterator, List, NamedTuple, Optional

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode

from rig_interfaces import contract as c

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
    schema_name: str = ""  # as the file names it, e.g. sensor_msgs/JointState


# ---- the checker -------------------------------------------------------------------------------------------

MAGIC = b"\x89MCAP0\r\n"
KINDS = ("complete", "truncated", "corrupt", "not_mcap", "empty")
READABLE = ("complete", "truncated")
_RECORD = struct.Struct("<BQ")  # opcode, length of the body
_FOOTER = struct.Struct("<QQI")  # summary_start, summary_offset_start, summary_crc
_FOOTER_CRC_SPAN = 1 + 8 + 8 + 8  # the footer's bytes its own CRC covers: opcode, length, two offsets
_PRIVATE_OPCODES = 0x80  # 0x80-0xFF: user records, skipped by the spec; 0x00-0x7F: the spec's own
_OPCODES = {int(o) for o in Opcode}


class FileCheck(NamedTuple):
    """What `check_file` found: kind (one of KINDS), a one-line reason, the byte offset where the readable
    data ends or the damage begins, and the messages and chunks intact before that offset."""

    kind: str
    reason: str
    offset: int = 0
    messages: int = 0
    chunks: int = 0

    @property
    def readable(self) -> bool:
        return self.kind in READABLE


class LogFileError(ValueError):
    """A file the readers refuse (corrupt, empty, not MCAP); `check` says what and where."""

    def __init__(self, path: str, check: FileCheck) -> None:
        super().__init__(f"{path}: {check.reason}")
        self.check = check


class _Damage(Exception):
    def __init__(self, offset: int, what: str) -> None:
        super().__init__(what)
        self.offset, self.what = offset, what


def check_file(path: str) -> FileCheck:
    """Classify an MCAP file as complete, truncated, corrupt, not_mcap or empty (see the module docstring).

    Pure: reads the file, decodes no message, never raises for what the file holds (only OSError)."""
    size = os.path.getsize(path)
    if size == 0:
        return FileCheck("empty", "empty file")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
        if head != MAGIC:
            if len(head) < len(MAGIC) and MAGIC.startswith(head):
                return FileCheck("corrupt", f"corrupt MCAP file: it stops inside its leading magic, at byte {size}",
                                 size)
            return FileCheck("not_mcap", "not an MCAP file (bad magic)")
        return _Scan(f, size).run()


class _Scan:
    """One pass over the top-level records; chunks are opened one at a time and dropped."""

    def __init__(self, f, size: int) -> None:
        self.f, self.size = f, size
        self.messages, self.chunks, self.chunk_offsets = 0, 0, []

    def run(self) -> FileCheck:
        offset = len(MAGIC)
        try:
            while offset < self.size:
                opcode, length = self._record_header(offset, first=offset == len(MAGIC))
                if opcode == Opcode.FOOTER:
                    self._footer(offset, length)
                    return FileCheck("complete", f"finished file ({self.chunks} chunks, {self.messages} messages)",
                                     self.size, self.messages, self.chunks)
                self._body(offset, opcode, length)
                offset += _RECORD.size + length
        except _Damage as d:
            return FileCheck("corrupt", f"corrupt MCAP file: {d.what}; {self.messages} messages before it are "
                                        f"intact", d.offset, self.messages, self.chunks)
        return FileCheck("truncated", f"cut off without its footer (a writer killed mid-session?): read up to "
                                      f"byte {self.size}, its last complete record ({self.chunks} chunks, "
                                      f"{self.messages} messages)", self.size, self.messages, self.chunks)

    def _record_header(self, offset: int, first: bool):
        left = self.size - offset
        if left < _RECORD.size:
            raise _Damage(offset, f"the file stops mid-record: {left} bytes of a record header at byte {offset}")
        self.f.seek(offset)
        opcode, length = _RECORD.unpack(self.f.read(_RECORD.size))
        if opcode < _PRIVATE_OPCODES and opcode not in _OPCODES:
            raise _Damage(offset, f"unknown record opcode 0x{opcode:02x} at byte {offset}")
        if first and opcode != Opcode.HEADER:
            raise _Damage(offset, f"the first record (byte {offset}) is a {_name(opcode)}, not the Header")
        if length > left - _RECORD.size:
            raise _Damage(offset, f"the file stops mid-record: the {_name(opcode)} record at byte {offset} "
                                  f"declares {length} bytes, {left - _RECORD.size} follow")
        return opcode, length

    def _body(self, offset: int, opcode: int, length: int) -> None:
        body = self.f.read(length)
        if opcode == Opcode.CHUNK:
            self.messages += _chunk_messages(body, offset)
            self.chunks += 1
            self.chunk_offsets.append(offset)
            return
        try:
            record = _parse(opcode, body)
        except Exception as exc:  # a damaged field can fail any of mcap's record parsers
            raise _Damage(offset, f"the {_name(opcode)} record at byte {offset} does not parse ({_one_line(exc)})")
        self.messages += opcode == Opcode.MESSAGE
        if opcode == Opcode.DATA_END and record.data_section_crc and _crc(self.f, 0, offset) != \
                record.data_section_crc:
            raise _Damage(offset, f"the data section fails its CRC (DataEnd record at byte {offset})")

    def _footer(self, offset: int, length: int) -> None:
        end = offset + _RECORD.size + length
        if length < _FOOTER.size:
            raise _Damage(offset, f"the Footer record at byte {offset} is {length} bytes, not {_FOOTER.size}")
        summary_start, _, summary_crc = _FOOTER.unpack(self.f.read(_FOOTER.size))
        self.f.seek(end)
        if self.f.read(len(MAGIC)) != MAGIC:
            raise _Damage(end, f"bad or missing closing magic after the Footer, at byte {end}")
        if end + len(MAGIC) != self.size:
            raise _Damage(end + len(MAGIC), f"{self.size - end - len(MAGIC)} unexpected bytes after the closing "
                                            f"magic, at byte {end + len(MAGIC)}")
        start = summary_start or offset
        if not len(MAGIC) <= start <= offset:
            raise _Damage(offset, f"the Footer at byte {offset} points its summary outside the file ({start})")
        if summary_crc and _crc(self.f, start, offset + _FOOTER_CRC_SPAN) != summary_crc:
            raise _Damage(start, f"the summary section fails its CRC (summary at byte {start}, footer at {offset})")
        self._index_matches(offset)

    def _index_matches(self, footer: int) -> None:
        from mcap.reader import SeekingReader

        self.f.seek(0)
        try:
            summary = SeekingReader(self.f, record_size_limit=self.size).get_summary()
        except Exception as exc:  # a summary that parses badly can fail in any of mcap's parsers
            raise _Damage(footer, f"the summary does not parse ({_one_line(exc)})")
        indexed = sorted(ci.chunk_start_offset for ci in summary.chunk_indexes) if summary else []
        if summary and summary.chunk_indexes and indexed != self.chunk_offsets:
            raise _Damage(footer, f"the chunk index (footer at byte {footer}) does not match the "
                                  f"{self.chunks} chunks in the file")


def _chunk_messages(body: bytes, offset: int) -> int:
    """Messages in one chunk record, after checking that it decompresses to its size, passes its CRC and
    that every record inside it parses."""
    from mcap.records import Chunk
    from mcap.stream_reader import CRCValidationError, get_chunk_data_stream

    try:
        chunk = Chunk.read(_Exact(body))
        records, size = get_chunk_data_stream(chunk, validate_crc=True)
        if size != chunk.uncompressed_size:
            raise ValueError(f"it decompresses to {size} bytes, not the {chunk.uncompressed_size} it declares")
        return _count_inner_messages(records, size)
    except CRCValidationError as exc:
        raise _Damage(offset, f"the Chunk record at byte {offset} fails its CRC (expected {exc.expected:#010x}, "
                              f"computed {exc.actual:#010x})")
    except Exception as exc:  # damaged compressed data can fail the decompressor or the parser in any way
        raise _Damage(offset, f"the Chunk record at byte {offset} is damaged ({_one_line(exc)})")


def _count_inner_messages(records, size: int) -> int:
    count, pos = 0, 0
    while pos < size:
        if size - pos < _RECORD.size:
            raise ValueError("its records end mid-record")
        opcode, length = records.read1(), records.read8()
        if opcode < _PRIVATE_OPCODES and opcode not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
            raise ValueError(f"it holds a record with opcode 0x{opcode:02x}")
        if length > size - pos - _RECORD.size:
            raise ValueError(f"a {_name(opcode)} record inside it overruns it")
        _parse(opcode, records.read(length))
        count += opcode == Opcode.MESSAGE
        pos += _RECORD.size + length
    return count


class _Exact(ReadDataStream):
    """A record body as mcap's parsers read it, except that a field running past the body is an error (mcap's
    own stream returns the short read)."""

    def __init__(self, body: bytes) -> None:
        super().__init__(io.BytesIO(body))

    def read(self, length: int) -> bytes:
        data = super().read(length)
        if len(data) != length:
            raise EndOfFile()
        return data


def _parse(opcode: int, body: bytes):
    """The record, parsed by its class in mcap.records (named after its opcode); fields after the known ones
    are allowed, as the spec says."""
    from mcap import records as r

    if opcode == Opcode.MESSAGE:
        return r.Message.read(_Exact(body), len(body))
    parser = getattr(r, _name(opcode), None) if opcode in _OPCODES else None
    return parser.read(_Exact(body)) if parser is not None else None


def _crc(f, start: int, end: int, block: int = 1 << 20) -> int:
    f.seek(start)
    crc = 0
    while start < end:
        data = f.read(min(block, end - start))
        if not data:
            break
        crc, start = zlib.crc32(data, crc), start + len(data)
    return crc


def _name(opcode: int) -> str:
    return Opcode(opcode).name.title().replace("_", "") if opcode in _OPCODES else f"private (0x{opcode:02x})"


def _one_line(exc: Exception) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def file_is_complete(path: str) -> bool:
    """Finished (footer, index) and intact."""
    return check_file(path).kind == "complete"


# ---- the reader --------------------------------------------------------------------------------------------

def is_rig_channel(topic: str, message_encoding: str, schema) -> bool:
    """A contract topic carrying its contract type (ros2msg schema, cdr messages); names with or without /msg/."""
    expected = c.TOPIC_TYPES.get(topic)
    return (expected is not None and schema is not None and schema.encoding == "ros2msg"
            and message_encoding == "cdr" and schema.name.replace("/msg/", "/") == expected[0].replace("/msg/", "/"))


class _Prefix(io.RawIOBase):
    """The first `size` bytes of a file: a log still being written is read as far as it was checked."""

    def __init__(self, f, size: int) -> None:
        super().__init__()
        self._f, self._left = f, size

    def readable(self) -> bool:
        return True

    def readinto(self, buffer) -> int:
        n = self._f.readinto(memoryview(buffer)[:min(len(buffer), self._left)])
        self._left -= n
        return n


class LogReader:
    """The decodable contract messages of one rig log; the others skipped and counted per topic.

    Raises LogFileError for a file `check_file` does not call complete or truncated."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.check = check_file(path)
        if not self.check.readable:
            raise LogFileError(path, self.check)
        self.undecodable: Dict[str, int] = {}
        self.unknown_schema: Dict[str, int] = {}

    def count_undecodable(self, topic: str) -> None:
        self.undecodable[topic] = self.undecodable.get(topic, 0) + 1

    def messages(self, topics: Optional[List[str]] = None) -> Iterator[RecordedMessage]:
        """Log-time order (a complete file) or file order (a truncated one), decoded by mcap_ros2."""
        from mcap_ros2.decoder import DecoderFactory

        factory, decoders = DecoderFactory(), {}  # channel id -> decoder, None if the channel is not usable
        for schema, channel, message in self._records(topics):
            if channel.id not in decoders:
                decoders[channel.id] = self._decoder(factory, schema, channel)
            decode = decoders[channel.id]
            if decode is None:
                self.unknown_schema[channel.topic] = self.unknown_schema.get(channel.topic, 0) + 1
                continue
            try:
                decoded = decode(message.data)
            except Exception:  # mcap_ros2 fails on bytes that are not its schema's CDR in many ways
                self.count_undecodable(channel.topic)
                continue
            yield RecordedMessage(channel.topic, message.log_time, message.publish_time, decoded, message.data,
                                  schema.name)

    @staticmethod
    def _decoder(factory, schema, channel):
        if not is_rig_channel(channel.topic, channel.message_encoding, schema):
            return None
        try:
            return factory.decoder_for(channel.message_encoding, schema)
        except Exception:  # a schema text mcap_ros2 cannot parse: nothing on this channel can be decoded
            return None

    def _records(self, topics):
        from mcap.reader import NonSeekingReader, SeekingReader

        limit = self.check.offset  # no record can be longer than the checked part of the file
        with open(self.path, "rb") as f:
            if self.check.kind == "complete":
                reader = SeekingReader(f, record_size_limit=limit)
                if reader.get_summary() is not None and reader.get_summary().chunk_indexes:
                    it = reader.iter_messages(topics=topics, log_time_order=True)
                else:  # no index: file order, not mcap's fallback that sorts the whole file in memory
                    f.seek(0)
                    it = NonSeekingReader(f, record_size_limit=limit).iter_messages(topics, log_time_order=False)
            else:
                it = NonSeekingReader(_Prefix(f, limit), record_size_limit=limit).iter_messages(
                    topics=topics, log_time_order=False)
            while True:
                try:
                    item = next(it)
                except StopIteration:
                    return
                except EndOfFile:
                    if self.check.kind == "truncated":
                        return  # the cut, at the record boundary check_file found
                    raise LogFileError(self.path, FileCheck("corrupt", "corrupt MCAP file: it ends early"))
                except Exception as exc:  # the file changed since it was checked
                    raise LogFileError(self.path, FileCheck("corrupt", f"corrupt MCAP file: {_one_line(exc)}"))
                yield item


def read_messages(path: str, topics: Optional[List[str]] = None) -> Iterator[RecordedMessage]:
    """Every decodable contract message of a complete or truncated log (see LogReader), decoded."""
    yield from LogReader(path).messages(topics)


def skipped_text(undecodable: Dict[str, int], unknown_schema: Dict[str, int]) -> str:
    """'3 undecodable (/paddle/cmd 2, /stim/frame 1); 1 with an unknown schema (/x 1)', or '' if none."""
    parts = []
    for what, counts in (("undecodable", undecodable), ("with an unknown schema", unknown_schema)):
        if counts:
            per_topic = ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))
            parts.append(f"{sum(counts.values())} {what} ({per_topic})")
    return "; ".join(parts)
