"""The topic contract: names, types, QoS, and the message <-> core conversions.

Every node, the recorder, the analysis and any bridge speak through this module. Only common_interfaces
types are used; where a topic carries named numeric channels with a stamp, sensor_msgs/JointState is the
carrier (names + values). Stamps are SIMULATED time: tick k is stamped k * tick_ns exactly, so a stamp
identifies its tick without any float rounding.

| topic              | type                        | carries                                                          |
|--------------------|-----------------------------|------------------------------------------------------------------|
| /pong/state        | sensor_msgs/JointState      | name = STATE_FIELDS, position = their values (px, px/step, ...)  |
| /pong/event        | sensor_msgs/JointState      | frame_id = serve/hit/miss/end, name = EVENT_FIELDS (counters)    |
| /stim/frame        | sensor_msgs/JointState      | frame_id = kind, name = electrodes, position = rate (Hz),        |
|                    |                             | velocity = amplitude (mV), effort = pulse width (us per phase)   |
| /paddle/cmd        | geometry_msgs/TwistStamped  | stamp = stamp of the frame answered, twist.linear.y in [-1, 1]   |
| /agent/diagnostics | sensor_msgs/JointState      | stamp = stamp of the frame answered, name = keys, position = val |
| /clock             | rosgraph_msgs/Clock         | simulated time of the latest tick                                |
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, Iterable, Optional, Tuple

from pong_game_node.game import DEFAULT_TICK_S, Action, Event, GameState, Phase
from stim_encoder.encoding import ELECTRODES, Frame

STATE_TOPIC = "/pong/state"
EVENT_TOPIC = "/pong/event"
FRAME_TOPIC = "/stim/frame"
CMD_TOPIC = "/paddle/cmd"
DIAGNOSTICS_TOPIC = "/agent/diagnostics"
CLOCK_TOPIC = "/clock"

# topic -> (ROS type name, python import path)
TOPIC_TYPES: Dict[str, Tuple[str, str]] = {
    STATE_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    EVENT_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    FRAME_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    CMD_TOPIC: ("geometry_msgs/msg/TwistStamped", "geometry_msgs.msg:TwistStamped"),
    DIAGNOSTICS_TOPIC: ("sensor_msgs/msg/JointState", "sensor_msgs.msg:JointState"),
    CLOCK_TOPIC: ("rosgraph_msgs/msg/Clock", "rosgraph_msgs.msg:Clock"),
}

STATE_FIELDS = ("tick", "phase", "ball_x", "ball_y", "ball_vx", "ball_vy", "paddle_y", "paddle_v",
                "event", "rally", "rally_hits", "total_hits", "cmd_latency_ms")
EVENT_FIELDS = ("tick", "rally", "rally_hits", "total_hits")
EVENT_NAMES = {Event.SERVE: "serve", Event.HIT: "hit", Event.MISS: "miss"}

# QoS of every rig topic: reliable, volatile, keep-last with a depth that absorbs the bursts of the
# post-miss wait (the game does not wait for the agent there).
QOS_DEPTH = 1000

# A command's twist.linear.y in [-1, 1]: above +1/3 is UP, below -1/3 is DOWN, in between STAY, so a bridge
# may send a continuous motor signal (e.g. normalised up-minus-down activity).
CMD_THRESHOLD = 1.0 / 3.0
ACTION_TO_CMD = {Action.UP: 1.0, Action.DOWN: -1.0, Action.STAY: 0.0}


class MalformedMessage(ValueError):
    """A message that breaks the contract. Nodes count and log these, and never crash on them."""


def rig_qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QOS_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def qos_metadata_yaml() -> str:
    """The offered QoS in rosbag2's channel-metadata form (history 1 = keep last, reliability 1 = reliable,
    durability 2 = volatile, liveliness 1 = automatic; infinite durations as rosbag2 writes them)."""
    inf = "{sec: 2147483647, nsec: 4294967295}"
    return (f"- history: 1\n  depth: {QOS_DEPTH}\n  reliability: 1\n  durability: 2\n"
            f"  deadline: {inf}\n  lifespan: {inf}\n  liveliness: 1\n  liveliness_lease_duration: {inf}\n"
            "  avoid_ros_namespace_conventions: false\n")


def import_type(topic: str):
    module, cls = TOPIC_TYPES[topic][1].split(":")
    return getattr(__import__(module, fromlist=[cls]), cls)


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


# ------------------------------------------------------------------------------------------ state and events
def state_to_msg(state: GameState, clock: SimClock, cmd_latency_ms: float = math.nan):
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, clock, state.tick)
    msg.name = list(STATE_FIELDS)
    msg.position = [float(state.tick), float(state.phase), state.ball_x, state.ball_y, state.ball_vx,
                    state.ball_vy, state.paddle_y, state.paddle_v, float(state.event), float(state.rally),
                    float(state.rally_hits), float(state.total_hits), float(cmd_latency_ms)]
    return msg


def state_from_msg(msg) -> GameState:
    values = _named_values(msg, STATE_FIELDS)
    try:
        return GameState(tick=int(values["tick"]), phase=Phase(int(values["phase"])), ball_x=values["ball_x"],
                         ball_y=values["ball_y"], ball_vx=values["ball_vx"], ball_vy=values["ball_vy"],
                         paddle_y=values["paddle_y"], paddle_v=values["paddle_v"],
                         event=Event(int(values["event"])), rally=int(values["rally"]),
                         rally_hits=int(values["rally_hits"]), total_hits=int(values["total_hits"]))
    except (ValueError, OverflowError) as exc:
        raise MalformedMessage(f"bad game state: {exc}") from None


def event_to_msg(kind: str, clock: SimClock, tick: int, counters: Dict[str, float]):
    """counters must hold EVENT_FIELDS; extra entries (e.g. the end-of-session statistics) are appended."""
    from sensor_msgs.msg import JointState

    msg = JointState()
    _set_stamp(msg.header, clock, tick)
    msg.header.frame_id = kind
    names = list(EVENT_FIELDS) + [k for k in counters if k not in EVENT_FIELDS]
    msg.name = names
    msg.position = [float(counters[k]) for k in names]
    return msg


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
    msg.header.frame_id = frame.kind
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
    tick = clock.tick(msg.header.stamp.sec, msg.header.stamp.nanosec)
    return Frame(tick, msg.header.frame_id, tuple(float(v) for v in msg.position),
                 tuple(float(v) for v in msg.velocity), tuple(float(v) for v in msg.effort))


# ------------------------------------------------------------------------------------------ commands
def cmd_to_msg(action: Action, stamp):
    from geometry_msgs.msg import TwistStamped

    msg = TwistStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = Action(action).name.lower()
    msg.twist.linear.y = ACTION_TO_CMD[Action(action)]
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
    msg.header.frame_id = "agent"
    msg.name = list(values)
    msg.position = [float(v) for v in values.values()]
    return msg


def clock_to_msg(clock: SimClock, tick: int):
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = clock.stamp(tick)
    return msg


def event_counters(state: GameState) -> Dict[str, float]:
    return {"tick": state.tick, "rally": state.rally, "rally_hits": state.rally_hits,
            "total_hits": state.total_hits}


def event_name(event: Event) -> Optional[str]:
    return EVENT_NAMES.get(event)
