//! The rail experiment (report §5.2): the cart runs a trapezoidal profile out along the rail
//! and back while the gaze controller steers the pan-tilt unit, the tracker follows the
//! scene's features and the stereo VO estimates the camera's motion; everything is recorded.
//!
//! This room holds the experiment's validated configuration, the [`Rig`] interface, and
//! the control loop ([`run`]) that the simulated and real rigs share.

pub mod live;
pub mod recording;
pub mod replay;
pub mod run;

use serde::Serialize;

use crate::config::{RailRig, RigProfile};
use crate::controller::{ControllerConfig, PanTilt};
use crate::perception::tracker::TrackerConfig;
use crate::scene::SceneSpec;
use crate::study::SourceFile;

/// The belt's motion: out by `stroke_m` with a trapezoidal velocity profile, `dwell_s`
/// standing, and the same back (report fig. 5.2).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RailMotion {
    pub cruise_speed_m_s: f64,
    pub acceleration_m_s2: f64,
    pub stroke_m: f64,
    pub dwell_s: f64,
    /// Standing before the first stroke, s.
    pub start_s: f64,
    /// Standing after the return, s.
    pub end_s: f64,
}

impl RailMotion {
    /// Duration of one stroke (accelerate, cruise, decelerate), s. The stroke is long
    /// enough to reach cruise speed (checked when the file is read).
    pub fn stroke_s(&self) -> f64 {
        self.stroke_m / self.cruise_speed_m_s + self.cruise_speed_m_s / self.acceleration_m_s2
    }

    /// The whole run, s.
    pub fn duration_s(&self) -> f64 {
        self.start_s + 2.0 * self.stroke_s() + self.dwell_s + self.end_s
    }
}

/// VO settings the experiment file may change.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoSettings {
    /// Tracking is lost below this many inliers.
    pub min_inliers: usize,
}

/// What goes into the recording.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RecordingSettings {
    pub images: bool,
    /// Rate of `/gaze/state` and `/tf`, Hz (the virtual model integrates at 1 kHz).
    pub state_rate_hz: f64,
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
    pub motion: RailMotion,
    pub tracker: TrackerConfig,
    pub vo: VoSettings,
    pub recording: RecordingSettings,
    /// The experiment file and the profile it names (attached to recordings).
    #[serde(skip)]
    pub sources: Vec<SourceFile>,
}

/// What the loop knows of the rig's pose: as simulated, or as measured on hardware.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RigPose {
    /// Joint angles in the profile's joint order, rad.
    pub q_rad: [f64; 2],
    /// Base position along the rail (world x), m.
    pub base_m: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum RigError {
    #[error("servo {name}: {reason}")]
    Servo { name: String, reason: String },
    #[error("rail: the base at {base_m:.3} m left the soft limits [{lo} m, {hi} m]")]
    RailLimit { base_m: f64, lo: f64, hi: f64 },
    #[error("stop requested (SIGINT or SIGTERM)")]
    StopRequested,
    /// Live perception failed in a way the profile says stops the run.
    #[error("{0}")]
    Perception(String),
}

/// A rig: two pan/tilt servos in position mode and a belt servo in velocity mode. The
/// simulated rig and the Dynamixel rig (`rig::hardware`) implement it; the loop in [`run`]
/// is the same. An error from any method is a fault: the rig has already stopped itself
/// safely, and the loop records it and ends the run.
pub trait Rig {
    /// Sends the goals: pan/tilt positions in the profile's joint order (rad) and the belt
    /// pulley's angular velocity (rad/s).
    fn command(&mut self, goals_rad: &[f64; 2], pulley_rate_rad_s: f64) -> Result<(), RigError>;
    /// Moves the rig to the run's time `t_ns` (the simulated rig integrates its servos; a
    /// real rig waits for its clock).
    fn advance_to(&mut self, t_ns: u64) -> Result<(), RigError>;
    /// The status of the pan, tilt and belt servos (`stamp_ns` set to the rig's time).
    fn status(&mut self) -> Result<[crate::record::messages::ServoStatus; 3], RigError>;
    /// Joint angles and base position as the rig knows them.
    fn pose(&self) -> RigPose;
}
