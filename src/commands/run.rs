//! `gaze run EXPERIMENT`: runs a study (one run per base speed), records each run to MCAP
//! and prints its summary — a table, or with `--json` one JSON document on stdout.
//!
//! Output files are planned by [`crate::plan`]: `--out FILE.mcap`, `--out DIR` or the
//! default `runs/` with the UTC start time in the names; with `--out` the names are fixed
//! and an existing file is refused (exit 2) unless `--force` is given. `--pace F` runs no
//! faster than F × real time (for watching a run live, and for the crash test).

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime};

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::controller::{JointRole, Timing};
use crate::live_view::LiveServer;
use crate::plan;
use crate::record::header::{Backend, Provenance};
use crate::record::{Overflow, PublishClock, RecordError, RecorderOptions};
use crate::rig::Rig;
use crate::study::recording::StudyRecorder;
use crate::study::{Study, StudySummary};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The experiment file (TOML).
    #[arg(required_unless_present = "replay")]
    pub experiment: Option<PathBuf>,
    /// Gaze control on or off (overrides the file's `controller.gaze`).
    #[arg(long, value_enum)]
    pub gaze: Option<GazeSwitch>,
    /// Seed for the scene's random clouds (overrides the file's `study.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print one JSON document on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// The recording: a file ending in `.mcap`, or a directory [default: runs/, with the
    /// start time in the file names].
    #[arg(long, value_name = "PATH")]
    pub out: Option<PathBuf>,
    /// Replace existing output files instead of refusing them.
    #[arg(long)]
    pub force: bool,
    /// Run no faster than this multiple of real time (1 = real time).
    #[arg(long, value_name = "FACTOR")]
    pub pace: Option<f64>,
    /// Rail experiments: leave the camera images out of the recording (the image front
    /// end still renders them).
    #[arg(long)]
    pub no_images: bool,
    /// Rail experiments: where the tracked features come from (overrides the file's
    /// `tracker.front_end`): corners tracked in the rendered images, or the model tracker
    /// on the scene's geometry.
    #[arg(long, value_enum, value_name = "KIND")]
    pub front_end: Option<FrontEndSwitch>,
    /// Rail experiments: run N seeds, from `--seed` (or the file's) upward, one recording
    /// each into the `--out` directory.
    #[arg(long, value_name = "N")]
    pub repeat: Option<u32>,
    /// Rail experiments whose profile has a Dynamixel bus: run on the servos at this serial
    /// port (e.g. /dev/ttyUSB0, or the link `gaze emulate --port-link` makes), in real time.
    /// Without it the same experiment runs on the simulated rig.
    #[arg(long, value_name = "DEVICE")]
    pub port: Option<PathBuf>,
    /// With --port: live perception from a ROS 1 rig (the VI-sensor driver and ROVIO; the
    /// profile's `[ros]` and `[live]` sections) in place of the simulated camera, IMU and VO.
    #[arg(long, requires = "port")]
    pub ros: bool,
    /// Replay a rail recording's gaze: feed its recorded features to a controller built
    /// from its recorded configuration and check that the recorded setpoints come out, bit
    /// for bit (exit 0), or print where they differ (exit 1).
    #[arg(long, value_name = "RUN.mcap", conflicts_with_all = ["experiment", "port", "repeat", "gaze", "live"])]
    pub replay: Option<PathBuf>,
    /// The ROS master for --ros [default: $ROS_MASTER_URI, else the profile's
    /// `ros.master_uri`, else http://127.0.0.1:11311].
    #[arg(long, value_name = "URI", requires = "ros")]
    pub ros_master: Option<String>,
    /// Serve the run while it runs over the Foxglove WebSocket protocol (Foxglove: Open
    /// connection → ws://ADDR:PORT), with the recording's channels [default: 127.0.0.1:8765].
    /// An address other than loopback serves the run, unauthenticated, to every machine that
    /// can reach this one. Simulated runs are best watched with --pace 1.
    #[arg(
        long,
        value_name = "ADDR:PORT",
        num_args = 0..=1,
        default_missing_value = crate::live_view::DEFAULT_ADDR
    )]
    pub live: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FrontEndSwitch {
    Image,
    Model,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum GazeSwitch {
    On,
    Off,
    /// Both, baseline first (rail experiments).
    Both,
}

impl Args {
    /// The experiment file (clap requires it unless `--replay` is given).
    fn experiment(&self) -> &Path {
        self.experiment
            .as_deref()
            .expect("clap requires the experiment without --replay")
    }
}

/// `--replay RUN.mcap`: the recorded features through the recorded controller again.
fn replay(path: &Path, json_out: bool) -> anyhow::Result<Outcome> {
    let mut recording =
        crate::record::Recording::open(path).context("cannot open the recording")?;
    let report = crate::experiment::replay::replay(&mut recording)?;
    if json_out {
        let doc = json!({
            "recording": path.display().to_string(),
            "reproduced": report.reproduced(),
            "replay": report,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{}: {} frames of features replayed; {} of {} setpoints identical (max difference {:.3e} rad)",
            path.display(),
            report.frames,
            report.identical,
            report.states,
            report.max_difference_rad
        );
    }
    if report.reproduced() {
        return Ok(Outcome::Success);
    }
    let detail = match report.first_difference {
        Some((t_s, recorded, replayed)) => format!(
            "first at {t_s:.3} s: recorded pan {:.9} tilt {:.9}, replayed pan {:.9} tilt {:.9}",
            recorded[0], recorded[1], replayed[0], replayed[1]
        ),
        None => format!("{} recorded states were never reached", report.unmatched),
    };
    anyhow::bail!(
        "{}: the replay differs from the recording ({detail})",
        path.display()
    )
}

/// The slowest and fastest `--pace`, × real time.
const PACE_MIN: f64 = 1e-3;
const PACE_MAX: f64 = 1e6;

pub fn run(ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    if let Some(path) = &args.replay {
        return replay(path, args.json);
    }
    // A pace below 1/1000 of real time turns the rail run's minute into 16 hours, and one
    // above a million is faster than any run goes: both are typos, not requests.
    if let Some(pace) = args.pace
        && !(pace.is_finite() && (PACE_MIN..=PACE_MAX).contains(&pace))
    {
        let message = format!(
            "--pace {pace}: must be a multiple of real time between {PACE_MIN} and {PACE_MAX}"
        );
        return Err(UsageError(message).into());
    }
    let text = std::fs::read_to_string(args.experiment()).unwrap_or_default();
    if crate::config::is_rail_experiment(&text) {
        return run_rail(ctx, args);
    }
    if let Some(port) = &args.port {
        let message = format!(
            "{}: --port {} is for rail experiments on a hardware profile",
            args.experiment().display(),
            port.display()
        );
        return Err(UsageError(message).into());
    }
    if args.gaze == Some(GazeSwitch::Both) || args.repeat.is_some() || args.front_end.is_some() {
        let message = format!(
            "{}: --gaze both, --repeat and --front-end are for rail experiments; run a study once per setting",
            args.experiment().display()
        );
        return Err(UsageError(message).into());
    }
    let mut study =
        crate::config::load_experiment(args.experiment()).context("cannot load the experiment")?;
    if let Some(g) = args.gaze {
        study.controller.gaze_on = g == GazeSwitch::On;
    }
    if let Some(seed) = args.seed {
        study.seed = seed;
    }
    let info = provenance(Backend::SimStudy);
    let speeds = study.motion.speeds();
    let paths = plan::study_paths(
        args.out.as_deref(),
        &study.name,
        study.controller.gaze_on,
        &speeds,
        &plan::compact_stamp(&info.start_wall_time),
    );
    plan::prepare_outputs(&paths, args.force).map_err(plan_error)?;
    let live = start_live(&args)?;
    let scene = study.scene.generate(study.seed);
    let mut summaries = Vec::new();
    let mut reports = Vec::new();
    for (speed, path) in speeds.iter().zip(&paths) {
        let recorder = StudyRecorder::create(
            path,
            recorder_options(
                args.pace,
                RecorderOptions::default().image_budget_bytes,
                live.as_ref(),
            ),
            &study,
            *speed,
            &info,
        )
        .map_err(usage_if_exists)
        .context("cannot start the recording")?;
        eprintln!("gaze: recording to {}", path.display());
        let start = Instant::now();
        let elapsed = || start.elapsed();
        let pacer = args
            .pace
            .map(|factor| plan::Pacer::new(factor, &elapsed, &std::thread::sleep));
        let mut progress = |t_s: f64| {
            if let Some(pacer) = &pacer {
                pacer.wait_for(t_s);
            }
        };
        let (summary, report) = recorder.record(&study, &scene, *speed, &mut progress)?;
        let messages: u64 = report.messages.values().sum();
        eprintln!("gaze: recorded {} ({messages} messages)", path.display());
        summaries.push(summary);
        reports.push(report);
    }
    let live = stop_live(live);
    if args.json {
        let mut doc = document(args.experiment(), &study, &summaries);
        doc["recordings"] = json!(reports);
        if let Some(live) = live {
            doc["live"] = json!(live);
        }
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        print_table(args.experiment(), &study, &summaries);
    }
    let lost: u64 = reports.iter().map(|r| r.images_dropped).sum();
    if lost > 0 {
        eprintln!("gaze: {lost} images were dropped (the disk did not keep up)");
        return Ok(Outcome::DataLost);
    }
    Ok(Outcome::Success)
}

/// A paced run keeps real time, so images that the disk cannot take are dropped (and the
/// run ends with exit code 3), and each message carries the wall time it was logged at as
/// its `publish_time`; an unpaced simulation runs ahead of real time and waits for the disk
/// instead, since its clock is its own, and its file is the same for the same seed.
fn recorder_options(
    pace: Option<f64>,
    image_budget_bytes: usize,
    live: Option<&LiveServer>,
) -> RecorderOptions {
    let (overflow, publish_clock) = match pace {
        Some(_) => (Overflow::DropImages, Some(wall_publish_clock())),
        None => (Overflow::Wait, None),
    };
    RecorderOptions {
        overflow,
        publish_clock,
        image_budget_bytes,
        tap: live.map(|server| -> std::sync::Arc<dyn crate::record::TapSource> {
            std::sync::Arc::new(server.view())
        }),
        ..RecorderOptions::default()
    }
}

/// `--live`: binds the address before anything moves or is recorded (an address in use is
/// bad input, exit 2) and says where to connect.
fn start_live(args: &Args) -> anyhow::Result<Option<LiveServer>> {
    let Some(text) = &args.live else {
        return Ok(None);
    };
    let addr: std::net::SocketAddr = text.parse().map_err(|_| {
        UsageError(format!(
            "--live {text}: not an address ADDR:PORT such as {} (give --live after the experiment file, or with an address)",
            crate::live_view::DEFAULT_ADDR
        ))
    })?;
    let server = LiveServer::start(addr, "gaze").map_err(|e| UsageError(e.to_string()))?;
    let url = format!("ws://{}", server.addr());
    eprintln!("gaze: live view on {url} (Foxglove: Open connection → {url})");
    if !crate::live_view::is_loopback(&server.addr()) {
        eprintln!(
            "gaze: warning: the live view on {} is open to every machine that can reach this one: \
             it serves the camera images, poses and servo states, unauthenticated and unencrypted",
            server.addr()
        );
    }
    Ok(Some(server))
}

/// Ends the live view after the last recording and says what it served.
fn stop_live(server: Option<LiveServer>) -> Option<crate::live_view::LiveReport> {
    let report = server?.stop();
    eprintln!(
        "gaze: live view: {} clients, {} subscriptions; {} messages sent, {} dropped by the live queue, {} thinned (a run faster than {}× real time is)",
        report.clients,
        report.subscriptions,
        report.sent,
        report.dropped,
        report.thinned,
        crate::live_view::MAX_SPEEDUP
    );
    Some(report)
}

/// Wall time in ns since the Unix epoch, read once and carried forward on the monotonic
/// clock, so that stamps never step back when the system clock is adjusted mid-run.
fn wall_publish_clock() -> PublishClock {
    let start = Instant::now();
    let epoch_ns = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    PublishClock::new(move || epoch_ns + start.elapsed().as_nanos() as u64)
}

/// The rail experiment on the simulated rig: one run, or with `--gaze both` and/or
/// `--repeat N` a set (seeds from `--seed` upward), each its own recording.
fn run_rail(ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let mut base = crate::config::load_rail_experiment(args.experiment())
        .context("cannot load the experiment")?;
    if let Some(front_end) = args.front_end {
        base.front_end = match front_end {
            FrontEndSwitch::Image => crate::experiment::FrontEndKind::Image,
            FrontEndSwitch::Model => crate::experiment::FrontEndKind::Model,
        };
    }
    let gazes = match args.gaze {
        None => vec![base.controller.gaze_on],
        Some(GazeSwitch::On) => vec![true],
        Some(GazeSwitch::Off) => vec![false],
        Some(GazeSwitch::Both) => vec![false, true],
    };
    if let Some(port) = &args.port {
        let port = port.display();
        if base.profile.servo_bus.is_none() {
            let message = format!(
                "{}: --port {port}: the profile {} has no Dynamixel bus ([bus] and [[servo]] sections)",
                args.experiment().display(),
                base.profile.name
            );
            return Err(UsageError(message).into());
        }
        if gazes.len() > 1 || args.repeat.is_some_and(|n| n > 1) || args.pace.is_some() {
            let message = format!(
                "--port {port}: a hardware run is one run in real time (no --gaze both, --repeat or --pace)"
            );
            return Err(UsageError(message).into());
        }
    }
    if let Some(port) = &args.port {
        super::check_port(port)?;
    }
    let first_seed = args.seed.unwrap_or(base.seed);
    let info = provenance(if args.port.is_some() {
        Backend::Dynamixel
    } else {
        Backend::Sim
    });
    let runs = plan::rail_runs(
        &base.name,
        &gazes,
        first_seed,
        args.repeat.unwrap_or(1),
        args.out.as_deref(),
        &plan::compact_stamp(&info.start_wall_time),
    )
    .map_err(plan_error)?;
    let paths: Vec<PathBuf> = runs.iter().map(|r| r.path.clone()).collect();
    plan::prepare_outputs(&paths, args.force).map_err(plan_error)?;
    let live = start_live(&args)?;
    let mut results = Vec::new();
    let mut dropped_total = 0;
    let mut faults = 0;
    for run in &runs {
        let mut exp = base.clone();
        exp.controller.gaze_on = run.gaze_on;
        exp.seed = run.seed;
        let images = exp.recording.images && !args.no_images;
        let crate::experiment::session::Recorded {
            summary,
            report,
            images_dropped: dropped,
            loop_period: jitter,
            ..
        } = record_rail_run(ctx, &args, &exp, images, &run.path, &info, live.as_ref())?;
        dropped_total += dropped;
        // Said with what the stop reached, in record_rail_run.
        if summary.fault.is_some() {
            faults += 1;
        }
        if let Some(live) = &summary.live {
            print_live(live);
            if live.lost > 0 {
                eprintln!(
                    "gaze: {} live messages were lost on the way (see /events)",
                    live.lost
                );
                faults += 1;
            }
        }
        if let Some(j) = &jitter {
            eprintln!(
                "gaze: control loop period over {} ticks: p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms (nominal {:.0} ms); {} overruns{}",
                j.ticks,
                j.p50_ns as f64 / 1e6,
                j.p99_ns as f64 / 1e6,
                j.max_ns as f64 / 1e6,
                j.nominal_ns as f64 / 1e6,
                j.overruns,
                if realtime(&exp.profile) {
                    "; real-time mode"
                } else {
                    ""
                }
            );
        }
        let mut result = json!({
            "gaze": if exp.controller.gaze_on { "on" } else { "off" },
            "seed": exp.seed,
            "images": images,
            "summary": summary,
            "images_dropped": dropped,
            "recordings": [report],
        });
        // Hardware runs only: the control ticks' real periods.
        if let Some(j) = &jitter {
            result["loop_period"] = json!(j);
            result["realtime"] = json!(realtime(&exp.profile));
        }
        results.push(result);
        if !args.json {
            print_rail(args.experiment(), &exp, &summary, dropped);
        }
    }
    let live = stop_live(live);
    if args.json {
        let mut doc = if results.len() == 1 {
            results.remove(0)
        } else {
            json!({ "runs": results })
        };
        if let Some(live) = live {
            doc["live"] = json!(live);
        }
        doc["experiment"] = json!(args.experiment().display().to_string());
        doc["name"] = json!(base.name);
        println!("{}", serde_json::to_string_pretty(&doc)?);
    }
    if dropped_total > 0 {
        eprintln!("gaze: {dropped_total} images were dropped (the disk did not keep up)");
        return Ok(Outcome::DataLost);
    }
    if faults > 0 {
        return Ok(Outcome::DataLost);
    }
    Ok(Outcome::Success)
}

/// What live perception delivered, on stderr.
fn print_live(live: &crate::experiment::summary::LiveSummary) {
    let ms = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
    let (p50, p99) = (ms(live.latency_ms_p50), ms(live.latency_ms_p99));
    match &live.images {
        None => eprintln!(
            "gaze: live perception: {} feature clouds; cloud → goal write latency p50 {p50} ms, p99 {p99} ms",
            live.clouds
        ),
        Some(i) => eprintln!(
            "gaze: live perception on the images: {} pairs, {} tracked, {} skipped for a newer one, {} unpaired (cam0 {}, cam1 {}), {} not of the profile's size; image stamp → goal write latency p50 {p50} ms, p99 {p99} ms",
            i.pairs,
            i.tracked,
            i.skipped,
            i.unpaired_cam0 + i.unpaired_cam1,
            i.unpaired_cam0,
            i.unpaired_cam1,
            i.wrong_size
        ),
    }
}

/// Whether the profile asks for real-time mode (`[bus] realtime`).
fn realtime(profile: &crate::profile::RigProfile) -> bool {
    profile.servo_bus.as_ref().is_some_and(|b| b.realtime)
}

/// Live perception (`--ros`), or in a build without the ROS bridge a type with no values.
#[cfg(feature = "ros")]
type LivePerceiver = crate::ros::live::LivePerceiver;
#[cfg(not(feature = "ros"))]
type LivePerceiver = super::NoRosBridge;

/// Connects live perception (`--ros`): the master from `--ros-master`, else
/// $ROS_MASTER_URI, else the profile's `ros.master_uri`. A master that cannot be reached is
/// exit 2, before anything moves.
#[cfg(feature = "ros")]
fn live_perception(
    args: &Args,
    exp: &crate::experiment::RailExperiment,
) -> anyhow::Result<LivePerceiver> {
    let config = super::ros_config(&exp.profile, args.ros_master.as_deref());
    let master = config.master_uri.clone();
    eprintln!("gaze: connecting to the ROS master at {master}");
    let origin = Instant::now();
    let monotonic: crate::ros::Clock =
        std::sync::Arc::new(move || origin.elapsed().as_nanos() as u64);
    // The wall clock, ns since the Unix epoch: only for the latency against ROS stamps.
    let unix: crate::ros::Clock = std::sync::Arc::new(|| {
        SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64)
    });
    // gaze's own front end and VO on the images, in place of ROVIO's, when the profile
    // says so.
    let own = match exp.profile.live.perception {
        crate::profile::LivePerception::Images => Some(
            crate::experiment::own_perception::OwnPerception::new(
                exp,
                &exp.profile.live.imu_from_cam0,
            )
            .context("cannot set up the image front end on the live cameras")?,
        ),
        crate::profile::LivePerception::Rovio => None,
    };
    crate::ros::live::LivePerceiver::connect(config, exp.profile.live, own, monotonic, unix)
        .map_err(|e| {
            anyhow::Error::new(UsageError(format!(
                "{}: --ros: {e}",
                exp.profile.path.display()
            )))
        })
}

#[cfg(not(feature = "ros"))]
fn live_perception(
    _args: &Args,
    _exp: &crate::experiment::RailExperiment,
) -> anyhow::Result<LivePerceiver> {
    Err(super::NoRosBridge::usage_error("--ros"))
}

/// The rig of a rail run: simulated, or the Dynamixel servos at `--port` (with Ctrl-C and
/// SIGTERM turned into a stop request the rig answers with a safe stop).
fn rail_rig(args: &Args, exp: &crate::experiment::RailExperiment) -> anyhow::Result<Box<dyn Rig>> {
    let Some(port) = &args.port else {
        return Ok(Box::new(
            exp.simulated_rig()
                .context("cannot build the simulated rig")?,
        ));
    };
    let bus = exp
        .profile
        .servo_bus
        .as_ref()
        .expect("checked: the profile has a bus");
    // Refused real-time mode is found out before anything moves.
    if bus.realtime
        && let Err(refusal) = crate::rig::realtime::probe()
    {
        let message = format!(
            "{}: [bus] realtime = true: {refusal}; or set realtime = false",
            exp.profile.path.display()
        );
        return Err(UsageError(message).into());
    }
    let rig = super::start_servos(bus, port, &exp.profile, exp.controller.initial_angles_rad)?;
    Ok(Box::new(rig))
}

/// What the terminal sees of a rail session: the pacer (`--pace`), the progress bar and
/// the messages.
struct Terminal<'a> {
    pacer: Option<plan::Pacer<'a>>,
    bar: Option<ProgressBar>,
    /// When the recording started: the real-time factors are of the loop alone.
    wall: Instant,
}

