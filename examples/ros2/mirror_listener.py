"""A ROS 2 node (rclpy) that listens to a run's mirror (`monitor --ros2`) and writes what it got.

    target/ros2-venv/bin/python examples/ros2/mirror_listener.py [--namespace /] [--seconds 60] OUT.json

It subscribes to every topic of the mirror with the QoS the mirror offers (docs/ros2.md), keeps
every message, and stops when /diagnostics says the run is over (or after --seconds, or when
nothing came for --idle-end seconds). OUT.json
then has the graph as it saw it while the mirror was up (nodes, topics and their types) and every
message, floats as Python writes them (shortest round trip, so they read back bit for bit). The
tests compare it with the run's trace.csv and run.mcap. `ROS_DOMAIN_ID` picks the domain, as for
any ROS 2 program.
"""

import argparse
import json
import time

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry, Path

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)
# A deeper queue than the publisher's keeps what a slow spin would otherwise lose.
SENSOR = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp(header):
    return [header.stamp.sec, header.stamp.nanosec, header.frame_id]


def pose(p):
    return [p.position.x, p.position.y, p.position.z,
            p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]


def twist(t):
    return [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("out")
    parser.add_argument("--namespace", default="/")
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--idle-end", type=float, default=5.0,
                        help="stop when nothing came for this long, once something did")
    args = parser.parse_args()
    ns = "" if args.namespace.strip("/") == "" else "/" + args.namespace.strip("/")

    rclpy.init()
    node = Node("mirror_listener")
    got = {"odom": [], "reference/pose": [], "command/controller": [], "command/applied": [],
           "path/robot": [], "path/reference": [], "/diagnostics": []}
    graph = {}
    ended = []

    last = []

    def keep(topic, row):
        got[topic].append(row)
        last[:] = [time.monotonic()]

    node.create_subscription(
        Odometry, f"{ns}/odom",
        lambda m: keep("odom", stamp(m.header) + [m.child_frame_id] + pose(m.pose.pose)
                       + twist(m.twist.twist) + [max(map(abs, m.pose.covariance))]), SENSOR)
    node.create_subscription(
        PoseStamped, f"{ns}/reference/pose",
        lambda m: keep("reference/pose", stamp(m.header) + pose(m.pose)), SENSOR)
    for topic in ["command/controller", "command/applied"]:
        node.create_subscription(
            TwistStamped, f"{ns}/{topic}",
            lambda m, topic=topic: keep(topic, stamp(m.header) + twist(m.twist)), SENSOR)
    for topic in ["path/robot", "path/reference"]:
        node.create_subscription(
            Path, f"{ns}/{topic}",
            lambda m, topic=topic: keep(topic, stamp(m.header) + [len(m.poses)]
                                        + (pose(m.poses[-1].pose) if m.poses else [])), LATCHED)

    def diagnostics(m):
        for status in m.status:
            values = {kv.key: kv.value for kv in status.values}
            keep("/diagnostics", {"level": int.from_bytes(status.level, "little")
                                  if isinstance(status.level, bytes) else int(status.level),
                                  "name": status.name, "message": status.message,
                                  "hardware_id": status.hardware_id, "values": values})
            if not graph:
                print("mirror_listener: first report", flush=True)
                graph["nodes"] = sorted(node.get_node_names_and_namespaces())
                graph["topics"] = {name: types for name, types in node.get_topic_names_and_types()}
            if values.get("state") not in (None, "running", "unknown"):
                ended.append(time.monotonic())

    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics, RELIABLE)

    started = time.monotonic()

    def done():
        now = time.monotonic()
        # After the final report, until nothing more came for half a second (messages still on
        # their way, or queued).
        return (now - started > args.seconds or (ended and now - last[0] > 0.5)
                or (last and now - last[0] > args.idle_end))

    while not done():
        rclpy.spin_once(node, timeout_sec=0.05)
    with open(args.out, "w") as out:
        json.dump({"graph": graph, "messages": got, "ended": bool(ended)}, out)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
