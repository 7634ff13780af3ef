//! The rigs of the final experiment (report §5.2) behind one interface, [`Rig`]: two
//! pan/tilt servos in position mode and a belt servo in velocity mode. Simulated
//! Dynamixel-like servos ([`servo`]; pure models, time steps passed in) make the simulated
//! rig ([`sim`]); Dynamixel Protocol 2.0 ([`protocol`], bytes in and out), the host bus
//! over dynamixel2 ([`dynamixel`]) and the safety guard make the Dynamixel rig
//! ([`hardware`]; the only clock reading is its `RealClock`), checked by `gaze check-rig`
//! ([`check`]; the USB-serial adapter's latency timer: [`latency`]) and dry-run against the servo emulator ([`emulator`]).

pub mod check;
pub mod dynamixel;
pub mod emulator;
pub mod hardware;
pub mod latency;
pub mod protocol;
pub mod realtime;
pub mod servo;
pub mod sim;

use crate::record::messages::ServoStatus;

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
    /// The serial port itself failed (an adapter unplugged, the emulator gone): no servo
    /// can be reached, so the safe stop cannot be sent either.
    #[error("serial port {path}: {reason}")]
    Port { path: String, reason: String },
    /// Live perception failed in a way the profile says stops the run.
    #[error("{0}")]
    Perception(String),
}

/// Something the rig saw that is not a fault but belongs in the run's `/events` (a servo's
/// missed reply that the run survives): the loop records each as it drains them.
#[derive(Clone, Debug, PartialEq)]
pub struct RigNote {
    /// The run's time of the tick that saw it, ns.
    pub stamp_ns: u64,
    pub message: String,
}

/// A rig: two pan/tilt servos in position mode and a belt servo in velocity mode. The
/// simulated rig and the Dynamixel rig ([`hardware`]) implement it; the rail loop
/// (`experiment::run`) is the same for both. An error from any method is a fault: the
/// rig has already stopped itself safely, and the loop records it and ends the run.
pub trait Rig {
    /// Sends the goals: pan/tilt positions in the profile's joint order (rad) and the belt
    /// pulley's angular velocity (rad/s).
    fn command(&mut self, goals_rad: &[f64; 2], pulley_rate_rad_s: f64) -> Result<(), RigError>;
    /// Moves the rig to the run's time `t_ns` (the simulated rig integrates its servos; a
    /// real rig waits for its clock).
    fn advance_to(&mut self, t_ns: u64) -> Result<(), RigError>;
    /// The status of the pan, tilt and belt servos (`stamp_ns` set to the rig's time).
    fn status(&mut self) -> Result<[ServoStatus; 3], RigError>;
    /// Joint angles and base position as the rig knows them.
    fn pose(&self) -> RigPose;
    /// The real periods of the control ticks so far (a rig that keeps real time).
    fn loop_period(&self) -> Option<hardware::LoopJitter> {
        None
    }
    /// Whether the last safe stop reached the servos: false when the port had failed and
    /// nothing could be sent (the servos then keep their last goals). A rig that needs no
    /// stop says true.
    fn stop_reached(&self) -> bool {
        true
    }
    /// The notes since the last call, oldest first (a rig that never has any: none).
    fn take_notes(&mut self) -> Vec<RigNote> {
        Vec::new()
    }
}
