//! Live perception for the rail loop: features, VO poses, images and IMU from a running
//! ROS 1 rig (the VI-sensor driver and ROVIO, through [`crate::perception::ros`]) in place of
//! the simulated camera, tracker, IMU and VO.
//!
//! What the loop gets, and how:
//! - Features: ROVIO's latest feature cloud, each feature at `d · b` in the camera frame
//!   (`cam0`, optical) with ROVIO's id, so the controller's ages γ work. ROVIO gives each
//!   feature's bearing in *its* camera (`camId`); only `cam0`'s are used, as the gaze steers
//!   the left camera in the simulation too.
//! - VO: ROVIO's odometry is `world_from_imu` in ROVIO's own world; the loop's world is the
//!   rail's. The first pose anchors one to the other: `rail_world_from_rovio_world` makes
//!   the first estimate coincide with the rig's measured camera pose (as the simulated VO
//!   starts at the true pose). `cam0 = imu · imu_from_cam0` (profile `[live]`).
//! - Images and IMU go to the recording as they arrive, stamped on the run's clock (the
//!   arrival time), the ROS stamp kept in the message header.
//! - Watchdog: once features have arrived, when no feature cloud has come for `watchdog_s`, the loop holds the gaze
//!   (`on_stale = "hold"`: the virtual model stops and the last goals stay) or stops the run
//!   (`"stop"`); either way an `/events` entry says so, and another when the stream is back.
//!
//! Time: the bridge stamps arrivals with a monotonic clock started at connect; the first
//! [`LivePerception::poll`] ties it to the run's time, so `received_ns` maps to the run's ns.

use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::controller::FeatureInCamera;
use crate::perception::ros::{
    BridgeStats, ImageMessage, Incoming, RosBridge, RosConfig, RosError, TopicKind,
};

/// What the loop does when the feature stream stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OnStale {
    /// Hold the gaze (the virtual model pauses; the servos keep the last goals).
    Hold,
    /// End the run as a fault (safe stop, exit 3).
    Stop,
}

/// The profile's `[live]` settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LiveSettings {
    pub watchdog_s: f64,
    pub on_stale: OnStale,
    /// The camera in the IMU frame (ROVIO's odometry is the IMU's).
    #[serde(skip)]
    pub imu_from_cam0: Isometry3<f64>,
}

impl Default for LiveSettings {
    fn default() -> Self {
        LiveSettings {
            watchdog_s: 0.5,
            on_stale: OnStale::Hold,
            imu_from_cam0: Isometry3::identity(),
        }
    }
}

/// A change of the feature stream's health, for an `/events` entry.
#[derive(Clone, Debug, PartialEq)]
pub enum StreamChange {
    Stale { topic: String, silent_s: f64 },
    Fresh { topic: String },
}

/// The live source of the loop's perception.
pub struct LivePerception {
    bridge: RosBridge,
    settings: LiveSettings,
    cloud_topic: String,
    /// Run ns = bridge ns − offset (set at the first poll).
    offset_ns: Option<i128>,
    features: Vec<FeatureInCamera>,
    last_cloud_run_ns: Option<u64>,
    clouds: u64,
    /// ROVIO's latest `world_from_cam0` in its own world, and when it arrived (run ns).
    odometry: Option<(u64, Isometry3<f64>)>,
    rail_world_from_rovio_world: Option<Isometry3<f64>>,
    stale: bool,
    pending: Vec<Incoming>,
    /// The bridge's clock: ns since this instant.
    origin: Instant,
    /// The ROS stamp of the latest cloud (wall-clock ns of its publisher).
    cloud_ros_stamp_ns: Option<u64>,
}

impl LivePerception {
    /// Connects to the master and subscribes (fails within `connect_timeout_s` when the
    /// master cannot be reached: nothing has moved yet).
    pub fn connect(config: RosConfig, settings: LiveSettings) -> Result<LivePerception, RosError> {
        let origin = Instant::now();
        let clock: crate::perception::ros::Clock =
            Arc::new(move || origin.elapsed().as_nanos() as u64);
        let cloud_topic = config.topics.cloud.clone();
        let bridge = RosBridge::connect(config, clock)?;
        Ok(LivePerception {
            bridge,
            settings,
            cloud_topic,
            offset_ns: None,
            features: Vec::new(),
            last_cloud_run_ns: None,
            clouds: 0,
            odometry: None,
            rail_world_from_rovio_world: None,
            stale: false,
            pending: Vec::new(),
            origin,
            cloud_ros_stamp_ns: None,
        })
    }

    pub fn settings(&self) -> &LiveSettings {
        &self.settings
    }

