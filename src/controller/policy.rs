//! Gaze policies beside the report's springs: what the features' torque on the virtual
//! camera rewards. Every policy is a torque about the camera's x and y axes on the same
//! joint-space dynamics ([`super::model::Dynamics`]), under the same limits, rates, delay and
//! servo model, so the simulated and the Dynamixel rigs run each one.
//!
//! - **report** (the default): the springs of report §3.3, eq. 3.10–3.16, unchanged.
//! - **information** (D-optimal, after Zhang & Scaramuzza's Fisher information field, ICRA
//!   2019, `act_map/info_utils.h`, and Zhao & Vela's good feature matching, T-RO 2020):
//!   `F(θ) = log det(Λ₀ + Σ_i v_i(θ) Λ_i)` over the features that act, or with
//!   `objective = "position"` the log det of the translation block's Schur complement,
//!   `log det M − log det M_θθ` (APE measures position). `Λ_i` is feature `i`'s information
//!   on the camera pose (translation, rotation; camera frame) as a stereo point: the point
//!   `p = Rᵀ(P − t)` measured with bearing noise σ_b = σ_px / f across the ray and range
//!   noise `√2 d² σ_px / (f b)` along it (disparity from two pixel measurements), in units of
//!   σ_b², so `Λ_i = Jᵀ W J` with `J = [−I, [p]×]` and
//!   `W = (I − uuᵀ)/d² + uuᵀ b²/(2 d⁴)`. Written so, `Λ_i` turns with the camera and its
//!   determinant does not (the field's "global" parameterisation): the gaze acts on `F` only
//!   through the visibilities `v_i`, a smooth stand-in for the image rectangle,
//!   `v = (1 − (ε_x/h_x)²)(1 − (ε_y/h_y)²)` inside the field of view and 0 outside
//!   (`ε` the angular errors of eq. 3.10, `h` the half angles; FIF uses a quadratic in the
//!   cosine of the view angle). The torque is the gradient ascent of `F` by its chain rule,
//!   `∂F/∂θ = Σ_i w_i ∂v_i/∂θ` with `w_i = ∂F/∂v_i = tr(M⁻¹ Λ_i)` (position:
//!   `− tr(M_θθ⁻¹ Λ_i,θθ)`), each feature's marginal information; scaled so that it reads
//!   as the report's springs with each feature's stiffness `K/n · w_i / w̄`: near the
//!   image centre `(h²/2) ∂v/∂θ ≈ ε`, so a feature the others make redundant (one of a
//!   dense cluster) pulls little and one that constrains what the others leave open pulls
//!   much. The penalties β (joint limits) and γ (maturation) multiply each feature's torque
//!   as in the report; α and δ do not act (the information already weighs distance).
//! - **coverage**: the report's springs plus `μ K ∂G/∂θ`, `G = ½ log det(C + ε² I)`, `C` the
//!   visibility-weighted covariance of the features' bearings `(ε_x, ε_y)`: a pull toward
//!   views whose features spread over the image. Bearings, not normalised image coordinates
//!   `m = (x/z, y/z)`: `m` stretches toward the image border (`∂m_x/∂θ_y = −(1 + m_x²)`), so
//!   its covariance grows when a cluster is pushed toward the edge, a reward for losing it;
//!   a rotation shifts bearings without stretching them (`∂ε/∂θ ≈ −I`), so only the
//!   visibilities and the spread move `G`. The term adds stiffness without damping: too
//!   large a weight sets the gaze swinging ([`Coverage::weight`]).
//! - **engage** (with any policy, [`Engage`]): the torque gated by the number of features
//!   in view, so that the gaze steers only as the view runs out of texture.
//!
//! Rotations: `θ_a` turns the camera about its own axis `a`; a fixed point moves in the camera
//! frame as `∂p/∂θ_a = −e_a × p`. Units: metres, radians; information in units of σ_b².

use nalgebra::{Matrix2, Matrix3, Matrix6, Vector2, Vector3};

use crate::geometry::skew;

