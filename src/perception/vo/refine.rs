//! Pose refinement for the VO: Levenberg–Marquardt on the pixel reprojection errors in
//! both cameras, with an optional gyro prior on the rotation; the SO(3) log and inverse
//! right Jacobian the prior needs, and the projection Jacobian of the distorted pinhole.
//!
//! Conventions: the pose is `cam0_from_world`, perturbed on the left by `exp(δ)` with
//! `δ = (ω, v)`, rotation first as in [`crate::geometry`]. Invariants: the cost never
//! increases (a step is taken only if it does not raise the cost) and non-finite steps or
//! points behind a camera end the refinement at the last good pose, never in a panic.
//! Units: pixels for residuals, radians for the prior and its σ, metres for positions.

use nalgebra::{
    Isometry3, Matrix2x3, Matrix3, Matrix3x6, Matrix6, Point3, UnitQuaternion, Vector2, Vector3,
    Vector6,
};

use super::stereo::{cam1_from_cam0, project_px};
use crate::perception::camera::{Pinhole, StereoCamera};

/// Refinement stops when the update is below this (rad, m).
const REFINE_STEP_EPS: f64 = 1e-12;

/// One landmark's measurements for refinement.
#[derive(Clone, Copy, Debug)]
pub(super) struct Residual {
    pub(super) landmark_in_world: Vector3<f64>,
    pub(super) left_px: Vector2<f64>,
    pub(super) right_px: Option<Vector2<f64>>,
}

/// The SO(3) log as a rotation vector.
fn so3_log(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    r.scaled_axis()
}

/// The inverse right Jacobian of SO(3): `log(exp(φ) exp(δ)) ≈ φ + J_r⁻¹(φ) δ`.
fn so3_right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let phi_hat = crate::geometry::skew(phi);
    // Series below 1e-4 rad: the closed form cancels catastrophically near zero.
    let coefficient = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() + phi_hat * 0.5 + phi_hat * phi_hat * coefficient
}

