//! The plain structs gaze uses instead of the ROS message types, and their conversions.
//!
//! The message types themselves are roslibrust's code in [`super::generated`]. Nothing
//! outside `ros` needs those types: the bridge converts each
//! message into [`ImuMessage`], [`ImageMessage`] or [`OdometryMessage`] here (and the feature
//! cloud into `cloud::FeatureCloud`, which builds on [`stamp_ns`]), checking what gaze relies
//! on (finite values, a valid stamp, a unit quaternion, mono8 images). This file imports
//! only `error` and `generated`: `cloud` imports it, never the reverse.
//!
//! Units and frames: stamps in ns (`ros_stamp_ns` from the message header, `received_ns`
//! from the run's clock at arrival), SI units everywhere (rad/s, m/s², m, m/s). Odometry
//! follows ROS: the pose is `world_from_imu` (`header.frame_id` ← `child_frame_id`), the
//! twist is expressed in the child (IMU) frame, which is what ROVIO publishes.

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use super::error::MessageError;
use super::generated::{geometry_msgs, nav_msgs, sensor_msgs};

/// ROS time of a header stamp, ns since the epoch. ROS 1 time is `uint32 secs, uint32 nsecs`;
/// the codegen types both as `i32`, so `secs` is read back as unsigned (valid past 2038) and
/// `nsecs` must lie in `0 … 999 999 999`.
pub fn stamp_ns(stamp: &roslibrust::codegen::integral_types::Time) -> Result<u64, MessageError> {
    let bad = || MessageError::BadStamp {
        secs: stamp.secs,
        nsecs: stamp.nsecs,
    };
    let nsecs = u64::try_from(stamp.nsecs).map_err(|_| bad())?;
    if nsecs >= 1_000_000_000 {
        return Err(bad());
    }
    Ok(u64::from(stamp.secs as u32) * 1_000_000_000 + nsecs)
}

/// The ROS stamp for a time in ns, the inverse of [`stamp_ns`] (for publishers and tests).
pub fn ros_time(stamp_ns: u64) -> roslibrust::codegen::integral_types::Time {
    roslibrust::codegen::integral_types::Time {
        secs: (stamp_ns / 1_000_000_000) as u32 as i32,
        nsecs: (stamp_ns % 1_000_000_000) as i32,
    }
}

fn finite_vector(
    v: &geometry_msgs::Vector3,
    field: &'static str,
) -> Result<Vector3<f64>, MessageError> {
    let out = Vector3::new(v.x, v.y, v.z);
    if out.iter().all(|x| x.is_finite()) {
        Ok(out)
    } else {
        Err(MessageError::NotFinite { field })
    }
}

/// One IMU sample (sensor_msgs/Imu without the orientation, which a VI-sensor does not fill).
#[derive(Clone, Debug, PartialEq)]
pub struct ImuMessage {
    pub ros_stamp_ns: u64,
    pub received_ns: u64,
    /// Gyroscope, rad/s, in the IMU frame.
    pub angular_velocity_rad_s: Vector3<f64>,
    /// Accelerometer (specific force), m/s², in the IMU frame.
    pub linear_acceleration_m_s2: Vector3<f64>,
}

impl ImuMessage {
    pub(crate) fn from_ros(
        msg: &sensor_msgs::Imu,
        received_ns: u64,
    ) -> Result<ImuMessage, MessageError> {
        Ok(ImuMessage {
            ros_stamp_ns: stamp_ns(&msg.header.stamp)?,
            received_ns,
            angular_velocity_rad_s: finite_vector(&msg.angular_velocity, "angular_velocity")?,
            linear_acceleration_m_s2: finite_vector(
                &msg.linear_acceleration,
                "linear_acceleration",
            )?,
        })
    }
}

/// One camera image, mono8 only (the VI-sensor's cameras are monochrome).
#[derive(Clone, Debug, PartialEq)]
pub struct ImageMessage {
    /// 0 for cam0 (left), 1 for cam1 (right).
    pub camera: u8,
    pub ros_stamp_ns: u64,
    pub received_ns: u64,
    pub width: u32,
    pub height: u32,
    /// Always "mono8" (anything else is rejected), kept for the recorder.
    pub encoding: String,
    /// Bytes per row, ≥ width.
    pub step: u32,
    /// `step · height` bytes, row-major (extra trailing bytes of the message are cut off).
    pub data: Vec<u8>,
}

