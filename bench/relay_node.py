"""The latency baseline: subscribes to u, y, theta like the observer, pairs them by stamp in a
dict, and publishes one JointState per completed sample on `relay` - no math."""
import sys

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState

sys.path.insert(0, __import__("os").path.dirname(__import__("os").path.dirname(__file__)))
from apo_ros.ros.messages import VECTOR_QOS  # noqa: E402


class Relay(Node):
    def __init__(self):
        super().__init__("relay")
        self.pending = {}
        self.pub = self.create_publisher(JointState, "relay", VECTOR_QOS)
        self.out = JointState()
        for t in ("u", "y", "theta"):
            self.create_subscription(JointState, t, self._cb(t), VECTOR_QOS)

    def _cb(self, topic):
        def cb(msg):
            st = msg.header.stamp
            key = (st.sec, st.nanosec)
            slot = self.pending.setdefault(key, set())
            slot.add(topic)
            if len(slot) == 3:
                del self.pending[key]
                for k in [k for k in self.pending if k < key]:
                    del self.pending[k]
                self.out.header.stamp = st
                self.pub.publish(self.out)
        return cb


def main():
    rclpy.init(args=sys.argv)
    node = Relay()
    ex = EventsExecutor()
    ex.add_node(node)
    try:
        while rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        if rclpy.ok():
            rclpy.shutdown()


if __name__ == "__main__":
    main()
