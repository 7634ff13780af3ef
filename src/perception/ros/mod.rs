//! The ROS 1 perception bridge: subscribes to a VI-sensor and ROVIO over native TCPROS
//! (roslibrust, no rosbridge), decodes what arrives into plain Rust structs and hands them
//! to gaze's synchronous control loop through a non-blocking [`RosBridge::drain`].
//!
//! Layout: [`generated`] is roslibrust's code for the ROS message types; [`messages`]
//! re-exports them and holds the plain structs the rest of gaze sees (IMU, image, odometry);
//! [`cloud`] decodes ROVIO's `rovio/pcl` feature cloud into a [`FeatureCloud`] (pure, bytes
//! in, structs out; it imports `messages`, never the reverse); [`config`] is the `[ros]`
//! configuration; [`backend`] is the seam between the bridge and a transport (ROS 1
//! `NodeHandle`, or any roslibrust `TopicProvider` such as the mock); [`bridge`] owns the
//! tokio runtime on its own thread, the per-topic statistics, the watchdog and the recovery
//! from publisher and master restarts.
//!
//! The bridge is the `ros` cargo feature (on by default); without it only the `[ros]`
//! configuration and its errors remain, so that profiles read the same.
//!
//! Invariants: no message from the network can panic the bridge or stop it; a bad message is
//! counted and dropped, a lagging consumer is counted, never silent. Time stamps on received
//! data come from the clock gaze passes in (ns), never from `Instant::now()`.

#[cfg(feature = "ros")]
pub mod backend;
#[cfg(feature = "ros")]
pub mod bridge;
#[cfg(feature = "ros")]
pub mod cloud;
pub mod config;
pub mod error;
#[cfg(feature = "ros")]
pub mod generated;
#[cfg(feature = "ros")]
mod master;
#[cfg(feature = "ros")]
pub mod messages;

#[cfg(feature = "ros")]
pub use backend::{Delivery, ProviderBackend, TopicBackend};
#[cfg(feature = "ros")]
pub use bridge::{BridgeStats, Clock, Incoming, RosBridge, TopicKind, TopicStats};
#[cfg(feature = "ros")]
pub use cloud::{FeatureCloud, RovioFeature, RovioStatus, decode_rovio_cloud};
pub use config::{RosConfig, RosQueues, RosTopics};
pub use error::{MessageError, RosError};
#[cfg(feature = "ros")]
pub use messages::{ImageMessage, ImuMessage, OdometryMessage};