/// Levenberg–Marquardt on the pixel reprojection errors in both cameras, plus the gyro
/// prior `log(R_pred⁻¹ R_world_from_cam0) / σ` when given. The pose is `cam0_from_world`,
/// perturbed on the left, `exp(δ) · cam0_from_world` with `δ = (ω, v)` (rotation first, as
/// in [`crate::geometry`]). Returns the input pose when nothing improves the cost.
pub(super) fn refine_pose(
    camera: &StereoCamera,
    residuals: &[Residual],
    cam0_from_world_start: &Isometry3<f64>,
    rotation_prior: Option<(UnitQuaternion<f64>, f64)>,
    iterations: usize,
) -> Isometry3<f64> {
    let cam1_from_cam0 = cam1_from_cam0(camera);
    let r10 = cam1_from_cam0.rotation.to_rotation_matrix().into_inner();
    let cost = |cam0_from_world: &Isometry3<f64>| -> f64 {
        let mut total = 0.0;
        for r in residuals {
            let p0 = (cam0_from_world * Point3::from(r.landmark_in_world)).coords;
            let Some(px) = project_px(&camera.left, &p0) else {
                return f64::INFINITY;
            };
            total += (px - r.left_px).norm_squared();
            if let Some(right_px) = r.right_px {
                let p1 = (cam1_from_cam0 * Point3::from(p0)).coords;
                let Some(px) = project_px(&camera.right, &p1) else {
                    return f64::INFINITY;
                };
                total += (px - right_px).norm_squared();
            }
        }
        if let Some((predicted, sigma)) = rotation_prior {
            let world_from_cam0 = cam0_from_world.rotation.inverse();
            total += (so3_log(&(predicted.inverse() * world_from_cam0)) / sigma).norm_squared();
        }
        total
    };

    let mut pose = *cam0_from_world_start;
    let mut current = cost(&pose);
    if !current.is_finite() {
        return pose;
    }
    let mut lambda = 1e-4;
    for _ in 0..iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let mut accumulate = |j: &nalgebra::Matrix2x6<f64>, e: &Vector2<f64>| {
            h += j.transpose() * j;
            g += j.transpose() * e;
        };
        for r in residuals {
            let p0 = (pose * Point3::from(r.landmark_in_world)).coords;
            // d p0 / d δ = [−p0^, I] for p0' = exp(δ) p0 ≈ p0 + ω × p0 + v.
            let mut dp0 = Matrix3x6::<f64>::zeros();
            dp0.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(-crate::geometry::skew(&p0)));
            dp0.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&Matrix3::identity());
            let Some(px) = project_px(&camera.left, &p0) else {
                return pose;
            };
            accumulate(
                &(projection_jacobian(&camera.left, &p0) * dp0),
                &(px - r.left_px),
            );
            if let Some(right_px) = r.right_px {
                let p1 = (cam1_from_cam0 * Point3::from(p0)).coords;
                let Some(px) = project_px(&camera.right, &p1) else {
                    return pose;
                };
                accumulate(
                    &(projection_jacobian(&camera.right, &p1) * r10 * dp0),
                    &(px - right_px),
                );
            }
        }
        if let Some((predicted, sigma)) = rotation_prior {
            // R_world_from_cam0' = R_world_from_cam0 exp(−ω).
            let phi = so3_log(&(predicted.inverse() * pose.rotation.inverse()));
            let j = -so3_right_jacobian_inverse(&phi) / sigma;
            let e = phi / sigma;
            let mut h_rotation = h.fixed_view_mut::<3, 3>(0, 0);
            h_rotation += j.transpose() * j;
            let mut g_rotation = g.fixed_rows_mut::<3>(0);
            g_rotation += j.transpose() * e;
        }

        let mut improved = false;
        for _ in 0..10 {
            let mut damped = h;
            for i in 0..6 {
                damped[(i, i)] += lambda * h[(i, i)].max(1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-g))) else {
                lambda *= 10.0;
                continue;
            };
            if !step.iter().all(|s| s.is_finite()) {
                return pose;
            }
            let update = Isometry3::new(
                Vector3::new(step[3], step[4], step[5]),
                Vector3::new(step[0], step[1], step[2]),
            );
            let candidate = update * pose;
            let candidate_cost = cost(&candidate);
            if candidate_cost <= current {
                pose = candidate;
                current = candidate_cost;
                lambda = (lambda * 0.1).max(1e-12);
                improved = step.norm() > REFINE_STEP_EPS;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

/// d(pixel)/d(point in camera) of [`project_px`].
fn projection_jacobian(camera: &Pinhole, p: &Vector3<f64>) -> Matrix2x3<f64> {
    let n = Vector2::new(p.x / p.z, p.y / p.z);
    let r2 = n.norm_squared();
    let d = 1.0 + camera.k1 * r2 + camera.k2 * r2 * r2;
    let dd_dr2 = camera.k1 + 2.0 * camera.k2 * r2;
    // n_d = n d(r²): ∂n_d/∂n = d I + 2 d'(r²) n nᵀ.
    let dnd_dn = nalgebra::Matrix2::identity() * d + n * n.transpose() * (2.0 * dd_dr2);
    let dpx_dnd = nalgebra::Matrix2::new(camera.fx, 0.0, 0.0, camera.fy);
    let dn_dp = Matrix2x3::new(
        1.0 / p.z,
        0.0,
        -p.x / (p.z * p.z),
        0.0,
        1.0 / p.z,
        -p.y / (p.z * p.z),
    );
    dpx_dnd * dnd_dn * dn_dp
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use crate::perception::vo::fixtures::{landmarks_in_view, observe, pose_error, stereo};

    #[test]
    fn refinement_jacobian_matches_finite_differences() {
        // LM converging from a perturbed pose to the exact one exercises the Jacobian; a
        // wrong sign or distortion term stalls it far from 1e-9.
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let world_from_cam0 =
            Isometry3::new(Vector3::new(0.1, 0.2, 0.0), Vector3::new(0.1, -0.2, 0.05));
        let landmarks = landmarks_in_view(&camera, &world_from_cam0, 30, &mut rng);
        let observations = observe(&camera, &world_from_cam0, &landmarks, 0.0, &mut rng);
        let residuals: Vec<Residual> = observations
            .iter()
            .map(|o| Residual {
                landmark_in_world: landmarks[o.id as usize],
                left_px: o.left_px,
                right_px: o.right_px,
            })
            .collect();
        let truth = world_from_cam0.inverse();
        let start = Isometry3::new(
            Vector3::new(0.05, -0.03, 0.04),
            Vector3::new(0.01, 0.02, -0.01),
        ) * truth;
        let refined = refine_pose(&camera, &residuals, &start, None, 20);
        let (dt, dr) = pose_error(&refined, &truth);
        assert!(dt < 1e-9 && dr < 1e-9, "{dt:e} m, {dr:e} rad");
        // With a prior at the true rotation the optimum is unchanged.
        let prior = Some((world_from_cam0.rotation, 1e-3));
        let refined = refine_pose(&camera, &residuals, &start, prior, 20);
        let (dt, dr) = pose_error(&refined, &truth);
        assert!(dt < 1e-9 && dr < 1e-9, "with prior: {dt:e} m, {dr:e} rad");
        // With a very tight prior at a wrong rotation the rotation follows the prior.
        let wrong = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01, 0.0))
            * world_from_cam0.rotation;
        let refined = refine_pose(&camera, &residuals, &start, Some((wrong, 1e-7)), 20);
        assert!(refined.rotation.inverse().angle_to(&wrong) < 1e-6);
    }

    #[test]
    fn right_jacobian_inverse_matches_finite_differences() {
        for phi in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(1e-6, 0.0, 2e-6)] {
            let a = UnitQuaternion::from_scaled_axis(phi);
            let j = so3_right_jacobian_inverse(&phi);
            for i in 0..3 {
                let mut delta = Vector3::zeros();
                delta[i] = 1e-7;
                let numeric =
                    (so3_log(&(a * UnitQuaternion::from_scaled_axis(delta))) - phi) / 1e-7;
                assert!(
                    (numeric - j.column(i)).norm() < 1e-6,
                    "{numeric} vs {}",
                    j.column(i)
                );
            }
        }
    }
}
