//! The two ROS 1 messages a recording of a real rig brings in its own encoding:
//! `sensor_msgs/Image` and `sensor_msgs/Imu`, as `mcap convert` (or `mcap-ros1-support`)
//! writes them from a ROS 1 bag — channel encoding `ros1`, schema encoding `ros1msg`, each
//! message its ROS 1 serialisation without the length prefix TCPROS puts before it.
//! Decoded with the ROS 1 serde format of roslibrust (`roslibrust_serde_rosmsg`) into
//! structs that hold the fields in their wire order; pure (bytes in, structs out).
//!
//! Units: the messages' own (stamps s + ns, rad/s, m/s²).

use serde::Deserialize;

/// A ROS 1 message that could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("not a ROS 1 {kind} message: {reason}")]
pub struct Ros1Error {
    pub kind: &'static str,
    pub reason: String,
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Header {
    pub seq: u32,
    pub secs: u32,
    pub nsecs: u32,
    pub frame_id: String,
}

impl Header {
    /// The stamp, ns since the epoch of the clock that stamped it.
    pub fn stamp_ns(&self) -> u64 {
        u64::from(self.secs) * 1_000_000_000 + u64::from(self.nsecs)
    }
}

/// `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    /// Bytes per row.
    pub step: u32,
    pub data: Bytes,
}

/// `geometry_msgs/Vector3`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

/// `geometry_msgs/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `sensor_msgs/Imu`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct Imu {
    pub header: Header,
    pub orientation: Quaternion,
    pub orientation_covariance: [f64; 9],
    /// rad/s, in the IMU frame.
    pub angular_velocity: Vector3,
    pub angular_velocity_covariance: [f64; 9],
    /// Specific force, m/s², in the IMU frame.
    pub linear_acceleration: Vector3,
    pub linear_acceleration_covariance: [f64; 9],
}

/// A `uint8[]` read in one piece (the format reads a `Vec<u8>` byte by byte otherwise).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Bytes(pub Vec<u8>);

impl<'de> Deserialize<'de> for Bytes {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Bytes, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = Bytes;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a uint8[]")
            }
            fn visit_byte_buf<E>(self, bytes: Vec<u8>) -> Result<Bytes, E> {
                Ok(Bytes(bytes))
            }
            fn visit_bytes<E>(self, bytes: &[u8]) -> Result<Bytes, E> {
                Ok(Bytes(bytes.to_vec()))
            }
        }
        deserializer.deserialize_byte_buf(Visitor)
    }
}

/// The schema names these decoders read (a channel's schema must be one of them).
pub const IMAGE_SCHEMA: &str = "sensor_msgs/Image";
pub const IMU_SCHEMA: &str = "sensor_msgs/Imu";

fn decode<T: for<'de> Deserialize<'de>>(kind: &'static str, bytes: &[u8]) -> Result<T, Ros1Error> {
    let fail = |reason: String| Ros1Error { kind, reason };
    let length = u32::try_from(bytes.len()).map_err(|_| fail("over 4 GiB".to_string()))?;
    roslibrust_serde_rosmsg::from_slice_known_length(bytes, length).map_err(|e| fail(e.to_string()))
}

/// One `sensor_msgs/Image` (the bytes of an MCAP message on a `ros1` channel).
pub fn image(bytes: &[u8]) -> Result<Image, Ros1Error> {
    decode(IMAGE_SCHEMA, bytes)
}

/// One `sensor_msgs/Imu`.
pub fn imu(bytes: &[u8]) -> Result<Imu, Ros1Error> {
    decode(IMU_SCHEMA, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A header's wire bytes: seq, stamp (s, ns), frame_id (u32 length, bytes).
    fn header(seq: u32, secs: u32, nsecs: u32, frame: &str) -> Vec<u8> {
        let mut b = Vec::new();
        for v in [seq, secs, nsecs, frame.len() as u32] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(frame.as_bytes());
        b
    }

    #[test]
    fn an_image_is_read_field_by_field_in_wire_order() {
        let mut b = header(7, 1_403_715_273, 262_142_976, "cam0");
        for v in [2u32, 3] {
            b.extend_from_slice(&v.to_le_bytes()); // height, width
        }
        b.extend_from_slice(&5u32.to_le_bytes());
        b.extend_from_slice(b"mono8");
        b.push(0); // is_bigendian
        b.extend_from_slice(&3u32.to_le_bytes()); // step
        b.extend_from_slice(&6u32.to_le_bytes());
        b.extend_from_slice(&[1, 2, 3, 4, 5, 6]);
        let m = image(&b).unwrap();
        assert_eq!(m.header.seq, 7);
        assert_eq!(m.header.stamp_ns(), 1_403_715_273_262_142_976);
        assert_eq!(m.header.frame_id, "cam0");
        assert_eq!((m.height, m.width, m.step), (2, 3, 3));
        assert_eq!(m.encoding, "mono8");
        assert_eq!(m.data.0, [1, 2, 3, 4, 5, 6]);
        // Cut short, or with a byte left over: not an image.
        assert!(image(&b[..b.len() - 1]).is_err());
        let mut longer = b.clone();
        longer.push(0);
        assert!(image(&longer).is_err());
    }

    #[test]
    fn an_imu_sample_has_its_vectors_after_fixed_covariances() {
        let mut b = header(1, 10, 5, "imu4");
        let floats: Vec<f64> = (0..(4 + 9 + 3 + 9 + 3 + 9)).map(f64::from).collect();
        for v in &floats {
            b.extend_from_slice(&v.to_le_bytes());
        }
        let m = imu(&b).unwrap();
        assert_eq!(m.header.stamp_ns(), 10_000_000_005);
        assert_eq!(m.orientation.w, 3.0);
        assert_eq!(m.orientation_covariance[8], 12.0);
        assert_eq!(
            m.angular_velocity,
            Vector3 {
                x: 13.0,
                y: 14.0,
                z: 15.0
            }
        );
        assert_eq!(m.linear_acceleration.x, 25.0);
        assert_eq!(m.linear_acceleration_covariance[8], 36.0);
        assert!(
            imu(&b[..b.len() - 8])
                .unwrap_err()
                .to_string()
                .starts_with("not a ROS 1 sensor_msgs/Imu message")
        );
    }
}
