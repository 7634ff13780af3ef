#!/usr/bin/env bash
# The live image perception's latency (docs/ros.md, `[live] perception = "images"`): a live
# run against the emulated servos while rospy plays a simulated run's stereo images at 20 Hz
# and its IMU at 200 Hz (tests/ros_live.rs's `live_images_latency`, a benchmark it ignores
# as a test), printing the latency from an image's ROS stamp to the first servo goal written
# after the controller perceived it, p50 and p99, and how many pairs the front end skipped.
# Needs Debian's ROS 1 (scripts/ros-packages.sh). The test profile (opt-level 2) is the
# build the test command makes; a release build is a little faster.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gaze/target}"
scripts/ros-packages.sh
cargo test --locked --test ros_live live_images_latency -- --ignored --nocapture --test-threads 1 2>&1 |
    grep -E "live images at|test result"
