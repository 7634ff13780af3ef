//! Analysis: recordings in, the research question's numbers out.
//!
//! - [`ground_truth`]: the base position from the belt servo (report §5.2).
//! - [`trajectory`]: TUM and EuRoC trajectories and the metrics the Python tool `evo`
//!   computes — association, Umeyama alignment, APE, RPE — with its semantics, so that
//!   numbers from `gaze` and from `evo` can be compared directly.
//! - [`series`] reads a rail run's time series (never its images); [`metrics`] turns them
//!   into the VO base trajectory (forward kinematics at the measured joint angles), its
//!   error against the ground truth, and the perception metrics.
//! - [`table`] writes the per-frame series as Parquet and CSV (polars); [`plot`] draws
//!   figures (plotters); [`report`] assembles `summary.json`, `report.md` and the plots of
//!   one run; [`compare`] sets of baseline and active runs against each other, with
//!   bootstrap confidence intervals.
//!
//! Nothing here reads the wall clock or the environment; outputs go only where asked.

pub mod compare;
pub mod ground_truth;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod series;
pub mod table;
pub mod trajectory;

use std::path::PathBuf;

use crate::record::RecordError;

#[derive(Debug, thiserror::Error)]
pub enum AnalysisError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    GroundTruth(#[from] ground_truth::GroundTruthError),
    #[error(transparent)]
    Recorded(#[from] crate::recorded::RecordedError),
    #[error("{path}: no {topic} messages ({hint})")]
    MissingTopic {
        path: String,
        topic: &'static str,
        hint: &'static str,
    },
    #[error("{path}: {topic} at {stamp_ns} ns: {reason}")]
    BadMessage {
        path: String,
        topic: &'static str,
        stamp_ns: u64,
        reason: String,
    },
    #[error("{path}: metadata {key}: {reason}")]
    Metadata {
        path: String,
        key: &'static str,
        reason: String,
    },
    #[error("{path}: cannot compute {what}: {source}")]
    Trajectory {
        path: String,
        what: &'static str,
        #[source]
        source: trajectory::TrajectoryError,
    },
    #[error("{path}: cannot write: {source}")]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot write the table: {reason}")]
    Table { path: PathBuf, reason: String },
    #[error(transparent)]
    Plot(#[from] plot::PlotError),
    #[error("{path}: {reason}")]
    Input { path: PathBuf, reason: String },
    #[error("{path}: already exists; a report is not overwritten without --force")]
    Exists { path: PathBuf },
}

impl AnalysisError {
    /// Whether the error is the input's fault (exit code 2): a recording or directory that
    /// is not what the analysis needs, as opposed to a failure to write the outputs.
    pub fn is_bad_input(&self) -> bool {
        match self {
            AnalysisError::Record(e) => e.is_bad_input(),
            AnalysisError::GroundTruth(ground_truth::GroundTruthError::Record(e)) => {
                e.is_bad_input()
            }
            AnalysisError::GroundTruth(_)
            | AnalysisError::Recorded(_)
            | AnalysisError::MissingTopic { .. }
            | AnalysisError::BadMessage { .. }
            | AnalysisError::Metadata { .. }
            | AnalysisError::Trajectory { .. }
            | AnalysisError::Input { .. }
            | AnalysisError::Exists { .. } => true,
            AnalysisError::Write { .. } | AnalysisError::Table { .. } | AnalysisError::Plot(_) => {
                false
            }
        }
    }
}

/// Opens and analyses one rail recording. The recording reader's warning (a file read by
/// a linear scan, without its index) goes to `warn` as soon as the file is open.
pub fn analyze_recording(
    path: &std::path::Path,
    options: &metrics::AnalyzeOptions,
    warn: &mut dyn FnMut(&str),
) -> Result<metrics::RunAnalysis, AnalysisError> {
    let mut recording = crate::record::Recording::open(path)?;
    if let Some(warning) = recording.warning() {
        warn(warning);
    }
    let series = series::RunSeries::read(&mut recording)?;
    metrics::analyze(&series, options)
}
