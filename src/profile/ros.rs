//! The `[ros]` settings of a rig profile: how the ROS 1 bridge (`crate::ros`) reaches the
//! master and which topics it reads. Defaults are the names ROVIO and the ETH
//! VI-sensor use (`/imu0`, `/cam0/image_raw`, `/cam1/image_raw`, `/rovio/odometry`,
//! `/rovio/pcl`), a master on this machine, and timeouts sized for a loaded 2-core machine.
//!
//! Units: durations in s (`*_s`), queue sizes in messages. Unknown keys are errors, so a
//! typo cannot silently leave a default in place.

use serde::Deserialize;

/// A `[ros]` setting out of range (the profile reader names the file: `ros.FIELD`).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("ros config: {field}: {reason}")]
pub struct RosConfigError {
    pub field: &'static str,
    pub reason: String,
}

/// Topic names.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosTopics {
    pub imu: String,
    pub cam0: String,
    pub cam1: String,
    pub odometry: String,
    pub cloud: String,
}

impl Default for RosTopics {
    fn default() -> RosTopics {
        RosTopics {
            imu: "/imu0".into(),
            cam0: "/cam0/image_raw".into(),
            cam1: "/cam1/image_raw".into(),
            odometry: "/rovio/odometry".into(),
            cloud: "/rovio/pcl".into(),
        }
    }
}

/// Queue sizes, per topic kind. `subscriber` is roslibrust's receive queue (a broadcast
/// channel: when the bridge falls that far behind, the oldest messages are lost and counted as
/// `lagged`); `outbox` is what waits for `drain` (when it is full the bridge stops reading,
/// so a slow control loop shows up as `lagged`, not as unbounded memory).
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosQueues {
    pub imu_subscriber: usize,
    pub imu_outbox: usize,
    pub image_subscriber: usize,
    pub image_outbox: usize,
    pub odometry_subscriber: usize,
    pub odometry_outbox: usize,
    pub cloud_subscriber: usize,
    pub cloud_outbox: usize,
}

impl Default for RosQueues {
    fn default() -> RosQueues {
        // About 1 s of IMU and odometry/cloud, and 1.6 s of images (360 KB each at 752×480:
        // 23 MB for both cameras) — a loaded 2-core machine stalls the loop for 0.4 s.
        RosQueues {
            imu_subscriber: 200,
            imu_outbox: 400,
            image_subscriber: 8,
            image_outbox: 24,
            odometry_subscriber: 20,
            odometry_outbox: 40,
            cloud_subscriber: 20,
            cloud_outbox: 40,
        }
    }
}

#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RosConfig {
    /// `http://HOST:PORT`, as ROS_MASTER_URI.
    pub master_uri: String,
    /// The bridge's node name ("/gaze"; a leading slash is added when missing).
    pub node_name: String,
    pub topics: RosTopics,
    /// Subscribe to cam0 and cam1 (off when the cameras are read elsewhere).
    pub images: bool,
    /// Subscribe to ROVIO's odometry and feature cloud (not a file's key: off when the
    /// profile's `[live] perception` is gaze's own, on the images).
    #[serde(skip, default = "subscribe_rovio")]
    pub rovio: bool,
    /// Budget for reaching the master, creating the node and subscribing, s.
    pub connect_timeout_s: f64,
    /// A topic silent this long is dropped and subscribed again (0: never), s. ROS 1
    /// reconnects by itself when a publisher restarts; this is the fallback when it does not.
    pub resubscribe_after_s: f64,
    /// How often the master's PID is polled to detect a restart (0: never), s.
    pub master_poll_interval_s: f64,
    /// How long `Drop` waits for the runtime thread to unregister and stop, s.
    pub shutdown_timeout_s: f64,
    pub queues: RosQueues,
}

impl Default for RosConfig {
    fn default() -> RosConfig {
        RosConfig {
            master_uri: "http://127.0.0.1:11311".into(),
            node_name: "/gaze".into(),
            topics: RosTopics::default(),
            images: true,
            rovio: subscribe_rovio(),
            connect_timeout_s: 3.0,
            resubscribe_after_s: 2.0,
            master_poll_interval_s: 1.0,
            shutdown_timeout_s: 3.0,
            queues: RosQueues::default(),
        }
    }
}

