#!/bin/sh
# The Python nominal controller in the controller slot (configs/nominal-python.toml): the first
# start creates the pinned virtual environment, then this becomes the controller process (exec:
# same pid, same stdout for the `ready` line).
exec "$(dirname "$0")/run-example.sh" nominal_controller.py "$@"
