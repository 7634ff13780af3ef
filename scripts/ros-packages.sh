#!/usr/bin/env bash
# Installs Debian's ROS 1 packages the ROS bridge tests run against (tests/ros_bridge.rs),
# unless they are there: rosmaster (ros-core), rospy and the sensor/nav message modules for
# /usr/bin/python3, and the C++ relay of topic-tools. Needs root (or sudo) only to install.
set -euo pipefail
packages=(ros-core python3-rospy python3-sensor-msgs python3-nav-msgs topic-tools)
if [[ -x /usr/bin/rosmaster && -x /usr/lib/topic_tools/relay ]] \
    && /usr/bin/python3 -c 'import rospy, sensor_msgs.msg, nav_msgs.msg' 2>/dev/null; then
    exit 0
fi
sudo=()
if [[ $(id -u) -ne 0 ]]; then
    sudo=(sudo)
fi
echo "scripts/ros-packages.sh: installing ${packages[*]}" >&2
"${sudo[@]}" apt-get update -qq
DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq "${packages[@]}" >/dev/null
