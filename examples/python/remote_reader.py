"""Reads a run's poses over Zenoh from its bridge (`supervisor --remote`): no iceoryx2 and no
shared memory on this side, only the documented layouts (docs/protocol.md, "Reading a run over
Zenoh") and the `eclipse-zenoh` package.

    run-example.sh remote_reader.py --run NAME --connect tcp/HOST:7447

Prints one CSV line per pose, `tick,x,y,theta` (the floats exact: Python's repr), and ends after
the run's final state (exit 0), or after --timeout seconds without one (exit 1).
"""

import argparse
import json
import struct
import sys
import threading

import zenoh

# neuroadaptive.Pose.v1 and neuroadaptive.RunState.v1: little-endian, #[repr(C)].
POSE = struct.Struct("<QQdddQQII")  # tick, stamp_ns, x, y, theta, latency_ns, misses, flags, _pad
RUN_STATE = struct.Struct("<QQQQII")  # stamp_ns, last_tick, planned, misses, state, _pad
RUN_RUNNING = 1


def encoding(type_name: str) -> str:
    return f"application/octet-stream;{type_name}"


def decoded(sample, layout: struct.Struct, type_name: str):
    """The sample's fields, or None when it is not of the key's type (anyone may put anything)."""
    payload = sample.payload.to_bytes()
    if str(sample.encoding) != encoding(type_name) or len(payload) != layout.size:
        print(f"remote_reader: ignored a sample on {sample.key_expr}", file=sys.stderr)
        return None
    return layout.unpack(payload)


def config(endpoint: str) -> zenoh.Config:
    """Talk to the bridge alone: no discovery, listen nowhere, keep trying to connect (every
    0.25-1 s, as the project's monitor does)."""
    conf = zenoh.Config()
    for key, value in [
        ("mode", '"peer"'),
        ("connect/endpoints", json.dumps([endpoint])),
        ("listen/endpoints", "[]"),
        ("scouting/multicast/enabled", "false"),
        ("scouting/gossip/enabled", "false"),
        ("connect/timeout_ms", "-1"),
        ("connect/exit_on_failure", "false"),
        ("connect/retry", "{ period_init_ms: 250, period_max_ms: 1000, period_increase_factor: 2 }"),
    ]:
        conf.insert_json5(key, value)
    return conf


def main() -> int:
    parser = argparse.ArgumentParser(description="prints a run's poses, read over Zenoh")
    parser.add_argument("--run", default="main")
    parser.add_argument("--connect", required=True, help="the bridge's endpoint, tcp/HOST:PORT")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()
    ended = threading.Event()

    def on_pose(sample):
        fields = decoded(sample, POSE, "neuroadaptive.Pose.v1")
        if fields is not None:
            tick, _stamp, x, y, theta = fields[:5]
            print(f"{tick},{x!r},{y!r},{theta!r}", flush=True)

    def on_run_state(sample):
        fields = decoded(sample, RUN_STATE, "neuroadaptive.RunState.v1")
        if fields is not None and fields[4] != RUN_RUNNING:
            ended.set()

    prefix = f"neuroadaptive/{args.run}"
    with zenoh.open(config(args.connect)) as session:
        session.declare_subscriber(f"{prefix}/pose", on_pose)
        session.declare_subscriber(f"{prefix}/run_state", on_run_state)
        if not ended.wait(args.timeout):
            print(f"remote_reader: no final state of run {args.run} within {args.timeout} s",
                  file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
