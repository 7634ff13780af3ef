//! Alignment of an associated estimate to its reference: Umeyama's least-squares SE(3)
//! and Sim(3) as evo computes them (`core/geometry.py: umeyama_alignment`), and a
//! position-and-yaw alignment for gravity-aligned worlds that evo does not have.
//!
//! Invariants: the fitted rotation is proper (det +1, evo's sign correction); a degenerate
//! point set (rank below 2, or no yaw information) is an error naming the alignment, never
//! a NaN similarity; orientations are rotated, never scaled. Units: metres; the scale is
//! unitless.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

use super::{Trajectory, TrajectoryError, check_same_length};

/// How the estimate is aligned to the reference before APE/RPE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alignment {
    /// Compare as is (evo without `--align`).
    None,
    /// Rotation and translation by Umeyama (evo `--align`).
    Se3,
    /// Rotation, translation and scale by Umeyama (evo `--align --correct_scale`).
    Sim3,
    /// Translation and a rotation about the world z axis only: for a world frame whose z is
    /// gravity-aligned in both trajectories (VIO), where roll and pitch are observable and must
    /// not be fitted away. Not in evo.
    PosYaw,
}

/// The similarity `reference_from_estimate`: `p_ref ≈ scale · rotation · p_est + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    pub rotation: Matrix3<f64>,
    pub translation_m: Vector3<f64>,
    pub scale: f64,
}

impl Sim3 {
    pub fn identity() -> Sim3 {
        Sim3 {
            rotation: Matrix3::identity(),
            translation_m: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// Applies the similarity to a `world_from_body` pose the way evo's `PosePath3D.align`
    /// does: scale the translation (`scale`), then left-multiply by SE(3)(rotation,
    /// translation) (`transform`). The body orientation is rotated, never scaled.
    pub fn apply(&self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        // Umeyama's R is orthonormal to rounding: the direct conversion (not the iterative
        // `from_matrix`, which made this most of an APE run on 100 000 poses).
        let rotation = UnitQuaternion::new_normalize(
            *UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                self.rotation,
            ))
            .quaternion(),
        );
        let position = self.rotation * (self.scale * pose.translation.vector) + self.translation_m;
        Isometry3::from_parts(Translation3::from(position), rotation * pose.rotation)
    }
}

fn centred(points: &[Vector3<f64>]) -> (Vector3<f64>, Vec<Vector3<f64>>) {
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    (mean, points.iter().map(|p| p - mean).collect())
}

/// Umeyama's least-squares similarity from `x` to `y` (`y ≈ c R x + t`), transcribing evo's
/// `core/geometry.py: umeyama_alignment`: σ²ₓ = (1/n) Σ|xᵢ − x̄|², Σ_xy = (1/n) Σ (yᵢ − ȳ)(xᵢ − x̄)ᵀ
/// = U D Vᵀ, S = diag(1, 1, −1) if det U · det V < 0 (else I), R = U S Vᵀ,
/// c = tr(D S) / σ²ₓ (1 without scale), t = ȳ − c R x̄. Rank below 2 is degenerate.
pub fn umeyama(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Sim3, TrajectoryError> {
    let alignment = if with_scale {
        Alignment::Sim3
    } else {
        Alignment::Se3
    };
    let n = x.len();
    if n != y.len() || n == 0 {
        return Err(TrajectoryError::TooFewPoses {
            needed: 1,
            got: n.min(y.len()),
        });
    }
    let (mean_x, xc) = centred(x);
    let (mean_y, yc) = centred(y);
    let sigma_x = xc.iter().map(|v| v.norm_squared()).sum::<f64>() / n as f64;
    let cov_xy = yc
        .iter()
        .zip(&xc)
        .map(|(yi, xi)| yi * xi.transpose())
        .sum::<Matrix3<f64>>()
        / n as f64;
    // `SVD::new` sorts the singular values in decreasing order, like numpy, so the sign
    // correction below lands on the smallest one.
    let svd = cov_xy.svd(true, true);
    let (u, v_t, d) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t, svd.singular_values),
        _ => return Err(TrajectoryError::Degenerate { alignment }),
    };
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < 2 {
        return Err(TrajectoryError::Degenerate { alignment });
    }
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = u * s * v_t;
    let scale = if with_scale {
        (Matrix3::from_diagonal(&d) * s).trace() / sigma_x
    } else {
        1.0
    };
    let translation_m = mean_y - scale * (rotation * mean_x);
    Ok(Sim3 {
        rotation,
        translation_m,
        scale,
    })
}

