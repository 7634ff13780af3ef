//! `gaze reprocess`: the image front end and the stereo VO run again on a rail recording's
//! stereo images and IMU samples, open loop — the camera looked where it looked — into a
//! new recording that keeps every topic that is not perception.
//!
//! What is replaced: `/gaze/features` (the new tracks, with the controller's terms for
//! them), `/cam0/features` and `/cam1/features` (their overlays), `/cam0/camera_info`,
//! `/vo/pose`, `/vo/status`, `/vo/path`, in simulation `/ground_truth/path` (written again
//! from the same poses), and the VO's tracking entries on `/events`. Everything else —
//! images, IMU, servos, the belt's command, `/gaze/state`, `/tf`, the base pose, the other
//! events — is copied byte for byte with its log and publish times, so the ground truth
//! and what the rig did are the run's.
//!
//! The configuration: the experiment and profile files attached to the recording, parsed
//! again (the run's seed and gaze side from `gaze.config`), must rebuild the recorded
//! configuration exactly — otherwise this build would not reprocess what the run ran, and
//! the reprocessing is refused naming the first key that differs (`--experiment FILE`
//! gives the file to use instead). Then each `--set tracker.KEY=VALUE` (or `vo.KEY`) is set
//! in the experiment's text and validated as the file's own key would be; the new
//! recording's `gaze.config` holds the changed settings and a `gaze.reprocess` record says
//! where it came from and what changed.
//!
//! In the loop's order: each frame is tracked once both its images are read, after the IMU
//! samples stamped before it have been integrated, as the run's perception did; the
//! controller (rebuilt from the configuration) steps the run's clock to each frame and
//! takes its tracks, which gives each track's terms — the gaze it would have commanded is
//! not applied (open loop) and `/gaze/state` stays the run's. The tracks' truth errors
//! (simulation) need the camera's true pose at the frame: the recorded `/tf` of that
//! instant composed as the run composed it (`world → base → joints → cam0`, bit for bit),
//! and the frames' scene regenerated from the experiment's seed. So a recording
//! reprocessed with its own settings gives its `/vo/pose` and `/gaze/features` back byte
//! for byte; a frame whose image the run dropped (its image budget) is not tracked and is
//! counted.
//!
//! A recording gaze did not write (an MCAP converted from a ROS 1 bag: no `gaze.config`)
//! is reprocessed by [`foreign`] with `--experiment`'s configuration.
//!
//! Units: ns of the run's clock, SI.

mod foreign;
mod live;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::config::ConfigError;
use crate::controller::{Controller, FeatureInCamera};
use crate::experiment::own_perception::OwnPerception;
use crate::experiment::perceiver::{PerceivedFrame, PredictedVo, tracking_event};
use crate::experiment::recording::RailRecorder;
use crate::experiment::run::ExperimentError;
use crate::experiment::schedule::{FrameClock, FrameInput, GazeStep, Schedule};
use crate::experiment::sink::{FrameRecord, RunSink};
use crate::experiment::{FrontEndKind, RailExperiment, run};
use crate::perception::imu::ImuSample;
use crate::perception::pixels::PixelTracker;
use crate::perception::vo::TrackingState;
use crate::record::header::{Backend, CONFIG_METADATA, Provenance, RUN_METADATA, SourceFile};
use crate::record::messages::{Event, EventKind, FrameTransforms, Imu, RawImage};
use crate::record::reader::{check_schema, decode};
use crate::record::topics;
use crate::record::{RecordError, RecorderOptions, Recording};

/// The topics reprocessing writes anew (module doc); `/ground_truth/path` too in simulation.
const REPLACED: [&str; 7] = [
    topics::GAZE_FEATURES.name,
    topics::CAM0_FEATURES.name,
    topics::CAM1_FEATURES.name,
    topics::CAM0_INFO.name,
    topics::VO_POSE.name,
    topics::VO_STATUS.name,
    topics::VO_PATH.name,
];

/// The metadata record saying what a reprocessing did.
pub const REPROCESS_METADATA: &str = "gaze.reprocess";

#[derive(Debug, thiserror::Error)]
pub enum ReprocessError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{path}: metadata {CONFIG_METADATA}: {reason} (is this a rail run gaze recorded?)")]
    NotRail { path: String, reason: String },
    #[error(
        "{path}: no stereo images to reprocess ({topic} has no messages: recorded with images off?)"
    )]
    NoImages { path: String, topic: &'static str },
    #[error("{path}: attachment {name:?}: {reason}")]
    Attachment {
        path: String,
        name: String,
        reason: String,
    },
    #[error(
        "{path}: the attached experiment does not rebuild the recorded configuration: \
         {key} was {recorded}, is {rebuilt} in this build (give the file with --experiment)"
    )]
    Rebuild {
        path: String,
        key: String,
        recorded: String,
        rebuilt: String,
    },
    #[error("{file} with --set {settings}: {reason}")]
    Setting {
        file: PathBuf,
        settings: String,
        reason: String,
    },
    #[error("--set {key}: {reason}")]
    NotPerception { key: String, reason: &'static str },
    #[error(
        "{path}: {topic} at {log_time_ns} ns: a {width} × {height} {encoding:?} image of {bytes} bytes, \
         expected {expected_width} × {expected_height} \"mono8\" (the profile's camera)"
    )]
    Image {
        path: String,
        topic: &'static str,
        log_time_ns: u64,
        width: u32,
        height: u32,
        encoding: String,
        bytes: usize,
        expected_width: u32,
        expected_height: u32,
    },
    #[error(
        "{path}: {topic} has a message logged at {log_time_ns} ns, after the run's end at \
         {run_end_ns} ns: its log times are not the run's clock"
    )]
    BeyondRun {
        path: String,
        topic: String,
        log_time_ns: u64,
        run_end_ns: u64,
    },
    /// A recording gaze did not write that cannot be reprocessed as it is.
    #[error("{path}: not a recording of gaze's (no {CONFIG_METADATA} metadata): {reason}")]
    Foreign { path: String, reason: String },
    #[error("{path}: reprocessing failed at {t_ns} ns: {source}")]
    Perception {
        path: String,
        t_ns: u64,
        #[source]
        source: ExperimentError,
    },
}

