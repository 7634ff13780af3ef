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
//! - **hand-over** ([`Handover`]): the gaze holds a view, as the baseline does, until
//!   another beats it. At each sample the views on a grid of offsets about the current one
//!   (±`search_rad`, `search_steps` a side) are valued by the information policy's `F` of the
//!   features, the same `Λ_i` serving every offset (a rotation turns `M` and leaves its
//!   determinant); the best becomes the held view only when it beats the held one by
//!   `margin` and at least `min_tracks` features (the VO's minimum inliers and a margin)
//!   stay inside the image at each quarter of the way. A reference moves toward the held
//!   view at most at `max_rate_rad_s`, so that KLT keeps up: `f (1 + x²) |ω| Δt ≤ d_KLT` at
//!   the image's edge `x`. The springs' full stiffness pulls the camera toward the
//!   reference, on the same dynamics. Sampling with one spring, not a gradient: a gradient
//!   never stands still, and standing still is what keeps tracks young (the engage note
//!   below); hysteresis needs a value to compare, which sampling has. It sees only the
//!   features it is given (the tracks): it can keep a receding patch in view, not find one
//!   it has never seen.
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
    Handover(Handover),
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
            Policy::Handover(_) => "handover",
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

/// The hand-over policy's parameters (module doc).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Handover {
    /// How a view is valued: the information policy's `F`.
    pub information: Information,
    /// A view must beat the held one's `F` by this much before the gaze turns to it, ln
    /// units (1: the determinant e times larger).
    pub margin: f64,
    /// n_min: features that must stay inside the image at every quarter of the way.
    pub min_tracks: usize,
    /// The views searched: offsets on a square grid of `search_steps` points per camera
    /// axis over ±`search_rad` about the current view.
    pub search_rad: f64,
    pub search_steps: usize,
    /// The fastest the held view moves, rad/s: KLT's reach per frame `d_KLT` over the image
    /// motion of a rotation at the image's edge, `f (1 + x²)` px per rad, times the frame
    /// rate (the experiment file gives `d_KLT`; the profile f, x and the rate).
    pub max_rate_rad_s: f64,
}

/// The most grid points per axis a hand-over searches (31² views a sample at most).
pub const MAX_SEARCH_STEPS: usize = 31;

/// Work space of [`handover_choice`], kept so that an update allocates nothing.
#[derive(Default)]
pub(crate) struct HandoverScratch {
    turned: Vec<Vector3<f64>>,
    plain: Vec<f64>,
}

/// The points at `positions` (camera frame) seen from the camera turned by `offset` (about
/// its x and y axes, rad).
fn turned_by(positions: &[Vector3<f64>], offset: &Vector2<f64>, out: &mut Vec<Vector3<f64>>) {
    let r = nalgebra::Rotation3::new(Vector3::new(offset.x, offset.y, 0.0));
    out.clear();
    out.extend(positions.iter().map(|p| r.inverse_transform_vector(p)));
}

/// The visibilities of the points at `positions` from the camera turned by `offset`, into
/// `scratch.plain`; how many lie inside that view.
fn turned_visibilities(
    positions: &[Vector3<f64>],
    visibility: &Visibility,
    offset: &Vector2<f64>,
    scratch: &mut HandoverScratch,
) -> usize {
    turned_by(positions, offset, &mut scratch.turned);
    scratch.plain.clear();
    scratch
        .plain
        .extend(scratch.turned.iter().map(|p| visibility.value(p)));
    scratch.plain.iter().filter(|v| **v > 0.0).count()
}

/// `F` of the view turned by `offset`, and how many of the points lie inside it. Each
/// `Λ_i` turns with the camera (`Λ₀ = prior · I` is isotropic), and a rotation leaves the
/// determinant, and the Schur complement's, as it is: only the visibilities change, so the
/// `infos` of the current view serve every offset.
fn view_value(
    information: &Information,
    positions: &[Vector3<f64>],
    infos: &[Matrix6<f64>],
    visibility: &Visibility,
    offset: &Vector2<f64>,
    scratch: &mut HandoverScratch,
) -> (Option<f64>, usize) {
    let inside = turned_visibilities(positions, visibility, offset, scratch);
    let value = information_value(
        infos,
        &scratch.plain,
        information.prior,
        information.objective,
    );
    (value, inside)
}

