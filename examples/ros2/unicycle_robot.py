"""A unicycle robot as a plain rclpy node, with the paper's kinematics: what a run's plant slot can
drive over ROS 2 as it would drive a real robot (`cmd_vel` in, `odom` out).

    examples/ros2/run-node.sh unicycle_robot.py SCENARIO [--namespace NS] [--free-running]
        [--stamped] [--start X Y THETA] [--silent-after S --silent-for D] [--odom-delay-ms D]
        [--report OUT.json] [--seconds S] [--idle-end S]

Node `unicycle` in NS (default: the scenario's `ros2.robot.namespace`, else /robot). It
subscribes `cmd_vel` (geometry_msgs/Twist; geometry_msgs/TwistStamped with --stamped or the
scenario's `ros2.robot.cmd_vel` = "twist_stamped"). Each command received moves it by one Euler step of eq (7) without noise,

    q ← q + c·T·[v cos θ, v sin θ, w],

T = `timing.period_s`, c the `period_scale` of the scenario's `[[plant.model_changes]]` in force
(their `at_s` counted from the first cmd_vel; 1 before), and it publishes its new pose at once:
the paper's discrete plant, pose k+1 the step from pose k under command k, on the loop's tick (a
non-finite command is ignored). When no command came for a tick and a half it goes on with the
last one (as a robot does until its cmd_vel timeout), and without one it publishes its pose every
T, so the odometry flows before the first command and after the last. With `--free-running` it moves on
its own timer instead, every T, with the latest command (zero when none came for 0.5 s, the
usual cmd_vel timeout), as a robot with its own control loop does: its odometry then lags the
loop's commands by up to a tick, which the paper's model does not have. Odometry:
nav_msgs/Odometry on `odom`, stamp the node's clock at the measurement, frame odom → base_link,
position (x, y, 0), orientation (0, 0, sin θ/2, cos θ/2), twist linear.x = v, angular.z = w
(what it applied). Both topics reliable, keep last 10. It starts at the scenario's reference at t = 0 (eq 37, the heading
of its first chord, as src/paper/reference.rs), or at --start.

- `--silent-after S --silent-for D`: from S seconds after the first cmd_vel, publishes no odom
  for D seconds (it keeps moving);
- `--odom-delay-ms D`: publishes each odom D ms after it was measured (the stamp stays the
  measurement's);
- `--report OUT.json` writes at the end {"odom_published", "cmd_vel_received",
  "cmd_vel_ignored", "max_abs_v", "max_abs_w", "final_pose": [x, y, θ], "last_cmd_vel": [v, w]}.

It prints `unicycle_robot: ready` once its subscription, publisher and timer exist, and ends with
exit 0 on SIGINT/SIGTERM, after --seconds (600), or when no cmd_vel came for --idle-end seconds
once some did. A bad scenario: a message naming the file and field, exit 2. `ROS_DOMAIN_ID`
picks the domain, as for any ROS 2 program.
"""

import argparse
import collections
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "python"))
from nominal_law import BadInput, read_scenario, scenario_field  # noqa: E402

from rclpy.node import Node  # noqa: E402
from geometry_msgs.msg import Twist, TwistStamped  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402

from node_life import (EXIT_BAD_INPUT, QOS, add_lifetime_args, optional_field,  # noqa: E402
                       run_node, scenario_namespace)

