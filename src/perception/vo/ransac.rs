//! RANSAC over P3P samples for the `cam0` pose from 2D–3D correspondences, scored by MSAC
//! on the left-image reprojection error, with the prior pose as one more hypothesis and an
//! adaptive stop.
//!
//! Invariants: the result is a deterministic function of the correspondences, the prior
//! and the RNG stream; fewer than three correspondences give `None`, and degenerate samples
//! only yield no hypothesis. Units: pixels for the threshold, metres for positions.

use nalgebra::Isometry3;

use super::Correspondence;
use super::p3p::p3p;
use super::stereo::left_error_px;
use crate::perception::camera::Pinhole;

/// RANSAC stops early once this probability of having drawn one all-inlier sample is met.
const RANSAC_CONFIDENCE: f64 = 0.999;

/// The result of [`ransac_pose`].
#[derive(Clone, Debug)]
pub(super) struct RansacResult {
    pub(super) cam0_from_world: Isometry3<f64>,
    pub(super) inliers: Vec<bool>,
}

/// RANSAC over P3P samples, scored by MSAC (sum of squared left-pixel errors, each capped
/// at the threshold²), so that among hypotheses with equal inlier counts the more accurate
/// wins. The prior pose (the prediction, or the previous pose) is scored first as one more
/// hypothesis: it is the fallback when no sample yields a better one. Stops early once the
/// best inlier ratio w makes `1 − (1 − w³)^k ≥` [`RANSAC_CONFIDENCE`]. `None` with fewer
/// than three correspondences.
pub(super) fn ransac_pose(
    left: &Pinhole,
    points: &[Correspondence],
    cam0_from_world_prior: &Isometry3<f64>,
    max_iterations: usize,
    threshold_px: f64,
    rng: &mut impl rand::Rng,
) -> Option<RansacResult> {
    use rand::RngExt;
    let n = points.len();
    if n < 3 {
        return None;
    }
    let threshold_sq = threshold_px * threshold_px;
    let score = |cam0_from_world: &Isometry3<f64>| -> (f64, usize) {
        let mut cost = 0.0;
        let mut inliers = 0;
        for c in points {
            let e2 = left_error_px(left, cam0_from_world, c).map_or(f64::INFINITY, |e| e * e);
            if e2 < threshold_sq {
                inliers += 1;
                cost += e2;
            } else {
                cost += threshold_sq;
            }
        }
        (cost, inliers)
    };
    // Samples needed for the confidence at the best inlier ratio so far.
    let needed_for = |inliers: usize| -> usize {
        let w = inliers as f64 / n as f64;
        let no_good_sample = 1.0 - w * w * w;
        if no_good_sample <= 0.0 {
            return 0;
        }
        let k = (1.0 - RANSAC_CONFIDENCE).ln() / no_good_sample.ln();
        if k.is_finite() {
            k.ceil() as usize
        } else {
            max_iterations
        }
    };
    let mut best_pose = *cam0_from_world_prior;
    let (mut best_cost, prior_inliers) = score(&best_pose);
    // The prior counts as a hypothesis for the stopping rule too: when the prediction is
    // already good, a few samples confirm it instead of all `max_iterations`.
    let mut needed = needed_for(prior_inliers);
    let mut iteration = 0;
    while iteration < needed.min(max_iterations) {
        iteration += 1;
        let i = rng.random_range(0..n);
        let mut j = rng.random_range(0..n - 1);
        if j >= i {
            j += 1;
        }
        let mut k = rng.random_range(0..n - 2);
        for taken in [i.min(j), i.max(j)] {
            if k >= taken {
                k += 1;
            }
        }
        let sample = [points[i], points[j], points[k]];
        let solutions = p3p(
            &sample.map(|c| c.left_bearing),
            &sample.map(|c| c.landmark_in_world),
        );
        for cam0_from_world in solutions {
            let (cost, inliers) = score(&cam0_from_world);
            if cost < best_cost {
                best_cost = cost;
                best_pose = cam0_from_world;
                needed = needed.min(needed_for(inliers));
            }
        }
    }
    let inliers = points
        .iter()
        .map(|c| left_error_px(left, &best_pose, c).is_some_and(|e| e * e < threshold_sq))
        .collect();
    Some(RansacResult {
        cam0_from_world: best_pose,
        inliers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector2, Vector3};
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::perception::vo::fixtures::{landmarks_in_view, pose_error, stereo};
    use crate::perception::vo::stereo::project_px;

    #[test]
    fn ransac_with_30_percent_outliers_finds_the_pose() {
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let world_from_cam0 =
            Isometry3::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.05, 0.2, -0.1));
        let landmarks = landmarks_in_view(&camera, &world_from_cam0, 50, &mut rng);
        let mut truly_inlier = Vec::new();
        let points: Vec<Correspondence> = landmarks
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let p = world_from_cam0.inverse_transform_point(&Point3::from(*l));
                let mut left_px = project_px(&camera.left, &p.coords).unwrap();
                let outlier = i % 10 < 3;
                if outlier {
                    left_px =
                        Vector2::new(rng.random_range(0.0..752.0), rng.random_range(0.0..480.0));
                }
                truly_inlier.push(!outlier);
                Correspondence {
                    landmark_in_world: *l,
                    left_px,
                    right_px: None,
                    left_bearing: camera.left.bearing(&left_px),
                }
            })
            .collect();
        // A prior far from the truth: RANSAC must find the pose itself.
        let prior = Isometry3::new(Vector3::new(5.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0));
        let result = ransac_pose(&camera.left, &points, &prior, 500, 1.0, &mut rng).unwrap();
        let (dt, dr) = pose_error(&result.cam0_from_world, &world_from_cam0.inverse());
        assert!(dt < 1e-8 && dr < 1e-8, "{dt:e} m, {dr:e} rad");
        assert_eq!(result.inliers, truly_inlier);
    }
}
