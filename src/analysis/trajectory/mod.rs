//! Trajectories and trajectory metrics computed the way the Python tool `evo` (1.38.1)
//! computes them, so that our numbers and `evo_ape` / `evo_rpe` numbers agree: TUM and
//! EuRoC readers, a TUM writer, nearest-time association, Umeyama SE(3)/Sim(3) alignment
//! (plus a position-and-yaw alignment evo does not have), APE and RPE on the translation
//! part with evo's statistics, and the final drift.
//!
//! Invariants: a [`Trajectory`] has as many stamps as poses; poses are `world_from_body`
//! (TUM and EuRoC ground truth both store the body's position and orientation in the world
//! frame). Units: stamps in seconds (`stamps_s`), positions and errors in metres, drift
//! percentages of the reference path length. Each function that mirrors evo names the evo
//! file and function it follows (paths relative to the `evo` package).
//!
//! Layout: this file holds the [`Trajectory`] and its error type; `formats` reads and
//! writes TUM and EuRoC files, `associate` pairs the poses of two trajectories, `align`
//! fits the similarity, `metrics` computes APE, RPE, statistics and drift. Everything is
//! re-exported here, so callers name `analysis::trajectory::X` only.

mod align;
mod associate;
mod formats;
mod metrics;

#[cfg(test)]
mod fixtures;

pub use align::{Alignment, Sim3, align, pos_yaw_alignment, umeyama};
pub use associate::{
    Association, MAX_INTERPOLATION_GAP, associate, associate_indices, associate_with,
    matching_time_indices,
};
pub use formats::{
    RepeatedStamps, TrajectoryFile, format_tum, parse_euroc_csv, parse_tum, read_euroc_csv,
    read_tum, write_tum,
};
pub use metrics::{
    FinalDrift, RpeDelta, RpeOptions, Statistics, ape_translation, final_drift, rpe_pairs,
    rpe_translation,
};

use std::path::PathBuf;

use nalgebra::{Isometry3, Vector3};

/// A trajectory error: which file, which line, what text, and why; or which metric could
/// not be computed and why.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{file}: cannot read")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: cannot write")]
    Write {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}: {reason}: `{text}`")]
    Parse {
        file: PathBuf,
        line: usize,
        text: String,
        reason: String,
    },
    #[error(
        "{file}:{line}: stamp {stamp} looks like nanoseconds, not seconds (median spacing \
         {median_spacing}); divide the stamps by 1e9, or read EuRoC ground truth with the \
         EuRoC reader"
    )]
    NanosecondStamps {
        file: PathBuf,
        line: usize,
        stamp: f64,
        median_spacing: f64,
    },
    #[error("{file}: no poses")]
    Empty { file: PathBuf },
    #[error("{stamps} stamps but {poses} poses")]
    LengthMismatch { stamps: usize, poses: usize },
    #[error("trajectories have {reference} and {estimate} poses; associate them first")]
    Unassociated { reference: usize, estimate: usize },
    #[error(
        "found no matching timestamps with max. time diff {max_diff_s} s and time offset \
         {offset_s} s"
    )]
    NoMatches { max_diff_s: f64, offset_s: f64 },
    #[error("alignment needs at least {needed} poses, got {got}")]
    TooFewPoses { needed: usize, got: usize },
    #[error("degenerate covariance rank, {alignment:?} alignment is not possible")]
    Degenerate { alignment: Alignment },
    #[error("rpe delta {delta} {unit} is invalid: {reason}")]
    InvalidDelta {
        delta: f64,
        unit: &'static str,
        reason: &'static str,
    },
    #[error("rpe delta {delta} {unit} produced an empty list of pose pairs")]
    NoPairs { delta: f64, unit: &'static str },
    #[error("no errors to summarise")]
    NoErrors,
}

/// Stamped `world_from_body` poses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub stamps_s: Vec<f64>,
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    pub fn new(
        stamps_s: Vec<f64>,
        poses: Vec<Isometry3<f64>>,
    ) -> Result<Trajectory, TrajectoryError> {
        if stamps_s.len() != poses.len() {
            return Err(TrajectoryError::LengthMismatch {
                stamps: stamps_s.len(),
                poses: poses.len(),
            });
        }
        Ok(Trajectory { stamps_s, poses })
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Body positions in the world frame (m).
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.translation.vector).collect()
    }

    /// Arc length of the position sequence (m), as evo's `core/geometry.py: arc_len`.
    pub(crate) fn path_length_m(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .fold(0.0, |a, d| a + d) // not sum(): an empty f64 sum is −0.0
    }

    /// The poses at `ids`, in that order (evo's `PosePath3D.reduce_to_ids`).
    pub fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps_s: ids.iter().map(|&i| self.stamps_s[i]).collect(),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }
}

/// Associated trajectories pair poses by index: every two-trajectory metric and the
/// alignment need equal lengths.
fn check_same_length(reference: &Trajectory, estimate: &Trajectory) -> Result<(), TrajectoryError> {
    if reference.len() != estimate.len() {
        return Err(TrajectoryError::Unassociated {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    Ok(())
}