NAME = "unicycle_robot"
DEFAULT_NAMESPACE = "/robot"
# A command older than this is no longer applied (the robot stops).
CMD_VEL_TIMEOUT_S = 0.5


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path, help="scenario file (timing.period_s, "
                        "reference, plant.model_changes, ros2.robot)")
    parser.add_argument("--namespace", help=f"the node's namespace (default: the scenario's, "
                        f"else {DEFAULT_NAMESPACE})")
    parser.add_argument("--free-running", action="store_true",
                        help="move on its own timer with the latest command (default: one "
                             "step per command received)")
    parser.add_argument("--stamped", action="store_true",
                        help="cmd_vel is geometry_msgs/TwistStamped (default: the scenario's "
                             "ros2.robot.cmd_vel, else Twist)")
    parser.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "THETA"),
                        help="start pose (default: the reference at t = 0)")
    parser.add_argument("--silent-after", type=float, metavar="S",
                        help="S seconds after the first cmd_vel, stop publishing odom ...")
    parser.add_argument("--silent-for", type=float, metavar="D", help="... for D seconds")
    parser.add_argument("--odom-delay-ms", type=float, default=0.0, metavar="D",
                        help="publish each odom D ms after its measurement")
    add_lifetime_args(parser, "cmd_vel")
    args = parser.parse_args(argv)
    if (args.silent_after is None) != (args.silent_for is None):
        parser.error("--silent-after and --silent-for go together")
    if args.odom_delay_ms < 0:
        parser.error("--odom-delay-ms needs D >= 0")
    return args


