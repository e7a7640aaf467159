"""Clients of a live run served by `monitor --foxglove`, as Foxglove is one: each connects with
the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1), subscribes to every channel and
counts what it receives until the server closes. Prints one JSON object: per client, the
messages and bytes per topic, the ticks of the first and last pose, and the seconds connected.

    examples/python/run-example.sh foxglove_clients.py ws://127.0.0.1:8765 --clients 3

This is how docs/foxglove.md measures the bandwidth a client takes.
"""

import argparse
import json
import struct
import sys
import threading
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
# opcode, subscription id, log time (ns): little-endian.
MESSAGE_HEADER = struct.Struct("<BIQ")


def follow(url: str, connect_timeout: float) -> dict:
    """One client, from connecting to the server's close."""
    deadline = time.monotonic() + connect_timeout
    while True:
        try:
            socket = connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    started = time.monotonic()
    topics, subscribed = {}, {}
    per_topic, poses = {}, []
    with socket:
        try:
            for frame in socket:
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message.get("op") == "advertise":
                        fresh = [c for c in message["channels"] if c["id"] not in topics]
                        for c in fresh:
                            topics[c["id"]] = c["topic"]
                        subscriptions = []
                        for c in fresh:
                            subscribed[len(subscribed) + 1] = c["topic"]
                            subscriptions.append({"id": len(subscribed), "channelId": c["id"]})
                        socket.send(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
                    continue
                if frame[0] != MESSAGE_DATA:
                    continue
                _, subscription, _ = MESSAGE_HEADER.unpack_from(frame)
                topic = subscribed[subscription]
                counts = per_topic.setdefault(topic, {"messages": 0, "bytes": 0})
                counts["messages"] += 1
                counts["bytes"] += len(frame)
                if topic == "/pose":
                    poses.append(json.loads(frame[MESSAGE_HEADER.size:])["tick"])
        except ConnectionClosed:
            pass
    return {
        "seconds": round(time.monotonic() - started, 3),
        "first_pose": poses[0] if poses else None,
        "last_pose": poses[-1] if poses else None,
        "topics": per_topic,
        "bytes": sum(c["bytes"] for c in per_topic.values()),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("url", help="the server, e.g. ws://127.0.0.1:8765")
    parser.add_argument("--clients", type=int, default=1)
    parser.add_argument("--connect-timeout", type=float, default=30.0)
    args = parser.parse_args()
    results = [None] * args.clients

    def run(i: int) -> None:
        results[i] = follow(args.url, args.connect_timeout)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(args.clients)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if any(r is None for r in results):
        print("foxglove_clients: a client failed", file=sys.stderr)
        return 1
    print(json.dumps({"clients": results}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
