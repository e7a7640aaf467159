#!/bin/sh
# Runs one of the ROS 2 nodes of this folder (e.g. nominal_controller_node.py) in the pinned ROS 2
# virtual environment (target/ros2-venv: rclpy of Kilted over Fast DDS, from PyPI): the first
# start creates it, then this becomes the node's process (exec: same pid, same stdout for its
# `ready` line).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
python=$(python3 "$here/../python/ensure_venv.py" ros2)
script=$1
shift
exec "$python" "$here/$script" "$@"
