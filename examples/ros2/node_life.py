"""What the rclpy nodes of examples/ros2/ share: their lifetime flags (--report, --seconds,
--idle-end), their namespace from the scenario, and their life: the node created (a bad
namespace: exit 2), `ready` printed, spun until SIGINT/SIGTERM, --seconds, or --idle-end seconds
without input once some came, then the report written.

A node's object (what `make(node)` returns) has `last_input` (time.monotonic() of its last
input, None before the first) and `report()` (a JSON-able dict); it may have `spin_timeout()`
(how long the next spin may wait, default 0.1 s) and `after_spin(now)` (work between spins).
"""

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

EXIT_BAD_INPUT = 2
# Every topic of the examples: reliable, volatile, keep last 10 (rclpy's default).
QOS = QoSProfile(depth=10)


def add_lifetime_args(parser, inputs: str):
    """--report, --seconds, --idle-end; `inputs` names what --idle-end waits for."""
    parser.add_argument("--report", type=Path, metavar="OUT.json")
    parser.add_argument("--seconds", type=float, default=600.0, help="end after this long")
    parser.add_argument("--idle-end", type=float, metavar="S",
                        help=f"end when no {inputs} came for S seconds, once some did")


def optional_field(scenario: dict, dotted: str):
    """The value at `dotted`, or None when the scenario has none."""
    value = scenario
    for key in dotted.split("."):
        if not isinstance(value, dict) or key not in value:
            return None
        value = value[key]
    return value


def scenario_namespace(path: Path, scenario: dict, section: str, default: str, bad_input):
    """The scenario's `ros2.<section>.namespace` (src/config/ros2.rs), else `default`; made
    absolute, as the run makes it. A value that is not a string raises `bad_input`."""
    value = optional_field(scenario, f"ros2.{section}.namespace")
    if value is None:
        return default
    if not isinstance(value, str):
        raise bad_input(f"{path}: field `ros2.{section}.namespace` is not a string")
    return "/" + value.strip("/")


def install_stop_flag():
    stop = {"requested": False}

    def handler(_signum, _frame):
        stop["requested"] = True

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, handler)
    return stop


def run_node(program: str, node_name: str, namespace: str, make, args) -> int:
    """The node's life (module docstring); `program` names it in what it prints."""
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    stop = install_stop_flag()
    try:
        node = Node(node_name, namespace=namespace)
    except Exception as e:  # an invalid namespace
        print(f"{program}: cannot create the node in namespace {namespace!r}: {e}",
              file=sys.stderr)
        rclpy.shutdown()
        return EXIT_BAD_INPUT
    thing = make(node)
    spin_timeout = getattr(thing, "spin_timeout", lambda: 0.1)
    after_spin = getattr(thing, "after_spin", lambda _now: None)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(f"{program}: ready", flush=True)
    started = time.monotonic()
    try:
        while not stop["requested"]:
            executor.spin_once(timeout_sec=spin_timeout())
            now = time.monotonic()
            after_spin(now)
            if now - started > args.seconds:
                break
            if args.idle_end is not None and thing.last_input is not None \
                    and now - thing.last_input > args.idle_end:
                break
    finally:
        if args.report is not None:
            args.report.write_text(json.dumps(thing.report()) + "\n")
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
