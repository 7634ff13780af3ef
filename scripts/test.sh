#!/usr/bin/env bash
# The test command (README): sets up what the tests need, then builds and runs every test
# target — unit tests, the tests in tests/, and the benchmarks once each in test mode —
# with one persistent target directory.
#
# Set-up: a temporary virtualenv with the independent MCAP reader (PyPI mcap,
# mcap-protobuf-support, jsonschema) and evo for tests/recording.rs, rail.rs and
# analysis.rs, removed on exit; and Debian's ROS 1 (rosmaster, rospy with the sensor and
# nav messages, the C++ topic_tools relay) for tests/ros_bridge.rs, installed once if
# missing. GAZE_REQUIRE_ROS=1 makes a missing ROS a test failure rather than a skip.
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/ros-packages.sh
export GAZE_REQUIRE_ROS=1
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
venv="$(mktemp -d -t gaze-venv.XXXXXX)"
trap 'rm -rf "$venv"' EXIT
GAZE_PYTHON="$(scripts/python-venv.sh "$venv")"
export GAZE_PYTHON
cargo test --locked --all-targets "$@"
