//! Live perception for the rail loop: features, VO poses, images and IMU from a running
//! ROS 1 rig (the VI-sensor driver and ROVIO, through [`crate::ros`]) in place of
//! the simulated camera, tracker, IMU and VO.
//!
//! With `[live] perception = "images"` ROVIO is not asked: gaze's own front end and VO run
//! on the driver's images ([`own_perception`]), a frame is taken when its pair arrives
//! (`Perceiver::frame_arrived`), and the watchdog, the latency and the counts below are
//! the pairs' instead of the clouds'. The rest of this doc is ROVIO's.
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
//! - Watchdog: once features have arrived, when no feature cloud has come for
//!   `watchdog_s`, the loop holds the gaze (`on_stale = "hold"`: the virtual model stops and
//!   the last goals stay) or stops the run (`"stop"`); either way an `/events` entry says
//!   so, and another when the stream is back.
//! - Latency: from a perceived cloud's ROS stamp to the first goal write after it, on the
//!   wall clock the command hands in (publisher and gaze on one clock).
//!
//! Time: the bridge stamps arrivals with the monotonic clock the command hands in; the first
//! poll ties it to the run's time, so `received_ns` maps to the run's ns. This module reads
//! no clock itself.

use nalgebra::Isometry3;

use super::bridge::{BridgeStats, Clock, Incoming, RosBridge};
use super::error::RosError;
use crate::controller::FeatureInCamera;
use crate::experiment::own_perception::{self, OwnPerception};
use crate::experiment::perceiver::{PerceivedFrame, Perceiver, StreamChange};
use crate::experiment::run::ExperimentError;
use crate::experiment::sink::{CameraImage, RunSink};
use crate::experiment::summary::{LiveSummary, LiveTopic};
use crate::perception::tracker::TrackedFeature;
use crate::perception::vo::VoEstimate;
use crate::profile::ros::RosConfig;
use crate::profile::{LiveSettings, OnStale};
use crate::record::RecordError;
use crate::record::messages::EventKind;

/// The live source of the loop's perception.
pub struct LivePerceiver {
    bridge: RosBridge,
    settings: LiveSettings,
    /// The stream the watchdog watches: ROVIO's cloud, or cam0's images.
    watched_topic: String,
    /// Run ns = bridge ns − offset (set at the first poll).
    offset_ns: Option<i128>,
    /// gaze's own perception on the images, in place of ROVIO's.
    own: Option<Box<OwnPerception>>,
    features: Vec<FeatureInCamera>,
    /// When the watched stream last delivered (a cloud, a complete pair), run ns.
    last_watched_run_ns: Option<u64>,
    clouds: u64,
    /// ROVIO's latest `world_from_cam0` in its own world, and when it arrived (run ns).
    odometry: Option<(u64, Isometry3<f64>)>,
    rail_world_from_rovio_world: Option<Isometry3<f64>>,
    stale: bool,
    pending: Vec<Incoming>,
    /// The bridge's clock (monotonic ns).
    monotonic: Clock,
    /// The wall clock, ns since the Unix epoch: only for the latency against ROS stamps.
    unix: Clock,
    /// The ROS stamp of the latest cloud or tracked pair (wall-clock ns of its publisher).
    latest_ros_stamp_ns: Option<u64>,
    /// End-to-end latency: a perceived cloud's (pair's) ROS stamp until the first goals
    /// after it.
    latency_pending: Option<u64>,
    latencies_ns: Vec<i64>,
}

impl LivePerceiver {
    /// Connects to the master and subscribes (fails within `connect_timeout_s` when the
    /// master cannot be reached: nothing has moved yet). `own` is gaze's own perception on
    /// the images (`[live] perception = "images"`), `None` for ROVIO's. `monotonic` stamps
    /// arrivals; `unix` (ns since the Unix epoch) is compared with the publishers' ROS
    /// stamps.
    pub fn connect(
        config: RosConfig,
        settings: LiveSettings,
        own: Option<OwnPerception>,
        monotonic: Clock,
        unix: Clock,
    ) -> Result<LivePerceiver, RosError> {
        let watched_topic = match own {
            Some(_) => config.topics.cam0.clone(),
            None => config.topics.cloud.clone(),
        };
        let bridge = RosBridge::connect(config, monotonic.clone())?;
        Ok(LivePerceiver {
            bridge,
            settings,
            watched_topic,
            offset_ns: None,
            own: own.map(Box::new),
            features: Vec::new(),
            last_watched_run_ns: None,
            clouds: 0,
            odometry: None,
            rail_world_from_rovio_world: None,
            stale: false,
            pending: Vec::new(),
            monotonic,
            unix,
            latest_ros_stamp_ns: None,
            latency_pending: None,
            latencies_ns: Vec::new(),
        })
    }

