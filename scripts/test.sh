#!/usr/bin/env bash
# The test command (README): sets up what the tests need, then builds and runs every test
# target — unit tests, the tests in tests/, and the benchmarks once each in test mode —
# with one persistent target directory.
#
# Set-up: a temporary virtualenv with the independent MCAP reader (PyPI mcap,
# mcap-protobuf-support, jsonschema) and evo for tests/recording.rs, rail.rs and
# analysis.rs, removed on exit; and Debian's ROS 1 (rosmaster, rospy with the sensor and
# nav messages, the C++ topic_tools relay) for tests/ros_bridge.rs and tests/ros_live.rs,
# installed once if missing; Chromium and the npm packages of scripts/foxglove/ for
# tests/foxglove.rs, likewise. Without ROS those tests fail. GAZE_SKIP_ROS=1 skips them
# instead (and skips installing ROS): each skipped test writes `SKIPPED (GAZE_SKIP_ROS=1):
# <test>` to stderr as it runs, and their names are listed again after cargo's summary.
set -euo pipefail
cd "$(dirname "$0")/.."
if [[ "${GAZE_SKIP_ROS:-}" != 1 ]]; then
    scripts/ros-packages.sh
fi
# Debian's Slurm and munge for tests/sweep.rs, which starts a single-node cluster of its own
# (scripts/slurm-cluster.sh), installed once if missing.
scripts/slurm-packages.sh
# Foxglove Studio 1.48.0, Foxglove's JavaScript MCAP libraries and Debian's Chromium for
# tests/foxglove.rs (into ~/.cache/gaze/foxglove, once).
scripts/foxglove-packages.sh >/dev/null
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
venv="$(mktemp -d -t gaze-venv.XXXXXX)"
trap 'rm -rf "$venv"' EXIT
GAZE_PYTHON="$(scripts/python-venv.sh "$venv")"
export GAZE_PYTHON
# The ROS tests append their names here when GAZE_SKIP_ROS=1 makes them skip.
export GAZE_SKIP_LOG="$venv/skipped-ros-tests.txt"
status=0
cargo test --locked --all-targets "$@" || status=$?
if [[ -s "$GAZE_SKIP_LOG" ]]; then
    echo >&2
    echo "SKIPPED (GAZE_SKIP_ROS=1): $(wc -l < "$GAZE_SKIP_LOG") ROS tests did not run:" >&2
    sort "$GAZE_SKIP_LOG" | sed 's/^/    /' >&2
fi
exit "$status"
