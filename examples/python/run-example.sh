#!/bin/sh
# Runs one of the Python examples (e.g. print_poses.py) in the pinned virtual environment.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
python=$(python3 "$here/ensure_venv.py")
script=$1
shift
exec "$python" "$here/$script" "$@"