impl ReprocessError {
    /// The recording or the request is at fault (exit 2), as against a failure.
    pub fn is_bad_input(&self) -> bool {
        match self {
            ReprocessError::Record(e) => e.is_bad_input(),
            ReprocessError::Perception { .. } => false,
            _ => true,
        }
    }
}

/// What to reprocess with.
#[derive(Clone, Debug, Default)]
pub struct ReprocessOptions {
    /// Settings changed from the run's: `tracker.KEY` or `vo.KEY`, and a TOML value.
    pub sets: Vec<(String, toml::Value)>,
    /// The experiment file to use instead of the recording's attached one (its profile
    /// read from where it names it).
    pub experiment: Option<PathBuf>,
}

/// What a reprocessing wrote.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ReprocessReport {
    pub input: PathBuf,
    pub output: PathBuf,
    /// Frames tracked.
    pub frames: u64,
    /// Frames with an image the recording lacks (the run's image budget dropped it; in a
    /// ROS recording, images without their partner of the same stamp).
    pub frames_without_images: u64,
    /// Frames the VO lost track at (transitions into lost).
    pub tracking_lost: u64,
    pub messages_copied: u64,
    /// The input's perception messages left out (written anew).
    pub messages_replaced: u64,
    /// Topics of the input the output has no channel for, left out.
    pub topics_left_out: Vec<String>,
    /// The settings changed, `key = value`.
    pub settings: Vec<String>,
    /// Whether the input was closed by its recorder (its end-of-run marker; for a
    /// recording gaze did not write, whether it has its index).
    pub input_complete: bool,
    /// Whether the input is a recording gaze did not write (a ROS 1 bag's MCAP).
    pub foreign: bool,
}

/// Reprocesses `input` into `output` (which must not exist), this build's `tool_version`
/// and `git_revision` in its header (module doc). On failure the partial output goes.
pub fn reprocess(
    input: &Path,
    output: &Path,
    options: &ReprocessOptions,
    tool: (&str, Option<&str>),
) -> Result<ReprocessReport, ReprocessError> {
    let mut recording = Recording::open(input)?;
    let path = input.display().to_string();
    perception_only(options)?;
    if !recording.metadata().contains_key(CONFIG_METADATA) {
        return foreign::reprocess(recording, input, output, options, tool);
    }
    let (exp, sources) = prepare(&mut recording, &path, options)?;
    let schedule = run::schedule(&exp);
    for (topic, check) in [
        (
            topics::CAM0_IMAGE.name,
            check_schema::<RawImage> as SchemaCheck,
        ),
        (topics::CAM1_IMAGE.name, check_schema::<RawImage>),
        (topics::IMU.name, check_schema::<Imu>),
        (topics::TF.name, check_schema::<FrameTransforms>),
        (topics::EVENTS.name, check_schema::<Event>),
    ] {
        if let Some(channel) = recording.channel(topic) {
            check(recording.path(), topic, channel)?;
        }
    }
    let settings: Vec<String> = options
        .sets
        .iter()
        .map(|(key, value)| format!("{key} = {value}"))
        .collect();
    let (info, live) = provenance(&recording, &path, &sources, &settings, tool);
    let backend = info.backend;
    let options = RecorderOptions {
        overflow: crate::record::Overflow::Wait,
        ..RecorderOptions::default()
    };
    let out = RailRecorder::create(output, options, &exp, true, live, &info)?;
    let truth = backend == Backend::Sim;
    let report = ReprocessReport {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        settings,
        input_complete: recording.complete(),
        ..ReprocessReport::default()
    };
    if on_arrival(&recording) {
        let taken = live::taken_pairs(&mut recording)?;
        let walk = live::LiveWalk::new(&exp, out, taken, &path);
        return walk_all(&mut recording, output, walk, report);
    }
    let walk = Walk::new(&exp, schedule, out, truth, &path);
    walk_all(&mut recording, output, walk, report)
}

/// Whether the recording is a live run's on gaze's own perception, its frames taken as
/// their pairs arrived (gaze metadata `frames = "on arrival"`): it is reprocessed as it ran,
/// by [`live`].
fn on_arrival(recording: &Recording) -> bool {
    recording
        .metadata()
        .get(RUN_METADATA)
        .and_then(|m| m.get(crate::experiment::recording::FRAMES_KEY))
        .is_some_and(|v| v == crate::experiment::recording::FRAMES_ON_ARRIVAL)
}

/// Refuses a setting that is not perception's: reprocessing changes how the images are
/// tracked and estimated, never where the camera looked.
fn perception_only(options: &ReprocessOptions) -> Result<(), ReprocessError> {
    for (key, _) in &options.sets {
        let reason = if key == "tracker.front_end" {
            "reprocessing always runs the image front end (on the recorded images)"
        } else if key.starts_with("tracker.") || key.starts_with("vo.") {
            continue;
        } else {
            "reprocessing changes perception only (tracker.KEY, vo.KEY): the camera looked where it looked"
        };
        return Err(ReprocessError::NotPerception {
            key: key.clone(),
            reason,
        });
    }
    Ok(())
}

/// A gaze recording's experiment as it is reprocessed ([`experiment`]), once the recording
/// is known to keep to the run's clock and to hold stereo images.
fn prepare(
    recording: &mut Recording,
    path: &str,
    options: &ReprocessOptions,
) -> Result<(RailExperiment, SourceFile), ReprocessError> {
    let (exp, sources) = experiment(recording, path, options)?;
    let schedule = run::schedule(&exp);
    let run_end_ns = schedule.duration_ns.saturating_add(schedule.step_ns);
    if let Some((_, last_ns)) = recording.time_range_ns()
        && last_ns > run_end_ns
    {
        let topic = latest_topic(recording, run_end_ns)?;
        return Err(ReprocessError::BeyondRun {
            path: path.to_string(),
            topic,
            log_time_ns: last_ns,
            run_end_ns,
        });
    }
    for topic in [topics::CAM0_IMAGE.name, topics::CAM1_IMAGE.name] {
        let count = recording
            .channel(topic)
            .map_or(0, |c| recording.message_count(c.id));
        if count == 0 {
            return Err(ReprocessError::NoImages {
                path: path.to_string(),
                topic,
            });
        }
    }
    Ok((exp, sources))
}

