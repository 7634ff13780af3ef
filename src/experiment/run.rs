//! The control loop of the rail experiment, shared by every [`Rig`].
//!
//! Time advances in integer nanoseconds in steps of the controller's integration step
//! (1 ms). Per step the virtual model integrates and the rig advances. At the control rate
//! (the camera's, 20 Hz) the servos are read and commanded — pan/tilt to the gaze setpoints
//! (or the neutral pose with gaze off), the belt to the profile's pulley rate. At the camera
//! rate the tracker looks from the camera pose that the rig's joint angles and base position
//! give (report eq. 3.25–3.26), the controller perceives the tracked features, the VO
//! estimates, and the images are rendered. The IMU (200 Hz) measures the camera body's motion
//! (finite differences of the poses one IMU period either side, so a sample is emitted one
//! period after its stamp). The IMU frame `imu0` coincides with `cam0`.
//!
//! An error from the rig ends the run as a fault: an `/events` fault entry naming the cause,
//! then `RunFinished` ("stopped: …"), and the summary carries it (`fault`); the caller
//! finishes the recording as usual. The simulated rig never fails, so its runs are as before.
//!
//! With live perception ([`run_with`], [`super::live`]) the same loop takes its features, VO
//! poses, images and IMU from a running ROS rig instead: the simulated tracker, IMU and VO
//! stay idle, the watchdog can hold the gaze (the virtual model pauses), and what the
//! bridge lost is reported at the end.
//!
//! Everything random comes from one seeded generator per stream (tracker, IMU, VO), so the
//! same experiment and seed give the same recording, byte for byte.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use super::live::{LivePerception, LiveSample, OnStale, StreamChange};
use super::{RailExperiment, Rig, RigError};
use crate::controller::{Controller, ControllerError, FeatureInCamera, FeatureTerm};
use crate::perception::imu::{ImuIntegrator, ImuModel, ImuNoise, ImuSample, ImuTruth};
use crate::perception::tracker::{TrackedFeature, Tracker};
use crate::perception::vo::{
    Prediction, StereoObservation, StereoVo, TrackingState, VoConfig, VoEstimate,
};
use crate::record::RecordError;
use crate::rig::rail::{RailProfile, RailSpec, Trapezoid};
use crate::scene::Scene;

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("rail profile: {0}")]
    Rail(#[from] crate::rig::rail::RailError),
    #[error("vo: {0}")]
    Vo(#[from] crate::perception::vo::VoError),
}

/// What happened at one camera frame, for the recording.
pub struct Frame<'a> {
    pub stamp_ns: u64,
    pub index: u64,
    pub world_from_cam0: Isometry3<f64>,
    pub tracked: &'a [TrackedFeature],
    pub features: &'a [FeatureInCamera],
    pub terms: &'a [FeatureTerm],
    pub vo_world_from_cam0: Isometry3<f64>,
    pub vo_state: TrackingState,
    pub vo_inliers: usize,
    pub vo_rms_px: Option<f64>,
}

/// Where the loop's output goes (the recording, or nothing).
pub trait Output {
    fn frame(&mut self, frame: &Frame<'_>) -> Result<(), RecordError>;
    fn imu(
        &mut self,
        stamp_ns: u64,
        angular_velocity_rad_s: &Vector3<f64>,
        linear_acceleration_m_s2: &Vector3<f64>,
    ) -> Result<(), RecordError>;
    fn control(
        &mut self,
        stamp_ns: u64,
        status: &[crate::record::messages::ServoStatus; 3],
        rail: &RailTick,
    ) -> Result<(), RecordError>;
    fn state(
        &mut self,
        stamp_ns: u64,
        gaze: &crate::controller::GazeState,
        q_rad: &[f64; 2],
        base_m: &Vector3<f64>,
    ) -> Result<(), RecordError>;
    fn event(
        &mut self,
        stamp_ns: u64,
        kind: crate::record::messages::EventKind,
        message: String,
    ) -> Result<(), RecordError>;
    /// A live IMU sample: `stamp_ns` on the run's clock (its arrival), `ros_stamp_ns` the
    /// sensor's own stamp.
    fn live_imu(
        &mut self,
        stamp_ns: u64,
        ros_stamp_ns: u64,
        angular_velocity_rad_s: &Vector3<f64>,
        linear_acceleration_m_s2: &Vector3<f64>,
    ) -> Result<(), RecordError> {
        let _ = ros_stamp_ns;
        self.imu(stamp_ns, angular_velocity_rad_s, linear_acceleration_m_s2)
    }
    /// A live camera image, `stamp_ns` on the run's clock (its arrival).
    fn live_image(
        &mut self,
        stamp_ns: u64,
        image: &crate::perception::ros::ImageMessage,
    ) -> Result<(), RecordError> {
        let _ = (stamp_ns, image);
        Ok(())
    }
}

/// The rail command at a control tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RailTick {
    pub velocity_m_s: f64,
    pub position_m: f64,
    pub pulley_rate_rad_s: f64,
    pub phase: &'static str,
}

