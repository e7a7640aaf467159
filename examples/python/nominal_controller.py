"""The non-adaptive (Corradini et al. 2003) controller of the neuroadaptive process set, in
Python, on the official iceoryx2 bindings: a program for the controller slot
(`[supervision.controller] command = [...]`, see docs/protocol.md).

    nominal_controller.py SCENARIO --run NAME [--seed N] [--resume]

It pairs pose k with reference k by tick, computes the law of eqs (33)-(36) with the robot's
true nominal functions (src/paper/control.rs, `NominalController`; the law itself is in
nominal_law.py, shared with examples/ros2/nominal_controller_node.py), sends Command{k} and a
Status{k} for the logger (NaN in the estimator columns), and exits when the plant announces the
end of the run. Every floating-point operation is done in the order of the Rust code, so in
lockstep the trace is bit for bit the one of `sim` (IEEE doubles, no fused multiply-add, the same
libm).
"""

import argparse
import ctypes
import gc
import math
import signal
import sys
from pathlib import Path

import neuroadaptive_wire as wire
from nominal_law import BadInput, NominalLaw, load_scenario, tracking_error

# How far ahead of now a sample's stamp may be (MAX_STAMP_AHEAD_NS in src/node/pairing.rs).
MAX_STAMP_AHEAD_NS = 1_000_000_000
# References kept while waiting for their pose (the reference runs one tick ahead).
REFERENCE_SLOTS = 8
EXIT_BAD_INPUT = 2


# ---- the input discipline of src/node/pairing.rs ----

class TickPairer:
    """Pairs pose k with reference k; rejects stale or repeated ticks and impossible stamps."""

    def __init__(self):
        self.answered = None
        self.pose = None
        self.references = [None] * REFERENCE_SLOTS

    def _stale(self, tick: int) -> bool:
        return self.answered is not None and tick <= self.answered

    @staticmethod
    def _stamp_ok(stamp_ns: int, now_ns: int) -> bool:
        return stamp_ns != 0 and stamp_ns <= now_ns + MAX_STAMP_AHEAD_NS

    def offer_pose(self, pose, now_ns: int) -> bool:
        if not self._stamp_ok(pose.stamp_ns, now_ns) or self._stale(pose.tick):
            return False
        if self.pose is not None and pose.tick <= self.pose.tick:
            return False
        self.pose = pose
        return True

    def offer_reference(self, reference, now_ns: int) -> bool:
        if not self._stamp_ok(reference.stamp_ns, now_ns) or self._stale(reference.tick):
            return False
        slot = reference.tick % REFERENCE_SLOTS
        held = self.references[slot]
        if held is not None and held.tick >= reference.tick:
            return False
        self.references[slot] = reference
        return True

    def take_pair(self):
        pose = self.pose
        if pose is None:
            return None
        slot = pose.tick % REFERENCE_SLOTS
        reference = self.references[slot]
        if reference is None or reference.tick != pose.tick:
            return None
        self.references[slot] = None
        self.pose = None
        self.answered = pose.tick
        return pose, reference


# ---- the process ----

def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("config", type=Path, help="scenario file (the supervisor's copy)")
    parser.add_argument("--run", default="main", help="name of the run to join")
    parser.add_argument("--seed", type=int, help="ignored: the nominal law draws nothing")
    parser.add_argument("--resume", action="store_true",
                        help="a restart mid-run; the nominal law has no state to restore")
    parser.add_argument("--realtime", action="store_true",
                        help="a real-time run; this controller applies no real-time profile")
    parser.add_argument("--standby", action="store_true",
                        help="run as the standby: publish on standby_command, no status "
                             "(the nominal law, whatever controller.kind says)")
    return parser.parse_args(argv)


def install_stop_flag():
    stop = {"requested": False}

    def handler(_signum, _frame):
        stop["requested"] = True

    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, handler)
    return stop


def main(argv) -> int:
    args = parse_args(argv)
    try:
        period, poles, divergence_limit = load_scenario(args.config, args.standby)
    except BadInput as e:
        print(f"nominal_controller.py: {e}", file=sys.stderr)
        return EXIT_BAD_INPUT
    law = NominalLaw(poles, period)
    stop = install_stop_flag()

    role, topic = ("standby", "standby_command") if args.standby else ("controller", "command")
    node = wire.node(args.run, role)
    try:
        commands = wire.TopicPublisher(node, topic)
    except Exception as e:  # the single publisher slot is taken
        print(f"nominal_controller.py: run `{args.run}` already has a {role} "
              f"(only one may publish on {topic}): {e}", file=sys.stderr)
        return 1
    # The standby reports nothing: the run's status is the controller's.
    statuses = None if args.standby else wire.TopicPublisher(node, "status")
    poses = wire.TopicSubscriber(node, "pose")
    references = wire.TopicSubscriber(node, "reference")
    states = wire.TopicSubscriber(node, "run_state")
    waitset = wire.waitset()
    guards = [waitset.attach_notification(s.listener) for s in (poses, references, states)]
    timeout = wire.iox2.Duration.from_millis(100)

    print(wire.READY_LINE, flush=True)
    if args.resume:
        print("nominal_controller.py: resuming (the nominal law has no state)", file=sys.stderr)
    # Reference counting frees every per-tick object; the cycle collector would only add pauses.
    gc.collect()
    gc.freeze()
    gc.disable()

    pairer = TickPairer()
    last_command = (0.0, 0.0)
    rejected = 0
    while not stop["requested"]:
        waitset.wait_and_process_with_timeout(timeout)
        for subscriber in (poses, references, states):
            subscriber.drain_events()
        now = wire.monotonic_ns()
        while (reference := references.receive()) is not None:
            rejected += not pairer.offer_reference(reference, now)
        while (pose := poses.receive()) is not None:
            rejected += not pairer.offer_pose(pose, now)
        while (pair := pairer.take_pair()) is not None:
            pose, reference = pair
            started = wire.monotonic_ns()
            e = tracking_error(pose.x, pose.y, pose.theta,
                               reference.x, reference.y, reference.theta)
            finite = all(math.isfinite(c) for c in e) and math.isfinite(reference.v) \
                and math.isfinite(reference.w)
            if finite:
                tick_flags = 0
                last_command = law.command(e, reference.v, reference.w)
            else:  # hold the last command, like the Rust controller
                tick_flags = wire.FLAG_INPUT_REJECTED
                rejected += 1
            if abs(e[0]) > divergence_limit or abs(e[1]) > divergence_limit:
                tick_flags |= wire.FLAG_DIVERGED
            v, w = last_command
            sent = wire.monotonic_ns()
            commands.send(wire.Command(tick=pose.tick, stamp_ns=sent, v=v, w=w,
                                       flags=tick_flags))
            if statuses is None:
                continue
            statuses.send(wire.Status(
                tick=pose.tick, stamp_ns=wire.monotonic_ns(), pose_stamp_ns=pose.stamp_ns,
                e=(ctypes.c_double * 3)(*e), v=v, w=w,
                p_mean_diag=math.nan, weight_min=math.nan, weight_max=math.nan,
                tracked_weights=(ctypes.c_double * 3)(math.nan, math.nan, math.nan),
                compute_ns=sent - started, deferred_ns=0, rejected_inputs=rejected,
                flags=tick_flags, t_hat_over_t=(ctypes.c_double * 2)(math.nan, math.nan)))
        while (state := states.receive()) is not None:
            if state.state != wire.RUN_RUNNING:
                return 0
    del guards
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
