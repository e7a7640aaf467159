"""A second ROS 2 node answering in the controller's place: it takes every tick's `odom` and, after
the first N, publishes its own answer on `cmd_vel` with the tick's stamp (v = 9, w = −9). What a
run whose controller is reached over ROS 2 must not apply (two writers on one topic are allowed
in ROS 2: DDS has no single-publisher rule).

    examples/ros2/run-node.sh rogue_answers.py [--namespace NS] [--after N] [--report OUT.json]
        [--seconds S] [--idle-end S]

Node `rogue` in NS (default /neuroadaptive/controller, where nominal_controller_node.py answers);
`odom` nav_msgs/Odometry in, `cmd_vel` geometry_msgs/TwistStamped out, both reliable, keep last
10. It prints `rogue_answers: ready` once both exist, and ends with exit 0 on SIGINT/SIGTERM,
after --seconds (600), or when no odom came for --idle-end seconds once some did. --report
writes {"sent": n}. `ROS_DOMAIN_ID` picks the domain, as for any ROS 2 program.
"""

import argparse
import json
import signal
import sys
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.signals import SignalHandlerOptions
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry

NAME = "rogue_answers"
DEFAULT_NAMESPACE = "/neuroadaptive/controller"
QOS = QoSProfile(depth=10)
ROGUE_V, ROGUE_W = 9.0, -9.0


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    parser.add_argument("--after", type=int, default=50, metavar="N",
                        help="answer every odom after the first N")
    parser.add_argument("--report", type=Path, metavar="OUT.json")
    parser.add_argument("--seconds", type=float, default=600.0, help="end after this long")
    parser.add_argument("--idle-end", type=float, metavar="S",
                        help="end when no odom came for S seconds, once some did")
    args = parser.parse_args(argv)
    if args.after < 0:
        parser.error("--after needs N >= 0")
    return args


def install_stop_flag():
    stop = {"requested": False}

    def handler(_signum, _frame):
        stop["requested"] = True

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, handler)
    return stop


def main(argv) -> int:
    args = parse_args(argv)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = install_stop_flag()
    try:
        node = Node("rogue", namespace=args.namespace)
    except Exception as e:  # an invalid namespace
        print(f"{NAME}: cannot create the node in namespace {args.namespace!r}: {e}",
              file=sys.stderr)
        rclpy.shutdown()
        return 2
    publisher = node.create_publisher(TwistStamped, "cmd_vel", QOS)
    state = {"seen": 0, "sent": 0, "last_input": None}
    out = TwistStamped()
    out.header.frame_id = "base_link"
    out.twist.linear.x = ROGUE_V
    out.twist.angular.z = ROGUE_W

    def on_odom(message):
        state["last_input"] = time.monotonic()
        state["seen"] += 1
        if state["seen"] <= args.after:
            return
        out.header.stamp = message.header.stamp
        publisher.publish(out)
        state["sent"] += 1

    node.create_subscription(Odometry, "odom", on_odom, QOS)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(f"{NAME}: ready", flush=True)
    started = time.monotonic()
    try:
        while not stop["requested"]:
            executor.spin_once(timeout_sec=0.1)
            now = time.monotonic()
            if now - started > args.seconds:
                break
            if args.idle_end is not None and state["last_input"] is not None \
                    and now - state["last_input"] > args.idle_end:
                break
    finally:
        if args.report is not None:
            args.report.write_text(json.dumps({"sent": state["sent"]}) + "\n")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
