"""A misbehaving participant for the tests: floods the rig's inputs with malformed messages.

Run with the rig's loopback environment; publishes until killed:
  /paddle/cmd   NaN, infinite and out-of-range linear.y; stamps off the tick grid
  /stim/frame   NaN rates, wrong electrode lists, unknown kinds, stamps off the tick grid
  /pong/state   states missing fields or with mismatched names / values
"""
import math
import sys

import rclpy
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from rig_interfaces import contract as c
from rig_interfaces.qos import rig_qos


def main() -> None:
    rclpy.init(args=sys.argv)
    node = rclpy.create_node("rogue")
    qos = rig_qos()
    cmd = node.create_publisher(TwistStamped, c.CMD_TOPIC, qos)
    frame = node.create_publisher(JointState, c.FRAME_TOPIC, qos)
    state = node.create_publisher(JointState, c.STATE_TOPIC, qos)
    k = [0]

    def flood() -> None:
        k[0] += 1
        m = TwistStamped()
        m.header.stamp.sec, m.header.stamp.nanosec = 1, 7  # not on any tick
        m.twist.linear.y = (math.nan, math.inf, 3.0, -2.0)[k[0] % 4]
        cmd.publish(m)
        m2 = TwistStamped()  # on the tick grid (tick 0) but NaN: rejected for its value
        m2.twist.linear.y = math.nan
        cmd.publish(m2)
        f = JointState()
        f.header.frame_id = ("sensory", "banana")[k[0] % 2]
        f.name = ["s0", "p0"] if k[0] % 3 == 0 else [f"s{i}" for i in range(8)] + [f"p{i}" for i in range(8)]
        f.position = [math.nan] * len(f.name)
        f.velocity = [75.0] * len(f.name)
        f.effort = [200.0] * len(f.name)
        frame.publish(f)
        s = JointState()
        s.name = ["tick", "ball_x"]
        s.position = [1.0]
        state.publish(s)

    node.create_timer(0.01, flood)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass


if __name__ == "__main__":
    main()