/// What reprocessing `input` with `options` would run, without writing anything: the
/// experiment as it runs (the settings set; the recording's seed and side, or for a
/// recording gaze did not write `--experiment`'s), after the checks [`reprocess`] makes of
/// the request and the configuration. A sweep over recordings plans with it.
pub fn resolve(input: &Path, options: &ReprocessOptions) -> Result<RailExperiment, ReprocessError> {
    let mut recording = Recording::open(input)?;
    let path = input.display().to_string();
    perception_only(options)?;
    if !recording.metadata().contains_key(CONFIG_METADATA) {
        return foreign::experiment(&path, options).map(|(exp, _)| exp);
    }
    prepare(&mut recording, &path, options).map(|(exp, _)| exp)
}

/// A walk through a recording's messages in log-time order: gaze's own ([`Walk`]), or a
/// ROS recording's (`foreign`).
trait Walker {
    /// The message at `log_time_ns` (`publish_time_ns`) on `topic`.
    fn message(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), ReprocessError>;
    /// Closes the new recording after the last message.
    fn finish(self) -> Result<ReprocessReport, ReprocessError>;
    /// Where the walk's report is kept.
    fn report(&mut self) -> &mut ReprocessReport;
}

/// Walks every message of `recording` through `walk` (the new recording at `output` just
/// made, `report` what is known before the walk); when the walk cannot start or fails, the
/// output goes (it was ours) and the input is never touched.
fn walk_all<W: Walker>(
    recording: &mut Recording,
    output: &Path,
    walk: Result<W, ReprocessError>,
    report: ReprocessReport,
) -> Result<ReprocessReport, ReprocessError> {
    let mut walk = walk.inspect_err(|_| {
        let _ = std::fs::remove_file(output);
    })?;
    *walk.report() = report;
    let mut failure: Option<ReprocessError> = None;
    let read = recording.for_each(&[], 0..u64::MAX, &mut |m| {
        if failure.is_none()
            && let Err(e) = walk.message(
                &m.channel.topic,
                m.header.log_time,
                m.header.publish_time,
                m.data,
            )
        {
            failure = Some(e);
        }
        Ok(())
    });
    read.map_err(ReprocessError::from)
        .and_then(|()| failure.map_or(Ok(()), Err))
        .and_then(|()| walk.finish())
        .inspect_err(|_| {
            let _ = std::fs::remove_file(output);
        })
}

/// The experiment to reprocess with, and the file it came from: the run's, rebuilt from
/// the attached files and checked against `gaze.config` (or `--experiment`'s), with the
/// settings of `options` and the image front end.
fn experiment(
    recording: &mut Recording,
    path: &str,
    options: &ReprocessOptions,
) -> Result<(RailExperiment, SourceFile), ReprocessError> {
    let recorded = recorded_config(recording, path)?;
    let (sources, attached) = match &options.experiment {
        Some(file) => {
            let text = crate::config::read(file)?;
            (
                SourceFile {
                    path: file.clone(),
                    text,
                },
                None,
            )
        }
        None => attached_sources(recording, path)?,
    };
    let run_exp = rebuild(&sources, attached.as_ref(), &recorded, &[])?;
    if options.experiment.is_none() {
        same_configuration(path, &recorded, &run_exp)?;
    }
    let mut exp = rebuild(&sources, attached.as_ref(), &recorded, &options.sets)?;
    // Whatever the run tracked with, reprocessing is the image front end's.
    exp.front_end = FrontEndKind::Image;
    Ok((exp, sources))
}

/// The new recording's provenance: this build, the run's backend and start time, and the
/// `gaze.reprocess` record (source, its build, the settings); and whether the run's
/// perception was live.
fn provenance(
    recording: &Recording,
    path: &str,
    sources: &SourceFile,
    settings: &[String],
    tool: (&str, Option<&str>),
) -> (Provenance, bool) {
    let run_metadata = recording
        .metadata()
        .get(RUN_METADATA)
        .cloned()
        .unwrap_or_default();
    let backend = match run_metadata.get("backend").map(String::as_str) {
        Some("dynamixel") => Backend::Dynamixel,
        Some("recording") => Backend::Recording,
        _ => Backend::Sim,
    };
    let live = run_metadata.get("perception").is_some_and(|p| p == "ros");
    let mut note = BTreeMap::from([
        ("source".to_string(), path.to_string()),
        ("front_end".to_string(), "image".to_string()),
        ("settings".to_string(), settings.join("; ")),
        ("experiment".to_string(), sources.path.display().to_string()),
    ]);
    for key in ["version", "git_revision"] {
        if let Some(value) = run_metadata.get(key) {
            note.insert(format!("source_{key}"), value.clone());
        }
    }
    let info = Provenance {
        tool_version: tool.0.to_string(),
        git_revision: tool.1.map(str::to_string),
        backend,
        start_wall_time: run_metadata
            .get("start_wall_time")
            .cloned()
            .unwrap_or_default(),
        extra_metadata: vec![(REPROCESS_METADATA.to_string(), note)],
    };
    (info, live)
}

type SchemaCheck = fn(&Path, &str, &crate::record::ChannelInfo) -> Result<(), RecordError>;

/// The recorded `gaze.config`'s experiment, as JSON.
fn recorded_config(recording: &Recording, path: &str) -> Result<serde_json::Value, ReprocessError> {
    let not_rail = |reason: &str| ReprocessError::NotRail {
        path: path.to_string(),
        reason: reason.to_string(),
    };
    let text = recording
        .metadata()
        .get(CONFIG_METADATA)
        .ok_or_else(|| not_rail("missing"))?
        .get(crate::recorded::RAIL_KEY)
        .ok_or_else(|| not_rail("no rail experiment in it (a study?)"))?;
    serde_json::from_str(text).map_err(|e| not_rail(&format!("not JSON: {e}")))
}

