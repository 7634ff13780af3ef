//! `gaze emulate --profile PROFILE [--port-link PATH] [--baud N] [--fault SPEC]… [--json]
//! [--realtime]`:
//! serves the Dynamixel servos a rig profile names (`[[servo]]`) on a pseudo-terminal, so
//! that a host program — `gaze` itself later, the ROBOTIS SDK, Dynamixel Wizard under
//! Wine — can be dry-run against the hardware profile without servos. Runs until SIGINT
//! (Ctrl-C) or SIGTERM, then removes the link and reports what the host did per servo
//! (counts of each instruction, and every Torque Enable write with its time). A second
//! signal exits at once (exit 1, no report).
//! The logic is in `rig::emulator`; this file parses, wires signals and prints.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::Context as _;

use super::{Context, Outcome, UsageError};
use crate::config::load_profile;
use crate::rig::emulator::pty::PtyEmulator;
use crate::rig::emulator::{Emulator, EventCounts, FaultSpec};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A rig profile with a `[[servo]]` section (e.g. profiles/rail-hardware.toml).
    #[arg(long)]
    pub profile: PathBuf,
    /// Create this symlink to the pseudo-terminal (an existing symlink is replaced).
    #[arg(long)]
    pub port_link: Option<PathBuf>,
    /// The baud rate the servos' Baud Rate register reports (default: the profile's). A
    /// pseudo-terminal itself carries any rate.
    #[arg(long)]
    pub baud: Option<u32>,
    /// Fault injection, repeatable: ID:KIND[=VALUE] or all:KIND[=VALUE], KIND one of
    /// drop-every=N, drop-after=N, bad-crc-every=N, slow=MS, disconnect, disconnect-after=N,
    /// hardware-error=BITS, hardware-error-after=N (overload after N instructions),
    /// short-status=LEN.
    #[arg(long = "fault", value_name = "SPEC")]
    pub faults: Vec<String>,
    /// Print one JSON document (the per-servo report) on stdout when stopped.
    #[arg(long)]
    pub json: bool,
    /// Serve real-time (SCHED_FIFO, memory locked; rig::realtime), so that the emulated
    /// servos answer in time as real ones do while the machine is busy (a build beside a
    /// test). Refused (no privileges): a warning, and it serves without.
    #[arg(long)]
    pub realtime: bool,
}

/// SIGINT and SIGTERM as for a hardware run (super::stop_on_signals): the first stops the
/// emulator with its report; a second exits at once without one, removing the link first
/// (a stale link would point the next host at a pseudo-terminal that is gone).
fn install_signal_handlers(port_link: Option<PathBuf>) -> anyhow::Result<Arc<AtomicBool>> {
    super::stop_on_signals(
        "stopping the emulator",
        Box::new(move || match &port_link {
            Some(link) => match std::fs::remove_file(link) {
                Ok(()) => format!("removed {}, no report", link.display()),
                Err(e) => format!("cannot remove {}: {e}; no report", link.display()),
            },
            None => "no report".to_string(),
        }),
    )
}

#[derive(Debug, serde::Serialize)]
struct ServoReport {
    id: u8,
    model: String,
    role: String,
    #[serde(flatten)]
    counts: EventCounts,
    /// Every applied write to Torque Enable: (ns since the emulator started, value), the
    /// latest of the emulator's log.
    torque_enable_writes: Vec<(u64, i64)>,
    /// Every Goal Velocity write (time, value): the belt's last one shows it was stopped.
    goal_velocity_writes: Vec<(u64, i64)>,
    /// When the emulator misbehaved for this servo (dropped reply, ignored instruction,
    /// hardware error), (ns, what): the reference for how fast the host stopped.
    fault_events: Vec<(u64, &'static str)>,
}

#[derive(Debug, serde::Serialize)]
struct Report {
    profile: PathBuf,
    device: PathBuf,
    port_link: Option<PathBuf>,
    baud_rate: u32,
    /// CLOCK_MONOTONIC (system-wide on Linux) at the emulator's time 0, ns: every time in
    /// the report plus this is a reading of that clock, comparable with another process's.
    clock_origin_monotonic_ns: u64,
    servos: Vec<ServoReport>,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let profile = load_profile(&args.profile)?;
    let Some(bus) = profile.servo_bus.clone() else {
        return Err(UsageError(format!(
            "{}: the profile names no servos (add [[servo]] sections with id, model and role)",
            args.profile.display()
        ))
        .into());
    };
    let mut emulator = Emulator::from_servo_bus(&bus)?;
    let baud_rate = args.baud.unwrap_or(bus.baud_rate);
    emulator
        .set_baud_rate(baud_rate)
        .map_err(|e| UsageError(format!("--baud {baud_rate}: {e}")))?;
    for spec in &args.faults {
        let fault: FaultSpec = spec
            .parse()
            .map_err(|e| UsageError(format!("--fault: {e}")))?;
        emulator
            .apply_fault(&fault)
            .map_err(|e| UsageError(format!("--fault {spec}: {e}")))?;
    }
    let stop = install_signal_handlers(args.port_link.clone())?;
    // Before the serving thread starts, which inherits it (the signal watcher does not).
    let realtime = args.realtime.then(crate::rig::realtime::enter);
    let mut pty = PtyEmulator::start(emulator, args.port_link.as_deref())
        .context("cannot start the emulator")?;
    let servos: Vec<String> = bus
        .servos
        .iter()
        .map(|s| format!("{} {} ({})", s.role.name(), s.id, s.model.model))
        .collect();
    eprintln!(
        "gaze: emulating {} on {} ({}) at {baud_rate} bps; Ctrl-C stops",
        servos.join(", "),
        pty.path().display(),
        pty.device().display()
    );
    // After the ready line, which hosts and tests wait for as the first.
    match realtime {
        Some(Ok(())) => eprintln!(
            "gaze: serving real-time (SCHED_FIFO priority {}, memory locked)",
            crate::rig::realtime::PRIORITY
        ),
        Some(Err(e)) => eprintln!("gaze: warning: --realtime: {e}; serving without it"),
        None => {}
    }
    while !stop.load(Ordering::SeqCst) {
        if !pty.is_running() {
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let device = pty.device().to_path_buf();
    let clock_origin_monotonic_ns = pty.origin_monotonic_ns();
    // Stopped before the report is taken, so that it holds what the host sent last.
    let ended = pty.halt();
    let servos: Vec<ServoReport> = {
        let core = pty.core();
        bus.servos
            .iter()
            .map(|s| ServoReport {
                id: s.id,
                model: s.model.key.clone(),
                role: s.role.name().to_string(),
                counts: core.counts(s.id),
                torque_enable_writes: core.register_writes(s.id, "torque_enable"),
                goal_velocity_writes: core.register_writes(s.id, "goal_velocity"),
                fault_events: core.fault_events(s.id),
            })
            .collect()
    };
    drop(pty);
    ended.context("the emulator stopped with an error")?;
    let report = Report {
        profile: args.profile.clone(),
        device,
        port_link: args.port_link.clone(),
        baud_rate,
        clock_origin_monotonic_ns,
        servos,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        for s in &report.servos {
            let c = &s.counts;
            println!(
                "{} {} ({}): {} pings, {} reads, {} writes ({} refused), {} reboots, {} replies dropped, {} corrupted",
                s.role,
                s.id,
                s.model,
                c.pings,
                c.reads,
                c.writes,
                c.refused_writes,
                c.reboots,
                c.replies_dropped,
                c.replies_corrupted
            );
        }
    }
    Ok(Outcome::Success)
}