/// Which torque the features put on the camera, with the policy's parameters.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Policy {
    /// The report's springs (§3.3).
    #[default]
    Report,
    Information(Information),
    Coverage(Coverage),
}

impl Policy {
    /// For `skip_serializing_if`: a configuration with the report's policy is recorded as it
    /// was before policies existed.
    pub(crate) fn is_report(&self) -> bool {
        matches!(self, Policy::Report)
    }

    /// The name used in experiment files and sweep results.
    pub fn name(&self) -> &'static str {
        match self {
            Policy::Report => "report",
            Policy::Information(_) => "information",
            Policy::Coverage(_) => "coverage",
        }
    }
}

/// What the information policy maximises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// log det of the whole pose information (6 × 6).
    Pose,
    /// log det of the translation's marginal information (the Schur complement).
    Position,
}

/// The information policy's parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Information {
    pub objective: Objective,
    /// The stereo baseline b, m.
    pub baseline_m: f64,
    /// Λ₀ = prior · I, in units of one feature's lateral information at 1 m: keeps `F`
    /// finite with fewer than three features.
    pub prior: f64,
}

/// The coverage policy's parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Coverage {
    /// μ: the coverage term's weight against the springs, rad² (the springs' total torque is
    /// `K ε`, the coverage term's `μ K ∂G/∂θ`). The term adds stiffness without damping: in
    /// the controller's two-cluster test the gaze settles for μ ≤ 0.3 and runs to a joint
    /// limit for μ ≥ 0.5; on pixels (rail-receding, seeds 1–5, image front end) μ = 0.2 set
    /// the gaze swinging on three seeds of five (44 rad of pan travel, 13–16 s lost) and
    /// 0.1 and 0.05 on none. The default is 0.05.
    pub weight: f64,
    /// ε: the spread of bearings below which the features count as one point, rad.
    pub epsilon_rad: f64,
}

/// Steering on need (any policy): the torque is scaled by a gate of the number `n` of
/// features in view, 0 while `n ≥ below`, rising linearly to 1 at `n ≤ full`. With the
/// tracker's budget full the gaze holds still, as the baseline does, and keeps its tracks
/// young; it turns only as the view runs out of texture. Written after the first policy runs:
/// on the wide lens, where the baseline never lost track, every policy that steered all the
/// time raised the APE, its tracks living the whole run with three times the baseline's
/// track error.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Engage {
    pub below: usize,
    pub full: usize,
}

impl Engage {
    /// The gate at `n` features in view, 0–1.
    pub fn gate(&self, n: usize) -> f64 {
        if n >= self.below {
            0.0
        } else if n <= self.full {
            1.0
        } else {
            (self.below - n) as f64 / (self.below - self.full) as f64
        }
    }
}

/// The smooth visibility of module doc, per camera axis: `h[0]` the half angle of `ε_x`
/// (about the camera x axis: the vertical half field of view), `h[1]` of `ε_y`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Visibility {
    half_angle_rad: [f64; 2],
}

impl Visibility {
    /// From the full (horizontal, vertical) field of view, radians.
    pub(crate) fn from_field_of_view(full_rad: [f64; 2]) -> Visibility {
        Visibility {
            half_angle_rad: [full_rad[1] / 2.0, full_rad[0] / 2.0],
        }
    }

    /// The half angle per camera axis (x, y).
    pub(crate) fn half_angle_rad(&self) -> [f64; 2] {
        self.half_angle_rad
    }

    /// `v` at `p` (camera frame) and its gradient over camera rotations about x and y.
    #[cfg(test)]
    pub fn at(&self, p: &Vector3<f64>) -> (f64, Vector2<f64>) {
        self.at_error(p, &super::angular_error(p))
    }