/// The hand-over's choice at one sample: among the grid's offsets (camera axes, rad, from
/// the current view) the one whose view holds the most information, when it beats the held
/// view's (at `held`, likewise an offset) by the margin and at least `min_tracks` of the
/// features (or all in view now, if fewer) stay in view at a quarter, half, three quarters
/// and the whole of the way there; `None` to keep the held view.
pub(crate) fn handover_choice(
    handover: &Handover,
    positions: &[Vector3<f64>],
    infos: &[Matrix6<f64>],
    visibility: &Visibility,
    held: &Vector2<f64>,
    scratch: &mut HandoverScratch,
) -> Option<Vector2<f64>> {
    let info = &handover.information;
    let (held_value, _) = view_value(info, positions, infos, visibility, held, scratch);
    let held_value = held_value.unwrap_or(f64::NEG_INFINITY);
    let n = handover.search_steps.max(1);
    let step = if n > 1 {
        2.0 * handover.search_rad / (n - 1) as f64
    } else {
        0.0
    };
    // The best view, and how many points lie inside it; the current view's count (offset
    // 0, on the grid when `search_steps` is odd).
    let mut best: Option<(f64, Vector2<f64>, usize)> = None;
    let mut now = None;
    for i in 0..n {
        for j in 0..n {
            // About the centre, so that an odd grid holds the current view exactly.
            let half = (n - 1) as f64 / 2.0;
            let offset = Vector2::new(step * (i as f64 - half), step * (j as f64 - half));
            let (value, inside) = view_value(info, positions, infos, visibility, &offset, scratch);
            if offset == Vector2::zeros() {
                now = Some(inside);
            }
            if let Some(value) = value
                && best.is_none_or(|(b, _, _)| value > b)
            {
                best = Some((value, offset, inside));
            }
        }
    }
    let (value, offset, at_best) = best?;
    if !(value > held_value + handover.margin) {
        return None;
    }
    // A view already short of `min_tracks` may turn, but not lose one on the way. The way
    // needs only the counts, not the information.
    let now = now
        .unwrap_or_else(|| turned_visibilities(positions, visibility, &Vector2::zeros(), scratch));
    let required = handover.min_tracks.min(now);
    let kept = at_best >= required
        && [0.25, 0.5, 0.75].iter().all(|s| {
            turned_visibilities(positions, visibility, &(offset * *s), scratch) >= required
        });
    kept.then_some(offset)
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
    /// Per axis, a tangent a little beyond the half angle's: a point whose image-plane
    /// coordinate exceeds it is outside for certain, with no arctangent (the hand-over
    /// values 49 views a sample). The margin (1e-9, relative) is far above the arctangent's
    /// rounding, so a point it passes gets the same visibility, bit for bit, as before.
    outside_tan: [f64; 2],
}

impl Visibility {
    /// From the full (horizontal, vertical) field of view, radians.
    pub(crate) fn from_field_of_view(full_rad: [f64; 2]) -> Visibility {
        let half_angle_rad = [full_rad[1] / 2.0, full_rad[0] / 2.0];
        let outside = |h: f64| {
            if h < std::f64::consts::FRAC_PI_2 {
                h.tan() * (1.0 + 1e-9)
            } else {
                f64::INFINITY
            }
        };
        Visibility {
            half_angle_rad,
            outside_tan: half_angle_rad.map(outside),
        }
    }

