//! One rail run's time series, read from its recording: what the analysis needs and nothing
//! more. Images are never read: the reader asks only for state topics, and the chunk index
//! lets it skip every image chunk (docs/architecture.md §7, mcap).
//!
//! Read: `/servo/pan`, `/servo/tilt`, `/servo/belt` (20 Hz; the belt's multi-turn ticks are
//! the ground truth), `/vo/pose` and `/vo/status` (per camera frame), `/gaze/state` (S and
//! the virtual model), `/rail/command` (the commanded base velocity), `/gaze/features` (the
//! track ids, their positions in the camera frame and, in simulation, each track's truth
//! error), and the metadata: the belt geometry (`gaze.pulley_diameter_m`,
//! `gaze.ticks_per_rev`) and the resolved configuration (`gaze.config`: the pan-tilt chain,
//! the base height, the VO's minimum inliers, the front end, the field of view and the stereo
//! baseline). `/ground_truth/base` (simulation only) is read too when present, for checks.
//!
//! Invariants: every series is in log-time order; stamps are the run's clock (ns).

use nalgebra::{Isometry3, Vector3};

use super::AnalysisError;
use super::ground_truth::{self, BasePosition, Belt};
use crate::controller::JointRole;
use crate::controller::policy::ViewMeasure;
use crate::geometry::TwoAxisChain;
use crate::record::Recording;
use crate::record::messages::{
    EventKind, FeatureRecord, GazeState, PoseInFrame, RailCommand, ServoStatus, VoStatus,
    isometry_from_pose,
};
use crate::record::reader::Stamped;
use crate::record::topics;

/// The topics a rail run's analysis reads (and the only ones it loads).
pub(crate) const TOPICS: [&str; 8] = [
    topics::SERVO_PAN.name,
    topics::SERVO_TILT.name,
    topics::SERVO_BELT.name,
    topics::VO_POSE.name,
    topics::VO_STATUS.name,
    topics::GAZE_STATE.name,
    topics::RAIL_COMMAND.name,
    topics::GAZE_FEATURES.name,
];

/// What the recording says about the run.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunInfo {
    pub path: String,
    pub experiment: Option<String>,
    /// `gaze` metadata: `on` / `off`.
    pub gaze_on: Option<bool>,
    pub seed: Option<u64>,
    pub backend: Option<String>,
    pub images_recorded: Option<bool>,
    pub images_dropped: Option<u64>,
}

/// The pan-tilt unit as recorded: the chain and which joint is pan and which tilt.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordedPanTilt {
    pub chain: TwoAxisChain,
    pub roles: [JointRole; 2],
}

/// A rail run's series, all in log-time order.
#[derive(Clone, Debug)]
pub struct RunSeries {
    pub info: RunInfo,
    pub belt: Belt,
    pub pan_tilt: RecordedPanTilt,
    /// Height of the pan-tilt base above the world origin, m.
    pub base_height_m: f64,
    /// The VO's minimum inliers (frames with fewer tracked features cannot be estimated).
    pub vo_min_inliers: usize,
    /// The camera's field of view and stereo baseline, for the view measures.
    pub view: ViewMeasure,
    pub pan: Vec<Stamped<ServoStatus>>,
    pub tilt: Vec<Stamped<ServoStatus>>,
    pub belt_status: Vec<Stamped<ServoStatus>>,
    /// Base position from the belt (ground truth), one per belt status.
    pub base: Vec<BasePosition>,
    /// The VO's `world_from_cam0`, per camera frame.
    pub vo_pose: Vec<(u64, Isometry3<f64>)>,
    pub vo_status: Vec<Stamped<VoStatus>>,
    pub gaze: Vec<Stamped<GazeState>>,
    pub rail: Vec<Stamped<RailCommand>>,
    /// The recorded front end (`image`, `model`), when the configuration names one.
    pub front_end: Option<String>,
    /// Per `/gaze/features` message: the track ids and their truth errors.
    pub tracks: Vec<FrameTracks>,
}

/// The tracks of one camera frame, from `/gaze/features`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameTracks {
    pub stamp_ns: u64,
    pub ids: Vec<u64>,
    /// Each track's position in the camera frame as the controller saw it, m.
    pub positions_in_camera_m: Vec<Vector3<f64>>,
    /// Simulation truth, px: one per track that has it.
    pub errors_px: Vec<f64>,
}

impl FrameTracks {
    fn of(stamp_ns: u64, features: &[FeatureRecord]) -> FrameTracks {
        FrameTracks {
            stamp_ns,
            ids: features.iter().map(|f| f.id).collect(),
            positions_in_camera_m: features
                .iter()
                .map(|f| Vector3::from(f.position_in_camera_m))
                .collect(),
            errors_px: features.iter().filter_map(|f| f.track_error_px).collect(),
        }
    }
}