impl crate::experiment::session::Hooks for Terminal<'_> {
    fn recording_started(&mut self, path: &Path, _channels: usize) {
        eprintln!("gaze: recording to {}", path.display());
        self.wall = Instant::now();
    }

    fn realtime(&mut self, entered: Result<(), crate::rig::realtime::RealtimeError>) {
        match entered {
            Ok(()) => eprintln!(
                "gaze: real-time mode: the loop runs SCHED_FIFO priority {}, memory locked",
                crate::rig::realtime::PRIORITY
            ),
            Err(refusal) => eprintln!("gaze: warning: real-time mode refused: {refusal}"),
        }
    }

    fn progress(&mut self, t_s: f64) {
        if let Some(pacer) = &self.pacer {
            pacer.wait_for(t_s);
        }
        if let Some(bar) = &self.bar {
            bar.set_position((t_s * 1000.0) as u64);
            let elapsed = self.wall.elapsed().as_secs_f64();
            if elapsed > 0.0 {
                bar.set_message(format!("{:.0}× real time", t_s / elapsed));
            }
        }
    }

    fn loop_ended(&mut self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

/// One rail run into `path` through the rail session (`experiment::session`, which keeps
/// the safety order), with the progress bar, and what the terminal is told after it.
fn record_rail_run(
    ctx: &Context,
    args: &Args,
    exp: &crate::experiment::RailExperiment,
    images: bool,
    path: &Path,
    info: &Provenance,
    live_view: Option<&LiveServer>,
) -> anyhow::Result<crate::experiment::session::Recorded> {
    use crate::experiment::session::{self, RecordingSpec, SessionError};
    let connect = || -> anyhow::Result<Option<Box<dyn crate::experiment::perceiver::Perceiver>>> {
        if !args.ros {
            return Ok(None);
        }
        Ok(Some(Box::new(live_perception(args, exp)?)))
    };
    // A hardware run keeps real time: images the disk cannot take are dropped.
    let options = recorder_options(
        args.pace.or(args.port.as_ref().map(|_| 1.0)),
        exp.recording.image_budget_bytes,
        live_view,
    );
    let spec = RecordingSpec {
        path,
        options,
        images,
        info,
        realtime: args.port.is_some() && realtime(&exp.profile),
    };
    let duration_s = exp.motion.run_s();
    let clock = Instant::now();
    let elapsed = || clock.elapsed();
    let mut terminal = Terminal {
        pacer: args
            .pace
            .map(|factor| plan::Pacer::new(factor, &elapsed, &std::thread::sleep)),
        bar: ctx.stderr_is_terminal.then(|| {
            let bar = ProgressBar::new((duration_s * 1000.0) as u64);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos:>6}/{len} ms simulated  {msg}")
                    .expect("a valid template"),
            );
            bar
        }),
        wall: clock,
    };
    let recorded = session::record(exp, connect, || rail_rig(args, exp), spec, &mut terminal)
        .map_err(|e| match e {
            SessionError::Setup(e) => e,
            SessionError::Create(e) => usage_if_exists(e).context("cannot start the recording"),
            other => other.into(),
        })?;
    if let Some(fault) = &recorded.summary.fault {
        let stop = if recorded.stop_reached {
            "servos stopped, torque off"
        } else {
            "the safe stop could not be sent: the servos keep their last goals (a moving belt \
             keeps moving), switch the rig's power off"
        };
        eprintln!("gaze: fault: {fault}; {stop}");
    }
    let messages: u64 = recorded.report.messages.values().sum();
    let wall_s = terminal.wall.elapsed().as_secs_f64();
    eprintln!(
        "gaze: recorded {} ({messages} messages, {:.0}× real time)",
        path.display(),
        recorded.summary.duration_s / wall_s
    );
    Ok(recorded)
}

