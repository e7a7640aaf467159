"""The non-adaptive (Corradini et al. 2003) law of the neuroadaptive controller as a plain rclpy
node: the controller of a run whose controller slot is reached over ROS 2.

    examples/ros2/run-node.sh nominal_controller_node.py SCENARIO [--namespace NS]
        [--misbehave N] [--answer-delay-ms D] [--report OUT.json] [--seconds S] [--idle-end S]

Node `nominal_controller` in NS (default: the scenario's `ros2.controller.namespace`, else
/neuroadaptive/controller). Every tick the run
publishes, all with the tick's stamp (the tick's identity):

- `odom` (nav_msgs/Odometry): the robot's pose of the tick (position x, y);
- `reference` (nav_msgs/Odometry): the reference of the tick (position x_r, y_r; twist linear.x
  = v_r, angular.z = w_r);
- `heading` (geometry_msgs/Vector3Stamped): vector.x = θ, vector.y = θ_r, exact and unwrapped
  (a quaternion would carry them rounded, modulo 2π).

When the three of a stamp are in, the node computes the law of examples/python/nominal_law.py
exactly as examples/python/nominal_controller.py does (so its commands are bit for bit the Rust
controller's; a non-finite input holds the last command, initially (0, 0)) and publishes
geometry_msgs/TwistStamped on `cmd_vel` with the same stamp, frame base_link, twist linear.x = v,
angular.z = w. Pending inputs older than an answered stamp are dropped. Every topic is reliable,
keep last 10. It prints `nominal_controller_node: ready` once its subscriptions and publisher
exist, and ends with exit 0 on SIGINT/SIGTERM, after --seconds, or when no input came for
--idle-end seconds once some did. A bad scenario: a message naming the file and field, exit 2.

For tests of the other side:
- `--answer-delay-ms D` sleeps D ms before answering each tick (late answers);
- `--misbehave N`, on every N-th answered tick, first publishes (a) an answer with v = NaN,
  (b) one with a stamp never sent (the tick's + 1 ns), (c) a stale one (the stamp and command of
  the tick answered 3 ticks earlier), (d) bytes that are no TwistStamped (a CDR header and 3
  bytes), then the correct answer, then (e) a repeat of the stamp with v + 1;
- `--report OUT.json` writes at the end {"answered", "misbehaved": {"nan", "unknown_stamp",
  "stale", "garbage", "repeated"}, "first_answer_stamp": [sec, nsec], "last_answer_stamp"}.

`ROS_DOMAIN_ID` picks the domain, as for any ROS 2 program.
"""

import argparse
import collections
import gc
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "python"))
from nominal_law import (BadInput, NominalLaw, load_scenario,  # noqa: E402
                         read_scenario, tracking_error)

from rclpy.node import Node  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from geometry_msgs.msg import TwistStamped, Vector3Stamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from node_life import (EXIT_BAD_INPUT, QOS, add_lifetime_args, run_node,  # noqa: E402
                       scenario_namespace)

NAME = "nominal_controller_node"
DEFAULT_NAMESPACE = "/neuroadaptive/controller"
# Stamps waiting for their other inputs (a tick whose input never comes is dropped once a later
# tick is answered, or when this many are waiting).
MAX_PENDING = 64
# Bytes that are no TwistStamped: a CDR little-endian encapsulation header, then 3 bytes (Fast
# DDS pads the payload to 4 bytes: readers get 00 01 00 00 01 02 03 00, and fail to decode it).
GARBAGE = b"\x00\x01\x00\x00\x01\x02\x03"
ODOM, REFERENCE, HEADING = 0, 1, 2


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path, help="scenario file (timing.period_s, "
                        "controller.poles, ros2.controller.namespace)")
    parser.add_argument("--namespace", help=f"the node's namespace (default: the scenario's, "
                        f"else {DEFAULT_NAMESPACE})")
    parser.add_argument("--misbehave", type=int, metavar="N",
                        help="on every N-th answered tick, also send wrong answers")
    parser.add_argument("--answer-delay-ms", type=float, default=0.0, metavar="D",
                        help="sleep D ms before answering each tick")
    add_lifetime_args(parser, "input")
    args = parser.parse_args(argv)
    if args.misbehave is not None and args.misbehave < 1:
        parser.error("--misbehave N needs N >= 1")
    if args.answer_delay_ms < 0:
        parser.error("--answer-delay-ms needs D >= 0")
    return args


def key_of(stamp):
    return stamp.sec, stamp.nanosec


def as_time(key) -> Time:
    return Time(sec=key[0], nanosec=key[1])


