"""The topic contract: every name, type, QoS, field list and vocabulary word that crosses a topic, and the
message <-> core conversions. Every node, the recorder, the analysis and any bridge read them from here.

Only common_interfaces types are used; where a topic carries named numeric channels with a stamp,
sensor_msgs/JointState is the carrier (names + values). Stamps are SIMULATED time: tick k is stamped
k * tick_ns exactly, so a stamp identifies its tick without any float rounding.

| topic              | type                        | carries                                                          |
|--------------------|-----------------------------|------------------------------------------------------------------|
| /pong/state        | sensor_msgs/JointState      | name = STATE_FIELDS, position = their values (px, px/step, ...)  |
| /pong/event        | sensor_msgs/JointState      | frame_id = an EventName, name = EVENT_FIELDS (counters)          |
| /stim/frame        | sensor_msgs/JointState      | frame_id = a FrameKind, name = ELECTRODES, position = rate (Hz), |
|                    |                             | velocity = amplitude (mV), effort = pulse width (us per phase)   |
| /paddle/cmd        | geometry_msgs/TwistStamped  | stamp = stamp of the frame answered, twist.linear.y in [-1, 1]   |
| /agent/diagnostics | sensor_msgs/JointState      | stamp = stamp of the frame answered, name = keys, position = val |
| /clock             | rosgraph_msgs/Clock         | simulated time of the latest tick                                |
| /bridge/spikes     | sensor_msgs/JointState      | a neuron bridge: stamp = the frame's, name = CL channels,         |
|                    |                             | position = spikes counted in that frame's window (REALTIME: every |
|                    |                             | 60 ms window once, stamp = session time at the window's end)     |
| /bridge/stim       | sensor_msgs/JointState      | a neuron bridge: stamp = the frame's, frame_id = its kind, one    |
|                    |                             | entry per delivered pulse: name = channel, position = current    |
|                    |                             | (uA, first phase), velocity = onset in the window (us),          |
|                    |                             | effort = phase width (us)                                        |

Authentication (rig_interfaces.authenticity): in a session every message on these topics but /clock carries
`<kind>|<seq>|<tag>` in header.frame_id, where <kind> is what the table above says frame_id holds ("" for
/pong/state and /bridge/spikes); `frame_kind(frame_id)` gives the kind with or without the suffix, so a log
written before the suffix existed reads as before (as unauthenticated).

The vocabulary of the domain is defined by the pure core that produces it (frame kinds, electrodes and
conditions by the encoder, actions, phases and game events by the engine) and re-exported here, so that the
cores stay free of ROS and of this module while every adapter reads one place. What exists only on topics
(event names including `end`, node roles, QoS) is defined here.

This module imports no rclpy (analysis and the in-process loop run without ROS); the rclpy QoS object is
built from QOS in rig_interfaces.qos. Message classes are imported where a message is built.
"""
from __future__ import annotations

import dataclasses
import enum
import math
import typing
from dataclasses import dataclass
from typing import Dict, FrozenSet, Iterable, List, Optional, Tuple

from cl_bridge.hardware import CHANNEL_COUNT
from rig_interfaces.authenticity import frame_kind
from pong_game_node.game import DEFAULT_TICK_S, Action, Event, GameState, Phase
from stim_encoder.encoding import CONDITIONS, ELECTRODES, KINDS, Condition, Frame, FrameKind

__all__ = ["CONDITIONS", "ELECTRODES", "KINDS", "Condition", "FrameKind", "Action", "Phase"]  # re-exported

# ------------------------------------------------------------------------------------------ topics and types
STATE_TOPIC = "/pong/state"
EVENT_TOPIC = "/pong/event"
FRAME_TOPIC = "/stim/frame"
CMD_TOPIC = "/paddle/cmd"
DIAGNOSTICS_TOPIC = "/agent/diagnostics"
CLOCK_TOPIC = "/clock"
BRIDGE_SPIKES_TOPIC = "/bridge/spikes"  # published only by a neuron bridge (cl_bridge); recorded like the rest
BRIDGE_STIM_TOPIC = "/bridge/stim"

