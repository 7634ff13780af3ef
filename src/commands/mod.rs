//! Subcommands, one file each, every one a `run(ctx, args) -> anyhow::Result<Outcome>`.
//! This is the only room that uses `anyhow`, prints, or looks at the process (terminal,
//! environment); the library below it is pure.

pub mod analyze;
pub mod check_rig;
pub mod compare;
pub mod emulate;
pub mod export;
pub mod info;
pub mod recover;
pub mod run;

use std::io::IsTerminal;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Perception-aware visual odometry experiments with a pan-tilt stereo camera.
#[derive(Debug, Parser)]
#[command(name = "gaze", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run an experiment file (the report's chapter-4 studies for now) and record it.
    Run(run::Args),
    /// Analyse a rail run (VO error against the belt's ground truth, perception metrics,
    /// plots, tables), or an estimated trajectory file against a reference (as evo does).
    Analyze(analyze::Args),
    /// Compare baseline (gaze off) runs against active (gaze on) runs.
    Compare(compare::Args),
    /// Write a rail run's trajectories as TUM files.
    Export(export::Args),
    /// Show what a recording holds.
    Info(info::Args),
    /// Rewrite a truncated recording with a full index.
    Recover(recover::Args),
    /// Serve a hardware profile's Dynamixel servos on a pseudo-terminal (a dry run).
    Emulate(emulate::Args),
    /// Move each joint of a powered rig a small step and back, and report what the
    /// encoders saw and which way each move should have gone.
    CheckRig(check_rig::Args),
}

/// What a command may know about the process it runs in.
#[derive(Clone, Debug)]
pub struct Context {
    /// Whether stderr is a terminal (progress output only then).
    pub stderr_is_terminal: bool,
}

impl Context {
    pub fn from_process() -> Self {
        Self {
            stderr_is_terminal: std::io::stderr().is_terminal(),
        }
    }
}

/// How a command that did not fail ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Success,
    /// Completed, but data was lost (exit code 3).
    DataLost,
}

impl Outcome {
    pub fn exit_code(self) -> ExitCode {
        match self {
            Outcome::Success => ExitCode::SUCCESS,
            Outcome::DataLost => ExitCode::from(3),
        }
    }
}

pub fn dispatch(ctx: &Context, command: Command) -> anyhow::Result<Outcome> {
    match command {
        Command::Run(args) => run::run(ctx, args),
        Command::Analyze(args) => analyze::run(ctx, args),
        Command::Compare(args) => compare::run(ctx, args),
        Command::Export(args) => export::run(ctx, args),
        Command::Info(args) => info::run(ctx, args),
        Command::Recover(args) => recover::run(ctx, args),
        Command::Emulate(args) => emulate::run(ctx, args),
        Command::CheckRig(args) => check_rig::run(ctx, args),
    }
}

/// Starts the Dynamixel servos of `profile` at `port` (DynamixelRig::connect), with
/// SIGINT and SIGTERM turned into a stop request the rig answers with a safe stop. A
/// profile that does not match the bus is bad input (exit 2).
pub(crate) fn start_servos(
    bus: &crate::profile::ServoBus,
    port: &std::path::Path,
    profile: &crate::profile::RigProfile,
    initial_angles_rad: [f64; 2],
) -> anyhow::Result<crate::rig::hardware::DynamixelRig> {
    use anyhow::Context as _;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;
    let stop = Arc::new(AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .context("cannot install the signal handlers")?;
    }
    let control = crate::rig::hardware::RunControl {
        clock: Box::new(crate::rig::hardware::RealClock::new()),
        stop,
    };
    match crate::rig::hardware::DynamixelRig::connect(
        bus,
        port,
        profile,
        initial_angles_rad,
        control,
    ) {
        Ok(rig) => {
            eprintln!(
                "gaze: servos started on {} at {} bps",
                port.display(),
                bus.baud_rate
            );
            Ok(rig)
        }
        Err(e) if e.is_configuration() => {
            Err(UsageError(format!("{}: {e}", port.display())).into())
        }
        Err(e) => {
            Err(anyhow::Error::new(e)
                .context(format!("{}: cannot start the servos", port.display())))
        }
    }
}

