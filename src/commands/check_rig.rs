//! `gaze check-rig PROFILE --port DEVICE [--step-deg D] [--belt-mm M] [--settle-s S] [--ros]
//! [--json]`: starts the profile's servos as a run would (ping, model check, modes, limits,
//! torque on), moves pan, tilt and belt a small step and back (`rig::check`), prints what the
//! encoders (and with `--ros` the live IMU) saw and which way each move should have looked,
//! and stops the servos (torque off) on every way out. Exit 0 when every move reached its goal, 1 when one did not, 2 for a
//! profile that does not match the bus.

use std::path::PathBuf;
#[cfg(feature = "ros")]
use std::sync::Arc;
#[cfg(feature = "ros")]
use std::time::{Duration, Instant};

use anyhow::Context as _;
use nalgebra::Vector3;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::config::load_profile;
#[cfg(feature = "ros")]
use crate::perception::imu::GyroIntegrator;
use crate::rig::check::{CheckOptions, MoveCheck, RotationSense, check_rig_with};
#[cfg(feature = "ros")]
use crate::ros::{Incoming, RosBridge};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A rig profile with a `[[servo]]` section (e.g. profiles/rail-hardware.toml).
    pub profile: PathBuf,
    /// The serial port of the Dynamixel bus (e.g. /dev/ttyUSB0, or `gaze emulate`'s link).
    #[arg(long)]
    pub port: PathBuf,
    /// The pan and tilt step, degrees.
    #[arg(long, default_value_t = 5.0)]
    pub step_deg: f64,
    /// The belt step, mm of cart travel (driven at 20 mm/s).
    #[arg(long, default_value_t = 20.0)]
    pub belt_mm: f64,
    /// The hold after each move before reading, s.
    #[arg(long, default_value_t = 1.0)]
    pub settle_s: f64,
    /// Also check each pan/tilt move against the live IMU (`/imu0` through the ROS 1
    /// master; the profile's `[ros]` and `[live] imu_from_cam0`): the encoders cannot tell
    /// a joint that turns the wrong way, the IMU can.
    #[arg(long)]
    pub ros: bool,
    /// The ROS master for --ros [default: $ROS_MASTER_URI, else the profile's].
    #[arg(long, value_name = "URI", requires = "ros")]
    pub ros_master: Option<String>,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

/// How long `--ros` waits for the first IMU sample before moving anything.
#[cfg(feature = "ros")]
const IMU_WAIT: Duration = Duration::from_secs(10);

/// The live IMU of `--ros`, subscribed and delivering, before anything moves.
#[cfg(feature = "ros")]
fn live_imu(args: &Args, profile: &crate::profile::RigProfile) -> anyhow::Result<BridgeImu> {
    let mut config = super::ros_config(profile, args.ros_master.as_deref());
    config.images = false;
    let origin = Instant::now();
    let clock: crate::ros::Clock = Arc::new(move || origin.elapsed().as_nanos() as u64);
    let bridge = RosBridge::connect(config, clock)
        .map_err(|e| UsageError(format!("{}: --ros: {e}", args.profile.display())))?;
    let topic = profile.ros.topics.imu.clone();
    let mut imu = BridgeImu {
        bridge,
        gyro: GyroIntegrator::default(),
    };
    if !imu.wait_for_samples(IMU_WAIT) {
        anyhow::bail!(
            "--ros: no messages on {topic} within {} s (is the VI-sensor driver running?)",
            IMU_WAIT.as_secs()
        );
    }
    Ok(imu)
}

#[cfg(not(feature = "ros"))]
type BridgeImu = super::NoRosBridge;

#[cfg(not(feature = "ros"))]
fn live_imu(_args: &Args, _profile: &crate::profile::RigProfile) -> anyhow::Result<BridgeImu> {
    Err(super::NoRosBridge::usage_error("--ros"))
}

#[cfg(not(feature = "ros"))]
impl RotationSense for super::NoRosBridge {
    fn start(&mut self) {
        match *self {}
    }
    fn rotation(&mut self) -> (Vector3<f64>, usize) {
        match *self {}
    }
}

/// The live IMU as a [`RotationSense`]: the gyro integrated between its samples' stamps.
#[cfg(feature = "ros")]
struct BridgeImu {
    bridge: RosBridge,
    gyro: GyroIntegrator,
}

#[cfg(feature = "ros")]
impl BridgeImu {
    fn take(&mut self) -> Vec<(u64, Vector3<f64>)> {
        self.bridge
            .drain()
            .into_iter()
            .filter_map(|m| match m {
                Incoming::Imu(m) => Some((m.ros_stamp_ns, m.angular_velocity_rad_s)),
                _ => None,
            })
            .collect()
    }
}