    /// [`Visibility::at`] with `p`'s angular errors (eq. 3.10) already known: the controller
    /// has them from the springs' pass.
    pub(crate) fn at_error(&self, p: &Vector3<f64>, error: &[f64; 2]) -> (f64, Vector2<f64>) {
        if p.z <= 0.0 {
            return (0.0, Vector2::zeros());
        }
        let r = [
            error[0] / self.half_angle_rad[0],
            error[1] / self.half_angle_rad[1],
        ];
        if r[0].abs() >= 1.0 || r[1].abs() >= 1.0 {
            return (0.0, Vector2::zeros());
        }
        let nu = [1.0 - r[0] * r[0], 1.0 - r[1] * r[1]];
        // ∂v/∂ε per axis, then the chain through ∂ε/∂θ (derived in the module doc's frame).
        let dv_de = Vector2::new(
            -2.0 * r[0] / self.half_angle_rad[0] * nu[1],
            -2.0 * r[1] / self.half_angle_rad[1] * nu[0],
        );
        (
            nu[0] * nu[1],
            error_rotation_jacobian(p).transpose() * dv_de,
        )
    }
}

/// `∂ε/∂θ`: rows ε_x, ε_y; columns rotations about the camera x and y axes. A rotation about
/// an axis lowers that axis's error by exactly its angle; the cross terms are second order.
pub(crate) fn error_rotation_jacobian(p: &Vector3<f64>) -> Matrix2<f64> {
    let xy = p.x * p.y;
    Matrix2::new(
        -1.0,
        xy / (p.y * p.y + p.z * p.z),
        xy / (p.x * p.x + p.z * p.z),
        -1.0,
    )
}

/// `Λ` of a stereo point at `p` (camera frame) on the camera pose (δt, δθ), module doc.
pub(crate) fn stereo_information(p: &Vector3<f64>, baseline_m: f64) -> Matrix6<f64> {
    let d2 = p.norm_squared();
    let u = p / d2.sqrt();
    let uu = u * u.transpose();
    let w = (Matrix3::identity() - uu) / d2 + uu * (baseline_m * baseline_m / (2.0 * d2 * d2));
    let px = skew(p);
    // J = [−I, [p]×]: Λ = [[W, −W[p]×], [−[p]×ᵀW, [p]×ᵀ W [p]×]].
    let w_px = w * px;
    let mut info = Matrix6::zeros();
    info.fixed_view_mut::<3, 3>(0, 0).copy_from(&w);
    info.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-w_px));
    info.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(&(-w_px.transpose()));
    info.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(px.transpose() * w_px));
    info
}

/// `F` of the information policy and each feature's `w_i = ∂F/∂v_i`, into `weights`.
/// `None` when `M` is not positive definite (a prior of 0 with too few features).
pub(crate) fn information_objective(
    infos: &[Matrix6<f64>],
    visibility: &[f64],
    prior: f64,
    objective: Objective,
    weights: &mut Vec<f64>,
) -> Option<f64> {
    let mut m = Matrix6::identity() * prior;
    for (info, v) in infos.iter().zip(visibility) {
        m += info * *v;
    }
    let full = m.cholesky()?;
    let m_inv = full.inverse();
    let log_det = |l: &Matrix6<f64>| 2.0 * (0..6).map(|i| l[(i, i)].ln()).sum::<f64>();
    let mut value = log_det(&full.l());
    weights.clear();
    let trace_product = |a: &Matrix6<f64>, b: &Matrix6<f64>| a.component_mul(b).sum();
    match objective {
        Objective::Pose => weights.extend(infos.iter().map(|info| trace_product(&m_inv, info))),
        Objective::Position => {
            let rot = m.fixed_view::<3, 3>(3, 3).into_owned().cholesky()?;
            let rot_inv = rot.inverse();
            let l = rot.l();
            value -= 2.0 * (0..3).map(|i| l[(i, i)].ln()).sum::<f64>();
            weights.extend(infos.iter().map(|info| {
                let info_rot = info.fixed_view::<3, 3>(3, 3);
                trace_product(&m_inv, info) - rot_inv.component_mul(&info_rot).sum()
            }));
        }
    }
    Some(value)
}