    /// `v` at `p` (camera frame), without its gradient: 0 at once for a point outside by
    /// the tangents, else [`Visibility::at_error`]'s value.
    pub(crate) fn value(&self, p: &Vector3<f64>) -> f64 {
        if p.z <= 0.0
            || p.y.abs() > self.outside_tan[0] * p.z
            || p.x.abs() > self.outside_tan[1] * p.z
        {
            return 0.0;
        }
        self.at_error(p, &super::angular_error(p)).0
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

/// `M = Λ₀ + Σ_i v_i Λ_i`, `Λ₀ = prior · I`.
fn information_matrix(infos: &[Matrix6<f64>], visibility: &[f64], prior: f64) -> Matrix6<f64> {
    let mut m = Matrix6::identity() * prior;
    // A point out of view adds zeros: skipped, the sum is the same bit for bit.
    for (info, v) in infos.iter().zip(visibility).filter(|(_, v)| **v != 0.0) {
        m += info * *v;
    }
    m
}

/// `log det` from a Cholesky factor's diagonal.
fn log_det<const N: usize>(l: &nalgebra::SMatrix<f64, N, N>) -> f64 {
    2.0 * (0..N).map(|i| l[(i, i)].ln()).sum::<f64>()
}

/// `F` alone (no weights: what the hand-over compares); `None` as below.
fn information_value(
    infos: &[Matrix6<f64>],
    visibility: &[f64],
    prior: f64,
    objective: Objective,
) -> Option<f64> {
    let m = information_matrix(infos, visibility, prior);
    let value = log_det(&m.cholesky()?.l());
    match objective {
        Objective::Pose => Some(value),
        Objective::Position => {
            let rot = m.fixed_view::<3, 3>(3, 3).into_owned().cholesky()?;
            Some(value - log_det(&rot.l()))
        }
    }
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
    let m = information_matrix(infos, visibility, prior);
    let full = m.cholesky()?;
    let m_inv = full.inverse();
    let mut value = log_det(&full.l());
    weights.clear();
    let trace_product = |a: &Matrix6<f64>, b: &Matrix6<f64>| a.component_mul(b).sum();
    match objective {
        Objective::Pose => weights.extend(infos.iter().map(|info| trace_product(&m_inv, info))),
        Objective::Position => {
            let rot = m.fixed_view::<3, 3>(3, 3).into_owned().cholesky()?;
            let rot_inv = rot.inverse();
            value -= log_det(&rot.l());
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

/// The information policy's default prior (`[controller.information] prior`), which the
/// view measures use too.
pub const DEFAULT_PRIOR: f64 = 1e-3;
/// The coverage term's default ε (`[controller.coverage] epsilon_rad`), which the view
/// measures use too, rad.
pub const DEFAULT_EPSILON_RAD: f64 = 0.05;

/// How one camera frame's features serve the VO, by the policies' own definitions (module
/// doc): the coverage term's `G` and the information policy's `F`, pose and position, each
/// through the same smooth visibility. The analysis measures every run so, whatever its
/// policy, with the default ε and prior, so that runs compare (issue 25, item 2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewMeasures {
    /// `G = ½ log det(C + ε² I)` of the bearings, ln rad²; `None` without a visible feature.
    pub coverage: Option<f64>,
    /// `F = log det(Λ₀ + Σ v_i Λ_i)` of the pose information, ln of σ_b² units.
    pub pose_information: Option<f64>,
    /// `F` of the translation's marginal information (the Schur complement).
    pub position_information: Option<f64>,
}

/// The camera a view is measured with: its field of view (the visibility) and its stereo
/// baseline (the information).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewMeasure {
    visibility: Visibility,
    baseline_m: f64,
}

impl ViewMeasure {
    /// From the full (horizontal, vertical) field of view, rad, and the stereo baseline, m.
    pub fn new(field_of_view_rad: [f64; 2], baseline_m: f64) -> ViewMeasure {
        ViewMeasure {
            visibility: Visibility::from_field_of_view(field_of_view_rad),
            baseline_m,
        }
    }

    /// The measures of the features at `positions` (camera frame, m).
    pub fn of(&self, positions: &[Vector3<f64>]) -> ViewMeasures {
        let errors: Vec<[f64; 2]> = positions.iter().map(super::angular_error).collect();
        let visibility: Vec<(f64, Vector2<f64>)> = positions
            .iter()
            .zip(&errors)
            .map(|(p, e)| self.visibility.at_error(p, e))
            .collect();
        let bearings: Vec<Vector2<f64>> = errors.iter().map(|e| Vector2::from(*e)).collect();
        let infos: Vec<Matrix6<f64>> = positions
            .iter()
            .map(|p| stereo_information(p, self.baseline_m))
            .collect();
        let plain: Vec<f64> = visibility.iter().map(|v| v.0).collect();
        let information = |objective| information_value(&infos, &plain, DEFAULT_PRIOR, objective);
        ViewMeasures {
            coverage: coverage_objective(positions, &bearings, &visibility, DEFAULT_EPSILON_RAD)
                .map(|(g, _)| g),
            pose_information: information(Objective::Pose),
            position_information: information(Objective::Position),
        }
    }
}

/// A hand-over for tests: the default grid, the pose objective, a 0.3 rad/s cap.
#[cfg(test)]
pub(crate) fn test_handover(margin: f64, min_tracks: usize) -> Handover {
    Handover {
        information: Information {
            objective: Objective::Pose,
            baseline_m: 0.11,
            prior: 1e-3,
        },
        margin,
        min_tracks,
        search_rad: 0.6,
        search_steps: 7,
        max_rate_rad_s: 0.3,
    }
}

/// A test layout (camera frame, m): 25 points of a patch at the very right edge of a 98°
/// view (yaw 43° to 47°, pitch ±10°, 3 m) and one point at the left edge (−46°, 10 m).
#[cfg(test)]
pub(crate) fn edge_and_lone_point() -> Vec<Vector3<f64>> {
    let mut points: Vec<_> = (0..25)
        .map(|k| {
            let (i, j) = ((k % 5) as f64, (k / 5) as f64);
            let (yaw, pitch) = ((43.0 + i).to_radians(), (-10.0 + 5.0 * j).to_radians());
            Vector3::new(yaw.sin(), pitch.sin(), yaw.cos()) * 3.0
        })
        .collect();
    let lone = (-46f64).to_radians();
    points.push(Vector3::new(lone.sin(), 0.0, lone.cos()) * 10.0);
    points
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

    #[test]
    fn the_tangent_shortcut_gives_the_same_visibility_bit_for_bit() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        // The rail lens, a narrow one and a wide one (180° across: no tangent bound).
        for full in [fov(), [0.05, 0.04], [std::f64::consts::PI, 2.0]] {
            let vis = Visibility::from_field_of_view(full);
            let h = vis.half_angle_rad();
            let mut outside = 0;
            for _ in 0..20_000 {
                // Angles about each edge (within ±1e-6 rad of it for a quarter of them).
                let edge = |rng: &mut rand_chacha::ChaCha8Rng, h: f64| {
                    let a = if rng.random_bool(0.25) {
                        h + rng.random_range(-1e-6..1e-6)
                    } else {
                        rng.random_range(0.0..1.5 * h)
                    };
                    if rng.random_bool(0.5) { a } else { -a }
                };
                let (ex, ey) = (edge(&mut rng, h[0]), edge(&mut rng, h[1]));
                let z = rng.random_range(-0.2..5.0);
                let p = Vector3::new(ey.tan() * z, -ex.tan() * z, z);
                let slow = vis.at_error(&p, &super::super::angular_error(&p)).0;
                assert_eq!(vis.value(&p).to_bits(), slow.to_bits(), "{p:?}");
                outside += usize::from(slow == 0.0);
            }
            // Both kinds were tried.
            assert!((2_000..18_000).contains(&outside), "{outside}");
        }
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

    /// 25 points in a 0.5 m square cluster 3 m ahead.
    fn cluster() -> Vec<Vector3<f64>> {
        (0..25)
            .map(|k| {
                let (i, j) = ((k % 5) as f64, (k / 5) as f64);
                Vector3::new(-0.25 + 0.125 * i, -0.25 + 0.125 * j, 3.0)
            })
            .collect()
    }

    /// 25 points spread over ±45° of yaw and ±30° of pitch at 2–8 m.
    fn spread() -> Vec<Vector3<f64>> {
        (0..25)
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
            .collect()
    }

    /// The view measures computed a second way: the coverage from its definition written out
    /// (bearings by atan2, the visibility's product, the weighted covariance), the position
    /// information as `−log det` of the translation block of `M⁻¹` (the measures take the
    /// Schur complement as `log det M − log det M_θθ`). A feature outside the image adds
    /// nothing; a view without features has the prior's information and no coverage.
    #[test]
    fn view_measures_are_the_objectives_computed_a_second_way() {
        let fov = fov();
        let measure = ViewMeasure::new(fov, 0.12);
        let h = [fov[1] / 2.0, fov[0] / 2.0];
        for points in [points(), cluster(), spread()] {
            let m = measure.of(&points);
            let bearing = |p: &Vector3<f64>| [(-p.y).atan2(p.z), p.x.atan2(p.z)];
            let v: Vec<f64> = points
                .iter()
                .map(|p| {
                    let r = bearing(p).map(f64::abs);
                    if p.z > 0.0 && r[0] < h[0] && r[1] < h[1] {
                        (1.0 - (r[0] / h[0]).powi(2)) * (1.0 - (r[1] / h[1]).powi(2))
                    } else {
                        0.0
                    }
                })
                .collect();
            let total: f64 = v.iter().sum();
            let mean = points.iter().zip(&v).fold([0.0; 2], |a, (p, w)| {
                let e = bearing(p);
                [a[0] + w * e[0] / total, a[1] + w * e[1] / total]
            });
            let mut c = [[0.0; 2]; 2];
            for (p, w) in points.iter().zip(&v) {
                let e = bearing(p);
                let d = [e[0] - mean[0], e[1] - mean[1]];
                for (i, row) in c.iter_mut().enumerate() {
                    for (j, cell) in row.iter_mut().enumerate() {
                        *cell += w * d[i] * d[j] / total;
                    }
                }
            }
            let eps2 = DEFAULT_EPSILON_RAD * DEFAULT_EPSILON_RAD;
            let coverage = 0.5 * ((c[0][0] + eps2) * (c[1][1] + eps2) - c[0][1] * c[1][0]).ln();
            assert!((m.coverage.unwrap() - coverage).abs() < 1e-9);
            let mut info = Matrix6::identity() * DEFAULT_PRIOR;
            for (p, w) in points.iter().zip(&v) {
                info += stereo_information(p, 0.12) * *w;
            }
            let pose = info.determinant().ln();
            let position = -info
                .try_inverse()
                .unwrap()
                .fixed_view::<3, 3>(0, 0)
                .determinant()
                .ln();
            assert!((m.pose_information.unwrap() - pose).abs() < 1e-6 * pose.abs());
            assert!((m.position_information.unwrap() - position).abs() < 1e-6 * position.abs());
            // Behind the camera, and just outside the image's right edge.
            let mut more = points.clone();
            more.push(Vector3::new(0.2, 0.1, -2.0));
            more.push(Vector3::new((h[1] + 0.01).tan() * 3.0, 0.0, 3.0));
            assert_eq!(measure.of(&more), m);
        }
        let empty = measure.of(&[]);
        assert_eq!(empty.coverage, None);
        assert!((empty.pose_information.unwrap() - 6.0 * DEFAULT_PRIOR.ln()).abs() < 1e-9);
        assert!((empty.position_information.unwrap() - 3.0 * DEFAULT_PRIOR.ln()).abs() < 1e-9);
        // The layouts through the image: spread beats the cluster on every measure.
        let (c, s) = (measure.of(&cluster()), measure.of(&spread()));
        assert!(
            s.coverage.unwrap() > c.coverage.unwrap() + 1.0,
            "{s:?} {c:?}"
        );
        assert!(s.pose_information.unwrap() > c.pose_information.unwrap() + 1.0);
        assert!(s.position_information.unwrap() > c.position_information.unwrap() + 1.0);
    }

    /// A turned view's `F` needs only the turned points' visibilities: the same as `F` with
    /// each point's information computed again in the turned camera.
    #[test]
    fn a_turned_views_information_needs_only_the_visibilities() {
        let visibility = Visibility::from_field_of_view(fov());
        let mut scratch = HandoverScratch::default();
        for objective in [Objective::Pose, Objective::Position] {
            let info = Information {
                objective,
                baseline_m: 0.12,
                prior: 1e-3,
            };
            for points in [points(), spread()] {
                let infos: Vec<_> = points.iter().map(|p| stereo_information(p, 0.12)).collect();
                for offset in [[0.0, 0.0], [0.3, -0.2], [-0.5, 0.4], [0.1, 0.6]] {
                    let (value, inside) = view_value(
                        &info,
                        &points,
                        &infos,
                        &visibility,
                        &Vector2::from(offset),
                        &mut scratch,
                    );
                    let seen: Vec<_> = points.iter().map(|p| turned(p, offset)).collect();
                    let v: Vec<f64> = seen.iter().map(|p| visibility.at(p).0).collect();
                    let again: Vec<_> = seen.iter().map(|p| stereo_information(p, 0.12)).collect();
                    let mut w = Vec::new();
                    let second =
                        information_objective(&again, &v, 1e-3, objective, &mut w).unwrap();
                    let value = value.unwrap();
                    assert!(
                        (value - second).abs() < 1e-9 * second.abs().max(1.0),
                        "{objective:?} {offset:?}: {value} vs {second}"
                    );
                    assert_eq!(inside, v.iter().filter(|v| **v > 0.0).count());
                }
            }
        }
    }

    /// The hand-over's choice: the best view when it beats the held one by the margin and
    /// enough features stay in view on the way; else none.
    #[test]
    fn a_handover_needs_its_margin_and_the_tracks_on_the_way() {
        let visibility = Visibility::from_field_of_view(fov());
        // A patch at the right edge of the view (yaw 40° of 49°), 3 m away.
        let patch: Vec<_> = (0..16)
            .map(|k| {
                let (i, j) = ((k % 4) as f64, (k / 4) as f64);
                let (yaw, pitch) = ((36.0 + 2.5 * i).to_radians(), (-4.0 + 2.5 * j).to_radians());
                Vector3::new(yaw.sin(), pitch.sin(), yaw.cos()) * 3.0
            })
            .collect();
        let infos: Vec<_> = patch.iter().map(|p| stereo_information(p, 0.12)).collect();
        let handover = test_handover;
        let mut scratch = HandoverScratch::default();
        let here = Vector2::zeros();
        let mut choose = |h: &Handover, held: &Vector2<f64>| {
            handover_choice(h, &patch, &infos, &visibility, held, &mut scratch)
        };
        // Toward the patch: a turn about the camera's y axis by a positive angle.
        let chosen = choose(&handover(1.0, 16), &here).expect("a better view");
        assert!(chosen.y > 0.3 && chosen.x.abs() < 0.25, "{chosen:?}");
        // Held there already: nothing beats it.
        assert_eq!(choose(&handover(1.0, 16), &chosen), None);
        // A margin no view reaches.
        assert_eq!(choose(&handover(1e3, 16), &here), None);
        // A view already short of min_tracks may turn if it loses none on the way.
        assert_eq!(choose(&handover(1.0, 20), &here), Some(chosen));

        // A patch at the very edge (yaw 43° to 47°) and one point at the other (−46°,
        // 10 m): centring the patch is worth more (F +3.5) than the point it loses on the
        // way. With 25 tracks asked for the turn is taken; with all 26, refused.
        let both = edge_and_lone_point();
        let infos: Vec<_> = both.iter().map(|p| stereo_information(p, 0.12)).collect();
        let turn = handover_choice(
            &handover(1.0, 25),
            &both,
            &infos,
            &visibility,
            &here,
            &mut scratch,
        )
        .expect("a better view");
        assert!(turn.y > 0.3, "{turn:?}");
        assert_eq!(
            handover_choice(
                &handover(1.0, 26),
                &both,
                &infos,
                &visibility,
                &here,
                &mut scratch
            ),
            None
        );
    }

    /// The layouts: 25 stereo points in a 0.5 m cluster 3 m away against 25 spread
    /// over ±45° at 2–8 m. A trace would prefer the cluster; log det prefers the spread, and
    /// within the cluster each feature's marginal information is a fraction of a spread one's.
    #[test]
    fn log_det_prefers_spread_points_to_a_dense_cluster() {
        let (cluster, spread) = (cluster(), spread());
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