#[cfg(feature = "ros")]
impl BridgeImu {
    /// Waits until IMU samples arrive (a ROS connection takes a second or so to set up), so
    /// that no move is checked against a half-integrated IMU.
    fn wait_for_samples(&mut self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if !self.take().is_empty() {
                return true;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        false
    }
}

#[cfg(feature = "ros")]
impl RotationSense for BridgeImu {
    fn start(&mut self) {
        let _ = self.take();
        self.gyro = GyroIntegrator::default();
    }

    fn rotation(&mut self) -> (Vector3<f64>, usize) {
        for (stamp_ns, w) in self.take() {
            self.gyro.push(stamp_ns, w);
        }
        (self.gyro.rotation_rad(), self.gyro.samples())
    }
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let profile = load_profile(&args.profile)?;
    let bus = profile.servo_bus.as_ref().ok_or_else(|| {
        UsageError(format!(
            "{}: the profile names no servos ([[servo]] sections): nothing to check",
            args.profile.display()
        ))
    })?;
    let options = CheckOptions {
        joint_step_rad: args.step_deg.to_radians(),
        belt_step_m: args.belt_mm * 1e-3,
        settle_s: args.settle_s,
        ..CheckOptions::default()
    };
    for (flag, value) in [
        ("--step-deg", args.step_deg),
        ("--belt-mm", args.belt_mm),
        ("--settle-s", args.settle_s),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(UsageError(format!("{flag} {value}: must be positive")).into());
        }
    }
    super::check_port(&args.port)?;
    // The IMU connects before anything moves: an unreachable master is bad input.
    let mut imu = if args.ros {
        Some(live_imu(&args, &profile)?)
    } else {
        None
    };
    let port = &args.port;
    let mut rig = super::start_servos(bus, port, &profile, [0.0; 2])?;
    eprintln!(
        "gaze: moving each joint {}° and the belt {} mm, and back",
        args.step_deg, args.belt_mm
    );
    let json_out = args.json;
    let mut print = |m: &MoveCheck| {
        if !json_out {
            println!("{}", describe(m));
        }
    };
    let sense = imu.as_mut().map(|i| i as &mut dyn RotationSense);
    let check = check_rig_with(&mut rig, &profile, &options, sense, &mut print)
        .with_context(|| format!("{}: the check stopped", port.display()));
    // The guard stops the servos (belt velocity 0, torque off) when the rig drops.
    drop(rig);
    let check = check?;
    if json_out {
        let doc = json!({
            "profile": args.profile.display().to_string(),
            "port": port.display().to_string(),
            "passed": check.passed,
            "moves": check.moves,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{}",
            if check.passed {
                "every move reached its goal. The encoders cannot tell a mounting that turns \
                 the wrong way: check each move went the way printed."
            } else {
                "the check failed: see the moves marked FAIL"
            }
        );
    }
    if check.passed {
        Ok(Outcome::Success)
    } else {
        let failed: Vec<String> = check
            .moves
            .iter()
            .filter_map(|m| {
                m.problem
                    .as_ref()
                    .map(|p| format!("{} {}: {p}", m.role, m.leg))
            })
            .collect();
        anyhow::bail!(
            "{}: check failed: {}",
            args.profile.display(),
            failed.join("; ")
        )
    }
}

/// One line per move, in the joint's units.
fn describe(m: &MoveCheck) -> String {
    let (commanded, seen) = if m.role == "belt" {
        (
            format!("{:+.1} mm", m.commanded * 1e3),
            format!("{:+.1} mm", m.seen * 1e3),
        )
    } else {
        (
            format!("{:+.2}°", m.commanded.to_degrees()),
            format!("{:+.2}°", m.seen.to_degrees()),
        )
    };
    let id = m
        .servo_id
        .map_or(String::new(), |id| format!(" (servo {id})"));
    let ticks = m
        .servo_ticks
        .map_or(String::new(), |t| format!(", encoder {t:+} ticks"));
    let imu = m.imu.as_ref().map_or(String::new(), |c| {
        let seen = Vector3::from(c.seen_rad).norm().to_degrees();
        format!(", IMU {seen:.2}° (agreement {:+.2})", c.agreement)
    });
    let verdict = match &m.problem {
        None => "ok".to_string(),
        Some(p) => format!("FAIL: {p}"),
    };
    format!(
        "{:<5}{id} {:<4} commanded {commanded}, seen {seen}{ticks}{imu}: {verdict}; {}",
        m.role, m.leg, m.expected_motion
    )
}