impl ImageMessage {
    /// Takes the message by value so that the pixels move instead of being copied.
    pub(crate) fn from_ros(
        msg: sensor_msgs::Image,
        camera: u8,
        received_ns: u64,
    ) -> Result<ImageMessage, MessageError> {
        let ros_stamp_ns = stamp_ns(&msg.header.stamp)?;
        if msg.encoding != "mono8" {
            return Err(MessageError::UnsupportedEncoding {
                encoding: msg.encoding,
            });
        }
        if msg.step < msg.width {
            return Err(MessageError::Layout {
                reason: format!("step {} < width {}", msg.step, msg.width),
            });
        }
        let needed = u64::from(msg.step) * u64::from(msg.height);
        if (msg.data.len() as u64) < needed {
            return Err(MessageError::ShortData {
                needed,
                found: msg.data.len(),
            });
        }
        let mut data = msg.data;
        // `needed` ≤ data.len() here, so it fits in usize.
        data.truncate(needed as usize);
        Ok(ImageMessage {
            camera,
            ros_stamp_ns,
            received_ns,
            width: msg.width,
            height: msg.height,
            encoding: msg.encoding,
            step: msg.step,
            data,
        })
    }

    /// The pixel at column `u`, row `v`, or None outside the image.
    pub fn pixel(&self, u: u32, v: u32) -> Option<u8> {
        if u >= self.width || v >= self.height {
            return None;
        }
        self.data
            .get(v as usize * self.step as usize + u as usize)
            .copied()
    }
}

/// ROVIO's state estimate (nav_msgs/Odometry).
#[derive(Clone, Debug, PartialEq)]
pub struct OdometryMessage {
    pub ros_stamp_ns: u64,
    pub received_ns: u64,
    /// The world frame's name (ROVIO: "/world" unless remapped).
    pub frame_id: String,
    /// The body frame's name (ROVIO: "/imu").
    pub child_frame_id: String,
    /// Pose of the IMU in the world, m and unit quaternion.
    pub world_from_imu: Isometry3<f64>,
    /// Linear velocity of the IMU, m/s, in the IMU frame.
    pub linear_velocity_in_imu_m_s: Vector3<f64>,
    /// Angular velocity of the IMU, rad/s, in the IMU frame.
    pub angular_velocity_in_imu_rad_s: Vector3<f64>,
    /// Row-major 6×6 covariance of (position m, rotation rad), as in the message.
    pub pose_covariance: [f64; 36],
    /// Row-major 6×6 covariance of (linear m/s, angular rad/s), as in the message.
    pub twist_covariance: [f64; 36],
}

/// How far a quaternion's norm may be from 1 before the message is rejected (float32
/// round trips and hand-written publishers are off by ~1e-7; anything past 1e-3 is a bug).
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