# topic -> (ROS type name, python import path)
TOPIC_TYPES: Dict[str, Tuple[str, str]] = {
    STATE_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    EVENT_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    FRAME_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    CMD_TOPIC: ("geometry_msgs/msg/TwistStamped", "geometry_msgs.msg:TwistStamped"),
    DIAGNOSTICS_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    CLOCK_TOPIC: ("rosgraph_msgs/msg/Clock", "rosgraph_msgs.msg:Clock"),
    BRIDGE_SPIKES_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    BRIDGE_STIM_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
}


def import_type(topic: str):
    module, cls = TOPIC_TYPES[topic][1].split(":")
    return getattr(__import__(module, fromlist=[cls]), cls)


@dataclass(frozen=True)
class QosSpec:
    """The QoS of every rig topic, as plain data (rig_interfaces.qos turns it into rclpy's QoSProfile, and
    the recorder writes rosbag2's metadata from that object)."""

    history: str = "keep_last"
    depth: int = 1000  # absorbs the bursts of the post-miss wait (the game does not wait for the agent there)
    reliability: str = "reliable"
    durability: str = "volatile"
    liveliness: str = "automatic"


QOS = QosSpec()


# ------------------------------------------------------------------------------------------ node roles
class NodeRole(str, enum.Enum):
    """The nodes of a session, by role; the value is the ROS node name."""

    GAME = "pong_game"
    ENCODER = "stim_encoder"
    AGENT = "agent"
    RECORDER = "recorder"
    REPLAY = "replay"

    def __str__(self) -> str:  # the value, as on the wire
        return self.value


CL_BRIDGE_NODE = "cl_bridge"  # the node that fills the agent role with `--agent cl` (cl_bridge/node.py)


@dataclass(frozen=True)
class Endpoints:
    subscribes: FrozenSet[str]
    publishes: FrozenSet[str]


# What makes a node fill a role, whatever its name: an agent (or bridge) takes frames and sends commands.
ROLE_ENDPOINTS: Dict[NodeRole, Endpoints] = {
    NodeRole.ENCODER: Endpoints(frozenset({STATE_TOPIC}), frozenset({FRAME_TOPIC})),
    NodeRole.AGENT: Endpoints(frozenset({FRAME_TOPIC}), frozenset({CMD_TOPIC})),
    NodeRole.RECORDER: Endpoints(frozenset({STATE_TOPIC, EVENT_TOPIC, FRAME_TOPIC, CMD_TOPIC}), frozenset()),
}


# Who may publish on each topic in a session: one node of the role, with one publisher. Anyone else
# publishing there is foreign (a second agent, a replay, an injector) and contaminates the session.
PUBLISHER_OF: Dict[str, NodeRole] = {
    STATE_TOPIC: NodeRole.GAME, EVENT_TOPIC: NodeRole.GAME, CLOCK_TOPIC: NodeRole.GAME,
    FRAME_TOPIC: NodeRole.ENCODER, CMD_TOPIC: NodeRole.AGENT, DIAGNOSTICS_TOPIC: NodeRole.AGENT,
    BRIDGE_SPIKES_TOPIC: NodeRole.AGENT, BRIDGE_STIM_TOPIC: NodeRole.AGENT,  # the bridge fills the agent role
}


UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"  # what the ROS graph shows for an endpoint whose node is not yet known


def foreign_publishers(topic: str, publishers: Iterable[Tuple[str, str]], agent_name: str = NodeRole.AGENT.value
                       ) -> List[str]:
    """The publishers on `topic` (as (namespace, node name) pairs, one per publisher endpoint) that are not
    the session's own: the expected node (the agent role may be filled by a declared external node,
    `agent_name`), once. A second publisher under the expected name is foreign too."""
    role = PUBLISHER_OF.get(topic)
    expected = agent_name if role == NodeRole.AGENT else (role.value if role else None)
    foreign, own_seen = [], False
    for namespace, name in publishers:
        if name == expected and namespace == "/" and not own_seen:
            own_seen = True
        else:
            foreign.append(f"{namespace.rstrip('/')}/{name}")
    return foreign


