//! Association: which estimate pose goes with which reference pose. evo's nearest-time
//! matching (`core/sync.py`), including its choice of which trajectory to iterate, and an
//! interpolating association that evo does not have.
//!
//! Invariants: associated trajectories have equal lengths and pair index by index; poses
//! travel with their stamps; an association that keeps nothing is an error, never an empty
//! result. Units: stamps, differences and offsets in seconds.

use nalgebra::{Isometry3, Translation3};

use super::{Trajectory, TrajectoryError};

/// Indices of the best-matching stamps, as evo's `core/sync.py: matching_time_indices`: for
/// each stamp of `stamps_1`, the nearest of `stamps_2 + offset_2_s`, kept if the difference
/// is at most `max_diff_s`. Several stamps of `stamps_1` may match the same one of
/// `stamps_2`. Ties go to the earlier stamp of `stamps_2`. Unsorted `stamps_2` fall back to
/// a linear search (first minimum, like `np.argmin`).
pub fn matching_time_indices(
    stamps_1: &[f64],
    stamps_2: &[f64],
    max_diff_s: f64,
    offset_2_s: f64,
) -> (Vec<usize>, Vec<usize>) {
    let stamps_2: Vec<f64> = stamps_2.iter().map(|s| s + offset_2_s).collect();
    let mut ids_1 = Vec::new();
    let mut ids_2 = Vec::new();
    if stamps_2.is_empty() {
        return (ids_1, ids_2);
    }
    let sorted = stamps_2.windows(2).all(|w| w[1] - w[0] >= 0.0);
    if !sorted {
        for (i1, &s1) in stamps_1.iter().enumerate() {
            let mut best = 0;
            for (i2, &s2) in stamps_2.iter().enumerate() {
                if (s2 - s1).abs() < (stamps_2[best] - s1).abs() {
                    best = i2;
                }
            }
            if (stamps_2[best] - s1).abs() <= max_diff_s {
                ids_1.push(i1);
                ids_2.push(best);
            }
        }
        return (ids_1, ids_2);
    }
    let last = stamps_2.len() - 1;
    for (i1, &s1) in stamps_1.iter().enumerate() {
        if s1 < stamps_2[0] - max_diff_s || s1 > stamps_2[last] + max_diff_s {
            continue;
        }
        // np.searchsorted(side="right"): the first index whose stamp exceeds s1, clamped.
        let i2 = stamps_2.partition_point(|&s2| s2 <= s1).min(last);
        let diff_ub = stamps_2[i2] - s1;
        let diff_lb = if i2 > 0 {
            s1 - stamps_2[i2 - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff_s && diff_ub < diff_lb {
            i2
        } else if diff_lb <= max_diff_s && diff_lb <= diff_ub {
            i2 - 1
        } else {
            continue;
        };
        ids_1.push(i1);
        ids_2.push(best);
    }
    (ids_1, ids_2)
}

/// Synchronised copies `(reference, estimate)`, as evo's `core/sync.py:
/// associate_trajectories(traj_ref, traj_est, max_diff, offset_2)` with the default
/// `nearest_time` method (evo_ape / evo_rpe: `--t_max_diff 0.01 --t_offset 0.0`).
/// evo iterates over the trajectory with FEWER poses, the estimate when both have as many,
/// and looks up its nearest stamp in the other; `offset_s` is added to the estimate's stamps
/// (subtracted from the reference's when the reference is the one searched).
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff_s: f64,
    offset_s: f64,
) -> Result<(Trajectory, Trajectory), TrajectoryError> {
    let (ids_reference, ids_estimate) =
        associate_indices(reference, estimate, max_diff_s, offset_s)?;
    Ok((
        reference.select(&ids_reference),
        estimate.select(&ids_estimate),
    ))
}

/// The indices [`associate`] keeps: `(reference ids, estimate ids)`, pairwise.
pub fn associate_indices(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff_s: f64,
    offset_s: f64,
) -> Result<(Vec<usize>, Vec<usize>), TrajectoryError> {
    let estimate_longer = estimate.len() > reference.len();
    let (short, long, offset) = if estimate_longer {
        (reference, estimate, offset_s)
    } else {
        (estimate, reference, -offset_s)
    };
    let (ids_short, ids_long) =
        matching_time_indices(&short.stamps_s, &long.stamps_s, max_diff_s, offset);
    if ids_short.is_empty() {
        return Err(TrajectoryError::NoMatches {
            max_diff_s,
            offset_s,
        });
    }
    Ok(if estimate_longer {
        (ids_short, ids_long)
    } else {
        (ids_long, ids_short)
    })
}

/// How estimate poses find their reference partner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Association {
    /// evo's nearest-time association within `max_diff_s` ([`associate`]).
    Nearest { max_diff_s: f64 },
    /// The reference interpolated at each estimate stamp (linear in position, slerp in
    /// rotation) between the two reference poses around it; estimate poses outside the
    /// reference's span, or in a gap longer than [`MAX_INTERPOLATION_GAP`] reference
    /// spacings, are left out.
    Interpolate,
}

