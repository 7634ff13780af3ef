//! `gaze check-rig PROFILE --port DEVICE [--step-deg D] [--belt-mm M] [--settle-s S] [--json]`:
//! starts the profile's servos as a run would (ping, model check, modes, limits, torque on),
//! moves pan, tilt and belt a small step and back (`rig::check`), prints what the encoders
//! saw and which way each move should have looked, and stops the servos (torque off) on
//! every way out. Exit 0 when every move reached its goal, 1 when one did not, 2 for a
//! profile that does not match the bus.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::config::load_profile;
use crate::rig::check::{CheckOptions, MoveCheck, check_rig};
use crate::rig::hardware::{Connection, DynamixelRig, RealClock};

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
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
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
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    let conn = Connection {
        clock: Box::new(RealClock::new()),
        stop,
    };
    let port = &args.port;
    let mut rig = match DynamixelRig::connect(bus, port, &profile, [0.0; 2], conn) {
        Ok(rig) => rig,
        Err(e) if e.is_configuration() => {
            return Err(UsageError(format!("{}: {e}", port.display())).into());
        }
        Err(e) => {
            return Err(anyhow::Error::new(e)
                .context(format!("{}: cannot start the servos", port.display())));
        }
    };
    eprintln!(
        "gaze: servos started on {} at {} bps; moving each joint {}° and the belt {} mm, and back",
        port.display(),
        bus.baud_rate,
        args.step_deg,
        args.belt_mm
    );
    let json_out = args.json;
    let mut print = |m: &MoveCheck| {
        if !json_out {
            println!("{}", describe(m));
        }
    };
    let check = check_rig(&mut rig, &profile, &options, &mut print)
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
    let verdict = match &m.problem {
        None => "ok".to_string(),
        Some(p) => format!("FAIL: {p}"),
    };
    format!(
        "{:<5}{id} {:<4} commanded {commanded}, seen {seen}{ticks}: {verdict}; {}",
        m.role, m.leg, m.expected_motion
    )
}