fn print_rail(
    experiment: &Path,
    exp: &crate::experiment::RailExperiment,
    s: &crate::experiment::summary::RailSummary,
    dropped: u64,
) {
    println!(
        "{} — {} (gaze {}, seed {})",
        experiment.display(),
        exp.name,
        if exp.controller.gaze_on { "on" } else { "off" },
        exp.seed
    );
    println!("duration        {:.1} s, {} frames", s.duration_s, s.frames);
    println!(
        "tracking lost   {:.2} s in {} intervals",
        s.tracking_lost_s, s.tracking_lost_intervals
    );
    println!(
        "tracked         {:.1} features per frame (minimum {})",
        s.tracked_features_mean, s.tracked_features_min
    );
    println!("S               {:.2} (mean)", s.score_mean);
    println!(
        "VO error        final {:.3} m, RMS {:.3} m, max {:.3} m over {:.2} m travelled",
        s.final_vo_error_m, s.rms_vo_error_m, s.max_vo_error_m, s.distance_m
    );
    println!("images dropped  {dropped}");
}

/// What the recording says about the run: this build, `backend`, and the start time now.
pub(crate) fn provenance(backend: Backend) -> Provenance {
    Provenance {
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        git_revision: option_env!("GAZE_GIT_REVISION").map(str::to_string),
        backend,
        start_wall_time: humantime::format_rfc3339_seconds(SystemTime::now()).to_string(),
        extra_metadata: Vec::new(),
    }
}

