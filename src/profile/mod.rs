//! The rig as a validated description: what a rig profile (`profiles/*.toml`) says once
//! [`crate::config`] has read and checked it — the pan-tilt unit, the rail rig (stereo
//! camera, IMU, belt drive, mount), the Dynamixel bus with its servos and their control
//! tables ([`control_table`]), the ROS bridge and live-perception settings.
//!
//! This room is the ground floor for everything that runs a rig: the rigs, the loop, the
//! analysis and the commands read these types; none of them reads files. Invariants are
//! those `config` checks (finite, in range, unit directions, unique servo ids and roles).
//! Units: SI and radians; encoder ticks and register steps where a name says so.

pub mod control_table;
pub mod ros;

use std::f64::consts::PI;
use std::path::PathBuf;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

pub use control_table::{Access, ControlTable, EEPROM_END, Register};

use crate::controller::{CameraBody, PanTilt};
use crate::perception::camera::StereoCamera;
use ros::RosConfig;

/// The stereo camera of a rail rig.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StereoSpec {
    pub camera: StereoCamera,
    pub rate_hz: f64,
    /// How long each frame is exposed, s: the camera's motion in that time blurs the
    /// rendered image.
    pub exposure_s: f64,
    /// The real pair before rectification (`[stereo.calibration]`, Kalibr's terms), whose
    /// rectification `camera` is; none for a simulated-only rig.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub calibration: Option<crate::perception::calibration::RigCalibration>,
}

/// IMU noise (continuous-time densities, as in Kalibr/EuRoC files).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct ImuSpec {
    pub rate_hz: f64,
    pub gyroscope_noise_density: f64,
    pub gyroscope_random_walk: f64,
    pub accelerometer_noise_density: f64,
    pub accelerometer_random_walk: f64,
}

/// The belt drive: a velocity-mode servo turning a pulley.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BeltSpec {
    pub pulley_diameter_m: f64,
    pub max_speed_rad_s: f64,
    pub max_acceleration_rad_s2: f64,
    pub ticks_per_rev: u32,
}

impl BeltSpec {
    /// v_max of report eq. 5.1 (`ω_max · π · d_p` with ω in rev/s), m/s.
    pub fn max_speed_m_s(&self) -> f64 {
        self.max_speed_rad_s * self.pulley_radius_m()
    }

    pub fn pulley_radius_m(&self) -> f64 {
        self.pulley_diameter_m / 2.0
    }

    /// Belt travel per encoder tick, m.
    pub fn metres_per_tick(&self) -> f64 {
        metres_per_tick(self.pulley_diameter_m, f64::from(self.ticks_per_rev))
    }
}

/// Belt travel per encoder tick of a pulley of `pulley_diameter_m` whose servo counts
/// `ticks_per_rev` per turn, m: one turn moves the belt by `π d_p`. The one home of the
/// conversion: the rigs, `check-rig` and the ground truth of the analysis use it.
pub fn metres_per_tick(pulley_diameter_m: f64, ticks_per_rev: f64) -> f64 {
    PI * pulley_diameter_m / ticks_per_rev
}

/// What a rail rig adds to the pan-tilt unit.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct RailRig {
    pub stereo: StereoSpec,
    pub imu: ImuSpec,
    pub belt: BeltSpec,
    pub base_height_m: f64,
    pub rail_limits_m: [f64; 2],
    pub servo_time_constant_s: f64,
}

/// What a servo does on the rig.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ServoRole {
    Pan,
    Tilt,
    Belt,
}

impl ServoRole {
    pub fn name(self) -> &'static str {
        match self {
            ServoRole::Pan => "pan",
            ServoRole::Tilt => "tilt",
            ServoRole::Belt => "belt",
        }
    }
}

/// One servo on the Dynamixel bus.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ServoSpec {
    pub id: u8,
    /// The model's control table (compiled in).
    #[serde(serialize_with = "serialize_model")]
    pub model: &'static ControlTable,
    pub role: ServoRole,
    /// +1: a positive joint angle is increasing ticks; −1: decreasing.
    pub direction: i8,
    /// The Present Position tick at joint zero.
    pub zero_offset_ticks: i64,
}

fn serialize_model<S: serde::Serializer>(
    t: &&'static ControlTable,
    s: S,
) -> Result<S::Ok, S::Error> {
    s.serialize_str(&t.key)
}

/// The Dynamixel bus of a hardware rig.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ServoBus {
    pub baud_rate: u32,
    /// A servo that misses this many replies in a row stops the run (default 3).
    pub missed_replies: u32,
    /// The wait for each reply, ms; `None`: the reply's wire time + 34 ms.
    pub reply_timeout_ms: Option<f64>,
    /// Run a hardware run's loop real-time: SCHED_FIFO (priority 50) and all memory locked
    /// (`mlockall`), for a rig whose PC is busy with other work. A system that refuses it is
    /// bad input (`gaze run` exits 2 before the servos start).
    pub realtime: bool,
    /// In file order.
    pub servos: Vec<ServoSpec>,
}