impl OdometryMessage {
    pub(crate) fn from_ros(
        msg: nav_msgs::Odometry,
        received_ns: u64,
    ) -> Result<OdometryMessage, MessageError> {
        let ros_stamp_ns = stamp_ns(&msg.header.stamp)?;
        let p = &msg.pose.pose.position;
        let position = Vector3::new(p.x, p.y, p.z);
        if !position.iter().all(|x| x.is_finite()) {
            return Err(MessageError::NotFinite {
                field: "pose.position",
            });
        }
        let q = &msg.pose.pose.orientation;
        let quaternion = Quaternion::new(q.w, q.x, q.y, q.z);
        let norm = quaternion.norm();
        if !norm.is_finite() || (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(MessageError::BadQuaternion { norm });
        }
        Ok(OdometryMessage {
            ros_stamp_ns,
            received_ns,
            world_from_imu: Isometry3::from_parts(
                Translation3::from(position),
                UnitQuaternion::from_quaternion(quaternion),
            ),
            linear_velocity_in_imu_m_s: finite_vector(&msg.twist.twist.linear, "twist.linear")?,
            angular_velocity_in_imu_rad_s: finite_vector(
                &msg.twist.twist.angular,
                "twist.angular",
            )?,
            pose_covariance: msg.pose.covariance,
            twist_covariance: msg.twist.covariance,
            frame_id: msg.header.frame_id,
            child_frame_id: msg.child_frame_id,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::generated::std_msgs;

    #[test]
    fn stamps_round_trip_and_reject_bad_nsecs() {
        let t = 1_765_000_000_123_456_789u64;
        assert_eq!(stamp_ns(&ros_time(t)), Ok(t));
        // Past 2038: secs does not fit in i32, but ROS 1 time is unsigned.
        let late = 3_000_000_000_000_000_001u64;
        assert_eq!(stamp_ns(&ros_time(late)), Ok(late));
        let bad = roslibrust::codegen::integral_types::Time { secs: 1, nsecs: -1 };
        assert!(matches!(
            stamp_ns(&bad),
            Err(MessageError::BadStamp { nsecs: -1, .. })
        ));
        let bad = roslibrust::codegen::integral_types::Time {
            secs: 1,
            nsecs: 1_000_000_000,
        };
        assert!(stamp_ns(&bad).is_err());
    }

    fn image(encoding: &str, width: u32, height: u32, step: u32, len: usize) -> sensor_msgs::Image {
        sensor_msgs::Image {
            header: std_msgs::Header {
                stamp: ros_time(5_000_000_001),
                ..Default::default()
            },
            height,
            width,
            encoding: encoding.to_string(),
            is_bigendian: 0,
            step,
            data: (0..len).map(|i| (i % 251) as u8).collect(),
        }
    }

    #[test]
    fn mono8_images_are_accepted_and_others_rejected() {
        let ok = ImageMessage::from_ros(image("mono8", 4, 3, 5, 16), 1, 7).expect("mono8");
        assert_eq!(
            (ok.camera, ok.ros_stamp_ns, ok.received_ns),
            (1, 5_000_000_001, 7)
        );
        assert_eq!(ok.data.len(), 15, "trailing byte cut off");
        assert_eq!(ok.pixel(3, 2), Some(13));
        assert_eq!(ok.pixel(4, 0), None);
        assert_eq!(
            ImageMessage::from_ros(image("rgb8", 4, 3, 12, 36), 0, 0),
            Err(MessageError::UnsupportedEncoding {
                encoding: "rgb8".into()
            })
        );
        assert_eq!(
            ImageMessage::from_ros(image("mono8", 4, 3, 4, 11), 0, 0),
            Err(MessageError::ShortData {
                needed: 12,
                found: 11
            })
        );
        assert!(matches!(
            ImageMessage::from_ros(image("mono8", 4, 3, 3, 12), 0, 0),
            Err(MessageError::Layout { .. })
        ));
    }

    #[test]
    fn imu_rejects_non_finite_values() {
        let mut msg = sensor_msgs::Imu::default();
        msg.angular_velocity.z = 0.5;
        msg.linear_acceleration.z = 9.81;
        let imu = ImuMessage::from_ros(&msg, 3).expect("finite");
        assert_eq!(imu.angular_velocity_rad_s, Vector3::new(0.0, 0.0, 0.5));
        msg.linear_acceleration.x = f64::NAN;
        assert_eq!(
            ImuMessage::from_ros(&msg, 3),
            Err(MessageError::NotFinite {
                field: "linear_acceleration"
            })
        );
    }

    #[test]
    fn odometry_gives_world_from_imu_and_rejects_bad_quaternions() {
        let mut msg = nav_msgs::Odometry::default();
        msg.header.frame_id = "world".into();
        msg.child_frame_id = "imu".into();
        msg.pose.pose.position.x = 1.0;
        let half = std::f64::consts::FRAC_PI_4; // 90° about z
        msg.pose.pose.orientation.w = half.cos();
        msg.pose.pose.orientation.z = half.sin();
        msg.twist.twist.linear.x = 0.25;
        let odom = OdometryMessage::from_ros(msg.clone(), 9).expect("valid");
        let p = odom.world_from_imu * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!((p - nalgebra::Point3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
        assert_eq!(odom.linear_velocity_in_imu_m_s.x, 0.25);
        assert_eq!(
            (odom.frame_id.as_str(), odom.child_frame_id.as_str()),
            ("world", "imu")
        );
        msg.pose.pose.orientation.w = 0.0;
        msg.pose.pose.orientation.z = 0.0;
        assert_eq!(
            OdometryMessage::from_ros(msg, 9),
            Err(MessageError::BadQuaternion { norm: 0.0 })
        );
    }
}