/// The run's summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RailSummary {
    pub duration_s: f64,
    pub frames: u64,
    pub tracking_lost_s: f64,
    pub tracking_lost_intervals: u64,
    pub tracked_features_mean: f64,
    pub tracked_features_min: usize,
    pub score_mean: f64,
    /// Camera position error of the VO against the simulated truth at the end, m.
    pub final_vo_error_m: f64,
    /// RMS of that error over all frames, m.
    pub rms_vo_error_m: f64,
    /// Largest error over the run, m.
    pub max_vo_error_m: f64,
    /// Distance the camera travelled, m (for drift in %).
    pub distance_m: f64,
    pub gimbal_travel_rad: f64,
    /// The rig fault that ended the run early (hardware runs), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// Live perception's streams (runs with `--ros`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveSummary>,
}

/// What live perception delivered.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveSummary {
    pub clouds: u64,
    /// From a cloud's ROS stamp to the first goal write after the controller perceived it,
    /// ms (publisher and gaze on one clock).
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    pub latency_samples: usize,
    pub topics: Vec<LiveTopic>,
    /// Messages lagged or rejected over all topics.
    pub lost: u64,
}

/// One live topic's counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveTopic {
    pub topic: String,
    pub received: u64,
    pub decoded: u64,
    pub rejected: u64,
    pub lagged: u64,
}

/// The wall clock, ns since the Unix epoch: only for the latency against ROS stamps.
fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

fn live_summary(live: &LivePerception, latencies_ns: &[i64]) -> LiveSummary {
    let mut ms: Vec<f64> = latencies_ns.iter().map(|ns| *ns as f64 * 1e-6).collect();
    ms.sort_by(f64::total_cmp);
    let quantile =
        |p: f64| (!ms.is_empty()).then(|| ms[((ms.len() - 1) as f64 * p).round() as usize]);
    let stats = live.stats();
    let topics: Vec<LiveTopic> = stats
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
        clouds: live.clouds(),
        latency_ms_p50: quantile(0.5),
        latency_ms_p99: quantile(0.99),
        latency_samples: ms.len(),
        lost: topics.iter().map(|t| t.lagged + t.rejected).sum(),
        topics,
    }
}

/// The IMU and camera rates of the rig.
const IMU_PERIOD_NS: u64 = 5_000_000;

/// Runs the experiment on `rig` with simulated perception, sending everything to `out`.
/// `progress` is called at every camera frame with the run's time, s.
pub fn run(
    exp: &RailExperiment,
    rig: &mut dyn Rig,
    out: &mut dyn Output,
    progress: &mut dyn FnMut(f64),
) -> Result<RailSummary, ExperimentError> {
    run_with(exp, rig, None, out, progress)
}