/// The VO's minimum inliers when the recording does not say (`VoConfig`'s default).
const DEFAULT_MIN_INLIERS: usize = 10;

/// The VO's cam0 poses of a recording, by log time: all there is of a trajectory in a
/// recording without a rig (a ROS recording reprocessed, `gaze export`).
pub fn vo_poses(recording: &mut Recording) -> Result<Vec<(u64, Isometry3<f64>)>, AnalysisError> {
    let path = recording.path().display().to_string();
    if recording.channel(topics::VO_POSE.name).is_none() {
        return Err(AnalysisError::MissingTopic {
            path,
            topic: topics::VO_POSE.name,
            hint: "a recording of gaze's has the VO's poses; was it reprocessed?",
        });
    }
    let batch = recording.read_batch(&[topics::VO_POSE.name], 0..u64::MAX)?;
    vo_poses_of(&path, batch.decode(topics::VO_POSE)?)
}

fn vo_poses_of(
    path: &str,
    messages: Vec<Stamped<PoseInFrame>>,
) -> Result<Vec<(u64, Isometry3<f64>)>, AnalysisError> {
    messages
        .iter()
        .map(|m| {
            let pose = isometry_from_pose(&m.message).ok_or_else(|| AnalysisError::BadMessage {
                path: path.to_string(),
                topic: topics::VO_POSE.name,
                stamp_ns: m.log_time_ns,
                reason: "the pose is missing a part or is not finite".into(),
            })?;
            Ok((m.log_time_ns, pose))
        })
        .collect()
}

impl RunSeries {
    /// Reads a rail run's series. A recording that lacks what the analysis needs (a study
    /// recording, a run without servos or VO) is refused with the name of what is missing.
    pub fn read(recording: &mut Recording) -> Result<RunSeries, AnalysisError> {
        let path = recording.path().display().to_string();
        let missing = |topic: &'static str, hint: &'static str| AnalysisError::MissingTopic {
            path: path.clone(),
            topic,
            hint,
        };
        for (topic, hint) in [
            (
                topics::SERVO_BELT.name,
                "the ground truth comes from the belt servo; is this a rail run?",
            ),
            (
                topics::SERVO_PAN.name,
                "the VO base pose needs the measured pan angle; is this a rail run?",
            ),
            (
                topics::SERVO_TILT.name,
                "the VO base pose needs the measured tilt angle; is this a rail run?",
            ),
            (
                topics::VO_POSE.name,
                "the VO error needs the VO poses; was the run stopped before the first frame?",
            ),
        ] {
            if recording.channel(topic).is_none() {
                return Err(missing(topic, hint));
            }
        }
        let config = crate::recorded::rail(recording)?;
        let view = view_measure(&config, &path)?;
        let info = run_info(recording)?;
        let belt = Belt::from_recording(recording)?;
        // One pass over the file for every topic (each chunk decompressed once).
        let batch = recording.read_batch(&TOPICS, 0..u64::MAX)?;
        let pan = batch.decode(topics::SERVO_PAN)?;
        let tilt = batch.decode(topics::SERVO_TILT)?;
        let belt_status = batch.decode(topics::SERVO_BELT)?;
        let base = ground_truth::positions_from_statuses(&belt, &belt_status);
        let vo_pose = vo_poses_of(&path, batch.decode(topics::VO_POSE)?)?;
        let vo_status = batch.decode(topics::VO_STATUS)?;
        let gaze = batch.decode(topics::GAZE_STATE)?;
        let rail = batch.decode(topics::RAIL_COMMAND)?;
        let tracks: Vec<FrameTracks> = batch
            .decode(topics::GAZE_FEATURES)?
            .into_iter()
            .map(|m| FrameTracks::of(m.log_time_ns, &m.message.features))
            .collect();
        // A run's messages are logged on its clock, which ends where the run says it
        // finished: a later log time (an edited or corrupt file) is not the run's.
        if let Some(finished_ns) = finished_ns(recording)? {
            let latest = [
                (
                    topics::SERVO_PAN.name,
                    pan.iter().map(|m| m.log_time_ns).max(),
                ),
                (
                    topics::SERVO_TILT.name,
                    tilt.iter().map(|m| m.log_time_ns).max(),
                ),
                (
                    topics::SERVO_BELT.name,
                    belt_status.iter().map(|m| m.log_time_ns).max(),
                ),
                (topics::VO_POSE.name, vo_pose.iter().map(|m| m.0).max()),
                (
                    topics::VO_STATUS.name,
                    vo_status.iter().map(|m| m.log_time_ns).max(),
                ),
                (
                    topics::GAZE_STATE.name,
                    gaze.iter().map(|m| m.log_time_ns).max(),
                ),
                (
                    topics::RAIL_COMMAND.name,
                    rail.iter().map(|m| m.log_time_ns).max(),
                ),
                (
                    topics::GAZE_FEATURES.name,
                    tracks.iter().map(|t| t.stamp_ns).max(),
                ),
            ];
            for (topic, latest) in latest {
                if let Some(stamp_ns) = latest
                    && stamp_ns > finished_ns
                {
                    return Err(AnalysisError::BadMessage {
                        path,
                        topic,
                        stamp_ns,
                        reason: format!(
                            "logged after the run finished (at {finished_ns} ns, /events): its \
                             log time is not the run's clock"
                        ),
                    });
                }
            }
        }
        for (topic, empty) in [
            (topics::SERVO_BELT.name, belt_status.is_empty()),
            (topics::SERVO_PAN.name, pan.is_empty()),
            (topics::SERVO_TILT.name, tilt.is_empty()),
            (topics::VO_POSE.name, vo_pose.is_empty()),
        ] {
            if empty {
                return Err(missing(topic, "the channel exists but holds no messages"));
            }
        }
        Ok(RunSeries {
            info,
            belt,
            pan_tilt: RecordedPanTilt {
                chain: config.pan_tilt.chain,
                roles: config.pan_tilt.joints.map(|j| j.role),
            },
            base_height_m: config.rig.base_height_m,
            vo_min_inliers: config.vo.map_or(DEFAULT_MIN_INLIERS, |v| v.min_inliers),
            view,
            front_end: config.front_end,
            tracks,
            pan,
            tilt,
            belt_status,
            base,
            vo_pose,
            vo_status,
            gaze,
            rail,
        })
    }

