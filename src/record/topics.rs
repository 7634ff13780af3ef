//! The topics of gaze's recordings, DESIGN.md §5, in one place: each a typed descriptor
//! ([`Topic`]: its name, its message type and its chunk [`Family`]) that writers add and
//! readers read by, so that a name is spelt once. [`RigChannels`] adds every rail-rig
//! topic: the rail experiment and the synthetic rig-like data (benchmarks, tests) record
//! exactly the same ones.

use std::marker::PhantomData;

use super::messages::{
    CameraCalibration, Event, Features, FrameTransforms, GazeState, Imu, PoseInFrame, RailCommand,
    RawImage, ServoStatus, StudyBase, VoStatus,
};
use super::{Channel, Family, RecordError, RecorderBuilder};

/// A topic: its name, the message type on it and the chunks it goes into.
#[derive(Debug)]
pub struct Topic<T> {
    pub name: &'static str,
    pub family: Family,
    _message: PhantomData<fn(&T)>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for Topic<T> {}

impl<T> Topic<T> {
    const fn state(name: &'static str) -> Topic<T> {
        Topic {
            name,
            family: Family::State,
            _message: PhantomData,
        }
    }

    const fn image(name: &'static str) -> Topic<T> {
        Topic {
            name,
            family: Family::Image,
            _message: PhantomData,
        }
    }
}

pub const EVENTS: Topic<Event> = Topic::state("/events");
pub const CAM0_IMAGE: Topic<RawImage> = Topic::image("/cam0/image_raw");
pub const CAM1_IMAGE: Topic<RawImage> = Topic::image("/cam1/image_raw");
pub const CAM0_INFO: Topic<CameraCalibration> = Topic::state("/cam0/camera_info");
pub const IMU: Topic<Imu> = Topic::state("/imu0");
pub const SERVO_PAN: Topic<ServoStatus> = Topic::state("/servo/pan");
pub const SERVO_TILT: Topic<ServoStatus> = Topic::state("/servo/tilt");
pub const SERVO_BELT: Topic<ServoStatus> = Topic::state("/servo/belt");
pub const GAZE_FEATURES: Topic<Features> = Topic::state("/gaze/features");
pub const GAZE_STATE: Topic<GazeState> = Topic::state("/gaze/state");
pub const VO_POSE: Topic<PoseInFrame> = Topic::state("/vo/pose");
pub const VO_STATUS: Topic<VoStatus> = Topic::state("/vo/status");
pub const RAIL_COMMAND: Topic<RailCommand> = Topic::state("/rail/command");
pub const TF: Topic<FrameTransforms> = Topic::state("/tf");
pub const GROUND_TRUTH_BASE: Topic<PoseInFrame> = Topic::state("/ground_truth/base");
/// The studies' base motion.
pub const STUDY_BASE: Topic<StudyBase> = Topic::state("/study/base");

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
            images: [b.add(CAM0_IMAGE)?, b.add(CAM1_IMAGE)?],
            camera_info: b.add(CAM0_INFO)?,
            imu: b.add(IMU)?,
            servos: [b.add(SERVO_PAN)?, b.add(SERVO_TILT)?, b.add(SERVO_BELT)?],
            features: b.add(GAZE_FEATURES)?,
            state: b.add(GAZE_STATE)?,
            vo_pose: b.add(VO_POSE)?,
            vo_status: b.add(VO_STATUS)?,
            rail: b.add(RAIL_COMMAND)?,
            tf: b.add(TF)?,
            ground_truth: b.add(GROUND_TRUTH_BASE)?,
        })
    }
}
