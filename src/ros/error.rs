//! Errors of the ROS bridge. [`RosError`] is what `connect` and the configuration return, and
//! what the statistics keep as the last rejection of a topic; [`MessageError`] is why one
//! message could not be decoded (it never stops the bridge, it is counted).
//!
//! Messages are lowercase and name the thing: the master URI, the topic, the field.

/// Why one received message was rejected. Pure data, no topic: [`RosError::BadMessage`] adds it.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MessageError {
    #[error("field {field:?} missing")]
    FieldMissing { field: &'static str },
    #[error("field {field:?} is {found}, expected {expected}")]
    FieldType {
        field: &'static str,
        expected: &'static str,
        found: String,
    },
    #[error("field {field:?} has count {count}, expected 1")]
    FieldCount { field: &'static str, count: u32 },
    #[error("field {field:?} at offset {offset} does not fit in point_step {point_step}")]
    FieldOutside {
        field: &'static str,
        offset: u32,
        point_step: u32,
    },
    #[error("layout: {reason}")]
    Layout { reason: String },
    #[error("data is {found} bytes, {needed} needed")]
    ShortData { needed: u64, found: usize },
    #[error("encoding {encoding:?} is not supported (mono8 only)")]
    UnsupportedEncoding { encoding: String },
    #[error("stamp {secs} s {nsecs} ns is not a valid ROS time")]
    BadStamp { secs: i32, nsecs: i32 },
    #[error("{field} is not finite")]
    NotFinite { field: &'static str },
    #[error("orientation quaternion has norm {norm}, not 1")]
    BadQuaternion { norm: f64 },
}

/// Everything the bridge can report as an error.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RosError {
    #[error(transparent)]
    InvalidConfig(#[from] crate::profile::ros::RosConfigError),
    #[error("ros master {uri}: not a valid master uri ({reason})")]
    InvalidMasterUri { uri: String, reason: String },
    #[error("ros master {uri}: not reachable within {timeout_s} s ({reason})")]
    MasterUnreachable {
        uri: String,
        timeout_s: f64,
        reason: String,
    },
    #[error("ros master {uri}: {reason}")]
    MasterReply { uri: String, reason: String },
    #[error("ros node {node} at {uri}: {reason}")]
    Node {
        node: String,
        uri: String,
        reason: String,
    },
    #[error("{topic}: cannot subscribe ({reason})")]
    Subscribe { topic: String, reason: String },
    #[error("{topic}: {source}")]
    BadMessage {
        topic: String,
        #[source]
        source: MessageError,
    },
    #[error("ros bridge runtime: {reason}")]
    Runtime { reason: String },
}