    /// Takes what has arrived. IMU samples and images go to `sink` (stamped on the run's
    /// clock); features and odometry are kept for [`Self::features`] and
    /// [`Self::vo_world_from_cam0`].
    fn take_arrivals(&mut self, t_ns: u64, sink: &mut dyn RunSink) -> Result<(), RecordError> {
        let bridge_now_ns = (self.monotonic)() as i128;
        let offset = *self.offset_ns.get_or_insert(bridge_now_ns - t_ns as i128);
        let to_run = |received_ns: u64| (received_ns as i128 - offset).max(0) as u64;
        let mut pending = std::mem::take(&mut self.pending);
        self.bridge.drain_into(&mut pending);
        for message in pending.drain(..) {
            let run_ns = to_run(message.received_ns());
            match message {
                Incoming::Imu(m) => {
                    sink.imu(
                        run_ns,
                        m.ros_stamp_ns,
                        &m.angular_velocity_rad_s,
                        &m.linear_acceleration_m_s2,
                    )?;
                    if let Some(own) = &mut self.own {
                        own.imu(
                            m.ros_stamp_ns,
                            &m.angular_velocity_rad_s,
                            &m.linear_acceleration_m_s2,
                        );
                    }
                }
                Incoming::Image(m) => {
                    sink.image(
                        run_ns,
                        &CameraImage {
                            camera: m.camera,
                            header_stamp_ns: m.ros_stamp_ns,
                            width: m.width,
                            height: m.height,
                            encoding: &m.encoding,
                            step: m.step,
                            data: &m.data,
                        },
                    )?;
                    if let Some(own) = &mut self.own {
                        let size = (m.width, m.height, m.step);
                        if own.image(m.camera, m.ros_stamp_ns, run_ns, size, m.data) {
                            self.last_watched_run_ns = Some(run_ns);
                        }
                    }
                }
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
                    self.last_watched_run_ns = Some(run_ns);
                    self.clouds += 1;
                    self.latest_ros_stamp_ns = Some(cloud.ros_stamp_ns);
                }
            }
        }
        self.pending = pending;
        Ok(())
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
    pub(crate) fn vo_fresh(&self, t_ns: u64) -> bool {
        self.odometry.is_some_and(|(at, _)| {
            t_ns.saturating_sub(at) as f64 * 1e-9 <= self.settings.watchdog_s
        })
    }

    /// The watchdog on the feature stream (the clouds, or the pairs): a change when it
    /// goes stale or comes back. It starts with the first cloud: a ROS connection takes a
    /// second or so to set up, and until features arrive the gaze has nothing to follow
    /// anyway (the summary counts the clouds; a run that got none says so).
    fn watchdog(&mut self, t_ns: u64) -> Option<StreamChange> {
        let since = self.last_watched_run_ns?;
        let silent_s = t_ns.saturating_sub(since) as f64 * 1e-9;
        let stale = silent_s > self.settings.watchdog_s;
        if stale == self.stale {
            return None;
        }
        self.stale = stale;
        let topic = self.watched_topic.clone();
        Some(if stale {
            StreamChange::Stale { topic, silent_s }
        } else {
            StreamChange::Fresh { topic }
        })
    }

    pub fn stats(&self) -> BridgeStats {
        self.bridge.stats()
    }
}