def number(path: Path, dotted: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise BadInput(f"{path}: field `{dotted}` is not a finite number")
    return float(value)


def load_robot(path: Path):
    """(period, model changes [(at_s, period_scale)], start pose, namespace, stamped)."""
    scenario = read_scenario(path)

    def field(dotted: str) -> float:
        return number(path, dotted, scenario_field(scenario, path, dotted))

    period = field("timing.period_s")
    if period <= 0:
        raise BadInput(f"{path}: field `timing.period_s` is not positive")
    changes = []
    plant = scenario.get("plant", {})
    listed = plant.get("model_changes", []) if isinstance(plant, dict) else []
    if not isinstance(listed, list):
        raise BadInput(f"{path}: field `plant.model_changes` is not a list of tables")
    for i, change in enumerate(listed):
        where = f"plant.model_changes[{i}]"
        if not isinstance(change, dict) or "at_s" not in change or "period_scale" not in change:
            raise BadInput(f"{path}: field `{where}` needs `at_s` and `period_scale`")
        changes.append((number(path, f"{where}.at_s", change["at_s"]),
                        number(path, f"{where}.period_scale", change["period_scale"])))
    # Eq (37), and the pose of reference sample 0 as src/paper/reference.rs computes it: the
    # position at t = 0 and the heading of the chord to the position at t = T.
    ax, wx = field("reference.amplitude_x_m"), field("reference.omega_x_rad_s")
    ay, wy = field("reference.amplitude_y_m"), field("reference.omega_y_rad_s")

    def position(tick: int):
        t = float(tick) * period
        return ax * math.cos(wx * t), ay * math.sin(wy * t)

    (x0, y0), (x1, y1) = position(0), position(1)
    start = (x0, y0, math.atan2(y1 - y0, x1 - x0))
    namespace = scenario_namespace(path, scenario, "robot", DEFAULT_NAMESPACE, BadInput)
    cmd_vel = optional_field(scenario, "ros2.robot.cmd_vel")
    if cmd_vel not in (None, "twist", "twist_stamped"):
        raise BadInput(f"{path}: field `ros2.robot.cmd_vel` = {cmd_vel!r}: "
                       "\"twist\" or \"twist_stamped\"")
    return period, changes, start, namespace, cmd_vel == "twist_stamped"


class Robot:
    def __init__(self, node: Node, args, period: float, changes, start):
        self.node = node
        self.period = period
        self.changes = changes
        self.x, self.y, self.theta = start
        self.stamped = args.stamped
        self.free_running = args.free_running
        self.stepped_at = 0.0
        self.silent = None if args.silent_after is None \
            else (args.silent_after, args.silent_after + args.silent_for)
        self.delay_s = args.odom_delay_ms / 1000.0
        self.command = (0.0, 0.0)
        self.command_at = None
        self.first_command_at = None
        self.last_input = None
        self.received = 0
        self.ignored = 0
        self.max_abs_v = 0.0
        self.max_abs_w = 0.0
        self.published = 0
        self.delayed = collections.deque()
        self.odom = node.create_publisher(Odometry, "odom", QOS)
        node.create_subscription(TwistStamped if args.stamped else Twist, "cmd_vel",
                                 self.on_cmd_vel, QOS)
        node.create_timer(period, self.on_tick)

    def on_cmd_vel(self, message):
        twist = message.twist if self.stamped else message
        v, w = twist.linear.x, twist.angular.z
        now = time.monotonic()
        self.received += 1
        self.last_input = now
        if self.first_command_at is None:
            self.first_command_at = now
        if not (math.isfinite(v) and math.isfinite(w)):
            self.ignored += 1
            return
        self.command, self.command_at = (v, w), now
        self.max_abs_v = max(self.max_abs_v, abs(v))
        self.max_abs_w = max(self.max_abs_w, abs(w))
        if not self.free_running:
            self.step(v, w, now)
            self.measure(v, w, now)

    def period_scale(self, since_first: float) -> float:
        """The `period_scale` of the latest-listed change in force (src/paper/plant.rs)."""
        for at_s, scale in reversed(self.changes):
            if at_s <= since_first:
                return scale
        return 1.0

    def on_tick(self):
        now = time.monotonic()
        fresh = self.command_at is not None and now - self.command_at <= CMD_VEL_TIMEOUT_S
        v, w = self.command if fresh else (0.0, 0.0)
        if not self.free_running and fresh:
            if now - self.stepped_at < 1.5 * self.period:
                return  # the commands' own steps publish the odometry
            # No command for a tick and a half: it goes on with the last one, as a robot does.
        if self.free_running or fresh:
            self.step(v, w, now)
        self.measure(v, w, now)

    def step(self, v: float, w: float, now: float):
        self.stepped_at = now
        since_first = None if self.first_command_at is None else now - self.first_command_at
        scale = 1.0 if since_first is None else self.period_scale(since_first)
        # Eq (7) without the noise, in the operation order of src/paper/plant.rs.
        scaled = scale * self.period
        theta = self.theta
        self.x = self.x + scaled * v * math.cos(theta)
        self.y = self.y + scaled * v * math.sin(theta)
        self.theta = theta + scaled * w

    def measure(self, v: float, w: float, now: float):
        """Publishes the pose (now, or --odom-delay-ms later), unless it is silent now."""
        since_first = None if self.first_command_at is None else now - self.first_command_at
        if self.silent is not None and since_first is not None \
                and self.silent[0] <= since_first < self.silent[1]:
            return
        odom = Odometry()
        odom.header.stamp = self.node.get_clock().now().to_msg()
        odom.header.frame_id = "odom"
        odom.child_frame_id = "base_link"
        pose = odom.pose.pose
        pose.position.x, pose.position.y = self.x, self.y
        half = self.theta / 2.0
        pose.orientation.z, pose.orientation.w = math.sin(half), math.cos(half)
        odom.twist.twist.linear.x, odom.twist.twist.angular.z = v, w
        if self.delay_s > 0:
            self.delayed.append((now + self.delay_s, odom))
        else:
            self.publish(odom)

    def publish(self, odom):
        self.odom.publish(odom)
        self.published += 1

    def publish_due(self, now: float):
        while self.delayed and self.delayed[0][0] <= now:
            self.publish(self.delayed.popleft()[1])

    def spin_timeout(self) -> float:
        """Until the next delayed odometry is due (at most 0.1 s)."""
        if not self.delayed:
            return 0.1
        return min(0.1, max(0.0, self.delayed[0][0] - time.monotonic()))

    def after_spin(self, now: float):
        self.publish_due(now)

    def report(self):
        return {"odom_published": self.published, "cmd_vel_received": self.received,
                "cmd_vel_ignored": self.ignored, "max_abs_v": self.max_abs_v,
                "max_abs_w": self.max_abs_w, "final_pose": [self.x, self.y, self.theta],
                "last_cmd_vel": list(self.command)}


def main(argv) -> int:
    args = parse_args(argv)
    try:
        period, changes, start, namespace, stamped = load_robot(args.scenario)
    except BadInput as e:
        print(f"{NAME}: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.start is not None:
        start = tuple(args.start)
    if args.namespace is not None:
        namespace = args.namespace
    args.stamped = args.stamped or stamped
    return run_node(NAME, "unicycle", namespace,
                    lambda node: Robot(node, args, period, changes, start), args)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
