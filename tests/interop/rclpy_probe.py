"""An rclpy haptic-rig stand-in: publishes PoseStamped poses that press the ball of
`box_rig` into the block at 1 kHz and prints the wrenches it gets back.

Runs in a ROS 2 Jazzy environment (the compose file's `probe` service); rclpy is not
installable on the development machines, where tests/interop/ros_loopback.py does the
same over Cyclone DDS directly.
"""
import math
import time

import rclpy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy


class Probe(Node):
    def __init__(self):
        super().__init__("palpate_probe")
        qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1)
        self.pub = self.create_publisher(PoseStamped, "/palpate/tool/probe/pose", qos)
        self.sub = self.create_subscription(WrenchStamped, "/palpate/tool/probe/wrench", self.on_wrench, 10)
        self.t0 = time.time()
        self.n = 0
        self.timer = self.create_timer(0.001, self.tick)

    def tick(self):
        t = time.time() - self.t0
        depth = 3e-3 * 0.5 * (1 - math.cos(min(t, 4.0) * math.pi / 2))  # 0 to 3 mm and back
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = "world"
        msg.pose.position.x = 0.02
        msg.pose.position.y = 0.02
        msg.pose.position.z = 0.02 + 0.008 - depth
        msg.pose.orientation.w = 1.0
        self.pub.publish(msg)

    def on_wrench(self, w):
        self.n += 1
        if self.n % 500 == 0:
            f = w.wrench.force
            print(f"wrench {self.n}: force ({f.x:+.4f}, {f.y:+.4f}, {f.z:+.4f}) N, stamp {w.header.stamp.sec}.{w.header.stamp.nanosec:09d}", flush=True)


def main():
    rclpy.init()
    node = Probe()
    end = time.time() + 20
    while rclpy.ok() and time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.01)
    print(f"received {node.n} wrenches")
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