impl LivePerceiver {
    /// The summary of what the streams delivered.
    fn summary(&self) -> LiveSummary {
        let mut ms: Vec<f64> = self
            .latencies_ns
            .iter()
            .map(|ns| *ns as f64 * 1e-6)
            .collect();
        ms.sort_by(f64::total_cmp);
        let quantile =
            |p: f64| (!ms.is_empty()).then(|| ms[((ms.len() - 1) as f64 * p).round() as usize]);
        let topics: Vec<LiveTopic> = self
            .stats()
            .topics
            .iter()
            .map(|t| LiveTopic {
                topic: t.topic.clone(),
                received: t.received,
                decoded: t.decoded,
                rejected: t.rejected,
                lagged: t.lagged,
            })
            .collect();
        LiveSummary {
            clouds: self.clouds,
            latency_ms_p50: quantile(0.5),
            latency_ms_p99: quantile(0.99),
            latency_samples: ms.len(),
            lost: topics.iter().map(|t| t.lagged + t.rejected).sum(),
            topics,
            images: self.own.as_ref().map(|own| own.counts()),
        }
    }
}

impl Perceiver for LivePerceiver {
    fn front_end(&self) -> &'static str {
        match self.own {
            Some(_) => "image",
            None => "ros",
        }
    }

    fn frame_arrived(&self) -> Option<bool> {
        self.own.as_ref().map(|own| own.ready())
    }

    fn poll(
        &mut self,
        t_ns: u64,
        sink: &mut dyn RunSink,
    ) -> Result<Option<StreamChange>, RecordError> {
        self.take_arrivals(t_ns, sink)?;
        Ok(self.watchdog(t_ns))
    }

    fn holding(&self) -> bool {
        self.stale
    }

    fn on_stale(&self) -> OnStale {
        self.settings.on_stale
    }

    /// ROVIO's latest features and pose (module doc); before its first odometry the VO is
    /// initialising at the rig's measured pose. With gaze's own perception: the newest
    /// pair, tracked.
    fn frame(
        &mut self,
        t_ns: u64,
        _index: u64,
        world_from_cam0: &Isometry3<f64>,
        _sink: &mut dyn RunSink,
    ) -> Result<PerceivedFrame, ExperimentError> {
        if let Some(own) = &mut self.own {
            let seen = own.frame(world_from_cam0)?;
            self.latest_ros_stamp_ns = seen.image_stamp_ns.or(self.latest_ros_stamp_ns);
            return Ok(seen);
        }
        let tracked: Vec<TrackedFeature> = self
            .features
            .iter()
            .map(|f| TrackedFeature::from_position(f.id, f.position))
            .collect();
        let fresh = self.vo_fresh(t_ns);
        let estimate = match self.vo_world_from_cam0(world_from_cam0) {
            None => VoEstimate::initialising(*world_from_cam0),
            Some(pose) => VoEstimate::external(pose, fresh, tracked.len()),
        };
        Ok(PerceivedFrame {
            tracked,
            estimate,
            vo_matches: Vec::new(),
            image_stamp_ns: None,
        })
    }

    fn perceived(&mut self) {
        // Each cloud (pair) once: the first perception after it arrived.
        self.latency_pending = self.latency_pending.or(self.latest_ros_stamp_ns.take());
    }

    fn goals_written(&mut self) {
        // The goals written now are the first to follow that cloud.
        if let Some(stamp) = self.latency_pending.take() {
            self.latencies_ns.push((self.unix)() as i64 - stamp as i64);
        }
    }

    fn finish(
        &mut self,
        t_ns: u64,
        sink: &mut dyn RunSink,
    ) -> Result<Option<LiveSummary>, RecordError> {
        let summary = self.summary();
        match &summary.images {
            None if summary.clouds == 0 => {
                let message = "perception: no feature cloud arrived during the run".to_string();
                sink.event(t_ns, EventKind::PerceptionStale, message)?;
            }
            None => {}
            Some(images) => own_perception::report(images, t_ns, sink)?,
        }
        for topic in summary.topics.iter().filter(|t| t.lagged + t.rejected > 0) {
            let message = format!(
                "perception: {}: {} lagged behind, {} undecodable",
                topic.topic, topic.lagged, topic.rejected
            );
            sink.event(t_ns, EventKind::MessagesLost, message)?;
        }
        Ok(Some(summary))
    }
}