    /// The servo series of chain joint `i` (0 = the base joint).
    pub(crate) fn joint_series(&self, i: usize) -> &[Stamped<ServoStatus>] {
        match self.pan_tilt.roles[i] {
            JointRole::Pan => &self.pan,
            JointRole::Tilt => &self.tilt,
        }
    }
}

/// The view measures' camera from the recorded configuration: a field of view inside
/// (0, π) per axis and a positive baseline, else the metadata is refused by name.
fn view_measure(
    config: &crate::recorded::RailConfig,
    path: &str,
) -> Result<ViewMeasure, AnalysisError> {
    let invalid = |reason: String| AnalysisError::Metadata {
        path: path.to_string(),
        key: crate::record::header::CONFIG_METADATA,
        reason,
    };
    let fov = config.controller.field_of_view_rad;
    if !fov.iter().all(|a| *a > 0.0 && *a < std::f64::consts::PI) {
        return Err(invalid(format!(
            "controller.field_of_view_rad = {fov:?}: each angle must lie between 0 and π"
        )));
    }
    let baseline_m = config.rig.stereo.camera.baseline_m;
    if !(baseline_m > 0.0 && baseline_m.is_finite()) {
        return Err(invalid(format!(
            "rig.stereo.camera.baseline_m = {baseline_m}: must be positive"
        )));
    }
    Ok(ViewMeasure::new(fov, baseline_m))
}

/// The log time of the run's last "run finished" event, if it has one (a killed run has
/// none).
fn finished_ns(recording: &mut Recording) -> Result<Option<u64>, AnalysisError> {
    if recording.channel(topics::EVENTS.name).is_none() {
        return Ok(None);
    }
    Ok(recording
        .read_topic(topics::EVENTS, 0..u64::MAX)?
        .iter()
        .filter(|e| e.message.kind == EventKind::RunFinished)
        .map(|e| e.log_time_ns)
        .max())
}

fn run_info(recording: &mut Recording) -> Result<RunInfo, AnalysisError> {
    let gaze = recording
        .metadata()
        .get(crate::record::header::RUN_METADATA)
        .cloned()
        .unwrap_or_default();
    Ok(RunInfo {
        path: recording.path().display().to_string(),
        experiment: gaze.get("experiment_name").cloned(),
        gaze_on: gaze.get("gaze").and_then(|g| match g.as_str() {
            "on" => Some(true),
            "off" => Some(false),
            _ => None,
        }),
        seed: gaze.get("seed").and_then(|s| s.parse().ok()),
        backend: gaze.get("backend").cloned(),
        images_recorded: gaze.get("images").and_then(|s| s.parse().ok()),
        images_dropped: recording.images_dropped()?,
    })
}