/// `G = ½ log det(C + ε² I)` of the visibility-weighted bearings of the features at
/// `positions` (camera frame; `bearings` their angular errors, eq. 3.10) and `∂G/∂θ`
/// (module doc); `None` without visible weight.
pub(crate) fn coverage_objective(
    positions: &[Vector3<f64>],
    bearings: &[Vector2<f64>],
    visibility: &[(f64, Vector2<f64>)],
    epsilon_rad: f64,
) -> Option<(f64, Vector2<f64>)> {
    let total: f64 = visibility.iter().map(|(v, _)| v).sum();
    if total <= 0.0 {
        return None;
    }
    let mean = bearings
        .iter()
        .zip(visibility)
        .fold(Vector2::zeros(), |acc, (b, (v, _))| acc + b * *v)
        / total;
    let c = bearings
        .iter()
        .zip(visibility)
        .fold(Matrix2::zeros(), |acc, (b, (v, _))| {
            let d = b - mean;
            acc + d * d.transpose() * *v
        })
        / total;
    let regularised = c + Matrix2::identity() * (epsilon_rad * epsilon_rad);
    let a = regularised.try_inverse()?;
    let value = 0.5 * regularised.determinant().ln();
    // dG = ½ tr(A dC), dC = Σ_i [dv_i (d_i d_iᵀ − C) + v_i (dε_i d_iᵀ + d_i dε_iᵀ)] / V.
    let trace_ac = a.component_mul(&c).sum();
    let mut gradient = Vector2::zeros();
    for ((p, b), (v, dv)) in positions.iter().zip(bearings).zip(visibility) {
        let d = b - mean;
        let spread = 0.5 * ((d.transpose() * a * d)[0] - trace_ac);
        gradient += dv * spread + (error_rotation_jacobian(p).transpose() * (a * d)) * *v;
    }
    Some((value, gradient / total))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Vector6};

    fn fov() -> [f64; 2] {
        [98f64.to_radians(), 73f64.to_radians()]
    }

    /// The camera turned by θ about its x and y axes: a fixed point's new camera coordinates.
    fn turned(p: &Vector3<f64>, theta: [f64; 2]) -> Vector3<f64> {
        let r = Rotation3::new(Vector3::new(theta[0], theta[1], 0.0));
        r.inverse() * p
    }

    fn finite_difference(f: impl Fn([f64; 2]) -> f64) -> Vector2<f64> {
        let h = 1e-6;
        Vector2::new(
            (f([h, 0.0]) - f([-h, 0.0])) / (2.0 * h),
            (f([0.0, h]) - f([0.0, -h])) / (2.0 * h),
        )
    }

    fn points() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(0.3, -0.2, 2.0),
            Vector3::new(-1.0, 0.4, 3.0),
            Vector3::new(0.1, 0.1, 8.0),
            Vector3::new(1.5, 0.8, 2.5),
            Vector3::new(-0.4, -0.9, 1.2),
        ]
    }

    #[test]
    fn the_engage_gate_opens_as_the_view_runs_out_of_features() {
        let e = Engage {
            below: 25,
            full: 15,
        };
        assert_eq!(e.gate(25), 0.0);
        assert_eq!(e.gate(30), 0.0);
        assert_eq!(e.gate(20), 0.5);
        assert_eq!(e.gate(15), 1.0);
        assert_eq!(e.gate(3), 1.0);
    }

    #[test]
    fn visibility_gradient_is_the_derivative_over_rotations() {
        let vis = Visibility::from_field_of_view(fov());
        for p in points() {
            let (_, grad) = vis.at(&p);
            let numeric = finite_difference(|t| vis.at(&turned(&p, t)).0);
            assert!((grad - numeric).norm() < 1e-6, "{p}: {grad} vs {numeric}");
        }
        // Near the centre the scaled gradient is the angular error: the springs' direction.
        let p = Vector3::new(0.02, -0.03, 1.0);
        let (_, grad) = vis.at(&p);
        let h = vis.half_angle_rad();
        let error = super::super::angular_error(&p);
        for a in 0..2 {
            assert!((grad[a] * h[a] * h[a] / 2.0 - error[a]).abs() < 2e-3 * error[a].abs());
        }
        assert_eq!(vis.at(&Vector3::new(0.0, 0.0, -1.0)).0, 0.0);
        assert_eq!(vis.at(&Vector3::new(10.0, 0.0, 1.0)).0, 0.0);
    }

    /// The information computed a second way: finite differences of the measurement the
    /// model stands for — a point on the optical axis seen as (u, v, disparity) by a stereo
    /// pinhole pair with pixel noise σ (disparity √2 σ) — for a perturbed camera pose.
    #[test]
    fn stereo_information_is_the_pixel_models_on_the_axis() {
        let (f, b, sigma) = (278.0, 0.12, 0.5);
        let point_in_world = Vector3::new(0.0, 0.0, 3.0);
        let measure = |x: &Vector6<f64>| {
            let t = Vector3::new(x[0], x[1], x[2]);
            let r = Rotation3::new(Vector3::new(x[3], x[4], x[5]));
            let p = r.inverse() * (point_in_world - t);
            Vector3::new(f * p.x / p.z, f * p.y / p.z, f * b / p.z)
        };
        let mut jac = nalgebra::Matrix3x6::zeros();
        for k in 0..6 {
            let mut plus = Vector6::zeros();
            plus[k] = 1e-6;
            let column = (measure(&plus) - measure(&-plus)) / 2e-6;
            jac.set_column(k, &column);
        }
        let noise = Matrix3::from_diagonal(&Vector3::new(
            1.0 / (sigma * sigma),
            1.0 / (sigma * sigma),
            1.0 / (2.0 * sigma * sigma),
        ));
        let pixel_model = jac.transpose() * noise * jac;
        // In units of σ_b² = (σ / f)².
        let ours = stereo_information(&point_in_world, b) / ((sigma / f) * (sigma / f));
        assert!(
            (pixel_model - ours).norm() < 1e-6 * ours.norm(),
            "{pixel_model}\n{ours}"
        );
    }

    #[test]
    fn information_determinant_does_not_turn_with_the_camera() {
        let infos = |theta: [f64; 2]| -> Vec<Matrix6<f64>> {
            points()
                .iter()
                .map(|p| stereo_information(&turned(p, theta), 0.11))
                .collect()
        };
        let ones = vec![1.0; points().len()];
        let mut w = Vec::new();
        let f0 = information_objective(&infos([0.0; 2]), &ones, 1e-3, Objective::Pose, &mut w);
        let f1 = information_objective(&infos([0.3, -0.2]), &ones, 1e-3, Objective::Pose, &mut w);
        assert!((f0.unwrap() - f1.unwrap()).abs() < 1e-9);
    }

    /// `∂F/∂θ = Σ w_i ∂v_i/∂θ` against finite differences of `F` over camera rotations, for
    /// both objectives.
    #[test]
    fn information_gradient_matches_finite_differences() {
        let vis = Visibility::from_field_of_view(fov());
        for objective in [Objective::Pose, Objective::Position] {
            let value = |theta: [f64; 2]| {
                let turned: Vec<_> = points().iter().map(|p| turned(p, theta)).collect();
                let infos: Vec<_> = turned.iter().map(|p| stereo_information(p, 0.11)).collect();
                let v: Vec<_> = turned.iter().map(|p| vis.at(p).0).collect();
                information_objective(&infos, &v, 1e-3, objective, &mut Vec::new()).unwrap()
            };
            let infos: Vec<_> = points()
                .iter()
                .map(|p| stereo_information(p, 0.11))
                .collect();
            let at: Vec<_> = points().iter().map(|p| vis.at(p)).collect();
            let v: Vec<_> = at.iter().map(|a| a.0).collect();
            let mut w = Vec::new();
            information_objective(&infos, &v, 1e-3, objective, &mut w).unwrap();
            let grad = w
                .iter()
                .zip(&at)
                .fold(Vector2::zeros(), |acc, (w, (_, dv))| acc + dv * *w);
            let numeric = finite_difference(value);
            assert!(
                (grad - numeric).norm() < 1e-5 * numeric.norm().max(1.0),
                "{objective:?}: {grad} vs {numeric}"
            );
        }
    }

    #[test]
    fn coverage_gradient_matches_finite_differences() {
        let vis = Visibility::from_field_of_view(fov());
        let bearings = |ps: &[Vector3<f64>]| -> Vec<_> {
            ps.iter()
                .map(|p| super::super::angular_error(p).into())
                .collect()
        };
        let value = |theta: [f64; 2]| {
            let turned: Vec<_> = points().iter().map(|p| turned(p, theta)).collect();
            let v: Vec<_> = turned.iter().map(|p| vis.at(p)).collect();
            coverage_objective(&turned, &bearings(&turned), &v, 0.05)
                .unwrap()
                .0
        };
        let v: Vec<_> = points().iter().map(|p| vis.at(p)).collect();
        let (_, grad) = coverage_objective(&points(), &bearings(&points()), &v, 0.05).unwrap();
        let numeric = finite_difference(value);
        assert!((grad - numeric).norm() < 1e-5, "{grad} vs {numeric}");
    }

    /// The layouts: 25 stereo points in a 0.5 m cluster 3 m away against 25 spread
    /// over ±45° at 2–8 m. A trace would prefer the cluster; log det prefers the spread, and
    /// within the cluster each feature's marginal information is a fraction of a spread one's.
    #[test]
    fn log_det_prefers_spread_points_to_a_dense_cluster() {
        let cluster: Vec<_> = (0..25)
            .map(|k| {
                let (i, j) = ((k % 5) as f64, (k / 5) as f64);
                Vector3::new(-0.25 + 0.125 * i, -0.25 + 0.125 * j, 3.0)
            })
            .collect();
        let spread: Vec<_> = (0..25)
            .map(|k| {
                let (i, j) = ((k % 5) as f64, (k / 5) as f64);
                let (yaw, pitch) = (
                    (-45.0 + 22.5 * i).to_radians(),
                    (-30.0 + 15.0 * j).to_radians(),
                );
                let d = 2.0 + 1.5 * ((k * 7) % 5) as f64;
                Vector3::new(
                    yaw.sin() * pitch.cos(),
                    pitch.sin(),
                    yaw.cos() * pitch.cos(),
                ) * d
            })
            .collect();
        let score = |pts: &[Vector3<f64>], objective| {
            let infos: Vec<_> = pts.iter().map(|p| stereo_information(p, 0.12)).collect();
            let mut w = Vec::new();
            let f = information_objective(&infos, &[1.0; 25], 1e-6, objective, &mut w);
            let trace: f64 = infos.iter().map(|i| i.trace()).sum();
            (f.unwrap(), trace)
        };
        for objective in [Objective::Pose, Objective::Position] {
            let (f_cluster, trace_cluster) = score(&cluster, objective);
            let (f_spread, trace_spread) = score(&spread, objective);
            assert!(
                trace_cluster > trace_spread,
                "{trace_cluster} {trace_spread}"
            );
            assert!(
                f_spread > f_cluster + 1.0,
                "{objective:?}: {f_spread} {f_cluster}"
            );
            // The cluster and three of the spread points: each spread point's marginal
            // information is many cluster points' (they are redundant with each other).
            let mixed: Vec<_> = cluster.iter().chain(&spread[..3]).copied().collect();
            let infos: Vec<_> = mixed.iter().map(|p| stereo_information(p, 0.12)).collect();
            let mut w = Vec::new();
            information_objective(&infos, &[1.0; 28], 1e-6, objective, &mut w).unwrap();
            let cluster_mean = w[..25].iter().sum::<f64>() / 25.0;
            for lone in &w[25..] {
                assert!(
                    *lone > 5.0 * cluster_mean,
                    "{objective:?}: {lone} vs {cluster_mean}"
                );
            }
        }
    }
}