fn subscribe_rovio() -> bool {
    true
}

impl RosConfig {
    pub fn validate(&self) -> Result<(), RosConfigError> {
        let invalid = |field, reason: &str| {
            Err(RosConfigError {
                field,
                reason: reason.to_string(),
            })
        };
        let positive = [
            ("connect_timeout_s", self.connect_timeout_s),
            ("shutdown_timeout_s", self.shutdown_timeout_s),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0 && value < 3600.0) {
                return invalid(field, &format!("{value} is not in (0, 3600) s"));
            }
        }
        let optional = [
            ("resubscribe_after_s", self.resubscribe_after_s),
            ("master_poll_interval_s", self.master_poll_interval_s),
        ];
        for (field, value) in optional {
            if !(value.is_finite() && (0.0..3600.0).contains(&value)) {
                return invalid(field, &format!("{value} is not in [0, 3600) s"));
            }
        }
        let q = &self.queues;
        let queues = [
            ("queues.imu_subscriber", q.imu_subscriber),
            ("queues.imu_outbox", q.imu_outbox),
            ("queues.image_subscriber", q.image_subscriber),
            ("queues.image_outbox", q.image_outbox),
            ("queues.odometry_subscriber", q.odometry_subscriber),
            ("queues.odometry_outbox", q.odometry_outbox),
            ("queues.cloud_subscriber", q.cloud_subscriber),
            ("queues.cloud_outbox", q.cloud_outbox),
        ];
        for (field, value) in queues {
            if value == 0 || value > 100_000 {
                return invalid(field, &format!("{value} is not in 1 … 100000"));
            }
        }
        let t = &self.topics;
        for (field, name) in [
            ("topics.imu", &t.imu),
            ("topics.cam0", &t.cam0),
            ("topics.cam1", &t.cam1),
            ("topics.odometry", &t.odometry),
            ("topics.cloud", &t.cloud),
        ] {
            if !name.starts_with('/') || name.len() < 2 || name.contains(char::is_whitespace) {
                return invalid(field, &format!("{name:?} is not a global topic name"));
            }
        }
        let node = self.node_name.trim_start_matches('/');
        if node.is_empty()
            || !node
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/')
        {
            return invalid(
                "node_name",
                &format!("{:?} is not a ROS name", self.node_name),
            );
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_rovio_names_and_valid() {
        let c = RosConfig::default();
        assert_eq!(c.topics.imu, "/imu0");
        assert_eq!(c.topics.cloud, "/rovio/pcl");
        assert!(c.images);
        assert_eq!(c.validate(), Ok(()));
    }

    #[test]
    fn toml_overrides_and_rejects_unknown_keys() {
        let c: RosConfig = toml::from_str(
            "master_uri = \"http://127.0.0.1:11411\"\nimages = false\n[topics]\ncloud = \"/x/pcl\"\n[queues]\nimu_subscriber = 50\n",
        )
        .expect("parses");
        assert_eq!(c.master_uri, "http://127.0.0.1:11411");
        assert!(!c.images);
        assert_eq!(c.topics.cloud, "/x/pcl");
        assert_eq!(c.topics.imu, "/imu0", "other topics keep their defaults");
        assert_eq!(c.queues.imu_subscriber, 50);
        assert_eq!(c.queues.imu_outbox, 400);
        assert!(toml::from_str::<RosConfig>("master_url = \"x\"").is_err());
        assert!(toml::from_str::<RosConfig>("[topics]\nimu0 = \"/imu0\"").is_err());
    }

    #[test]
    fn validate_names_the_field() {
        let c = RosConfig {
            connect_timeout_s: 0.0,
            ..RosConfig::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "ros config: connect_timeout_s: 0 is not in (0, 3600) s"
        );
        let mut c = RosConfig::default();
        c.topics.imu = "imu0".into();
        assert!(matches!(
            c.validate(),
            Err(RosConfigError {
                field: "topics.imu",
                ..
            })
        ));
        let mut c = RosConfig::default();
        c.queues.cloud_outbox = 0;
        assert!(c.validate().is_err());
    }
}
