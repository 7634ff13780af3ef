//! The rail experiment (report §5.2): the cart runs a trapezoidal profile out along the rail
//! and back while the gaze controller steers the pan-tilt unit, the tracker follows the
//! scene's features and the stereo VO estimates the camera's motion; everything is recorded.
//!
//! This room holds the experiment's validated configuration and the control loop ([`run`])
//! that every [`Rig`](crate::rig::Rig) shares: its [`schedule`] and
//! gaze step (which [`replay`] steps too), the [`Perceiver`](perceiver::Perceiver) it
//! perceives through (simulated in [`perceiver`], live from ROS in `crate::ros::live`, with
//! gaze's own front end and VO on a real camera's images in [`own_perception`]), the
//! [`RunSink`](sink::RunSink) its output goes to (the recording, [`recording`]) and its
//! [`summary`]; the belt's [`motion`] plan; and the [`session`] that records one run, from
//! set-up to tear-down in the rig's safety order, for every caller.

pub mod motion;
pub mod overlay;
pub mod own_perception;
pub mod paths;
pub mod perceiver;
pub mod recording;
pub mod replay;
pub mod run;
pub mod schedule;
pub mod session;
pub mod sink;
pub mod summary;

use serde::Serialize;

use crate::controller::{ControllerConfig, PanTilt};
use crate::perception::front_end::FrontEndConfig;
use crate::perception::tracker::TrackerConfig;
use crate::profile::{RailRig, RigProfile};
use crate::record::header::SourceFile;
use crate::scene::SceneSpec;
use motion::MotionPlan;

/// VO settings the experiment file may change.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoSettings {
    /// Tracking is lost below this many inliers.
    pub min_inliers: usize,
}

/// Which front end turns the camera's view into tracked features (`[tracker] front_end`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum FrontEndKind {
    /// Corners detected and tracked in the rendered images (the believable one).
    Image,
    /// Features chosen from the scene's geometry and noised: an approximation, fast, for
    /// sweeps (no rendering unless images are recorded).
    #[default]
    Model,
}

impl FrontEndKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FrontEndKind::Image => "image",
            FrontEndKind::Model => "model",
        }
    }
}

/// What goes into the recording.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RecordingSettings {
    pub images: bool,
    /// Rate of `/gaze/state` and `/tf`, Hz (the virtual model integrates at 1 kHz).
    pub state_rate_hz: f64,
    /// Images not yet on disk may take this much memory in a run that keeps real time;
    /// beyond it images are dropped (exit code 3), never state. Bytes.
    pub image_budget_bytes: usize,
}

/// A validated rail experiment.
#[derive(Clone, Debug, Serialize)]
pub struct RailExperiment {
    pub name: String,
    pub description: String,
    pub seed: u64,
    #[serde(skip)]
    pub profile: RigProfile,
    /// The profile's rail rig (camera, IMU, belt, mount), here for the recorded
    /// configuration; the same as `profile.rail`.
    pub rig: RailRig,
    pub pan_tilt: PanTilt,
    pub inertia_kg_m2: [f64; 3],
    pub controller: ControllerConfig,
    pub scene: SceneSpec,
    pub motion: MotionPlan,
    pub front_end: FrontEndKind,
    pub tracker: TrackerConfig,
    /// The image front end's settings (`[tracker]`; used when `front_end` is `Image`).
    pub image_front_end: FrontEndConfig,
    pub vo: VoSettings,
    pub recording: RecordingSettings,
    /// The experiment file and the profile it names (attached to recordings).
    #[serde(skip)]
    pub sources: Vec<SourceFile>,
}

impl RailExperiment {
    /// The simulated rig of this experiment: its profile's rail rig with the experiment's
    /// pan-tilt unit at the controller's initial angles.
    pub fn simulated_rig(&self) -> Result<crate::rig::sim::SimRig, crate::rig::RigError> {
        crate::rig::sim::SimRig::new(
            &self.profile,
            &self.pan_tilt,
            self.controller.initial_angles_rad,
        )
    }
}
