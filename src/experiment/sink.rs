//! Where the rail loop's output goes: the [`RunSink`] interface that the recording
//! (`super::recording::RailRecorder`) implements, and the records the loop hands it.
//!
//! Stamps are ns of the run's clock (the MCAP log time). A sample from a live sensor also
//! carries the sensor's own stamp (`header_stamp_ns`), which goes into the message header;
//! simulated samples use the run's clock for both.

use nalgebra::{Isometry3, Vector3};

use crate::controller::{FeatureInCamera, FeatureTerm, GazeState};
use crate::perception::tracker::TrackedFeature;
use crate::perception::vo::TrackingState;
use crate::record::RecordError;
use crate::record::messages::{EventKind, ServoStatus};

/// What happened at one camera frame.
pub struct FrameRecord<'a> {
    pub stamp_ns: u64,
    /// The stamp of the images it tracked, their camera's clock (a live rig's ROS stamp;
    /// `stamp_ns` when they were taken on the run's): the overlays' and the camera info's.
    pub image_stamp_ns: u64,
    pub index: u64,
    pub world_from_cam0: Isometry3<f64>,
    pub tracked: &'a [TrackedFeature],
    pub features: &'a [FeatureInCamera],
    /// The controller's per-feature terms, in `tracked`'s order (empty before the first
    /// sample).
    pub terms: &'a [FeatureTerm],
    pub vo_world_from_cam0: Isometry3<f64>,
    pub vo_state: TrackingState,
    pub vo_inliers: usize,
    pub vo_rms_px: Option<f64>,
    /// The VO's verdict per matched feature (id, inlier), [`crate::experiment::perceiver::PerceivedFrame::vo_matches`].
    pub vo_matches: &'a [(u64, bool)],
}

impl<'a> FrameRecord<'a> {
    /// Frame `index` at `stamp_ns` as perception `seen` it and the gaze took it in, the
    /// rig's camera at `world_from_cam0`.
    pub(crate) fn new(
        stamp_ns: u64,
        index: u64,
        world_from_cam0: Isometry3<f64>,
        seen: &'a crate::experiment::perceiver::PerceivedFrame,
        gaze: &'a crate::experiment::schedule::GazeStep,
    ) -> FrameRecord<'a> {
        let estimate = &seen.estimate;
        FrameRecord {
            stamp_ns,
            image_stamp_ns: seen.image_stamp_ns.unwrap_or(stamp_ns),
            index,
            world_from_cam0,
            tracked: &seen.tracked,
            features: gaze.features(),
            terms: gaze.terms(),
            vo_world_from_cam0: estimate.world_from_cam0,
            vo_state: estimate.state,
            vo_inliers: estimate.inliers,
            vo_rms_px: estimate.reprojection_rms_px,
            vo_matches: &seen.vo_matches,
        }
    }
}

/// The belt's command at a control tick.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BeltCommand {
    pub velocity_m_s: f64,
    pub position_m: f64,
    pub pulley_rate_rad_s: f64,
    pub phase: &'static str,
}

/// A camera image, rendered or from a live camera.
pub struct CameraImage<'a> {
    /// 0 for `cam0`, 1 for `cam1`.
    pub camera: u8,
    pub header_stamp_ns: u64,
    pub width: u32,
    pub height: u32,
    pub encoding: &'a str,
    pub step: u32,
    pub data: &'a [u8],
}

/// Where the loop's output goes (the recording, or nothing).
pub trait RunSink {
    fn frame(&mut self, frame: &FrameRecord<'_>) -> Result<(), RecordError>;
    fn image(&mut self, stamp_ns: u64, image: &CameraImage<'_>) -> Result<(), RecordError>;
    fn imu(
        &mut self,
        stamp_ns: u64,
        header_stamp_ns: u64,
        angular_velocity_rad_s: &Vector3<f64>,
        linear_acceleration_m_s2: &Vector3<f64>,
    ) -> Result<(), RecordError>;
    fn control(
        &mut self,
        stamp_ns: u64,
        status: &[ServoStatus; 3],
        belt: &BeltCommand,
    ) -> Result<(), RecordError>;
    fn state(
        &mut self,
        stamp_ns: u64,
        gaze: &GazeState,
        q_rad: &[f64; 2],
        base_m: &Vector3<f64>,
    ) -> Result<(), RecordError>;
    fn event(&mut self, stamp_ns: u64, kind: EventKind, message: String)
    -> Result<(), RecordError>;
}