/// Runs the experiment on `rig`, with live perception when `live` is given (module doc of
/// [`super::live`]): its features drive the gaze, its VO poses, images and IMU are
/// recorded, and the simulated camera, IMU and VO stay idle.
pub fn run_with(
    exp: &RailExperiment,
    rig: &mut dyn Rig,
    mut live: Option<&mut LivePerception>,
    out: &mut dyn Output,
    progress: &mut dyn FnMut(f64),
) -> Result<RailSummary, ExperimentError> {
    let rail_rig = exp.profile.rail.expect("a rail experiment has a rail rig");
    let profile = rail_profile(exp)?;
    let scene: Scene = exp.scene.generate(exp.seed);
    let mut controller = Controller::new(
        exp.controller.clone(),
        exp.pan_tilt.clone(),
        exp.inertia_kg_m2,
    )?;
    let stereo = rail_rig.stereo.camera;
    let mut tracker = Tracker::new(stereo, exp.tracker);
    let frame_period_ns = (1e9 / rail_rig.stereo.rate_hz).round() as u64;
    let step_ns = (exp.controller.step_s * 1e9).round() as u64;
    let state_period_ns = ((1e9 / exp.recording.state_rate_hz).round() as u64).max(step_ns);
    let duration_ns = ((profile.end_s() + exp.motion.end_s) * 1e9).round() as u64;
    // Independent streams: changing one model's draws does not shift another's.
    let mut rng_tracker = ChaCha8Rng::seed_from_u64(exp.seed ^ 0x7472_6163);
    let mut rng_imu = ChaCha8Rng::seed_from_u64(exp.seed ^ 0x696d_7530);
    let mut rng_vo = ChaCha8Rng::seed_from_u64(exp.seed ^ 0x766f_7630);
    let imu_spec = rail_rig.imu;
    let mut imu = ImuModel::new(ImuNoise {
        gyroscope_noise_density: imu_spec.gyroscope_noise_density,
        gyroscope_random_walk: imu_spec.gyroscope_random_walk,
        accelerometer_noise_density: imu_spec.accelerometer_noise_density,
        accelerometer_random_walk: imu_spec.accelerometer_random_walk,
        rate_hz: imu_spec.rate_hz,
    });
    let pose_at = |rig: &dyn Rig| -> Isometry3<f64> {
        let p = rig.pose();
        world_from_base(p.base_m, rail_rig.base_height_m)
            * exp.pan_tilt.chain.base_from_camera(&p.q_rad)
    };
    let start_pose = pose_at(rig);
    let vo_config = VoConfig {
        min_inliers: exp.vo.min_inliers,
        ..VoConfig::default()
    };
    let mut vo = StereoVo::new(stereo, vo_config, start_pose)?;
    let mut integrator = ImuIntegrator::new(start_pose, Vector3::zeros());
    let mut vo_velocity = Vector3::zeros();
    let mut last_vo_pose = start_pose;

    let neutral = controller.setpoints();
    let mut features: Vec<FeatureInCamera> = Vec::new();
    let mut terms: Vec<FeatureTerm> = Vec::new();
    let mut stats = Stats::default();
    // Camera poses one IMU period before, at, and after the IMU stamp.
    let mut imu_poses = [start_pose, start_pose, start_pose];
    let mut last_q = rig.pose().q_rad;
    let mut frame_index = 0u64;
    let mut vo_state = TrackingState::Initialising;
    let mut last_imu: Option<ImuSample> = None;
    let mut last_frame_pose = start_pose;
    out.event(
        0,
        crate::record::messages::EventKind::RunStarted,
        format!("rail experiment {}", exp.name),
    )?;
    let mut last_phase = "";
    let mut held_goals = neutral;
    // End-to-end latency (live): a cloud's ROS stamp until the first goals after it.
    let mut latency_pending: Option<u64> = None;
    let mut latencies_ns: Vec<i64> = Vec::new();
    let mut t_ns = 0u64;
    // A rig error is a fault: the rig has stopped itself; record it and end the run.
    let mut fault: Option<RigError> = None;
    macro_rules! rig_call {
        ($e:expr) => {
            match $e {
                Ok(v) => v,
                Err(e) => {
                    fault = Some(e);
                    break;
                }
            }
        };
    }
    while t_ns <= duration_ns {
        let t_s = t_ns as f64 / 1e9;
        if let Some(live) = live.as_deref_mut() {
            live.poll(t_ns, &mut |sample| match sample {
                LiveSample::Imu {
                    stamp_ns,
                    ros_stamp_ns,
                    angular_velocity_rad_s,
                    linear_acceleration_m_s2,
                } => out.live_imu(
                    stamp_ns,
                    ros_stamp_ns,
                    &angular_velocity_rad_s,
                    &linear_acceleration_m_s2,
                ),
                LiveSample::Image { stamp_ns, image } => out.live_image(stamp_ns, image),
            })?;
            if let Some(change) = live.watchdog(t_ns) {
                use crate::record::messages::EventKind;
                match change {
                    StreamChange::Stale { topic, silent_s } => {
                        let stop = live.settings().on_stale == OnStale::Stop;
                        let message = format!(
                            "perception: {topic} silent for {silent_s:.2} s: {}",
                            if stop { "stopping" } else { "gaze held" }
                        );
                        out.event(t_ns, EventKind::PerceptionStale, message.clone())?;
                        if stop {
                            fault = Some(RigError::Perception(message));
                            break;
                        }
                    }
                    StreamChange::Fresh { topic } => {
                        out.event(
                            t_ns,
                            EventKind::PerceptionResumed,
                            format!("perception: {topic} back: gaze resumed"),
                        )?;
                    }
                }
            }
        }
        let holding = live.as_deref().is_some_and(LivePerception::holding);
        if t_ns.is_multiple_of(frame_period_ns) {
            // Control tick: read, then command.
            let status = rig_call!(rig.status());
            let goals = if !exp.controller.gaze_on {
                neutral
            } else if holding {
                held_goals
            } else {
                controller.setpoints()
            };
            held_goals = goals;
            let pulley = profile.pulley_rate_rad_s(t_s);
            rig_call!(rig.command(&goals, pulley));
            if let Some(stamp) = latency_pending.take() {
                // The goals written now are the first to follow that cloud.
                latencies_ns.push(wall_ns() as i64 - stamp as i64);
            }
            let phase = profile.phase(t_s).as_str();
            if phase != last_phase {
                out.event(
                    t_ns,
                    crate::record::messages::EventKind::Phase,
                    phase.to_string(),
                )?;
                last_phase = phase;
            }
            out.control(
                t_ns,
                &status,
                &RailTick {
                    velocity_m_s: profile.velocity_m_s(t_s),
                    position_m: profile.position_m(t_s),
                    pulley_rate_rad_s: pulley,
                    phase,
                },
            )?;
            // Camera frame.
            let world_from_cam0 = pose_at(rig);
            let tracked: Vec<TrackedFeature> = match live.as_deref() {
                None => tracker.track(&world_from_cam0, &scene.features, &mut rng_tracker),
                Some(live) => live
                    .features()
                    .iter()
                    .map(|f| TrackedFeature::from_position(f.id, f.position))
                    .collect(),
            };
            features.clear();
            features.extend(tracked.iter().map(|f| FeatureInCamera {
                id: f.id,
                position: f.position_in_cam0_m,
            }));
            let observations: Vec<StereoObservation> = tracked
                .iter()
                .map(|f| StereoObservation {
                    id: f.id,
                    left_px: f.left_px,
                    right_px: f.right_px,
                })
                .collect();
            let prediction = (frame_index > 0).then(|| Prediction {
                cam0_prev_from_cam0: last_vo_pose.inverse() * integrator.world_from_imu(),
                rotation_only: false,
            });
            let estimate = match live.as_deref_mut() {
                None => vo.process(&observations, prediction.as_ref(), &mut rng_vo),
                Some(live) => {
                    let fresh = live.vo_fresh(t_ns);
                    match live.vo_world_from_cam0(&world_from_cam0) {
                        None => VoEstimate::initialising(world_from_cam0),
                        Some(pose) => VoEstimate::external(pose, fresh, tracked.len()),
                    }
                }
            };
            let dt = frame_period_ns as f64 * 1e-9;
            if estimate.state == TrackingState::Tracking && frame_index > 0 {
                vo_velocity = (estimate.world_from_cam0.translation.vector
                    - last_vo_pose.translation.vector)
                    / dt;
            }
            if estimate.state != vo_state {
                use crate::record::messages::EventKind;
                let (kind, what) = match estimate.state {
                    TrackingState::Lost => (EventKind::TrackingLost, "tracking lost"),
                    TrackingState::Tracking => (EventKind::TrackingRegained, "tracking"),
                    TrackingState::Initialising => (EventKind::TrackingRegained, "initialising"),
                };
                out.event(
                    t_ns,
                    kind,
                    format!(
                        "vo: {what} ({} inliers of {})",
                        estimate.inliers,
                        tracked.len()
                    ),
                )?;
                if estimate.state == TrackingState::Lost {
                    stats.lost_intervals += 1;
                }
                vo_state = estimate.state;
            }
            last_vo_pose = estimate.world_from_cam0;
            integrator.reset(last_vo_pose, vo_velocity);
            // The gaze controller perceives at its own rate (here the camera's), from the
            // latest frame's features.
            if controller.sample_due() && !holding {
                let sample = controller.perceive(&features, Some(&mut terms));
                stats.score_sum += sample.score;
                stats.samples += 1;
                if let Some(live) = live.as_deref() {
                    latency_pending = latency_pending.or(live.cloud_ros_stamp_ns());
                }
            }
            let error = (estimate.world_from_cam0.translation.vector
                - world_from_cam0.translation.vector)
                .norm();
            stats.frame(
                tracked.len(),
                estimate.state == TrackingState::Lost,
                error,
                dt,
            );
            out.frame(&Frame {
                stamp_ns: t_ns,
                index: frame_index,
                world_from_cam0,
                tracked: &tracked,
                features: &features,
                terms: &terms,
                vo_world_from_cam0: estimate.world_from_cam0,
                vo_state: estimate.state,
                vo_inliers: estimate.inliers,
                vo_rms_px: estimate.reprojection_rms_px,
            })?;
            stats.distance_m +=
                (world_from_cam0.translation.vector - last_frame_pose.translation.vector).norm();
            last_frame_pose = world_from_cam0;
            frame_index += 1;
            progress(t_s);
        }
        // Between frames (a perception rate other than the camera's), the held features.
        if controller.sample_due() && !holding {
            let sample = controller.perceive(&features, Some(&mut terms));
            stats.score_sum += sample.score;
            stats.samples += 1;
            if let Some(live) = live.as_deref() {
                latency_pending = latency_pending.or(live.cloud_ros_stamp_ns());
            }
        }
        // Holding (a live stream went silent): the virtual model pauses where it is.
        let gaze = if holding {
            controller.gaze_state()
        } else {
            controller.step()
        };
        let next_ns = t_ns + step_ns;
        rig_call!(rig.advance_to(next_ns));
        let q = rig.pose().q_rad;
        stats.gimbal_travel_rad += (q[0] - last_q[0]).abs() + (q[1] - last_q[1]).abs();
        last_q = q;
        // imu_poses[1] is the pose one IMU period ago: emit the IMU sample stamped then.
        if next_ns.is_multiple_of(IMU_PERIOD_NS) {
            imu_poses = [imu_poses[1], imu_poses[2], pose_at(rig)];
        }
        let imu_stamp_ns = next_ns.saturating_sub(IMU_PERIOD_NS);
        if next_ns.is_multiple_of(IMU_PERIOD_NS) && imu_stamp_ns > 0 && live.is_none() {
            let dt = IMU_PERIOD_NS as f64 * 1e-9;
            let truth = truth_from_poses(&imu_poses, dt);
            let sample = imu.measure(&truth, dt, &mut rng_imu);
            if let Some(previous) = &last_imu {
                integrator.integrate(previous, &sample, dt);
            }
            last_imu = Some(sample);
            out.imu(
                imu_stamp_ns,
                &sample.angular_velocity_rad_s,
                &sample.linear_acceleration_m_s2,
            )?;
        }
        if next_ns.is_multiple_of(state_period_ns) {
            let p = rig.pose();
            let base = world_from_base(p.base_m, rail_rig.base_height_m)
                .translation
                .vector;
            out.state(next_ns, &gaze, &p.q_rad, &base)?;
        }
        t_ns = next_ns;
    }
    // Live messages lost on the way are reported, never dropped silently.
    let live_summary = live.as_deref().map(|l| live_summary(l, &latencies_ns));
    if let Some(l) = &live_summary {
        if l.clouds == 0 {
            out.event(
                t_ns,
                crate::record::messages::EventKind::PerceptionStale,
                "perception: no feature cloud arrived during the run".to_string(),
            )?;
        }
        for topic in l.topics.iter().filter(|t| t.lagged + t.rejected > 0) {
            out.event(
                t_ns,
                crate::record::messages::EventKind::MessagesLost,
                format!(
                    "perception: {}: {} lagged behind, {} undecodable",
                    topic.topic, topic.lagged, topic.rejected
                ),
            )?;
        }
    }
    if let Some(e) = fault {
        use crate::record::messages::EventKind;
        let message = e.to_string();
        out.event(t_ns, EventKind::Fault, message.clone())?;
        out.event(t_ns, EventKind::RunFinished, format!("stopped: {message}"))?;
        let mut summary = stats.summary(t_ns as f64 / 1e9, frame_index);
        summary.fault = Some(message);
        summary.live = live_summary;
        return Ok(summary);
    }
    out.event(
        t_ns,
        crate::record::messages::EventKind::RunFinished,
        "completed".to_string(),
    )?;
    let mut summary = stats.summary(duration_ns as f64 / 1e9, frame_index);
    summary.live = live_summary;
    Ok(summary)
}

