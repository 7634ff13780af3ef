<?xml version="1.0"?>
<!-- Minimal manifest: roslibrust_codegen only treats a folder as a ROS package if it has a package.xml.
     .msg files vendored verbatim from Debian 12 package ros-std-msgs (/usr/share/std_msgs/msg). -->
<package format="2">
  <name>std_msgs</name>
  <version>0.0.0</version>
  <description>Vendored subset of std_msgs for gaze</description>
  <maintainer email="none@example.com">gaze</maintainer>
  <license>BSD</license>
  <buildtool_depend>catkin</buildtool_depend>
</package>
