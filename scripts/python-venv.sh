#!/usr/bin/env bash
# Creates a Python virtualenv holding the packages that tests/validate_mcap.py needs
# (mcap, mcap-protobuf-support, jsonschema), tests/evo_check.py needs (evo) and
# tests/dxl_sdk_check.py needs (dynamixel-sdk, the official ROBOTIS SDK, with pyserial),
# tests/real_images.py needs (opencv-python-headless) and tests/ros1_mcap.py needs
# (mcap-ros1-support; its ROS 1 messages are Debian's, from scripts/ros-packages.sh), pinned
# to the versions tested, and prints the path of its python.
# Usage: scripts/python-venv.sh DIR
# Only the interpreter path goes to stdout; pip's own output goes to stderr.
set -euo pipefail

if [ "$#" -ne 1 ]; then
    echo "usage: $0 DIR" >&2
    exit 2
fi
dir="$1"

python3 -m venv "$dir" >&2
"$dir/bin/python" -m pip install --quiet --disable-pip-version-check \
    mcap==1.6.0 mcap-protobuf-support==0.6.0 jsonschema==4.26.0 evo==1.38.1 \
    dynamixel-sdk==4.1.0 pyserial==3.5 opencv-python-headless==4.10.0.84 \
    mcap-ros1-support==0.9.0 >&2

echo "$(cd "$dir" && pwd)/bin/python"