/// The experiment file and the profile attached to the recording.
fn attached_sources(
    recording: &mut Recording,
    path: &str,
) -> Result<(SourceFile, Option<SourceFile>), ReprocessError> {
    let fail = |name: &str, reason: &str| ReprocessError::Attachment {
        path: path.to_string(),
        name: name.to_string(),
        reason: reason.to_string(),
    };
    let Some(experiment) = recording
        .metadata()
        .get(RUN_METADATA)
        .and_then(|m| m.get("experiment"))
        .cloned()
    else {
        return Err(fail(
            "(experiment)",
            "the gaze metadata names no experiment file",
        ));
    };
    let names: Vec<String> = recording
        .attachments()
        .iter()
        .map(|a| a.name.clone())
        .collect();
    let Some(profile) = names.iter().find(|n| **n != experiment).cloned() else {
        return Err(fail("(profile)", "the recording has no profile attached"));
    };
    let mut text = |name: &str| -> Result<String, ReprocessError> {
        let bytes = recording
            .attachment(name)?
            .ok_or_else(|| fail(name, "missing"))?;
        String::from_utf8(bytes).map_err(|_| fail(name, "not UTF-8 text"))
    };
    let experiment_file = SourceFile {
        text: text(&experiment)?,
        path: PathBuf::from(&experiment),
    };
    let profile_file = SourceFile {
        text: text(&profile)?,
        path: PathBuf::from(&profile),
    };
    Ok((experiment_file, Some(profile_file)))
}

/// The experiment of `sources` with `sets` set, and the run's seed and gaze side.
fn rebuild(
    experiment: &SourceFile,
    profile: Option<&SourceFile>,
    recorded: &serde_json::Value,
    sets: &[(String, toml::Value)],
) -> Result<RailExperiment, ReprocessError> {
    let text = if sets.is_empty() {
        experiment.text.clone()
    } else {
        // A table the file leaves out entirely is made, so its keys can be set.
        let mut table: toml::Table = crate::config::parse_toml(&experiment.path, &experiment.text)?;
        for (key, _) in sets {
            if let Some((first, _)) = key.split_once('.') {
                table
                    .entry(first)
                    .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            }
        }
        let text = toml::to_string(&table).expect("a TOML table serialises");
        crate::config::with_keys(&experiment.path, &text, sets)?
    };
    let mut exp = crate::config::parse_rail_experiment_with(&experiment.path, &text, profile)
        .map_err(|e| match e {
            // A value of the wrong type for a key the file left out: the parser's message
            // quotes the rewritten text, whose lines are not the file's.
            ConfigError::Parse { file, message } if !sets.is_empty() => ReprocessError::Setting {
                file,
                settings: sets
                    .iter()
                    .map(|(key, value)| format!("{key}={value}"))
                    .collect::<Vec<_>>()
                    .join(" "),
                reason: message
                    .lines()
                    .last()
                    .unwrap_or_default()
                    .trim()
                    .to_string(),
            },
            other => other.into(),
        })?;
    if let Some(seed) = recorded.get("seed").and_then(serde_json::Value::as_u64) {
        exp.seed = seed;
    }
    if let Some(on) = recorded
        .pointer("/controller/gaze_on")
        .and_then(serde_json::Value::as_bool)
    {
        exp.controller.gaze_on = on;
    }
    if let Some(kind) = recorded
        .get("front_end")
        .and_then(serde_json::Value::as_str)
    {
        exp.front_end = if kind == FrontEndKind::Image.as_str() {
            FrontEndKind::Image
        } else {
            FrontEndKind::Model
        };
    }
    Ok(exp)
}

/// Refuses a rebuilt experiment whose configuration is not the recorded one, naming the
/// first key that differs.
fn same_configuration(
    path: &str,
    recorded: &serde_json::Value,
    rebuilt: &RailExperiment,
) -> Result<(), ReprocessError> {
    // Through the text, as the recording holds it: an `f32` setting is printed as the
    // shortest `f32` (0.01), which a `Value` made directly would widen (0.009999999776…).
    let text = serde_json::to_string(rebuilt).expect("a configuration serialises");
    let rebuilt: serde_json::Value = serde_json::from_str(&text).expect("its own JSON parses");
    match first_difference(recorded, &rebuilt, String::new()) {
        None => Ok(()),
        Some((key, recorded, rebuilt)) => Err(ReprocessError::Rebuild {
            path: path.to_string(),
            key,
            recorded,
            rebuilt,
        }),
    }
}

/// The first key (`a.b.c`, `[i]` for an index) at which two JSON values differ, with both
/// values as JSON (`(absent)` for a key one lacks).
fn first_difference(
    a: &serde_json::Value,
    b: &serde_json::Value,
    at: String,
) -> Option<(String, String, String)> {
    use serde_json::Value;
    let join = |key: &str| {
        if at.is_empty() {
            key.to_string()
        } else {
            format!("{at}.{key}")
        }
    };
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            let keys: std::collections::BTreeSet<&String> = x.keys().chain(y.keys()).collect();
            keys.into_iter().find_map(|k| match (x.get(k), y.get(k)) {
                (Some(p), Some(q)) => first_difference(p, q, join(k)),
                (p, q) => {
                    let show =
                        |v: Option<&Value>| v.map_or("(absent)".to_string(), Value::to_string);
                    Some((join(k), show(p), show(q)))
                }
            })
        }
        (Value::Array(x), Value::Array(y)) if x.len() == y.len() => x
            .iter()
            .zip(y)
            .enumerate()
            .find_map(|(i, (p, q))| first_difference(p, q, format!("{at}[{i}]"))),
        _ if a == b => None,
        _ => Some((at, a.to_string(), b.to_string())),
    }
}

/// The topic of the latest message beyond `run_end_ns`.
fn latest_topic(recording: &mut Recording, run_end_ns: u64) -> Result<String, ReprocessError> {
    let mut topic = String::new();
    recording.for_each(&[], run_end_ns.saturating_add(1)..u64::MAX, &mut |m| {
        topic = m.channel.topic.clone();
        Ok(())
    })?;
    Ok(topic)
}

/// A frame whose images are being read.
struct PendingFrame {
    t_ns: u64,
    images: [Option<Vec<u8>>; 2],
}