/// The rotation about z and the translation that best map `x` onto `y` in least squares.
/// With centred points x', y', the cost Σ|y' − R_z(θ) x'|² depends on θ only through the xy
/// components and is minimal at θ = atan2(Σ (x'ₓ y'ᵧ − x'ᵧ y'ₓ), Σ (x'ₓ y'ₓ + x'ᵧ y'ᵧ));
/// then t = ȳ − R_z(θ) x̄ (all three axes). Degenerate when both sums vanish (e.g. all
/// points on the z axis).
pub fn pos_yaw_alignment(x: &[Vector3<f64>], y: &[Vector3<f64>]) -> Result<Sim3, TrajectoryError> {
    let n = x.len();
    if n != y.len() || n == 0 {
        return Err(TrajectoryError::TooFewPoses {
            needed: 1,
            got: n.min(y.len()),
        });
    }
    let (mean_x, xc) = centred(x);
    let (mean_y, yc) = centred(y);
    let (mut cos_sum, mut sin_sum) = (0.0, 0.0);
    for (a, b) in xc.iter().zip(&yc) {
        cos_sum += a.x * b.x + a.y * b.y;
        sin_sum += a.x * b.y - a.y * b.x;
    }
    let magnitude = cos_sum.hypot(sin_sum);
    let spread = xc
        .iter()
        .chain(&yc)
        .map(|v| v.xy().norm_squared())
        .sum::<f64>();
    if magnitude <= f64::EPSILON * spread.max(f64::MIN_POSITIVE) || magnitude == 0.0 {
        return Err(TrajectoryError::Degenerate {
            alignment: Alignment::PosYaw,
        });
    }
    let yaw_rad = sin_sum.atan2(cos_sum);
    let rotation = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).matrix();
    Ok(Sim3 {
        rotation,
        translation_m: mean_y - rotation * mean_x,
        scale: 1.0,
    })
}