/// The longest reference gap interpolated across, in median reference spacings.
pub const MAX_INTERPOLATION_GAP: f64 = 10.0;

/// The reference at (or interpolated to) the kept estimate poses, and their indices in the
/// estimate. `offset_s` is added to the estimate's stamps.
pub fn associate_with(
    reference: &Trajectory,
    estimate: &Trajectory,
    association: Association,
    offset_s: f64,
) -> Result<(Trajectory, Vec<usize>), TrajectoryError> {
    let max_diff_s = match association {
        Association::Nearest { max_diff_s } => {
            let (ids_reference, ids_estimate) =
                associate_indices(reference, estimate, max_diff_s, offset_s)?;
            return Ok((reference.select(&ids_reference), ids_estimate));
        }
        Association::Interpolate => 0.0,
    };
    let stamps = &reference.stamps_s;
    // Repeated stamps (spacing 0) are left out of the median: a file with many of them
    // would otherwise allow no gap at all.
    let mut spacings: Vec<f64> = stamps
        .windows(2)
        .map(|w| w[1] - w[0])
        .filter(|&d| d > 0.0)
        .collect();
    spacings.sort_by(f64::total_cmp);
    let max_gap_s = spacings
        .get(spacings.len() / 2)
        .map_or(0.0, |m| MAX_INTERPOLATION_GAP * m);
    let mut out = Trajectory::default();
    let mut ids = Vec::new();
    for (i, &t) in estimate.stamps_s.iter().enumerate() {
        let t = t + offset_s;
        let k = stamps.partition_point(|&s| s <= t);
        let pose = if k > 0 && stamps[k - 1] == t {
            reference.poses[k - 1]
        } else if k == 0 || k == stamps.len() || stamps[k] - stamps[k - 1] > max_gap_s {
            continue;
        } else {
            let w = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1]);
            let (a, b) = (&reference.poses[k - 1], &reference.poses[k]);
            let p = a.translation.vector.lerp(&b.translation.vector, w);
            let q = a
                .rotation
                .try_slerp(&b.rotation, w, 1e-12)
                .unwrap_or(a.rotation);
            Isometry3::from_parts(Translation3::from(p), q)
        };
        out.stamps_s.push(t);
        out.poses.push(pose);
        ids.push(i);
    }
    if ids.is_empty() {
        return Err(TrajectoryError::NoMatches {
            max_diff_s,
            offset_s,
        });
    }
    Ok((out, ids))
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::analysis::trajectory::fixtures::{pose, stamped};

    #[test]
    fn interpolation_recovers_poses_between_reference_stamps() {
        // A reference at 10 Hz moving at 1 m/s and turning; an estimate at 33 Hz on the
        // very same motion. Interpolation pairs every estimate inside the span exactly (to
        // rounding); nearest-time pairs only those within 10 ms, with errors up to 1 cm.
        let motion = |t: f64| pose([t, 0.5 * t, 0.0], [0.0, 0.0, 0.3 * t]);
        let reference = Trajectory {
            stamps_s: (0..21).map(|i| i as f64 * 0.1).collect(),
            poses: (0..21).map(|i| motion(i as f64 * 0.1)).collect(),
        };
        let stamps: Vec<f64> = (0..70).map(|i| 0.013 + i as f64 / 33.0).collect();
        let estimate = Trajectory {
            poses: stamps.iter().map(|&t| motion(t)).collect(),
            stamps_s: stamps,
        };
        let (at, ids) =
            associate_with(&reference, &estimate, Association::Interpolate, 0.0).unwrap();
        let inside = estimate.stamps_s.iter().filter(|&&t| t <= 2.0).count();
        assert_eq!(ids.len(), inside);
        for (k, &i) in ids.iter().enumerate() {
            let e = estimate.poses[i].translation.vector - at.poses[k].translation.vector;
            assert!(e.norm() < 1e-12, "{i}: {e}");
            // Slerp between rotations about one axis is exact, too.
            assert!(at.poses[k].rotation.angle_to(&estimate.poses[i].rotation) < 1e-12);
        }
        let (near, ids_near) = associate_with(
            &reference,
            &estimate,
            Association::Nearest { max_diff_s: 0.01 },
            0.0,
        )
        .unwrap();
        assert!(ids_near.len() < ids.len());
        let worst = ids_near
            .iter()
            .zip(&near.poses)
            .map(|(&i, r)| (estimate.poses[i].translation.vector - r.translation.vector).norm())
            .fold(0.0, f64::max);
        assert!(worst > 1e-3, "{worst}");
        // A gap of more than ten spacings is not bridged.
        let mut gappy = reference.clone();
        gappy.stamps_s.drain(3..17);
        gappy.poses.drain(3..17);
        let (_, ids_gappy) =
            associate_with(&gappy, &estimate, Association::Interpolate, 0.0).unwrap();
        assert!(ids_gappy.len() < ids.len() / 2, "{}", ids_gappy.len());
    }

    #[test]
    fn association_with_jitter_and_gaps() {
        let reference = stamped(&(0..11).map(|i| i as f64 * 0.1).collect::<Vec<_>>());
        // Jitter within 10 ms, a gap at 0.4–0.6 s, one stamp 20 ms off (dropped).
        let estimate = stamped(&[0.003, 0.098, 0.2, 0.32, 0.7041, 0.795, 0.9, 1.006]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        let expected_ref = [0.0, 0.1, 0.2, 0.7, 0.8, 0.9, 1.0];
        let expected_est = [0.003, 0.098, 0.2, 0.7041, 0.795, 0.9, 1.006];
        for (got, want) in r.stamps_s.iter().zip(expected_ref) {
            assert!((got - want).abs() < 1e-12);
        }
        assert_eq!(r.len(), expected_ref.len());
        assert_eq!(e.stamps_s, expected_est);
        // Poses travel with their stamps.
        assert_eq!(e.poses[3].translation.x, 0.7041);
        // A time offset added to the estimate's stamps.
        let late = stamped(
            &estimate
                .stamps_s
                .iter()
                .map(|s| s + 5.0)
                .collect::<Vec<_>>(),
        );
        let (r_late, e_late) = associate(&reference, &late, 0.01, -5.0).unwrap();
        assert_eq!(r_late.stamps_s, r.stamps_s);
        assert_eq!(e_late.len(), e.len());
        assert!(matches!(
            associate(&reference, &late, 0.01, 0.0),
            Err(TrajectoryError::NoMatches { .. })
        ));
    }

    #[test]
    fn association_iterates_the_shorter_trajectory_and_the_estimate_on_ties() {
        // Equal lengths: evo searches, for each ESTIMATE stamp, the nearest reference stamp.
        // Iterating the reference instead would give two pairs (0.0 and 0.007 both match 0.004).
        let reference = stamped(&[0.0, 0.007, 2.0]);
        let estimate = stamped(&[0.004, 1.0, 3.0]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        assert_eq!((r.stamps_s, e.stamps_s), (vec![0.007], vec![0.004]));
        // Longer estimate: iterate the reference; one estimate pose may serve two.
        let reference = stamped(&[0.0, 0.007]);
        let estimate = stamped(&[0.004, 1.0, 3.0]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        assert_eq!(
            (r.stamps_s, e.stamps_s),
            (vec![0.0, 0.007], vec![0.004, 0.004])
        );
        // An exact tie goes to the earlier stamp (binary-exact values).
        let (i1, i2) = matching_time_indices(&[0.125], &[0.0, 0.25, 0.5], 0.2, 0.0);
        assert_eq!((i1, i2), (vec![0], vec![0]));
        // Unsorted stamps: linear search, same answer.
        let (i1, i2) = matching_time_indices(&[0.26, 0.125], &[0.5, 0.0, 0.25], 0.2, 0.0);
        assert_eq!((i1, i2), (vec![0, 1], vec![2, 1]));
    }
}
