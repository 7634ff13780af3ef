//! The channels of a rail-rig recording, DESIGN.md §5, in one place: the rail experiment
//! and the synthetic rig-like data (benchmarks, tests) add exactly the same topics.

use super::messages::{
    CameraCalibration, Features, FrameTransforms, GazeState, Imu, PoseInFrame, RailCommand,
    RawImage, ServoStatus, VoStatus,
};
use super::{Channel, Family, RecordError, RecorderBuilder};

/// Typed handles to every rail-rig topic (`/events` comes with every recorder).
#[derive(Clone, Copy, Debug)]
pub struct RigChannels {
    /// `/cam0/image_raw`, `/cam1/image_raw`.
    pub images: [Channel<RawImage>; 2],
    pub camera_info: Channel<CameraCalibration>,
    pub imu: Channel<Imu>,
    /// `/servo/pan`, `/servo/tilt`, `/servo/belt`.
    pub servos: [Channel<ServoStatus>; 3],
    pub features: Channel<Features>,
    pub state: Channel<GazeState>,
    pub vo_pose: Channel<PoseInFrame>,
    pub vo_status: Channel<VoStatus>,
    pub rail: Channel<RailCommand>,
    pub tf: Channel<FrameTransforms>,
    pub ground_truth: Channel<PoseInFrame>,
}

impl RigChannels {
    pub fn add(b: &mut RecorderBuilder) -> Result<RigChannels, RecordError> {
        Ok(RigChannels {
            images: [
                b.channel("/cam0/image_raw", Family::Image)?,
                b.channel("/cam1/image_raw", Family::Image)?,
            ],
            camera_info: b.channel("/cam0/camera_info", Family::State)?,
            imu: b.channel("/imu0", Family::State)?,
            servos: [
                b.channel("/servo/pan", Family::State)?,
                b.channel("/servo/tilt", Family::State)?,
                b.channel("/servo/belt", Family::State)?,
            ],
            features: b.channel("/gaze/features", Family::State)?,
            state: b.channel("/gaze/state", Family::State)?,
            vo_pose: b.channel("/vo/pose", Family::State)?,
            vo_status: b.channel("/vo/status", Family::State)?,
            rail: b.channel("/rail/command", Family::State)?,
            tf: b.channel("/tf", Family::State)?,
            ground_truth: b.channel("/ground_truth/base", Family::State)?,
        })
    }
}