    /// Takes what has arrived. IMU samples and images are handed to `sink` (stamped on the
    /// run's clock); features and odometry are kept for [`Self::features`] and
    /// [`Self::vo_world_from_cam0`].
    pub fn poll(
        &mut self,
        t_ns: u64,
        sink: &mut dyn FnMut(LiveSample<'_>) -> Result<(), crate::record::RecordError>,
    ) -> Result<(), crate::record::RecordError> {
        let bridge_now_ns = self.origin.elapsed().as_nanos() as i128;
        let offset = *self.offset_ns.get_or_insert(bridge_now_ns - t_ns as i128);
        let to_run = |received_ns: u64| (received_ns as i128 - offset).max(0) as u64;
        let mut pending = std::mem::take(&mut self.pending);
        self.bridge.drain_into(&mut pending);
        for message in pending.drain(..) {
            let run_ns = to_run(message.received_ns());
            match message {
                Incoming::Imu(m) => sink(LiveSample::Imu {
                    stamp_ns: run_ns,
                    ros_stamp_ns: m.ros_stamp_ns,
                    angular_velocity_rad_s: m.angular_velocity_rad_s,
                    linear_acceleration_m_s2: m.linear_acceleration_m_s2,
                })?,
                Incoming::Image(m) => sink(LiveSample::Image {
                    stamp_ns: run_ns,
                    image: &m,
                })?,
                Incoming::Odometry(m) => {
                    let world_from_cam0 = m.world_from_imu * self.settings.imu_from_cam0;
                    self.odometry = Some((run_ns, world_from_cam0));
                }
                Incoming::Features(cloud) => {
                    self.features.clear();
                    self.features
                        .extend(cloud.features.iter().filter(|f| f.camera == 0).map(|f| {
                            FeatureInCamera {
                                id: f.id,
                                position: f.feature_in_camera_m,
                            }
                        }));
                    self.last_cloud_run_ns = Some(run_ns);
                    self.clouds += 1;
                    self.cloud_ros_stamp_ns = Some(cloud.ros_stamp_ns);
                }
            }
        }
        self.pending = pending;
        Ok(())
    }

    /// The ROS stamp of the latest feature cloud (for the end-to-end latency: the loop
    /// compares it with the wall clock when the goals it led to are written).
    pub fn cloud_ros_stamp_ns(&self) -> Option<u64> {
        self.cloud_ros_stamp_ns
    }

    /// The features of the latest cloud (camera 0), in `cam0`, m.
    pub fn features(&self) -> &[FeatureInCamera] {
        &self.features
    }

    pub fn clouds(&self) -> u64 {
        self.clouds
    }

    /// The VO's latest camera pose in the rail's world; `None` before the first odometry.
    /// The first call after the first odometry anchors ROVIO's world at `measured`, the
    /// rig's camera pose then.
    pub fn vo_world_from_cam0(&mut self, measured: &Isometry3<f64>) -> Option<Isometry3<f64>> {
        let (_, rovio) = self.odometry?;
        let anchor = *self
            .rail_world_from_rovio_world
            .get_or_insert_with(|| measured * rovio.inverse());
        Some(anchor * rovio)
    }

    /// Whether the VO's latest pose is recent (within the watchdog).
    pub fn vo_fresh(&self, t_ns: u64) -> bool {
        self.odometry.is_some_and(|(at, _)| {
            t_ns.saturating_sub(at) as f64 * 1e-9 <= self.settings.watchdog_s
        })
    }

    /// The watchdog on the feature stream: a change when it goes stale or comes back.
    /// It starts with the first cloud: a ROS connection takes a second or so to set up,
    /// and until features arrive the gaze has nothing to follow anyway (the summary counts
    /// the clouds; a run that got none says so).
    pub fn watchdog(&mut self, t_ns: u64) -> Option<StreamChange> {
        let since = self.last_cloud_run_ns?;
        let silent_s = t_ns.saturating_sub(since) as f64 * 1e-9;
        let stale = silent_s > self.settings.watchdog_s;
        if stale == self.stale {
            return None;
        }
        self.stale = stale;
        let topic = self.cloud_topic.clone();
        Some(if stale {
            StreamChange::Stale { topic, silent_s }
        } else {
            StreamChange::Fresh { topic }
        })
    }

    pub fn holding(&self) -> bool {
        self.stale
    }

    pub fn stats(&self) -> BridgeStats {
        self.bridge.stats()
    }

    /// Messages lost on the way (lagged or rejected), per topic with any.
    pub fn losses(&self) -> Vec<(String, u64, u64)> {
        self.bridge
            .stats()
            .topics
            .iter()
            .filter(|t| t.lagged > 0 || t.rejected > 0)
            .map(|t| (t.topic.clone(), t.lagged, t.rejected))
            .collect()
    }

    /// Which kinds of stream have gone silent for `timeout_s`.
    pub fn stale_topics(&self, timeout_s: f64) -> Vec<TopicKind> {
        let now = self.origin.elapsed().as_nanos() as u64;
        self.bridge.stale(now, (timeout_s * 1e9) as u64)
    }
}

/// A sample for the recording.
pub enum LiveSample<'a> {
    Imu {
        stamp_ns: u64,
        ros_stamp_ns: u64,
        angular_velocity_rad_s: Vector3<f64>,
        linear_acceleration_m_s2: Vector3<f64>,
    },
    Image {
        stamp_ns: u64,
        image: &'a ImageMessage,
    },
}

/// `imu_from_cam0` from a translation and an x, y, z, w quaternion.
pub fn isometry(translation_m: [f64; 3], rotation_xyzw: [f64; 4]) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = rotation_xyzw;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6)
        || translation_m.iter().any(|v| !v.is_finite())
    {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(translation_m[0], translation_m[1], translation_m[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}