class ForeignPublisherWatch:
    """Polls of the ROS graph -> the foreign publishers seen, each reported once. An endpoint whose node name
    has not arrived yet (or that is leaving) reads as unknown for a moment: an unnamed publisher counts as
    foreign only if it stays so for `unnamed_polls` polls in a row.

    Publishers may come with their endpoint GID (namespace, name, gid): the GID of the one publisher of a topic
    that was the session's own is remembered, and an unnamed endpoint with that GID is that publisher again.
    A node stopped longer than its DDS lease (SIGSTOP for 30 s) is dropped by the others' participants; when it
    resumes, its endpoints are rediscovered but its node name may never be shown again (rmw's graph cache drops
    the participant's node list with the participant)."""

    def __init__(self, agent_name: str = NodeRole.AGENT.value, unnamed_polls: int = 10) -> None:
        self.agent_name, self.unnamed_polls = agent_name, unnamed_polls
        self.seen: set = set()
        self._unnamed: Dict[str, int] = {}
        self._own_gids: Dict[str, bytes] = {}  # topic -> the GID of its own publisher, once seen named

    def observe(self, topic: str, publishers: Iterable[tuple]) -> List[str]:
        """The publishers on `topic` newly found foreign by this poll."""
        endpoints = [(p[0], p[1], bytes(p[2]) if len(p) > 2 else None) for p in publishers]
        if len(endpoints) == 1 and endpoints[0][2] is not None \
                and not foreign_publishers(topic, [endpoints[0][:2]], self.agent_name):
            self._own_gids[topic] = endpoints[0][2]
        own_gid = self._own_gids.get(topic)
        endpoints = [e for e in endpoints if not (UNKNOWN_NODE in e[1] and e[2] is not None and e[2] == own_gid)]
        found = foreign_publishers(topic, [e[:2] for e in endpoints], self.agent_name)
        unnamed = [n for n in found if UNKNOWN_NODE in n]
        self._unnamed[topic] = self._unnamed.get(topic, 0) + 1 if unnamed else 0
        new = []
        for name in found:
            if UNKNOWN_NODE in name and self._unnamed[topic] < self.unnamed_polls:
                continue
            if (name, topic) not in self.seen:
                self.seen.add((name, topic))
                new.append(name)
        return new


# ------------------------------------------------------------------------------------------ events
class EventName(str, enum.Enum):
    """header.frame_id of /pong/event, in the order they happen within one tick."""

    SERVE = "serve"
    HIT = "hit"
    MISS = "miss"
    END = "end"  # once, after the last tick, with the session statistics

    def __str__(self) -> str:  # the value, as on the wire
        return self.value


EVENT_NAMES: Dict[Event, EventName] = {Event.SERVE: EventName.SERVE, Event.HIT: EventName.HIT,
                                       Event.MISS: EventName.MISS}
EVENT_ORDER: Dict[str, int] = {e.value: i for i, e in enumerate(EventName)}
EVENT_FIELDS = ("tick", "rally", "rally_hits", "total_hits")


def event_name(event: Event) -> Optional[EventName]:
    return EVENT_NAMES.get(event)


# ------------------------------------------------------------------------------------------ commands
# A command's twist.linear.y in [-1, 1]: above +1/3 is UP, below -1/3 is DOWN, in between STAY, so a bridge
# may send a continuous motor signal (e.g. normalised up-minus-down activity).
CMD_THRESHOLD = 1.0 / 3.0
ACTION_TO_CMD = {Action.UP: 1.0, Action.DOWN: -1.0, Action.STAY: 0.0}


class MalformedMessage(ValueError):
    """A message that breaks the contract. Nodes count and log these, and never crash on them."""


@dataclass(frozen=True)
class SimClock:
    """Tick <-> simulated-time stamp, in integer nanoseconds."""

    tick_s: float = DEFAULT_TICK_S

    @property
    def tick_ns(self) -> int:
        return int(round(self.tick_s * 1e9))

    def stamp(self, tick: int) -> Tuple[int, int]:
        ns = tick * self.tick_ns
        return ns // 1_000_000_000, ns % 1_000_000_000

    def tick(self, sec: int, nanosec: int) -> int:
        ns = sec * 1_000_000_000 + nanosec
        if ns % self.tick_ns:
            raise MalformedMessage(f"stamp {sec}.{nanosec:09d} is not on a tick of {self.tick_ns} ns")
        return ns // self.tick_ns


def _set_stamp(header, clock: SimClock, tick: int) -> None:
    header.stamp.sec, header.stamp.nanosec = clock.stamp(tick)