/// The profile's `[ros]` settings with the master every ROS tool would use: `flag`
/// (`--ros-master`), else $ROS_MASTER_URI, else the profile's.
#[cfg(feature = "ros")]
pub(crate) fn ros_config(
    profile: &crate::profile::RigProfile,
    flag: Option<&str>,
) -> crate::perception::ros::RosConfig {
    let mut config = profile.ros.clone();
    if let Some(uri) = flag {
        config.master_uri = uri.to_string();
    } else if let Ok(uri) = std::env::var("ROS_MASTER_URI") {
        config.master_uri = uri;
    }
    config
}

/// Stands in for live perception in a build without the `ros` feature: it has no values, so
/// the code that would use one compiles and never runs.
#[cfg(not(feature = "ros"))]
pub enum NoRosBridge {}

#[cfg(not(feature = "ros"))]
impl NoRosBridge {
    /// `flag` asked for the bridge this build does not have (exit 2).
    pub fn usage_error(flag: &str) -> anyhow::Error {
        UsageError(format!(
            "{flag}: this gaze was built without the ROS bridge (the `ros` cargo feature, \
             on by default; build with it to use a live rig)"
        ))
        .into()
    }
}

#[cfg(not(feature = "ros"))]
impl crate::experiment::perception::Perception for NoRosBridge {
    fn frame(
        &mut self,
        _t_ns: u64,
        _index: u64,
        _world_from_cam0: &nalgebra::Isometry3<f64>,
        _sink: &mut dyn crate::experiment::sink::RunSink,
    ) -> Result<
        crate::experiment::perception::PerceivedFrame,
        crate::experiment::run::ExperimentError,
    > {
        match *self {}
    }
}

/// A command-line request that cannot be honoured as given (exit code 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// The message for an error and its causes, joined by ": " as anyhow's `{:#}` does, but
/// without a cause whose text the message already holds (errors that print their source
/// would otherwise say it twice) and without control characters (terminal escapes).
pub fn error_message(error: &anyhow::Error) -> String {
    join_causes(error.chain())
}

/// An error and its sources as one line (as [`error_message`]), for errors that become a
/// [`UsageError`]'s text: `e.to_string()` alone drops the sources ("cannot read", but why).
pub fn full_text(error: &(dyn std::error::Error + 'static)) -> String {
    join_causes(std::iter::successors(Some(error), |e| e.source()))
}

fn join_causes<'a>(causes: impl Iterator<Item = &'a (dyn std::error::Error + 'static)>) -> String {
    let mut message = String::new();
    for cause in causes {
        let text = cause.to_string();
        if message.contains(&text) {
            continue;
        }
        if !message.is_empty() {
            message.push_str(": ");
        }
        message.push_str(&text);
    }
    crate::record::writer::printable(&message)
}

/// Bad input (a configuration or usage error anywhere in the chain) is exit code 2;
/// anything else 1.
pub fn exit_code_for(error: &anyhow::Error) -> ExitCode {
    let bad_input = |e: &(dyn std::error::Error + 'static)| {
        e.is::<crate::config::ConfigError>()
            || e.is::<UsageError>()
            || e.downcast_ref::<crate::record::RecordError>()
                .is_some_and(crate::record::RecordError::is_bad_input)
            || e.downcast_ref::<crate::analysis::AnalysisError>()
                .is_some_and(crate::analysis::AnalysisError::is_bad_input)
            || e.downcast_ref::<crate::experiment::replay::ReplayError>()
                .is_some_and(crate::experiment::replay::ReplayError::is_bad_input)
    };
    if error.chain().any(bad_input) {
        ExitCode::from(2)
    } else {
        ExitCode::FAILURE
    }
}

/// Opens and analyses one rail recording for `analyze` and `compare`; bad input is a usage
/// error (exit 2).
pub fn analyze_run(
    path: &std::path::Path,
    options: &crate::analysis::metrics::AnalyzeOptions,
) -> anyhow::Result<crate::analysis::metrics::RunAnalysis> {
    let mut warn = |warning: &str| eprintln!("gaze: warning: {warning}");
    match crate::analysis::analyze_recording(path, options, &mut warn) {
        Ok(analysis) => Ok(analysis),
        Err(e) if e.is_bad_input() => Err(UsageError(full_text(&e)).into()),
        Err(e) => {
            Err(anyhow::Error::from(e).context(format!("{}: cannot analyse", path.display())))
        }
    }
}
