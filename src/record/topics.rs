//! The topics of gaze's recordings, docs/architecture.md §5, in one place: each a typed
//! descriptor ([`Topic`]: its name, its message type and its chunk [`Family`]) that writers
//! add and readers read by, so that a name is spelt once. [`RigChannels`] adds every
//! rail-rig topic: the rail experiment and the synthetic rig-like data (benchmarks, tests)
//! record exactly the same ones.

use std::marker::PhantomData;

use super::messages::{
    CameraCalibration, Event, Features, FrameTransforms, GazeState, ImageAnnotations, Imu,
    PoseInFrame, PosesInFrame, RailCommand, RawImage, ServoStatus, StudyBase, VoStatus,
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
pub(crate) const CAM1_IMAGE: Topic<RawImage> = Topic::image("/cam1/image_raw");
pub(crate) const CAM0_INFO: Topic<CameraCalibration> = Topic::state("/cam0/camera_info");
/// The tracked features drawn over each camera's image (`experiment::overlay`).
pub(crate) const CAM0_FEATURES: Topic<ImageAnnotations> = Topic::state("/cam0/features");
pub(crate) const CAM1_FEATURES: Topic<ImageAnnotations> = Topic::state("/cam1/features");
pub const IMU: Topic<Imu> = Topic::state("/imu0");
pub const SERVO_PAN: Topic<ServoStatus> = Topic::state("/servo/pan");
pub const SERVO_TILT: Topic<ServoStatus> = Topic::state("/servo/tilt");
pub const SERVO_BELT: Topic<ServoStatus> = Topic::state("/servo/belt");
pub const GAZE_FEATURES: Topic<Features> = Topic::state("/gaze/features");
pub const GAZE_STATE: Topic<GazeState> = Topic::state("/gaze/state");
pub const VO_POSE: Topic<PoseInFrame> = Topic::state("/vo/pose");
pub const VO_STATUS: Topic<VoStatus> = Topic::state("/vo/status");
/// The camera's path so far, by the VO and (simulation) in truth (`experiment::paths`).
pub(crate) const VO_PATH: Topic<PosesInFrame> = Topic::state("/vo/path");
pub(crate) const GROUND_TRUTH_PATH: Topic<PosesInFrame> = Topic::state("/ground_truth/path");
pub const RAIL_COMMAND: Topic<RailCommand> = Topic::state("/rail/command");
pub const TF: Topic<FrameTransforms> = Topic::state("/tf");
pub const GROUND_TRUTH_BASE: Topic<PoseInFrame> = Topic::state("/ground_truth/base");
/// The base pose a hardware run's loop measured (the belt servo's last reading,
/// extrapolated and blended between reads): recorded in place of `/ground_truth/base`,
/// which it is not.
pub const MEASURED_BASE: Topic<PoseInFrame> = Topic::state("/rig/measured_base");
/// The studies' base motion.
pub const STUDY_BASE: Topic<StudyBase> = Topic::state("/study/base");

/// Typed handles to every rail-rig topic (`/events` comes with every recorder).
#[derive(Clone, Copy, Debug)]
pub struct RigChannels {
    /// `/cam0/image_raw`, `/cam1/image_raw`.
    pub images: [Channel<RawImage>; 2],
    pub camera_info: Channel<CameraCalibration>,
    /// `/cam0/features`, `/cam1/features`.
    pub overlays: [Channel<ImageAnnotations>; 2],
    pub imu: Channel<Imu>,
    /// `/servo/pan`, `/servo/tilt`, `/servo/belt`.
    pub servos: [Channel<ServoStatus>; 3],
    pub features: Channel<Features>,
    pub state: Channel<GazeState>,
    pub vo_pose: Channel<PoseInFrame>,
    pub vo_status: Channel<VoStatus>,
    /// `/vo/path`, `/ground_truth/path` (the latter has no messages on hardware).
    pub paths: [Channel<PosesInFrame>; 2],
    pub rail: Channel<RailCommand>,
    pub tf: Channel<FrameTransforms>,
    /// The base pose on `base_topic` of [`RigChannels::add`].
    pub base_pose: Channel<PoseInFrame>,
}

impl RigChannels {
    /// Every rail-rig topic, the base pose on `base_topic` ([`GROUND_TRUTH_BASE`] in
    /// simulation, [`MEASURED_BASE`] on hardware).
    pub fn add(
        b: &mut RecorderBuilder,
        base_topic: Topic<PoseInFrame>,
    ) -> Result<RigChannels, RecordError> {
        Ok(RigChannels {
            images: [b.add(CAM0_IMAGE)?, b.add(CAM1_IMAGE)?],
            camera_info: b.add(CAM0_INFO)?,
            overlays: [b.add(CAM0_FEATURES)?, b.add(CAM1_FEATURES)?],
            imu: b.add(IMU)?,
            servos: [b.add(SERVO_PAN)?, b.add(SERVO_TILT)?, b.add(SERVO_BELT)?],
            features: b.add(GAZE_FEATURES)?,
            state: b.add(GAZE_STATE)?,
            vo_pose: b.add(VO_POSE)?,
            vo_status: b.add(VO_STATUS)?,
            paths: [b.add(VO_PATH)?, b.add(GROUND_TRUTH_PATH)?],
            rail: b.add(RAIL_COMMAND)?,
            tf: b.add(TF)?,
            base_pose: b.add(base_topic)?,
        })
    }
}
