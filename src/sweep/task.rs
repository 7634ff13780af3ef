//! One task of a sweep: its cell's experiment with its seed and side, run on the simulated
//! rig into its recording (or, in a sweep over recordings, its input reprocessed with its
//! cell's settings, as `gaze reprocess` does), analysed as `gaze analyze` analyses one, and
//! its result written beside the recording. The local pool and a Slurm array task both run this (`gaze sweep
//! run-task DIR --index I`), so a result is the same however it was run.
//!
//! Order of the files (module doc of [`super`]): the recording is written as
//! `NAME.mcap.partial` and renamed to `NAME.mcap` when it is whole; then the result
//! `NAME.json` is written by rename. A run that fails (an experiment error, an analysis that
//! refuses the recording, a panic) still gets a result, with `status = "failed"` and the
//! error; only a task that is killed leaves none.

use std::path::{Path, PathBuf};

use super::{SweepError, SweepPlan, Task, io, write_file};
use crate::analysis::metrics::{AnalyzeOptions, RunSummary};
use crate::experiment::RailExperiment;
use crate::plan::partial;
use crate::record::header::Provenance;
use crate::record::{Overflow, RecorderOptions, WriterThread};
use crate::text::error_text;

/// Why a task's run failed: its text is the result's `error` (one line, causes included).
#[derive(Debug, thiserror::Error)]
pub(crate) enum TaskError {
    #[error("panicked: {0}")]
    Panicked(String),
    #[error("{}: cannot {action}: {source}", path.display())]
    File {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    #[error("cannot build the simulated rig: {0}")]
    Rig(String),
    #[error("cannot start the recording: {0}")]
    Start(String),
    /// The run or its recording failed once started.
    #[error("{0}")]
    Run(String),
    #[error("analysis: {0}")]
    Analysis(String),
    #[error("cannot keep the summary: {0}")]
    Summary(String),
}

/// How a task ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Ok,
    Failed,
}

impl Status {
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Failed => "failed",
        }
    }
}

/// A task's result file.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskResult {
    pub index: usize,
    pub cell: usize,
    pub seed: u64,
    #[serde(alias = "gaze")]
    pub side: crate::plan::Side,
    pub config_hash: String,
    pub status: Status,
    pub error: Option<String>,
    /// Wall time of the run (simulation and recording), s; the analysis is not counted.
    pub wall_time_s: f64,
    /// The recording, relative to the sweep directory.
    pub recording: PathBuf,
    pub tool_version: String,
    pub git_revision: Option<String>,
    /// A rail run's analysis (`gaze analyze --json`'s summary); `None` for a failed run.
    pub summary: Option<RunSummary>,
    /// A study run's summary (`gaze run STUDY --json`'s), as JSON: a study's summary holds
    /// values that may not be finite, which JSON writes as `null`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub study: Option<serde_json::Value>,
}

impl TaskResult {
    /// A failed result for `task`, e.g. when the process running it died.
    pub fn failed(task: &Task, error: String, wall_time_s: f64, info: &Provenance) -> TaskResult {
        TaskResult {
            index: task.index,
            cell: task.cell,
            seed: task.seed,
            side: task.side,
            config_hash: task.config_hash.clone(),
            status: Status::Failed,
            error: Some(error),
            wall_time_s,
            recording: task.output.clone(),
            tool_version: info.tool_version.clone(),
            git_revision: info.git_revision.clone(),
            summary: None,
            study: None,
        }
    }
}

/// The task's result as its file holds it, if it has one that reads.
pub fn read_result(dir: &Path, task: &Task) -> Option<TaskResult> {
    let text = std::fs::read_to_string(dir.join(task.result_path())).ok()?;
    serde_json::from_str::<TaskResult>(&text)
        .ok()
        .filter(|r| r.index == task.index)
}

/// Writes a task's result file (atomically).
pub fn write_result(dir: &Path, task: &Task, result: &TaskResult) -> Result<(), SweepError> {
    let path = dir.join(task.result_path());
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let text = serde_json::to_string_pretty(result).expect("a result serialises") + "\n";
    write_file(&path, text.as_bytes())
}

/// The text of a panic's payload.
fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".to_string())
}