/// The IMU's true motion at the middle of three poses `h_s` apart (central differences).
///
/// `h_s` is the IMU period, not the loop step: the acceleration is then the mean over the
/// period, so integrating the samples telescopes to the poses' own velocity change. A rig
/// whose pose moves in steps (the hardware rig corrects its extrapolation at every 20 Hz
/// read) would otherwise show a step as a one-millisecond spike that a 5 ms sample blows up
/// fivefold, or misses entirely.
fn truth_from_poses(poses: &[Isometry3<f64>; 3], h_s: f64) -> ImuTruth {
    let x = |i: usize| poses[i].translation.vector;
    let pose = poses[1];
    let phi = |p: &Isometry3<f64>| (pose.rotation.inverse() * p.rotation).scaled_axis();
    ImuTruth {
        world_from_imu: pose,
        velocity_in_world: (x(2) - x(0)) / (2.0 * h_s),
        angular_velocity_in_imu: (phi(&poses[2]) - phi(&poses[0])) / (2.0 * h_s),
        acceleration_in_world: (x(2) - 2.0 * x(1) + x(0)) / (h_s * h_s),
    }
}

/// The validated belt profile of an experiment.
pub fn rail_profile(exp: &RailExperiment) -> Result<RailProfile, ExperimentError> {
    let rig = exp.profile.rail.expect("a rail experiment has a rail rig");
    let m = &exp.motion;
    Ok(RailProfile::new(
        RailSpec {
            pulley_diameter_m: rig.belt.pulley_diameter_m,
            ticks_per_rev: rig.belt.ticks_per_rev,
            belt_servo_max_speed_rad_s: rig.belt.max_speed_rad_s,
            soft_limits_m: (rig.rail_limits_m[0], rig.rail_limits_m[1]),
        },
        Trapezoid {
            cruise_speed_m_s: m.cruise_speed_m_s,
            acceleration_m_s2: m.acceleration_m_s2,
            stroke_m: m.stroke_m,
            dwell_s: m.dwell_s,
            start_s: m.start_s,
        },
    )?)
}