/// The walk through the recording in log-time order (module doc).
struct Walk<'a> {
    exp: &'a RailExperiment,
    path: &'a str,
    schedule: Schedule,
    writer: FrameWriter,
    tracker: PixelTracker,
    vo: PredictedVo,
    /// Since when a live run held the gaze (its `/events`).
    held_since: Option<u64>,
    pending: Option<PendingFrame>,
    /// IMU samples stamped at a frame's instant: the run emitted each one IMU period
    /// later, after that frame, so they are integrated after it.
    deferred_imu: Vec<(u64, ImuSample)>,
    /// The camera's true pose (simulation): at the start, then from each `/tf`.
    truth: Option<(u64, Isometry3<f64>)>,
    /// The camera pose last known, for a frame without a `/tf` of its instant.
    last_pose: Isometry3<f64>,
    left_out: std::collections::BTreeSet<String>,
}

/// What a walk writes each tracked frame with: the new recording, the controller on the
/// run's clock (rebuilt from the configuration, open loop: its terms are recorded, its
/// gaze is not applied), the VO's last state and the report.
struct FrameWriter {
    out: RailRecorder,
    gaze: GazeStep,
    /// The next step the controller takes.
    gaze_t_ns: u64,
    step_ns: u64,
    /// When the controller samples: on its own clock (a run's frames), or as the frames
    /// come (a ROS recording's, as a live rig on gaze's own perception samples them).
    clock: FrameClock,
    vo_state: TrackingState,
    report: ReprocessReport,
}

impl FrameWriter {
    fn new(
        out: RailRecorder,
        controller: Controller,
        step_ns: u64,
        clock: FrameClock,
    ) -> FrameWriter {
        FrameWriter {
            out,
            gaze: GazeStep::new(controller, true),
            gaze_t_ns: 0,
            step_ns,
            clock,
            vo_state: TrackingState::Initialising,
            report: ReprocessReport::default(),
        }
    }

    /// Frame `index` at `t_ns` as perception `seen` it, the camera at `pose` (the truth, or
    /// the pose last known): the VO's change of state said, the controller stepped up to
    /// the frame (held from `held_since`) and then with its tracks, the frame recorded.
    fn write(
        &mut self,
        t_ns: u64,
        index: u64,
        pose: Isometry3<f64>,
        seen: &PerceivedFrame,
        held_since: Option<u64>,
    ) -> Result<(), ReprocessError> {
        if seen.estimate.state != self.vo_state {
            let (kind, message) = tracking_event(&seen.estimate, seen.tracked.len());
            self.out.event(t_ns, kind, message)?;
            if seen.estimate.state == TrackingState::Lost {
                self.report.tracking_lost += 1;
            }
            self.vo_state = seen.estimate.state;
        }
        // The controller's steps up to the frame's, then the frame's with its tracks.
        while self.gaze_t_ns < t_ns {
            let holding = held_since.is_some_and(|since| since <= self.gaze_t_ns);
            self.gaze.step_on(self.clock, FrameInput::None, holding);
            self.gaze_t_ns += self.step_ns;
        }
        let mut features = seen.tracked.iter().map(|f| FeatureInCamera {
            id: f.id,
            position: f.position_in_cam0_m,
        });
        let holding = held_since.is_some();
        self.gaze
            .step_on(self.clock, FrameInput::New(&mut features), holding);
        self.gaze_t_ns = t_ns + self.step_ns;
        let record = FrameRecord::new(t_ns, index, pose, seen, &self.gaze);
        self.out.frame(&record)?;
        self.report.frames += 1;
        Ok(())
    }
}

impl<'a> Walk<'a> {
    fn new(
        exp: &'a RailExperiment,
        schedule: Schedule,
        out: RailRecorder,
        truth: bool,
        path: &'a str,
    ) -> Result<Walk<'a>, ReprocessError> {
        let fail = |source: ExperimentError| ReprocessError::Perception {
            path: path.to_string(),
            t_ns: 0,
            source,
        };
        let rail = &exp.rig;
        let camera = rail.stereo.camera;
        let (controller, start) = controller_and_start(exp, path)?;
        let scene = exp.scene.generate(exp.seed);
        let tracker = PixelTracker::new(
            camera,
            &scene,
            exp.seed ^ 0x696d_6167,
            rail.stereo.exposure_s,
            exp.image_front_end,
            exp.tracker.initial_depth_m,
        )
        .map_err(|e| fail(e.into()))?;
        let vo = PredictedVo::new(exp, camera, &schedule, start).map_err(|e| fail(e.into()))?;
        Ok(Walk {
            exp,
            path,
            writer: FrameWriter::new(out, controller, schedule.step_ns, FrameClock::Schedule),
            schedule,
            tracker,
            vo,
            held_since: None,
            pending: None,
            deferred_imu: Vec::new(),
            truth: truth.then_some((0, start)),
            last_pose: start,
            left_out: Default::default(),
        })
    }

    /// Before a message logged at `log_time_ns`: the frame and the deferred IMU samples
    /// of every earlier instant, in the run's order (the frame first).
    fn catch_up(&mut self, log_time_ns: u64) -> Result<(), ReprocessError> {
        if self
            .pending
            .as_ref()
            .is_some_and(|pending| pending.t_ns < log_time_ns)
        {
            self.frame()?;
        }
        while let Some(&(at, sample)) = self.deferred_imu.first()
            && at < log_time_ns
        {
            self.vo.imu(sample);
            self.deferred_imu.remove(0);
        }
        Ok(())
    }

    /// An image's pixels, checked against the profile's camera.
    fn checked_pixels(
        &self,
        camera: usize,
        log_time_ns: u64,
        image: RawImage,
    ) -> Result<Vec<u8>, ReprocessError> {
        let lens = &self.exp.rig.stereo.camera.left;
        let expected = lens.width as usize * lens.height as usize;
        if image.width == lens.width
            && image.height == lens.height
            && image.encoding == "mono8"
            && image.step == image.width
            && image.data.len() == expected
        {
            return Ok(image.data.to_vec());
        }
        Err(ReprocessError::Image {
            path: self.path.to_string(),
            topic: [topics::CAM0_IMAGE.name, topics::CAM1_IMAGE.name][camera],
            log_time_ns,
            width: image.width,
            height: image.height,
            encoding: image.encoding,
            bytes: image.data.len(),
            expected_width: lens.width,
            expected_height: lens.height,
        })
    }

    /// Tracks the pending frame, steps the controller to it and records its perception.
    fn frame(&mut self) -> Result<(), ReprocessError> {
        let Some(PendingFrame { t_ns, images }) = self.pending.take() else {
            return Ok(());
        };
        let [Some(left), Some(right)] = images else {
            self.writer.report.frames_without_images += 1;
            return Ok(());
        };
        let fail = |source: ExperimentError| ReprocessError::Perception {
            path: self.path.to_string(),
            t_ns,
            source,
        };
        let truth = self
            .truth
            .filter(|(at, _)| *at == t_ns)
            .map(|(_, pose)| pose);
        let tracked = self
            .tracker
            .frame_of_images(&left, &right, truth.as_ref())
            .map_err(|e| fail(e.into()))?;
        let index = t_ns / self.schedule.frame_period_ns;
        let seen = self.vo.frame(index, tracked);
        let pose = truth.unwrap_or(self.last_pose);
        self.writer.write(t_ns, index, pose, &seen, self.held_since)
    }
}