def stamp_msg(clock: SimClock, tick: int):
    """builtin_interfaces/Time of a tick."""
    from builtin_interfaces.msg import Time

    sec, nanosec = clock.stamp(tick)
    return Time(sec=sec, nanosec=nanosec)


# ------------------------------------------------------------------------------------------ state
# /pong/state's names are GameState's fields in declaration order, then the command latency; each value is
# converted back with its field's type, so the list and the packing cannot drift apart.
_STATE_TYPES = typing.get_type_hints(GameState)
STATE_FIELDS: Tuple[str, ...] = tuple(f.name for f in dataclasses.fields(GameState)) + ("cmd_latency_ms",)


def _from_float(name: str, kind, value: float):
    if kind is float:
        if not math.isfinite(value):
            raise MalformedMessage(f"state field {name} is {value!r}: not finite")
        return value
    if not math.isfinite(value) or value != int(value):
        raise MalformedMessage(f"state field {name} is {value!r}: not a whole number")
    try:
        return kind(int(value))  # int, Phase or Event
    except ValueError:
        raise MalformedMessage(f"state field {name} is {value!r}: not a valid {kind.__name__}") from None


def state_to_msg(state: GameState, clock: SimClock, cmd_latency_ms: float = math.nan):
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, clock, state.tick)
    msg.name = list(STATE_FIELDS)
    msg.position = [float(getattr(state, f)) for f in STATE_FIELDS[:-1]] + [float(cmd_latency_ms)]
    return msg


def state_from_msg(msg) -> GameState:
    values = _named_values(msg, STATE_FIELDS)
    return GameState(**{f: _from_float(f, _STATE_TYPES[f], values[f]) for f in STATE_FIELDS[:-1]})


def event_to_msg(name: EventName, clock: SimClock, tick: int, counters: Dict[str, float]):
    """counters must hold EVENT_FIELDS; extra entries (e.g. the end-of-session statistics) are appended."""
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, clock, tick)
    msg.header.frame_id = EventName(name).value
    names = list(EVENT_FIELDS) + [k for k in counters if k not in EVENT_FIELDS]
    msg.name = names
    msg.position = [float(counters[k]) for k in names]
    return msg


def event_counters(state: GameState) -> Dict[str, float]:
    return {f: getattr(state, f) for f in EVENT_FIELDS}


def _named_values(msg, required: Iterable[str]) -> Dict[str, float]:
    if len(msg.name) != len(msg.position):
        raise MalformedMessage(f"{len(msg.name)} names but {len(msg.position)} values")
    values = dict(zip(msg.name, (float(v) for v in msg.position)))
    missing = [k for k in required if k not in values]
    if missing:
        raise MalformedMessage(f"missing fields {missing}")
    return values


# ------------------------------------------------------------------------------------------ stimulation
def frame_to_msg(frame: Frame, clock: SimClock):
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, clock, frame.tick)
    msg.header.frame_id = FrameKind(frame.kind).value
    msg.name = list(ELECTRODES)
    msg.position = list(frame.rate_hz)
    msg.velocity = list(frame.amplitude_mv)
    msg.effort = list(frame.pulse_width_us)
    return msg