/// `estimate` aligned to `reference` (both already associated, same length), and the
/// similarity used. Uses all poses, as evo's default `--n_to_align -1`.
pub fn align(
    reference: &Trajectory,
    estimate: &Trajectory,
    alignment: Alignment,
) -> Result<(Trajectory, Sim3), TrajectoryError> {
    check_same_length(reference, estimate)?;
    let (x, y) = (estimate.positions(), reference.positions());
    let sim3 = match alignment {
        Alignment::None => return Ok((estimate.clone(), Sim3::identity())),
        Alignment::Se3 => umeyama(&x, &y, false)?,
        Alignment::Sim3 => umeyama(&x, &y, true)?,
        Alignment::PosYaw => pos_yaw_alignment(&x, &y)?,
    };
    let aligned = Trajectory {
        stamps_s: estimate.stamps_s.clone(),
        poses: estimate.poses.iter().map(|p| sim3.apply(p)).collect(),
    };
    Ok((aligned, sim3))
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::analysis::trajectory::fixtures::{pose, winding_reference, with_poses};
    use crate::analysis::trajectory::{Statistics, ape_translation};

    fn assert_positions_close(a: &Trajectory, b: &Trajectory, tol: f64) {
        assert_eq!(a.len(), b.len());
        for (pa, pb) in a.positions().iter().zip(b.positions()) {
            assert!((pa - pb).norm() < tol, "{pa} vs {pb}");
        }
    }

    #[test]
    fn se3_alignment_removes_a_known_rigid_offset() {
        let reference = winding_reference(50);
        let est_from_ref = pose([1.0, -2.0, 0.5], [0.3, -0.2, 1.1]);
        let estimate = with_poses(&reference, |p| est_from_ref * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::Se3).unwrap();
        assert_positions_close(&aligned, &reference, 1e-12);
        let ref_from_est = est_from_ref.inverse();
        assert!(
            (sim3.rotation - ref_from_est.rotation.to_rotation_matrix().matrix()).norm() < 1e-12
        );
        assert!((sim3.translation_m - ref_from_est.translation.vector).norm() < 1e-12);
        assert_eq!(sim3.scale, 1.0);
        // Orientations come back too: the whole pose error vanishes.
        for (a, r) in aligned.poses.iter().zip(&reference.poses) {
            assert!((a.inverse() * r).rotation.angle() < 1e-12);
        }
        let stats =
            Statistics::from_errors(&ape_translation(&reference, &aligned).unwrap()).unwrap();
        assert!(stats.max < 1e-12);
    }

    #[test]
    fn sim3_alignment_recovers_a_known_scale() {
        let reference = winding_reference(50);
        let est_from_ref = pose([0.2, 0.1, -0.4], [0.0, 0.5, -0.7]);
        let estimate = with_poses(&reference, |p| {
            let moved = est_from_ref * p;
            Isometry3::from_parts(
                Translation3::from(0.25 * moved.translation.vector),
                moved.rotation,
            )
        });
        let (aligned, sim3) = align(&reference, &estimate, Alignment::Sim3).unwrap();
        assert!((sim3.scale - 4.0).abs() < 1e-12, "scale {}", sim3.scale);
        assert_positions_close(&aligned, &reference, 1e-12);
        // SE(3) cannot absorb the scale.
        let (rigid, _) = align(&reference, &estimate, Alignment::Se3).unwrap();
        let stats = Statistics::from_errors(&ape_translation(&reference, &rigid).unwrap()).unwrap();
        assert!(stats.rmse > 0.1);
    }

    #[test]
    fn umeyama_returns_a_rotation_for_mirrored_points() {
        // The best orthogonal map is the mirror; evo's sign correction keeps det R = +1.
        let x: Vec<Vector3<f64>> = winding_reference(30).positions();
        let y: Vec<Vector3<f64>> = x.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let sim3 = umeyama(&x, &y, false).unwrap();
        assert!((sim3.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((sim3.rotation.transpose() * sim3.rotation - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn umeyama_rejects_collinear_points() {
        let x: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        let y: Vec<Vector3<f64>> = x.iter().map(|p| p + Vector3::new(0.0, 1.0, 0.0)).collect();
        assert!(matches!(
            umeyama(&x, &y, true),
            Err(TrajectoryError::Degenerate {
                alignment: Alignment::Sim3
            })
        ));
    }

    #[test]
    fn pos_yaw_alignment_removes_yaw_but_not_tilt() {
        let reference = winding_reference(50);
        let yawed = pose([4.0, -1.0, 2.0], [0.0, 0.0, 2.5]);
        let estimate = with_poses(&reference, |p| yawed * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::PosYaw).unwrap();
        assert_positions_close(&aligned, &reference, 1e-12);
        assert!(
            (sim3.rotation - yawed.inverse().rotation.to_rotation_matrix().matrix()).norm() < 1e-12
        );
        // A roll is not a yaw: it stays in the error, while SE(3) removes it.
        let tilted = pose([0.0, 0.0, 0.0], [0.2, 0.0, 0.0]);
        let estimate = with_poses(&reference, |p| tilted * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::PosYaw).unwrap();
        assert_eq!(sim3.rotation[(2, 2)], 1.0);
        let errors = ape_translation(&reference, &aligned).unwrap();
        assert!(Statistics::from_errors(&errors).unwrap().rmse > 0.05);
    }
}
