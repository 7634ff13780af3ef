//! The ROS 1 integration (`gaze run --port DEV --ros`, `gaze check-rig --ros`): the bridge
//! that subscribes to a VI-sensor and ROVIO over native TCPROS (roslibrust, no rosbridge),
//! decodes what arrives into plain Rust structs and hands them to gaze's synchronous control
//! loop through a non-blocking [`RosBridge::drain`]; and the [`live`] perceiver that feeds
//! them to the rail loop in place of the simulated camera.
//!
//! Layout: [`generated`] is roslibrust's code for the ROS message types; [`messages`] holds
//! the plain structs the rest of gaze sees (IMU, image, odometry); [`cloud`] decodes ROVIO's
//! `rovio/pcl` feature cloud into a [`cloud::FeatureCloud`] (pure, bytes in, structs out; it imports
//! `messages`, never the reverse); [`backend`] is the seam between the bridge and a transport
//! (ROS 1 `NodeHandle`, or any roslibrust `TopicProvider` such as the mock); [`bridge`] owns
//! the tokio runtime on its own thread, the per-topic statistics, the watchdog and the
//! recovery from publisher and master restarts. The `[ros]` settings are the rig's, in
//! [`crate::profile::ros`].
//!
//! The room is the `ros` cargo feature (on by default); a build without it reads the same
//! profiles and refuses `--ros` (exit 2).
//!
//! Invariants: no message from the network can panic the bridge or stop it; a bad message is
//! counted and dropped, a lagging consumer is counted, never silent. Time stamps on received
//! data come from the clock gaze passes in (ns), never from `Instant::now()`.

pub mod backend;
pub mod bridge;
pub mod cloud;
pub mod error;
pub mod generated;
pub mod live;
mod master;
pub mod messages;

// What the commands and the tests use; the rest is reached through its module.
pub use bridge::{Clock, Incoming, RosBridge, TopicKind};
pub use cloud::decode_rovio_cloud;
pub use error::RosError;