impl Walker for Walk<'_> {
    fn message(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), ReprocessError> {
        self.catch_up(log_time_ns)?;
        if replaced(topic, self.truth.is_some(), &mut self.writer.report) {
            return Ok(());
        }
        let path = Path::new(self.path);
        let message = (topic, log_time_ns, data);
        match topic {
            t if t == topics::EVENTS.name => {
                let report = &mut self.writer.report;
                if !keep_event(path, message, &mut self.held_since, report)? {
                    return Ok(());
                }
            }
            t if t == topics::IMU.name => {
                let (_, w, a) = imu_sample(path, message)?;
                let sample = ImuSample {
                    angular_velocity_rad_s: w,
                    linear_acceleration_m_s2: a,
                };
                if self.schedule.frame_due(log_time_ns) {
                    self.deferred_imu.push((log_time_ns, sample));
                } else {
                    self.vo.imu(sample);
                }
            }
            t if t == topics::TF.name => {
                if let Some(pose) = tf_pose(path, message)? {
                    self.last_pose = pose;
                    if self.truth.is_some() {
                        self.truth = Some((log_time_ns, pose));
                    }
                }
            }
            t if t == topics::CAM0_IMAGE.name || t == topics::CAM1_IMAGE.name => {
                let camera = usize::from(t == topics::CAM1_IMAGE.name);
                let image = decode::<RawImage>(path, topic, log_time_ns, data)?.message;
                let pixels = self.checked_pixels(camera, log_time_ns, image)?;
                let pending = self.pending.get_or_insert(PendingFrame {
                    t_ns: log_time_ns,
                    images: [None, None],
                });
                pending.images[camera] = Some(pixels);
            }
            _ => {}
        }
        let message = (topic, log_time_ns, publish_time_ns, data);
        copy_message(&mut self.writer, &mut self.left_out, message)
    }

    /// Tracks the last frame and closes the new recording.
    fn finish(mut self) -> Result<ReprocessReport, ReprocessError> {
        self.catch_up(u64::MAX)?;
        self.writer.out.finish()?;
        self.writer.report.topics_left_out = self.left_out.into_iter().collect();
        Ok(self.writer.report)
    }

    fn report(&mut self) -> &mut ReprocessReport {
        &mut self.writer.report
    }
}

/// What every walk steps and starts from: the controller, rebuilt from the configuration,
/// and the run's start pose, the simulated rig's camera at the controller's initial angles.
fn controller_and_start(
    exp: &RailExperiment,
    path: &str,
) -> Result<(Controller, Isometry3<f64>), ReprocessError> {
    let fail = |source: ExperimentError| ReprocessError::Perception {
        path: path.to_string(),
        t_ns: 0,
        source,
    };
    let rig = exp
        .simulated_rig()
        .map_err(|e| fail(ExperimentError::Rig(e)))?;
    let controller = Controller::new(
        exp.controller.clone(),
        exp.pan_tilt.clone(),
        exp.inertia_kg_m2,
    )
    .map_err(|e| fail(e.into()))?;
    Ok((controller, run::camera_pose(exp, &rig)))
}

/// gaze's own perception of a live rig on `exp`'s cameras (`[live] perception =
/// "images"`), for a walk of a recording of such images.
fn live_perception(exp: &RailExperiment, path: &str) -> Result<OwnPerception, ReprocessError> {
    OwnPerception::new(exp, &exp.profile.live.imu_from_cam0).map_err(|e| {
        ReprocessError::Perception {
            path: path.to_string(),
            t_ns: 0,
            source: e.into(),
        }
    })
}

/// Whether a topic of gaze's own recording is one reprocessing writes anew (module doc),
/// counted as replaced: a perception topic, or the simulation's ground-truth path when there
/// is a truth. (The VO's tracking entries of `/events` too: [`keep_event`].)
fn replaced(topic: &str, truth: bool, report: &mut ReprocessReport) -> bool {
    let replaced = REPLACED.contains(&topic) || (truth && topic == topics::GROUND_TRUTH_PATH.name);
    if replaced {
        report.messages_replaced += 1;
    }
    replaced
}

/// An `/events` entry (topic, log time, data), read once: the VO's tracking entries are
/// written anew (counted as replaced; `false`, not to be copied); any other is kept, and
/// its hold of the gaze (a live run's stale stream) kept in `held_since`, `None` once the
/// gaze resumes.
fn keep_event(
    path: &Path,
    (topic, log_time_ns, data): (&str, u64, &[u8]),
    held_since: &mut Option<u64>,
    report: &mut ReprocessReport,
) -> Result<bool, ReprocessError> {
    let event = decode::<Event>(path, topic, log_time_ns, data)?.message;
    if matches!(
        event.kind,
        EventKind::TrackingLost | EventKind::TrackingRegained
    ) {
        report.messages_replaced += 1;
        return Ok(false);
    }
    match crate::experiment::replay::hold_change(&event) {
        Some(true) => {
            held_since.get_or_insert(event.stamp_ns);
        }
        Some(false) => *held_since = None,
        None => {}
    }
    Ok(true)
}

/// The camera's pose a `/tf` message (topic, log time, data) holds ([`world_from_cam0`]).
fn tf_pose(
    path: &Path,
    (topic, log_time_ns, data): (&str, u64, &[u8]),
) -> Result<Option<Isometry3<f64>>, ReprocessError> {
    let tf = decode::<FrameTransforms>(path, topic, log_time_ns, data)?.message;
    Ok(world_from_cam0(&tf))
}