class Controller:
    """Pairs the three inputs of a stamp and answers it."""

    def __init__(self, node: Node, law: NominalLaw, misbehave, answer_delay_s: float):
        self.law = law
        self.misbehave = misbehave
        self.answer_delay_s = answer_delay_s
        self.publisher = node.create_publisher(TwistStamped, "cmd_vel", QOS)
        self.pending = {}
        self.answered_key = None
        self.last_command = (0.0, 0.0)
        self.answered = 0
        self.first_key = None
        # (stamp, v, w) of the latest answers, for the stale answer of --misbehave.
        self.history = collections.deque(maxlen=3)
        self.misbehaved = {"nan": 0, "unknown_stamp": 0, "stale": 0, "garbage": 0,
                           "repeated": 0}
        self.last_input = None
        self.collected_at = time.monotonic()
        self.out = TwistStamped()
        self.out.header.frame_id = "base_link"
        node.create_subscription(Odometry, "odom", lambda m: self.offer(ODOM, m), QOS)
        node.create_subscription(Odometry, "reference", lambda m: self.offer(REFERENCE, m), QOS)
        node.create_subscription(Vector3Stamped, "heading", lambda m: self.offer(HEADING, m),
                                 QOS)

    def offer(self, which: int, message):
        self.last_input = time.monotonic()
        key = key_of(message.header.stamp)
        if self.answered_key is not None and key <= self.answered_key:
            return  # a tick already answered (or older)
        entry = self.pending.get(key)
        if entry is None:
            if len(self.pending) >= MAX_PENDING:
                del self.pending[min(self.pending)]
            entry = self.pending[key] = [None, None, None]
        entry[which] = message
        if entry[ODOM] is not None and entry[REFERENCE] is not None \
                and entry[HEADING] is not None:
            for older in [k for k in self.pending if k <= key]:
                del self.pending[older]
            self.answer(key, *entry)

    def answer(self, key, odom, reference, heading):
        position, reference_position = odom.pose.pose.position, reference.pose.pose.position
        e = tracking_error(position.x, position.y, heading.vector.x,
                           reference_position.x, reference_position.y, heading.vector.y)
        v_r, w_r = reference.twist.twist.linear.x, reference.twist.twist.angular.z
        finite = all(math.isfinite(c) for c in e) and math.isfinite(v_r) and math.isfinite(w_r)
        if finite:
            self.last_command = self.law.command(e, v_r, w_r)
        v, w = self.last_command
        self.answered_key = key
        self.answered += 1
        if self.first_key is None:
            self.first_key = key
        if self.answer_delay_s > 0:
            time.sleep(self.answer_delay_s)
        misbehave = self.misbehave is not None and self.answered % self.misbehave == 0
        stamp = odom.header.stamp
        if misbehave:
            self.wrong_answers(key, stamp, v, w)
        self.send(stamp, v, w)
        if misbehave:
            self.send(stamp, v + 1.0, w)
            self.misbehaved["repeated"] += 1
        self.history.append((key, v, w))

    def wrong_answers(self, key, stamp, v, w):
        self.send(stamp, math.nan, w)
        self.misbehaved["nan"] += 1
        sec, nanosec = key[0], key[1] + 1
        if nanosec >= 1_000_000_000:
            sec, nanosec = sec + 1, nanosec - 1_000_000_000
        self.send(as_time((sec, nanosec)), v, w)
        self.misbehaved["unknown_stamp"] += 1
        if len(self.history) == self.history.maxlen:  # the tick answered 3 ticks earlier
            stale_key, stale_v, stale_w = self.history[0]
            self.send(as_time(stale_key), stale_v, stale_w)
            self.misbehaved["stale"] += 1
        self.publisher.publish(GARBAGE)
        self.misbehaved["garbage"] += 1

    def send(self, stamp, v, w):
        out = self.out
        out.header.stamp = stamp
        out.twist.linear.x = v
        out.twist.angular.z = w
        self.publisher.publish(out)

    def after_spin(self, now: float):
        """A pass of the cycle collector once a second (see `main`)."""
        if now - self.collected_at > 1.0:
            gc.collect()
            self.collected_at = now

    def report(self):
        last = self.answered_key if self.answered else None
        return {"answered": self.answered, "misbehaved": self.misbehaved,
                "first_answer_stamp": list(self.first_key) if self.first_key else None,
                "last_answer_stamp": list(last) if last else None}


def main(argv) -> int:
    args = parse_args(argv)
    try:
        period, poles, _divergence_limit = load_scenario(args.scenario, standby=False)
        namespace = args.namespace
        if namespace is None:
            namespace = scenario_namespace(args.scenario, read_scenario(args.scenario),
                                           "controller", DEFAULT_NAMESPACE, BadInput)
    except BadInput as e:
        print(f"{NAME}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    law = NominalLaw(poles, period)

    def make(node: Node):
        controller = Controller(node, law, args.misbehave, args.answer_delay_ms / 1000.0)
        # Reference counting frees every per-tick object (the executor's per-callback objects
        # make no cycles: measured); the cycle collector would only add pauses. A pass once a
        # second (after_spin), over the few objects made since the freeze, frees any cycle.
        gc.collect()
        gc.freeze()
        gc.disable()
        return controller

    return run_node(NAME, "nominal_controller", namespace, make, args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
