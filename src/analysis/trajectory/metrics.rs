//! Trajectory error metrics with evo's semantics (`core/metrics.py`, `core/filters.py`):
//! APE and RPE on the translation part, evo's summary statistics, RPE pose pairs by frames
//! or by travelled distance, and the final drift.
//!
//! Invariants: both trajectories must already be associated (same length, paired by
//! index), else the metric is an error; RPE pairs are chosen on the estimate unless asked
//! otherwise; an empty error list is an error, not a NaN statistic. Units: errors in metres,
//! drift as a percentage of the reference path length.

use nalgebra::Vector3;

use super::{Trajectory, TrajectoryError, check_same_length};

/// Summary statistics with evo's definitions (`core/metrics.py: PE.get_statistic`): rmse
/// = √(mean e²), sse = Σ e², `std` is the population deviation (`np.std`, ddof = 0), median
/// averages the two middle values of an even count (`np.median`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Statistics {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

impl Statistics {
    pub fn from_errors(errors: &[f64]) -> Result<Statistics, TrajectoryError> {
        if errors.is_empty() {
            return Err(TrajectoryError::NoErrors);
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let variance = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n;
        Ok(Statistics {
            rmse: (sse / n).sqrt(),
            mean,
            median: median(&mut errors.to_vec()),
            std: variance.sqrt(),
            min: errors.iter().copied().fold(f64::INFINITY, f64::min),
            max: errors.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            sse,
        })
    }
}

pub(super) fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len() % 2 == 1 {
        values[mid]
    } else {
        (values[mid - 1] + values[mid]) / 2.0
    }
}

/// Absolute position errors |p_est − p_ref| (m) of associated, aligned trajectories, as
/// evo's `core/metrics.py: APE.process_data` with `PoseRelation.translation_part` (evo_ape's
/// default `--pose_relation trans_part`).
pub fn ape_translation(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<Vec<f64>, TrajectoryError> {
    check_same_length(reference, estimate)?;
    Ok(reference
        .poses
        .iter()
        .zip(&estimate.poses)
        .map(|(r, e)| (e.translation.vector - r.translation.vector).norm())
        .collect())
}

/// The spacing of RPE pose pairs (evo_rpe `--delta` with `--delta_unit`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RpeDelta {
    /// `--delta_unit f`: pairs `delta` poses apart (evo's default: 1 frame).
    Frames(usize),
    /// `--delta_unit m`: pairs `delta_m` of travelled path apart; `rel_tol` (`--delta_tol`,
    /// default 0.1) is the relative tolerance used in all-pairs mode only.
    Metres { delta_m: f64, rel_tol: f64 },
}

/// RPE options with evo_rpe's defaults: `--delta 1 --delta_unit f`, consecutive pairs, pairs
/// chosen on the estimate (no `--pairs_from_reference`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpeOptions {
    pub delta: RpeDelta,
    pub all_pairs: bool,
    pub pairs_from_reference: bool,
}

impl Default for RpeOptions {
    fn default() -> RpeOptions {
        RpeOptions {
            delta: RpeDelta::Frames(1),
            all_pairs: false,
            pairs_from_reference: false,
        }
    }
}