/// Runs task `index` of the sweep in `dir` and writes its result (module doc); `elapsed`
/// gives the wall time since the task started, s. An error is returned (and no result
/// written) only when the task cannot be started at all: no such task, or a configuration
/// that is not the one planned.
pub fn run_task(
    dir: &Path,
    plan: &SweepPlan,
    index: usize,
    info: &Provenance,
    elapsed: &dyn Fn() -> f64,
) -> Result<TaskResult, SweepError> {
    let task = plan.tasks.get(index).ok_or(SweepError::NoSuchTask {
        dir: dir.to_path_buf(),
        index,
        count: plan.tasks.len(),
    })?;
    let recording = dir.join(&task.output);
    let planned = |now: String| {
        if now == task.config_hash {
            Ok(())
        } else {
            Err(SweepError::Changed {
                dir: dir.to_path_buf(),
                index,
                planned: task.config_hash.clone(),
                now,
            })
        }
    };
    let text = &plan.cell_texts[task.cell];
    let (outcome, wall_time_s) = match plan.info.kind {
        super::Kind::Rail => {
            let experiment = super::experiment_file(dir, &plan.info)?;
            let exp = super::task_experiment(experiment, text, task.seed, task.gaze_on())?;
            planned(super::config_hash(
                &exp,
                plan.info.images,
                &plan.info.tool_version,
            ))?;
            let outcome = catch(|| record(&exp, plan.info.images, &recording, info));
            let wall_time_s = elapsed();
            (
                outcome.and_then(|()| analyse(&recording, task)),
                wall_time_s,
            )
        }
        super::Kind::Reprocess => {
            let input = task.input.as_deref().ok_or_else(|| SweepError::NotASweep {
                dir: dir.to_path_buf(),
                reason: format!("task {index} of a sweep over recordings names no recording"),
            })?;
            let cell_file = dir.join(&plan.info.cells[task.cell].experiment);
            let options = super::reprocess_options(&plan.info, &cell_file, text)?;
            let exp = crate::reprocess::resolve(input, &options)?;
            planned(super::reprocess_config_hash(
                &super::file_sha256(input)?,
                &exp,
                &plan.info.tool_version,
            ))?;
            let outcome = catch(|| reprocessed(input, &options, &recording, info));
            let wall_time_s = elapsed();
            (
                outcome.and_then(|()| analyse(&recording, task)),
                wall_time_s,
            )
        }
        super::Kind::Study => {
            let experiment = super::experiment_file(dir, &plan.info)?;
            let study = super::task_study(experiment, text, task.seed, task.gaze_on())?;
            let speed = task.base_speed_m_s;
            planned(super::study_config_hash(
                &study,
                speed,
                &plan.info.tool_version,
            ))?;
            let outcome = catch(|| record_study(&study, speed, &recording, info));
            (outcome.map(Outcome::Study), elapsed())
        }
    };
    let failed = |error| TaskResult::failed(task, error, wall_time_s, info);
    let result = match outcome {
        Ok(Outcome::Rail(summary)) => TaskResult {
            status: Status::Ok,
            error: None,
            summary: Some(*summary),
            ..failed(String::new())
        },
        Ok(Outcome::Study(summary)) => TaskResult {
            status: Status::Ok,
            error: None,
            study: Some(summary),
            ..failed(String::new())
        },
        Err(error) => failed(error.to_string()),
    };
    write_result(dir, task, &result)?;
    Ok(result)
}

/// What a run that finished gives.
enum Outcome {
    Rail(Box<RunSummary>),
    Study(serde_json::Value),
}

/// A rail task's recording analysed as `gaze analyze` analyses it, its summary named as
/// the task's.
fn analyse(recording: &Path, task: &Task) -> Result<Outcome, TaskError> {
    let mut quiet = |_: &str| {};
    crate::analysis::analyze_recording(recording, &AnalyzeOptions::default(), &mut quiet)
        .map(|a| Outcome::Rail(Box::new(named(a.summary, task))))
        .map_err(|e| TaskError::Analysis(error_text(&e)))
}

/// A rail summary named relative to the sweep directory, wherever that is (a result is the
/// same however and wherever it was run).
fn named(summary: RunSummary, task: &Task) -> RunSummary {
    RunSummary {
        run: crate::analysis::series::RunInfo {
            path: task.output.display().to_string(),
            ..summary.run
        },
        ..summary
    }
}

