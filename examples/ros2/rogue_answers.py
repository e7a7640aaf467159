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
import sys
import time

from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Odometry

from node_life import QOS, add_lifetime_args, run_node

NAME = "rogue_answers"
DEFAULT_NAMESPACE = "/neuroadaptive/controller"
ROGUE_V, ROGUE_W = 9.0, -9.0


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE)
    parser.add_argument("--after", type=int, default=50, metavar="N",
                        help="answer every odom after the first N")
    add_lifetime_args(parser, "odom")
    args = parser.parse_args(argv)
    if args.after < 0:
        parser.error("--after needs N >= 0")
    return args


class Rogue:
    """Answers every odom after the first `after` with its own command, under the odom's stamp."""

    def __init__(self, node, after: int):
        self.after = after
        self.seen = self.sent = 0
        self.last_input = None
        self.publisher = node.create_publisher(TwistStamped, "cmd_vel", QOS)
        self.out = TwistStamped()
        self.out.header.frame_id = "base_link"
        self.out.twist.linear.x = ROGUE_V
        self.out.twist.angular.z = ROGUE_W
        node.create_subscription(Odometry, "odom", self.on_odom, QOS)

    def on_odom(self, message):
        self.last_input = time.monotonic()
        self.seen += 1
        if self.seen <= self.after:
            return
        self.out.header.stamp = message.header.stamp
        self.publisher.publish(self.out)
        self.sent += 1

    def report(self):
        return {"sent": self.sent}


def main(argv) -> int:
    args = parse_args(argv)
    return run_node(NAME, "rogue", args.namespace, lambda node: Rogue(node, args.after), args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