/// Bad usage (an existing recording, an impossible set) is exit 2.
fn plan_error(e: plan::PlanError) -> anyhow::Error {
    if e.is_bad_usage() {
        UsageError(e.to_string()).into()
    } else {
        e.into()
    }
}

/// An existing file found at creation (a race with another run) is bad usage too.
fn usage_if_exists(e: RecordError) -> anyhow::Error {
    match e {
        RecordError::Exists { .. } => UsageError(e.to_string()).into(),
        other => other.into(),
    }
}

/// The JSON summary: study identity, the controller as tuned, and the run's response (at
/// the top level for one run, as `sweep` with one entry per base speed otherwise).
pub fn document(experiment: &Path, study: &Study, summaries: &[StudySummary]) -> serde_json::Value {
    let c = &study.controller;
    let pan = study.pan_tilt.joint(JointRole::Pan);
    let tilt = study.pan_tilt.joint(JointRole::Tilt);
    let timing = match c.timing {
        Timing::Continuous => json!({"kind": "continuous"}),
        Timing::SampleAndHold {
            rate_hz,
            delay_periods,
        } => {
            json!({"kind": "sample-and-hold", "rate_hz": rate_hz, "delay_periods": delay_periods})
        }
    };
    let joint_damping = c.joint_damping(&study.pan_tilt);
    let mut doc = json!({
        "experiment": experiment.display().to_string(),
        "study": study.name,
        "description": study.description,
        "gaze": if c.gaze_on { "on" } else { "off" },
        "seed": study.seed,
        "features": study.scene.feature_count(),
        "controller": {
            "timing": timing,
            "step_s": c.step_s,
            "max_features": c.max_features,
            "field_of_view": c.use_field_of_view,
            "inertia_kg_m2": study.inertia_kg_m2,
            "stiffness_n_m_rad": c.tuning.stiffness_n_m_rad,
            "damping_n_m_s_rad": c.tuning.damping_n_m_s_rad,
            "damping_compensation": c.damping_compensation,
            "joint_damping_n_m_s_rad": {
                "pan": joint_damping[pan],
                "tilt": joint_damping[tilt],
            },
            "penalties": {
                "alpha": c.penalties.alpha.is_some(),
                "beta": c.penalties.beta.is_some(),
                "gamma": c.penalties.gamma.is_some(),
                "delta": c.penalties.delta.is_some(),
            },
        },
    });
    let body = match summaries {
        [one] if one.base_speed_m_s.is_none() || study.motion.speeds().len() == 1 => {
            serde_json::to_value(one)
        }
        many => serde_json::to_value(json!({ "sweep": many })),
    }
    .expect("summaries serialise");
    if let (Some(doc), Some(body)) = (doc.as_object_mut(), body.as_object()) {
        doc.extend(body.clone());
    }
    doc
}