/// The cart's base frame: `base_m` along the rail (world x), `height_m` up, not rotated.
pub fn world_from_base(base_m: f64, height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(base_m, 0.0, height_m),
        UnitQuaternion::identity(),
    )
}

#[derive(Default)]
struct Stats {
    frames: u64,
    lost_frames: u64,
    lost_s: f64,
    lost_intervals: u64,
    tracked_sum: usize,
    tracked_min: Option<usize>,
    score_sum: f64,
    samples: u64,
    error_sq_sum: f64,
    error_max: f64,
    last_error: f64,
    distance_m: f64,
    gimbal_travel_rad: f64,
}

impl Stats {
    fn frame(&mut self, tracked: usize, lost: bool, error_m: f64, dt_s: f64) {
        self.frames += 1;
        if lost {
            self.lost_frames += 1;
            self.lost_s += dt_s;
        }
        self.tracked_sum += tracked;
        self.tracked_min = Some(self.tracked_min.map_or(tracked, |m| m.min(tracked)));
        self.error_sq_sum += error_m * error_m;
        self.error_max = self.error_max.max(error_m);
        self.last_error = error_m;
    }

    fn summary(&self, duration_s: f64, frames: u64) -> RailSummary {
        let n = self.frames.max(1) as f64;
        RailSummary {
            duration_s,
            frames,
            tracking_lost_s: self.lost_s,
            tracking_lost_intervals: self.lost_intervals,
            tracked_features_mean: self.tracked_sum as f64 / n,
            tracked_features_min: self.tracked_min.unwrap_or(0),
            score_mean: self.score_sum / self.samples.max(1) as f64,
            final_vo_error_m: self.last_error,
            rms_vo_error_m: (self.error_sq_sum / n).sqrt(),
            max_vo_error_m: self.error_max,
            distance_m: self.distance_m,
            gimbal_travel_rad: self.gimbal_travel_rad,
            fault: None,
            live: None,
        }
    }
}