impl ServoBus {
    pub fn by_role(&self, role: ServoRole) -> Option<&ServoSpec> {
        self.servos.iter().find(|s| s.role == role)
    }
}

/// The baud rates a Protocol 2.0 servo's Baud Rate register can select.
pub const DYNAMIXEL_BAUD_RATES: [u32; 8] = [
    9_600, 57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000,
];

/// A validated rig profile.
#[derive(Clone, Debug)]
pub struct RigProfile {
    pub path: PathBuf,
    /// The file as read, for recording verbatim.
    pub text: String,
    pub name: String,
    pub description: String,
    pub pan_tilt: PanTilt,
    pub link_lengths_m: [f64; 3],
    pub fov_rad: [f64; 2],
    pub body: CameraBody,
    /// No-load speed of the pan/tilt servos, rad/s (v_max of report eq. 4.10).
    pub servo_max_speed_rad_s: f64,
    /// Present when the profile describes a rail rig (stereo, IMU, belt, mount).
    pub rail: Option<RailRig>,
    /// Present when the profile names its Dynamixel servos (`[[servo]]`).
    pub servo_bus: Option<ServoBus>,
    /// The ROS 1 bridge (`[ros]`; ROVIO's defaults when absent).
    pub ros: RosConfig,
    /// Live perception in the loop (`[live]`).
    pub live: LiveSettings,
}

impl RigProfile {
    /// The same unit with all link lengths zero: the camera turns about one point, as in
    /// the report's virtual model and studies (§3.1, "l_j = 0").
    pub fn pan_tilt_without_links(&self) -> PanTilt {
        let mut p = self.pan_tilt.clone();
        for j in &mut p.chain.joints {
            j.point = Vector3::zeros();
        }
        p.chain.base_from_camera_zero.translation = Translation3::identity();
        p
    }
}

/// The profile's `[live]` settings.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct LiveSettings {
    /// Where a live run's features and VO come from.
    #[serde(skip_serializing_if = "LivePerception::is_rovio")]
    pub perception: LivePerception,
    pub watchdog_s: f64,
    pub on_stale: OnStale,
    /// The camera in the IMU frame (ROVIO's odometry is the IMU's).
    #[serde(skip)]
    pub imu_from_cam0: Isometry3<f64>,
}

impl Default for LiveSettings {
    fn default() -> Self {
        LiveSettings {
            perception: LivePerception::Rovio,
            watchdog_s: 0.5,
            on_stale: OnStale::Hold,
            imu_from_cam0: Isometry3::identity(),
        }
    }
}

/// Where a live run's features and VO come from (`[live] perception`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LivePerception {
    /// ROVIO's feature cloud and odometry.
    Rovio,
    /// gaze's image front end and stereo VO on the cameras' images
    /// (`crate::experiment::own_perception`).
    Images,
}

impl LivePerception {
    pub fn is_rovio(&self) -> bool {
        *self == LivePerception::Rovio
    }
}

/// What the loop does when a live feature stream stops.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum OnStale {
    /// Hold the gaze (the virtual model pauses; the servos keep the last goals).
    Hold,
    /// End the run as a fault (safe stop, exit 3).
    Stop,
}

/// `imu_from_cam0` from a translation and an x, y, z, w quaternion.
pub fn isometry(translation_m: [f64; 3], rotation_xyzw: [f64; 4]) -> Option<Isometry3<f64>> {
    let [x, y, z, w] = rotation_xyzw;
    let q = nalgebra::Quaternion::new(w, x, y, z);
    let norm = q.norm();
    if !(norm.is_finite() && (norm - 1.0).abs() < 1e-6)
        || translation_m.iter().any(|v| !v.is_finite())
    {
        return None;
    }
    Some(Isometry3::from_parts(
        Translation3::new(translation_m[0], translation_m[1], translation_m[2]),
        UnitQuaternion::from_quaternion(q),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_pulley_turn_moves_the_belt_by_its_circumference() {
        let belt = BeltSpec {
            pulley_diameter_m: 0.04,
            max_speed_rad_s: 6.18,
            max_acceleration_rad_s2: 10.0,
            ticks_per_rev: 4096,
        };
        assert!((4096.0 * belt.metres_per_tick() - PI * 0.04).abs() < 1e-15);
        assert!((belt.max_speed_m_s() - 6.18 * 0.02).abs() < 1e-15);
    }
}