fn print_table(experiment: &Path, study: &Study, summaries: &[StudySummary]) {
    let gaze = if study.controller.gaze_on {
        "on"
    } else {
        "off"
    };
    println!(
        "{} — {} (gaze {gaze}, seed {}, {} features)",
        experiment.display(),
        study.name,
        study.seed,
        study.scene.feature_count()
    );
    println!(
        "{:>8} {:>9} {:>9} {:>13} {:>15} {:>15} {:>8} {:>8} {:>9}",
        "v m/s",
        "pan rad",
        "tilt rad",
        "max rad/s p/t",
        "settle s p/t",
        "overshoot p/t",
        "S final",
        "S mean",
        "S stroke"
    );
    for s in summaries {
        let speed = s.base_speed_m_s.map_or("-".to_string(), |v| format!("{v}"));
        let stroke = s
            .score
            .mean_over_stroke
            .map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "{:>8} {:>9.4} {:>9.4} {:>6.3}/{:<6.3} {:>7.3}/{:<7.3} {:>7.3}/{:<7.3} {:>8.3} {:>8.3} {:>9}",
            speed,
            s.r#final.pan_rad,
            s.r#final.tilt_rad,
            s.max_speed_rad_s.pan,
            s.max_speed_rad_s.tilt,
            s.settling_time_s.pan,
            s.settling_time_s.tilt,
            s.overshoot_frac.pan,
            s.overshoot_frac.tilt,
            s.score.r#final,
            s.score.mean,
            stroke
        );
    }
}