/// `run()`, with a panic turned into an error (a result of its own, not the end of the
/// process).
fn catch<T>(run: impl FnOnce() -> Result<T, TaskError>) -> Result<T, TaskError> {
    std::panic::catch_unwind(std::panic::AssertUnwindSafe(run))
        .unwrap_or_else(|payload| Err(TaskError::Panicked(panic_text(payload.as_ref()))))
}

fn file_error<'a>(
    path: &'a Path,
    action: &'static str,
) -> impl Fn(std::io::Error) -> TaskError + 'a {
    move |source| TaskError::File {
        path: path.to_path_buf(),
        action,
        source,
    }
}

/// The recording's `.partial` name, its directory made and what an earlier (killed or
/// failed) attempt left removed.
fn prepare(path: &Path) -> Result<PathBuf, TaskError> {
    let partial = partial(path);
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(file_error(parent, "create"))?;
    }
    for stale in [&partial, &path.to_path_buf()] {
        match std::fs::remove_file(stale) {
            Ok(()) => {}
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(file_error(stale, "remove")(e)),
        }
    }
    Ok(partial)
}

fn rename(partial: &Path, path: &Path) -> Result<(), TaskError> {
    std::fs::rename(partial, path).map_err(file_error(partial, "rename"))
}

/// A study run into `path` (through its `.partial` name), as `gaze run STUDY` records one
/// speed; its summary as JSON.
fn record_study(
    study: &crate::study::Study,
    speed_m_s: Option<f64>,
    path: &Path,
    info: &Provenance,
) -> Result<serde_json::Value, TaskError> {
    let partial = prepare(path)?;
    let options = RecorderOptions {
        overflow: Overflow::Wait,
        writer: SWEEP_WRITER,
        ..RecorderOptions::default()
    };
    let recorder =
        crate::study::recording::StudyRecorder::create(&partial, options, study, speed_m_s, info)
            .map_err(|e| TaskError::Start(error_text(&e)))?;
    let scene = study.scene.generate(study.seed);
    let (summary, _) = recorder
        .record(study, &scene, speed_m_s, &mut |_| {})
        .map_err(|e| TaskError::Run(error_text(&e)))?;
    rename(&partial, path)?;
    serde_json::to_value(&summary).map_err(|e| TaskError::Summary(e.to_string()))
}

/// A sweep's task is one process on one core (a Slurm task gets one CPU): its recorder
/// writes inline, on the loop's thread. With a writer thread of its own a run used about
/// 1.27 cores (compression is about a fifth of its CPU), so that two workers on two cores
/// could not reach twice one worker's throughput, and each hand-off cost context switches.
const SWEEP_WRITER: WriterThread = WriterThread::Inline;

/// `input` reprocessed (`gaze reprocess`) into `path`, through its `.partial` name.
fn reprocessed(
    input: &Path,
    options: &crate::reprocess::ReprocessOptions,
    path: &Path,
    info: &Provenance,
) -> Result<(), TaskError> {
    let partial = prepare(path)?;
    let tool = (info.tool_version.as_str(), info.git_revision.as_deref());
    crate::reprocess::reprocess(input, &partial, options, tool)
        .map_err(|e| TaskError::Run(error_text(&e)))?;
    rename(&partial, path)
}

/// The run into `path` (through its `.partial` name), through the rail session `gaze run`
/// records with (`experiment::session`); an error as text for the result.
fn record(
    exp: &RailExperiment,
    images: bool,
    path: &Path,
    info: &Provenance,
) -> Result<(), TaskError> {
    use crate::experiment::session::{self, Quiet, RecordingSpec};
    let partial = prepare(path)?;
    // A sweep keeps no real time: the recording waits for the disk, and its file is the
    // same for the same seed.
    let spec = RecordingSpec {
        path: &partial,
        options: RecorderOptions {
            overflow: Overflow::Wait,
            image_budget_bytes: exp.recording.image_budget_bytes,
            writer: SWEEP_WRITER,
            ..RecorderOptions::default()
        },
        images,
        info,
        realtime: false,
    };
    let rig = || session::simulated_rig(exp);
    session::record(exp, || Ok(None), rig, spec, &mut Quiet).map_err(|e| match e {
        session::SessionError::Setup(e) => TaskError::Rig(error_text(&e)),
        session::SessionError::Create(e) => TaskError::Start(error_text(&e)),
        other => TaskError::Run(error_text(&other)),
    })?;
    rename(&partial, path)
}