/// Index pairs as evo's `core/metrics.py: id_pairs_from_delta` with
/// `core/filters.py: filter_pairs_by_index` / `filter_pairs_by_path`.
/// Frames, consecutive: ids 0, δ, 2δ, … paired neighbour to neighbour; all pairs: (i, i+δ)
/// for every i. Metres, consecutive: walk the path, start a new id whenever the distance
/// accumulated since the last id reaches δ (no tolerance); all pairs: for each i the later
/// pose whose accumulated distance from i is nearest δ, kept if within δ·rel_tol.
pub fn rpe_pairs(
    positions: &[Vector3<f64>],
    delta: RpeDelta,
    all_pairs: bool,
) -> Result<Vec<(usize, usize)>, TrajectoryError> {
    let n = positions.len();
    let (delta_value, unit) = match delta {
        RpeDelta::Frames(d) => (d as f64, "frames"),
        RpeDelta::Metres { delta_m, .. } => (delta_m, "m"),
    };
    let pairs: Vec<(usize, usize)> = match delta {
        // np.arange with a zero step raises in evo; say so instead.
        RpeDelta::Frames(0) => {
            return Err(TrajectoryError::InvalidDelta {
                delta: 0.0,
                unit,
                reason: "must be at least one frame",
            });
        }
        RpeDelta::Frames(d) if all_pairs => {
            (0..n).filter(|i| i + d < n).map(|i| (i, i + d)).collect()
        }
        RpeDelta::Frames(d) => {
            let ids: Vec<usize> = (0..n).step_by(d).collect();
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
        RpeDelta::Metres { delta_m, .. } if !delta_m.is_finite() || delta_m < 0.0 => {
            return Err(TrajectoryError::InvalidDelta {
                delta: delta_m,
                unit,
                reason: "must be a finite, non-negative distance",
            });
        }
        RpeDelta::Metres { delta_m, rel_tol } if all_pairs => {
            let tol = delta_m * rel_tol;
            let mut accumulated = vec![0.0; n];
            for i in 1..n {
                accumulated[i] = accumulated[i - 1] + (positions[i] - positions[i - 1]).norm();
            }
            let mut pairs = Vec::new();
            for i in 0..n.saturating_sub(1) {
                // np.argmin: the first index of the smallest |distance − δ|.
                let mut best = i + 1;
                for j in i + 1..n {
                    let gap = (accumulated[j] - accumulated[i] - delta_m).abs();
                    if gap < (accumulated[best] - accumulated[i] - delta_m).abs() {
                        best = j;
                    }
                }
                if (accumulated[best] - accumulated[i] - delta_m).abs() <= tol {
                    pairs.push((i, best));
                }
            }
            pairs
        }
        RpeDelta::Metres { delta_m, .. } => {
            let mut ids = vec![0];
            let mut current_path_m = 0.0;
            for i in 1..n {
                current_path_m += (positions[i] - positions[i - 1]).norm();
                if current_path_m >= delta_m {
                    ids.push(i);
                    current_path_m = 0.0;
                }
            }
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
    };
    if pairs.is_empty() {
        return Err(TrajectoryError::NoPairs {
            delta: delta_value,
            unit,
        });
    }
    Ok(pairs)
}

/// Relative translation errors (m), as evo's `core/metrics.py: RPE.process_data` with
/// `PoseRelation.translation_part`: for each pair (i, j), E = (Qᵢ⁻¹Qⱼ)⁻¹ (Pᵢ⁻¹Pⱼ) with Q the
/// reference and P the estimate (`RPE.rpe_base`), and the error is |translation(E)|.
pub fn rpe_translation(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: RpeOptions,
) -> Result<Vec<f64>, TrajectoryError> {
    check_same_length(reference, estimate)?;
    let chooser = if options.pairs_from_reference {
        reference
    } else {
        estimate
    };
    let pairs = rpe_pairs(&chooser.positions(), options.delta, options.all_pairs)?;
    Ok(pairs
        .iter()
        .map(|&(i, j)| {
            let ref_rel = reference.poses[i].inverse() * reference.poses[j];
            let est_rel = estimate.poses[i].inverse() * estimate.poses[j];
            (ref_rel.inverse() * est_rel).translation.vector.norm()
        })
        .collect())
}

/// End-point error of associated, aligned trajectories.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FinalDrift {
    /// |p_est − p_ref| at the last associated pose (m).
    pub end_error_m: f64,
    /// Arc length of the (associated) reference (m).
    pub reference_path_length_m: f64,
    /// `end_error_m` as a percentage of `reference_path_length_m`; `None` for a reference
    /// that does not move.
    pub percent_of_path: Option<f64>,
}

pub fn final_drift(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<FinalDrift, TrajectoryError> {
    check_same_length(reference, estimate)?;
    let (Some(r), Some(e)) = (reference.poses.last(), estimate.poses.last()) else {
        return Err(TrajectoryError::NoErrors);
    };
    let end_error_m = (e.translation.vector - r.translation.vector).norm();
    let reference_path_length_m = reference.path_length_m();
    let percent_of_path =
        (reference_path_length_m > 0.0).then(|| 100.0 * end_error_m / reference_path_length_m);
    Ok(FinalDrift {
        end_error_m,
        reference_path_length_m,
        percent_of_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    use crate::analysis::trajectory::fixtures::{pose, stamped, with_poses};

    #[test]
    fn statistics_match_hand_values() {
        let s = Statistics::from_errors(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!(s.sse, 30.0);
        assert_eq!(s.rmse, 7.5f64.sqrt());
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.median, 2.5);
        // Population deviation (np.std, ddof = 0): mean square deviation 5/4.
        assert_eq!(s.std, 1.25f64.sqrt());
        assert_eq!((s.min, s.max), (1.0, 4.0));
        assert_eq!(
            Statistics::from_errors(&[3.0, 1.0, 2.0]).unwrap().median,
            2.0
        );
        assert!(matches!(
            Statistics::from_errors(&[]),
            Err(TrajectoryError::NoErrors)
        ));
    }

    /// A reference moving 1 m per pose along x and an estimate moving 1.1 m, both turning.
    fn stretched_pair(n: usize) -> (Trajectory, Trajectory) {
        let make = |step_m: f64| {
            let mut body = Isometry3::identity();
            let mut poses = Vec::new();
            for _ in 0..n {
                poses.push(body);
                body *= pose([step_m, 0.0, 0.0], [0.0, 0.0, 0.2]);
            }
            Trajectory {
                stamps_s: (0..n).map(|i| i as f64).collect(),
                poses,
            }
        };
        (make(1.0), make(1.1))
    }

    #[test]
    fn rpe_in_frames_measures_per_step_drift_in_the_body_frame() {
        let (reference, estimate) = stretched_pair(10);
        let errors = rpe_translation(&reference, &estimate, RpeOptions::default()).unwrap();
        assert_eq!(errors.len(), 9);
        assert!(errors.iter().all(|e| (e - 0.1).abs() < 1e-12), "{errors:?}");
        // delta 3, consecutive: ids 0 3 6 9 → three pairs; all pairs: (i, i+3) for i < 7.
        let three = RpeOptions {
            delta: RpeDelta::Frames(3),
            ..RpeOptions::default()
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, three).unwrap().len(),
            3
        );
        let all = RpeOptions {
            all_pairs: true,
            ..three
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, all).unwrap().len(),
            7
        );
        // RPE ignores a global transform of the estimate.
        let moved = with_poses(&reference, |p| pose([5.0, 1.0, 2.0], [0.3, 0.2, 0.1]) * p);
        let errors = rpe_translation(&reference, &moved, RpeOptions::default()).unwrap();
        assert!(errors.iter().all(|e| *e < 1e-12));
        assert!(matches!(
            rpe_translation(
                &reference,
                &estimate,
                RpeOptions {
                    delta: RpeDelta::Frames(0),
                    ..RpeOptions::default()
                }
            ),
            Err(TrajectoryError::InvalidDelta { .. })
        ));
        assert!(matches!(
            rpe_translation(
                &reference,
                &estimate,
                RpeOptions {
                    delta: RpeDelta::Frames(10),
                    ..RpeOptions::default()
                }
            ),
            Err(TrajectoryError::NoPairs { .. })
        ));
    }

    #[test]
    fn rpe_pairs_in_metres_follow_evo_filters() {
        let positions: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(0.4 * i as f64, 0.0, 0.0))
            .collect();
        // Consecutive: a new id once 1 m has accumulated since the last one (0.4·3 at id 3),
        // then 0.8 m more is not enough.
        let delta = RpeDelta::Metres {
            delta_m: 1.0,
            rel_tol: 0.1,
        };
        assert_eq!(rpe_pairs(&positions, delta, false).unwrap(), vec![(0, 3)]);
        // All pairs: nearest to 1 m is 1.2 m (gap 0.2 > tol 0.1): nothing.
        assert!(matches!(
            rpe_pairs(&positions, delta, true),
            Err(TrajectoryError::NoPairs { .. })
        ));
        let loose = RpeDelta::Metres {
            delta_m: 1.0,
            rel_tol: 0.25,
        };
        // 0.8 m and 1.2 m ahead are equally far from 1 m but for rounding, which favours
        // 0.8 m (i+2), exactly as evo's cumulative sums and `np.argmin` do; the last pose
        // pairs with the one 0.8 m ahead too.
        let pairs = rpe_pairs(&positions, loose, true).unwrap();
        assert_eq!(pairs, vec![(0, 2), (1, 3), (2, 4), (3, 5)]);
    }

    #[test]
    fn rpe_pairs_come_from_the_estimate_unless_asked_otherwise() {
        // 2.1 m of path: every 2nd estimate pose (1.1 m steps), every 3rd reference pose.
        let (reference, estimate) = stretched_pair(10);
        let delta = RpeDelta::Metres {
            delta_m: 2.1,
            rel_tol: 0.1,
        };
        let options = RpeOptions {
            delta,
            ..RpeOptions::default()
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, options)
                .unwrap()
                .len(),
            4
        );
        let from_reference = RpeOptions {
            pairs_from_reference: true,
            ..options
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, from_reference)
                .unwrap()
                .len(),
            3
        );
    }

    #[test]
    fn final_drift_is_the_end_point_error_over_the_path_length() {
        let reference = stamped(&(0..11).map(|i| i as f64).collect::<Vec<_>>());
        let estimate = with_poses(&reference, |p| {
            pose([p.translation.x, 0.05 * p.translation.x, 0.0], [0.0; 3])
        });
        let drift = final_drift(&reference, &estimate).unwrap();
        assert_eq!(drift.reference_path_length_m, 10.0);
        assert!((drift.end_error_m - 0.5).abs() < 1e-12);
        assert!((drift.percent_of_path.unwrap() - 5.0).abs() < 1e-10);
        let still = stamped(&[0.0, 0.0]);
        assert_eq!(final_drift(&still, &still).unwrap().percent_of_path, None);
        assert!(matches!(
            final_drift(&reference, &still),
            Err(TrajectoryError::Unassociated {
                reference: 11,
                estimate: 2
            })
        ));
    }
}
