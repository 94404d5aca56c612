"""A complete minimal bridge: takes the rig's stimulation and plays, as a hardware or neuron bridge would.

Pure rclpy and common_interfaces, nothing from this project, so it shows the whole topic contract:
  /stim/frame  (sensor_msgs/JointState)       in:  frame_id = kind; name = s0..s7, p0..p7; position = rate (Hz)
  /paddle/cmd  (geometry_msgs/TwistStamped)   out: one per `sensory` or `none` frame, with that frame's stamp;
                                                   twist.linear.y in [-1, 1] (> 1/3 up, < -1/3 down)
Its "culture" is a reflex: move towards the lit sensory electrode from the lit proprioceptive one.

Start `rig run --agent external --external-node bridge`, then run this with the environment it prints:
    env ROS_DOMAIN_ID=... ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ... python examples/minimal_bridge.py
"""
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

# the rig's QoS on every topic: reliable, volatile, keep-last 1000
QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)


def lit(frame: JointState, group: str):
    """Index of the stimulated electrode of a group ('s' sensory, 'p' proprioceptive), or None."""
    for name, rate in zip(frame.name, frame.position):
        if name.startswith(group) and rate > 0:
            return int(name[1:])
    return None


class MinimalBridge(Node):
    def __init__(self) -> None:
        super().__init__("bridge")  # the name `rig run --external-node` declares
        self.cmd_pub = self.create_publisher(TwistStamped, "/paddle/cmd", QOS)
        self.create_subscription(JointState, "/stim/frame", self.on_frame, QOS)

    def on_frame(self, frame: JointState) -> None:
        if frame.header.frame_id not in ("sensory", "none"):
            return  # feedback (predictable = hit, unpredictable = miss): a culture would learn from it
        ball, paddle = lit(frame, "s"), lit(frame, "p")
        cmd = TwistStamped()
        cmd.header.stamp = frame.header.stamp  # answers exactly this frame's tick
        if ball is not None and paddle is not None and ball != paddle:
            cmd.twist.linear.y = 1.0 if ball > paddle else -1.0
        self.cmd_pub.publish(cmd)


def main() -> None:
    rclpy.init()
    node = MinimalBridge()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