/// An `/imu0` message (topic, log time, data): its sensor stamp, angular velocity (rad/s)
/// and specific force (m/s²).
fn imu_sample(
    path: &Path,
    (topic, log_time_ns, data): (&str, u64, &[u8]),
) -> Result<(u64, Vector3<f64>, Vector3<f64>), ReprocessError> {
    let imu = decode::<Imu>(path, topic, log_time_ns, data)?.message;
    let (w, a) = (imu.angular_velocity, imu.linear_acceleration);
    Ok((
        imu.header.stamp.ns(),
        Vector3::new(w.x, w.y, w.z),
        Vector3::new(a.x, a.y, a.z),
    ))
}

/// The newest pair `own` holds, perceived from the camera at `world_from_cam0` (a walk's
/// frame at `t_ns` of the recording at `path`).
fn perceive(
    own: &mut OwnPerception,
    path: &str,
    t_ns: u64,
    world_from_cam0: &Isometry3<f64>,
) -> Result<PerceivedFrame, ReprocessError> {
    own.frame(world_from_cam0)
        .map_err(|source| ReprocessError::Perception {
            path: path.to_string(),
            t_ns,
            source,
        })
}

/// A message (topic, log and publish time, data) copied into the new recording as it is,
/// or its topic listed as left out when the new recording has no channel for it.
fn copy_message(
    writer: &mut FrameWriter,
    left_out: &mut std::collections::BTreeSet<String>,
    (topic, log_time_ns, publish_time_ns, data): (&str, u64, u64, &[u8]),
) -> Result<(), ReprocessError> {
    if !writer.out.has_channel(topic) {
        left_out.insert(topic.to_string());
        return Ok(());
    }
    // A write that fails is the output's failure, never a topic left out.
    writer
        .out
        .copy(topic, log_time_ns, publish_time_ns, data.to_vec())?;
    writer.report.messages_copied += 1;
    Ok(())
}