def frame_from_msg(msg, clock: SimClock) -> Frame:
    if tuple(msg.name) != ELECTRODES:
        raise MalformedMessage(f"frame electrodes must be {','.join(ELECTRODES)}")
    n = len(ELECTRODES)
    if not (len(msg.position) == len(msg.velocity) == len(msg.effort) == n):
        raise MalformedMessage(f"frame needs {n} rates, amplitudes and pulse widths")
    try:
        kind = FrameKind(frame_kind(msg.header.frame_id))
    except ValueError:
        raise MalformedMessage(f"unknown frame kind {msg.header.frame_id!r}") from None
    tick = clock.tick(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return Frame(tick, kind, tuple(float(v) for v in msg.position),
                 tuple(float(v) for v in msg.velocity), tuple(float(v) for v in msg.effort))


# ------------------------------------------------------------------------------------------ commands
def cmd_to_msg(action: Action, stamp):
    from geometry_msgs.msg import TwistStamped

    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = Action(action).name.lower()
    msg.twist.linear.y = ACTION_TO_CMD[Action(action)]
    return msg


def motor_to_msg(signal: float, stamp):
    """A continuous motor signal in [-1, 1] (e.g. a bridge's normalised up-minus-down activity)."""
    from geometry_msgs.msg import TwistStamped

    if not (math.isfinite(signal) and -1.0 <= signal <= 1.0):
        raise ValueError(f"motor signal {signal!r} outside [-1, 1]")
    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = "motor"
    msg.twist.linear.y = float(signal)
    return msg


def action_from_cmd(msg) -> Action:
    y = msg.twist.linear.y
    if not math.isfinite(y) or abs(y) > 1.0:
        raise MalformedMessage(f"paddle command linear.y={y!r} outside [-1, 1]")
    if y > CMD_THRESHOLD:
        return Action.UP
    if y < -CMD_THRESHOLD:
        return Action.DOWN
    return Action.STAY


def diagnostics_to_msg(values: Dict[str, float], stamp):
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = NodeRole.AGENT.value
    msg.name = list(values)
    msg.position = [float(v) for v in values.values()]
    return msg


def clock_to_msg(clock: SimClock, tick: int):
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = clock.stamp(tick)
    return msg


# ------------------------------------------------------------------------------------------ neuron bridge
# Cortical Labs' MEA: 8 x 8 electrodes, channel = column * 8 + row; the count is the hardware's (cl_bridge.hardware,
# a core below this contract, the one place it is written)
CL_CHANNEL_COUNT = CHANNEL_COUNT
CL_CHANNELS: Tuple[str, ...] = tuple(f"ch{i}" for i in range(CL_CHANNEL_COUNT))


@dataclass(frozen=True)
class DeliveredPulse:
    """One biphasic pulse as delivered: channel, onset inside the frame's window, width and current of the
    first (cathodic) phase; the second phase is its mirror."""

    channel: int
    at_us: float
    phase_us: float
    current_ua: float


def spikes_to_msg(counts, stamp):
    from sensor_msgs.msg import JointState

    if len(counts) != CL_CHANNEL_COUNT:
        raise ValueError(f"spike counts need {CL_CHANNEL_COUNT} channels, got {len(counts)}")
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(CL_CHANNELS)
    msg.position = [float(n) for n in counts]
    return msg


def spikes_from_msg(msg) -> Tuple[int, ...]:
    """The per-channel spike counts of one window; a message that is not 64 whole counts >= 0 is malformed."""
    if tuple(msg.name) != CL_CHANNELS or len(msg.position) != CL_CHANNEL_COUNT:
        raise MalformedMessage(f"spike counts need the {CL_CHANNEL_COUNT} channels ch0..ch63")
    counts = []
    for v in msg.position:
        if not math.isfinite(v) or v < 0 or v != int(v):
            raise MalformedMessage(f"spike count {v!r} is not a whole number >= 0")
        counts.append(int(v))
    return tuple(counts)


def stim_to_msg(pulses: Iterable[DeliveredPulse], kind: FrameKind, stamp):
    from sensor_msgs.msg import JointState

    pulses = list(pulses)
    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = FrameKind(kind).value
    msg.name = [CL_CHANNELS[p.channel] for p in pulses]
    msg.position = [float(p.current_ua) for p in pulses]
    msg.velocity = [float(p.at_us) for p in pulses]
    msg.effort = [float(p.phase_us) for p in pulses]
    return msg


def stim_from_msg(msg) -> Tuple[FrameKind, List[DeliveredPulse]]:
    n = len(msg.name)
    if not (len(msg.position) == len(msg.velocity) == len(msg.effort) == n):
        raise MalformedMessage("delivered stimulation needs a current, onset and width per pulse")
    try:
        kind = FrameKind(frame_kind(msg.header.frame_id))
        channels = [CL_CHANNELS.index(name) for name in msg.name]
    except ValueError:
        raise MalformedMessage(f"bad delivered stimulation ({msg.header.frame_id!r}, {list(msg.name)[:3]}...)") \
            from None
    values = list(zip(msg.position, msg.velocity, msg.effort))
    if not all(math.isfinite(v) for triple in values for v in triple):
        raise MalformedMessage("delivered stimulation with a value that is not finite")
    return kind, [DeliveredPulse(ch, at, width, current) for ch, (current, at, width) in zip(channels, values)]
