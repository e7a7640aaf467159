"""Prints the live poses of a running process set, one line per second (a read-only client).

    run-example.sh print_poses.py [--run NAME] [--count N]

Any number of readers may attach (up to the topic's subscriber limit); the loop never waits for
them. Exits when the plant announces the end of the run, or after N lines.
"""

import argparse

import neuroadaptive_wire as wire


def main() -> None:
    parser = argparse.ArgumentParser(description="prints live poses of a run")
    parser.add_argument("--run", default="main")
    parser.add_argument("--count", type=int, default=0, help="stop after this many lines")
    args = parser.parse_args()
    node = wire.node(args.run, "print-poses")
    poses = wire.TopicSubscriber(node, "pose")
    states = wire.TopicSubscriber(node, "run_state")
    printed, last_second = 0, None
    while True:
        poses.listener.timed_wait(wire.iox2.Duration.from_millis(100))
        while (pose := poses.receive()) is not None:
            second = pose.stamp_ns // 1_000_000_000
            if second != last_second:
                last_second = second
                printed += 1
                print(f"tick {pose.tick:6d}  x {pose.x:+.6f} m  y {pose.y:+.6f} m  "
                      f"theta {pose.theta:+.6f} rad  misses {pose.deadline_misses}", flush=True)
                if printed == args.count:
                    return
        while (state := states.receive()) is not None:
            if state.state != wire.RUN_RUNNING:
                return


if __name__ == "__main__":
    main()
