//! roslibrust's generated ROS 1 message types (std_msgs, geometry_msgs, sensor_msgs,
//! nav_msgs), from the `.msg` files vendored in `ros/msgs/`: build.rs runs the codegen into
//! `OUT_DIR`, so building needs no ROS installation.
//!
//! Invariant: the definitions are verbatim ROS 1 ones, so the MD5 sums are those of ROS 1
//! and ROS nodes accept our subscriptions (checked by the test below). Units and
//! conventions are ROS's (SI units, `header.stamp` as `secs`/`nsecs`). Nothing is written by
//! hand here: the lints are off because the code is generated.

#![allow(
    dead_code,
    non_snake_case,
    unused_imports,
    clippy::all,
    clippy::pedantic,
    missing_docs
)]

include!(concat!(env!("OUT_DIR"), "/ros_msgs.rs"));

#[cfg(test)]
mod tests {
    use super::*;
    use roslibrust::RosMessageType;

    #[test]
    fn md5_sums_are_those_of_ros1() {
        assert_eq!(
            <sensor_msgs::Imu as RosMessageType>::DESCRIPTION.md5sum,
            "6a62c6daae103f4ff57a132d6f95cec2"
        );
        assert_eq!(
            <sensor_msgs::Image as RosMessageType>::DESCRIPTION.md5sum,
            "060021388200f6f0f447d0fcd9c64743"
        );
        assert_eq!(
            <sensor_msgs::PointCloud2 as RosMessageType>::DESCRIPTION.md5sum,
            "1158d486dd51d683ce2f1be655c3c181"
        );
        assert_eq!(
            <nav_msgs::Odometry as RosMessageType>::DESCRIPTION.md5sum,
            "cd5e73d190d741a2f92e81eda573aca7"
        );
    }
}