/// The camera's pose from a `/tf` of the rail's links (world → base → joint → joint →
/// cam0, as `RailRecorder` writes them), composed as the loop composes it
/// (`world_from_base · ((e₁ · e₂) · base_from_camera(0))`), so that it is the run's pose to
/// the bit. `None` when the links are not those.
fn world_from_cam0(tf: &FrameTransforms) -> Option<Isometry3<f64>> {
    let isometry = |k: usize| -> Option<Isometry3<f64>> {
        let t = tf.transforms.get(k)?;
        let (p, q) = (t.translation.as_ref()?, t.rotation.as_ref()?);
        Some(Isometry3::from_parts(
            Translation3::new(p.x, p.y, p.z),
            UnitQuaternion::new_unchecked(Quaternion::new(q.w, q.x, q.y, q.z)),
        ))
    };
    let chain = ["world", "base"];
    let first = tf.transforms.first()?;
    if [
        first.parent_frame_id.as_str(),
        first.child_frame_id.as_str(),
    ] != chain
        || tf.transforms.get(3)?.child_frame_id != "cam0"
    {
        return None;
    }
    let base_from_camera = isometry(1)? * isometry(2)? * isometry(3)?;
    Some(isometry(0)? * base_from_camera)
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use super::*;
    use crate::experiment::session::{Quiet, RecordingSpec, record, simulated_rig};

    /// The short rail experiment of the tests with the image front end and its images
    /// recorded, `tweak` applied after validation (a configuration its file does not say).
    fn experiment(tweak: impl FnOnce(&mut RailExperiment)) -> RailExperiment {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail-hardware-short.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let sets = [
            ("tracker.front_end".to_string(), toml::Value::from("image")),
            ("recording.images".to_string(), toml::Value::from(true)),
        ];
        let text = crate::config::with_keys(&path, &text, &sets).unwrap();
        let mut exp = crate::config::parse_rail_experiment(&path, &text).unwrap();
        tweak(&mut exp);
        exp
    }

    fn record_run(exp: &RailExperiment, path: &Path) {
        let info = Provenance {
            tool_version: "test".to_string(),
            ..Provenance::default()
        };
        let spec = RecordingSpec {
            path,
            options: RecorderOptions {
                overflow: crate::record::Overflow::Wait,
                ..RecorderOptions::default()
            },
            images: true,
            info: &info,
            realtime: false,
        };
        record(exp, || Ok(None), || simulated_rig(exp), spec, &mut Quiet).unwrap();
    }

    /// One run of [`experiment`], recorded once for every test here.
    fn run() -> &'static Path {
        static RUN: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
        let (_, path) = RUN.get_or_init(|| {
            let dir = tempfile::tempdir().unwrap();
            let path = dir.path().join("run.mcap");
            record_run(&experiment(|_| {}), &path);
            (dir, path)
        });
        path
    }

    /// Every message's log time and bytes on `topic`, in order.
    fn payloads(path: &Path, topic: &str) -> Vec<(u64, Vec<u8>)> {
        let mut recording = Recording::open(path).unwrap();
        let mut out = Vec::new();
        recording
            .for_each(&[topic], 0..u64::MAX, &mut |m| {
                out.push((m.header.log_time, m.data.to_vec()));
                Ok(())
            })
            .unwrap();
        out
    }

    #[test]
    fn with_its_own_settings_a_run_reprocesses_into_its_own_perception_byte_for_byte() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("same.mcap");
        let report = reprocess(run(), &out, &ReprocessOptions::default(), ("test", None)).unwrap();
        assert!(report.frames > 150, "{report:?}");
        assert_eq!(report.frames_without_images, 0);
        assert!(report.topics_left_out.is_empty(), "{report:?}");
        assert!(report.input_complete);
        for topic in [
            topics::GAZE_FEATURES.name,
            topics::VO_POSE.name,
            topics::VO_STATUS.name,
            topics::VO_PATH.name,
            topics::GROUND_TRUTH_PATH.name,
            topics::CAM0_FEATURES.name,
            topics::CAM1_FEATURES.name,
            topics::CAM0_INFO.name,
            topics::EVENTS.name,
            topics::IMU.name,
            topics::GAZE_STATE.name,
            topics::CAM1_IMAGE.name,
        ] {
            let (before, after) = (payloads(run(), topic), payloads(&out, topic));
            assert!(!before.is_empty(), "{topic}");
            assert_eq!(before.len(), after.len(), "{topic}");
            let first = before.iter().zip(&after).position(|(a, b)| a != b);
            assert!(
                first.is_none(),
                "{topic}: message {first:?} differs: {:?} against {:?}",
                first.map(
                    |i| String::from_utf8_lossy(&before[i].1[..before[i].1.len().min(300)])
                        .to_string()
                ),
                first.map(
                    |i| String::from_utf8_lossy(&after[i].1[..after[i].1.len().min(300)])
                        .to_string()
                ),
            );
        }
        // Some tracks have a truth error: the poses were the run's.
        let features = Recording::open(&out)
            .unwrap()
            .read_topic(topics::GAZE_FEATURES, 0..u64::MAX)
            .unwrap();
        assert!(
            features
                .iter()
                .flat_map(|f| &f.message.features)
                .any(|f| f.track_error_px.is_some())
        );
        let recording = Recording::open(&out).unwrap();
        let note = &recording.metadata()[REPROCESS_METADATA];
        assert_eq!(note["settings"], "");
        assert!(recording.complete());
    }

    #[test]
    fn a_changed_setting_changes_the_tracks_and_is_recorded_in_the_configuration() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("coarse.mcap");
        let options = ReprocessOptions {
            sets: vec![("tracker.grid_cols".to_string(), toml::Value::Integer(2))],
            experiment: None,
        };
        let report = reprocess(run(), &out, &options, ("test", None)).unwrap();
        assert_eq!(report.settings, ["tracker.grid_cols = 2"]);
        assert_ne!(
            payloads(run(), topics::GAZE_FEATURES.name),
            payloads(&out, topics::GAZE_FEATURES.name)
        );
        // What the rig did is the run's.
        assert_eq!(
            payloads(run(), topics::GAZE_STATE.name),
            payloads(&out, topics::GAZE_STATE.name)
        );
        let recording = Recording::open(&out).unwrap();
        let config: serde_json::Value =
            serde_json::from_str(&recording.metadata()[CONFIG_METADATA]["experiment"]).unwrap();
        assert_eq!(config["image_front_end"]["grid_cols"], 2);
        assert_eq!(
            recording.metadata()[REPROCESS_METADATA]["settings"],
            "tracker.grid_cols = 2"
        );
        let analysis = crate::analysis::analyze_recording(
            &out,
            &crate::analysis::metrics::AnalyzeOptions::default(),
            &mut |_| {},
        )
        .unwrap();
        let ape = &analysis.summary.trajectory.ape;
        assert!(ape.rmse.is_finite() && ape.rmse > 0.0, "{ape:?}");
    }

    #[test]
    fn a_setting_out_of_range_or_not_of_perception_is_refused_by_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("no.mcap");
        let refuse = |key: &str, value: toml::Value| {
            let options = ReprocessOptions {
                sets: vec![(key.to_string(), value)],
                experiment: None,
            };
            let e = reprocess(run(), &out, &options, ("test", None)).unwrap_err();
            assert!(e.is_bad_input(), "{e}");
            assert!(!out.exists(), "{e}");
            e.to_string()
        };
        let e = refuse("tracker.window_px", toml::Value::Integer(0));
        assert!(e.contains("tracker.window_px") && e.contains('0'), "{e}");
        let e = refuse("rail.cruise_speed_m_s", toml::Value::Float(0.05));
        assert!(
            e.contains("--set rail.cruise_speed_m_s: reprocessing changes perception only"),
            "{e}"
        );
        let e = refuse("tracker.window_px", toml::Value::from("wide"));
        assert!(
            e.ends_with("with --set tracker.window_px=\"wide\": invalid type: string \"wide\", expected usize"),
            "{e}"
        );
    }

    #[test]
    fn a_recording_its_attached_files_do_not_rebuild_is_refused_naming_the_key() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("edited.mcap");
        // What no file said: the configuration was changed after it was read.
        let mut exp = experiment(|e| e.tracker.initial_depth_m = 7.5);
        exp.motion = experiment(|_| {}).motion;
        record_run(&exp, &run);
        let out = dir.path().join("out.mcap");
        let e = reprocess(&run, &out, &ReprocessOptions::default(), ("test", None)).unwrap_err();
        assert!(e.is_bad_input());
        let text = e.to_string();
        assert!(
            text.contains("tracker.initial_depth_m was 7.5, is 5"),
            "{text}"
        );
        assert!(!out.exists());
    }

    #[test]
    fn a_recording_without_images_is_refused_saying_so() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("blind.mcap");
        let info = Provenance::default();
        let mut exp = experiment(|_| {});
        exp.front_end = FrontEndKind::Model;
        let spec = RecordingSpec {
            path: &path,
            options: RecorderOptions::default(),
            images: false,
            info: &info,
            realtime: false,
        };
        record(&exp, || Ok(None), || simulated_rig(&exp), spec, &mut Quiet).unwrap();
        let e = reprocess(
            &path,
            &dir.path().join("out.mcap"),
            &ReprocessOptions::default(),
            ("test", None),
        )
        .unwrap_err();
        assert!(e.is_bad_input());
        assert!(
            e.to_string()
                .contains("no stereo images to reprocess (/cam0/image_raw has no messages"),
            "{e}"
        );
    }

    #[test]
    fn the_first_difference_of_two_configurations_is_named_by_its_path() {
        let a = serde_json::json!({"a": {"b": [1, 2, {"c": true}]}, "d": 1});
        let b = serde_json::json!({"a": {"b": [1, 2, {"c": false}]}, "d": 1});
        assert_eq!(
            first_difference(&a, &b, String::new()),
            Some(("a.b[2].c".to_string(), "true".into(), "false".into()))
        );
        let c = serde_json::json!({"a": {"b": [1, 2, {"c": true}]}});
        assert_eq!(
            first_difference(&a, &c, String::new()),
            Some(("d".to_string(), "1".into(), "(absent)".into()))
        );
        assert_eq!(first_difference(&a, &a, String::new()), None);
    }
}
