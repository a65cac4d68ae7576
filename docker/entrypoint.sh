#!/bin/bash
# Enter the project's environment (.venv and what the ROS 2 wheels need, exported by
# scripts/setup_env.sh; nothing is installed at this point), then run the command.
set -e
cd /opt/uav-rompc
# shellcheck disable=SC1091
source scripts/setup_env.sh
exec "$@"
