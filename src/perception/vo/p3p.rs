//! P3P by Grunert's method: from three bearings in the camera and the three world points,
//! the up-to-four camera poses that map each point onto its bearing; and the polynomial
//! helpers it is built on (product, evaluation, real roots of a quartic).
//!
//! Invariants: degenerate configurations (collinear or coincident points, parallel or zero
//! bearings) give no or fewer solutions, never a panic; only poses with positive depths
//! along every bearing are returned. Polynomial coefficients are stored low to high. Units:
//! whatever the world points are in (metres in the VO); bearings are unitless.

use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};

/// P3P by Grunert's method (Haralick et al. 1994, with the quartic built here by polynomial
/// arithmetic rather than from tabulated coefficients): from three unit bearings in the
/// camera and the three world points, the up-to-four `cam_from_world` poses that map each
/// point onto its bearing. Degenerate configurations (collinear points, parallel bearings)
/// give no or fewer solutions, never a panic.
pub(crate) fn p3p(
    bearings: &[Vector3<f64>; 3],
    points_in_world: &[Vector3<f64>; 3],
) -> Vec<Isometry3<f64>> {
    let [x1, x2, x3] = *points_in_world;
    let y: Vec<Vector3<f64>> = bearings.iter().map(|b| b.normalize()).collect();
    if y.iter().any(|b| !b.iter().all(|v| v.is_finite())) {
        return Vec::new();
    }
    // Side lengths opposite each camera ray and the cosines of the angles between rays:
    // a = |x2 − x3| ↔ cos α = y2·y3, b = |x1 − x3| ↔ cos β = y1·y3, c = |x1 − x2| ↔ cos γ.
    let a2 = (x2 - x3).norm_squared();
    let b2 = (x1 - x3).norm_squared();
    let c2 = (x1 - x2).norm_squared();
    let (cos_a, cos_b, cos_g) = (y[1].dot(&y[2]), y[0].dot(&y[2]), y[0].dot(&y[1]));
    if b2.is_nan()
        || b2 <= 0.0
        || (x2 - x1).cross(&(x3 - x1)).norm_squared() < 1e-18 * (b2 * c2).max(1e-300)
    {
        return Vec::new();
    }
    // With depths s1, s2 = u s1, s3 = v s1 the law of cosines gives
    //   u² − 2uv cos α + v² = K1 (1 + v² − 2v cos β),   K1 = a²/b²
    //   u² − 2u cos γ + 1  = K2 (1 + v² − 2v cos β),   K2 = c²/b².
    // Their difference is linear in u: u = N(v) / (2 D(v)); substituting into the second
    // gives the quartic N² − 4 cos γ N D + 4 D² M = 0.
    let k1 = a2 / b2;
    let k2 = c2 / b2;
    let k = k1 - k2;
    let n_poly = [1.0 + k, -2.0 * k * cos_b, k - 1.0];
    let d_poly = [cos_g, -cos_a];
    let m_poly = [1.0 - k2, 2.0 * k2 * cos_b, -k2];
    let nn = poly_mul(&n_poly, &n_poly);
    let nd = poly_mul(&n_poly, &d_poly);
    let dd = poly_mul(&d_poly, &d_poly);
    let ddm = poly_mul(&dd, &m_poly);
    let mut quartic = [0.0; 5];
    for (i, q) in quartic.iter_mut().enumerate() {
        *q = nn.get(i).copied().unwrap_or(0.0) - 4.0 * cos_g * nd.get(i).copied().unwrap_or(0.0)
            + 4.0 * ddm.get(i).copied().unwrap_or(0.0);
    }
    let mut solutions = Vec::new();
    for &v in real_roots(&quartic).iter() {
        if v.is_nan() || v <= 0.0 {
            continue;
        }
        let d = poly_eval(&d_poly, v);
        if d.abs() < 1e-12 {
            continue;
        }
        let u = poly_eval(&n_poly, v) / (2.0 * d);
        let denominator = 1.0 + v * v - 2.0 * v * cos_b;
        if !(u > 0.0 && denominator > 0.0) {
            continue;
        }
        let s1 = (b2 / denominator).sqrt();
        let depths = polish_depths([s1, u * s1, v * s1], [a2, b2, c2], [cos_a, cos_b, cos_g]);
        if depths.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            continue;
        }
        let in_cam = [y[0] * depths[0], y[1] * depths[1], y[2] * depths[2]];
        if let Some(pose) = align_three_points(points_in_world, &in_cam) {
            solutions.push(pose);
        }
    }
    solutions
}

/// Newton iterations on the three law-of-cosines equations, to recover the accuracy the
/// quartic's root loses when it is ill-conditioned. Keeps the input if Newton does not help.
fn polish_depths(s: [f64; 3], sides_sq: [f64; 3], cosines: [f64; 3]) -> [f64; 3] {
    let [a2, b2, c2] = sides_sq;
    let [ca, cb, cg] = cosines;
    let f = |s: &Vector3<f64>| {
        Vector3::new(
            s[1] * s[1] + s[2] * s[2] - 2.0 * s[1] * s[2] * ca - a2,
            s[0] * s[0] + s[2] * s[2] - 2.0 * s[0] * s[2] * cb - b2,
            s[0] * s[0] + s[1] * s[1] - 2.0 * s[0] * s[1] * cg - c2,
        )
    };
    let mut s = Vector3::from(s);
    let mut residual = f(&s).norm();
    for _ in 0..5 {
        let j = Matrix3::new(
            0.0,
            2.0 * (s[1] - s[2] * ca),
            2.0 * (s[2] - s[1] * ca),
            2.0 * (s[0] - s[2] * cb),
            0.0,
            2.0 * (s[2] - s[0] * cb),
            2.0 * (s[0] - s[1] * cg),
            2.0 * (s[1] - s[0] * cg),
            0.0,
        );
        let Some(step) = j.lu().solve(&f(&s)) else {
            break;
        };
        let candidate = s - step;
        let candidate_residual = f(&candidate).norm();
        if candidate_residual.is_nan() || candidate_residual >= residual {
            break;
        }
        s = candidate;
        residual = candidate_residual;
    }
    [s[0], s[1], s[2]]
}

/// The rigid `cam_from_world` mapping three (non-collinear, exactly congruent) world points
/// onto their camera-frame positions, from the orthonormal frames the triangles span.
fn align_three_points(
    in_world: &[Vector3<f64>; 3],
    in_cam: &[Vector3<f64>; 3],
) -> Option<Isometry3<f64>> {
    let frame = |p: &[Vector3<f64>; 3]| -> Option<Matrix3<f64>> {
        let e1 = (p[1] - p[0]).try_normalize(1e-12)?;
        let e3 = (p[1] - p[0]).cross(&(p[2] - p[0])).try_normalize(1e-12)?;
        let e2 = e3.cross(&e1);
        Some(Matrix3::from_columns(&[e1, e2, e3]))
    };
    let world = frame(in_world)?;
    let cam = frame(in_cam)?;
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(cam * world.transpose());
    let rotation = UnitQuaternion::from_rotation_matrix(&rotation);
    let translation = in_cam[0] - rotation * in_world[0];
    Some(Isometry3::from_parts(
        Translation3::from(translation),
        rotation,
    ))
}

/// Coefficients low to high.
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn poly_eval(coefficients: &[f64], x: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, c| acc * x + c)
}

/// The most coefficients [`real_roots`] takes (degree 7; P3P's quartic has five).
const MAX_COEFFICIENTS: usize = 8;

/// Room for the knots and roots of [`real_roots`] of degree d: in exact arithmetic at most
/// d + 1 knots, but a root found at the bound as well as just inside it adds one per level
/// of the recursion (at most 2d − 1 in all), so twice the coefficients.
const FEW: usize = 2 * MAX_COEFFICIENTS;

/// A few numbers, on the stack: the coefficients, knots and roots of [`real_roots`], which
/// RANSAC calls thousands of times a second (as `Vec`s they were a quarter of the rail
/// run's allocations). Reads as a slice.
#[derive(Clone, Copy)]
struct Few {
    values: [f64; FEW],
    len: usize,
}

impl Few {
    const fn new() -> Self {
        Few {
            values: [0.0; FEW],
            len: 0,
        }
    }

    fn push(&mut self, x: f64) {
        self.values[self.len] = x;
        self.len += 1;
    }

    fn pop(&mut self) {
        self.len -= 1;
    }

    /// Removes consecutive repeats (`==`), as `Vec::dedup`.
    fn dedup(&mut self) {
        let mut kept = 0;
        for i in 0..self.len {
            if kept == 0 || self.values[i] != self.values[kept - 1] {
                self.values[kept] = self.values[i];
                kept += 1;
            }
        }
        self.len = kept;
    }
}

impl std::ops::Deref for Few {
    type Target = [f64];

    fn deref(&self) -> &[f64] {
        &self.values[..self.len]
    }
}

impl std::fmt::Debug for Few {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

/// The real roots of a polynomial (coefficients low to high, at most
/// [`MAX_COEFFICIENTS`]), ascending. The roots of the
/// derivative split the line into monotone pieces, each bracketing at most one root, which
/// bisection then finds to full precision. Robust and branch-free of special cases, at the
/// cost of missing roots of even multiplicity (tangent roots: degenerate P3P geometry),
/// unless the derivative's root itself evaluates to zero.
fn real_roots(coefficients: &[f64]) -> Few {
    assert!(coefficients.len() <= MAX_COEFFICIENTS, "degree above 7");
    let scale = coefficients.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return Few::new();
    }
    let mut c = Few::new();
    for x in coefficients {
        c.push(x / scale);
    }
    // A vanishing leading coefficient lowers the degree (and sends a root to infinity).
    while c.len() > 1 && c[c.len() - 1].abs() < 1e-14 {
        c.pop();
    }
    let degree = c.len() - 1;
    if degree == 0 {
        return Few::new();
    }
    if degree == 1 {
        let mut root = Few::new();
        root.push(-c[0] / c[1]);
        return root;
    }
    // Cauchy's bound: every root lies within 1 + max |c_i / c_n|.
    let lead = c[degree];
    let bound = 1.0
        + c[..degree]
            .iter()
            .fold(0.0f64, |m, x| m.max((x / lead).abs()));
    let mut derivative = Few::new();
    for i in 1..=degree {
        derivative.push(c[i] * i as f64);
    }
    let mut knots = Few::new();
    knots.push(-bound);
    for &x in real_roots(&derivative).iter() {
        if x.abs() < bound {
            knots.push(x);
        }
    }
    knots.push(bound);
    let mut roots = Few::new();
    for w in knots.windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        let (mut f_lo, f_hi) = (poly_eval(&c, lo), poly_eval(&c, hi));
        if f_lo == 0.0 {
            roots.push(lo);
            continue;
        }
        if f_lo.signum() == f_hi.signum() {
            continue;
        }
        // Safeguarded Newton: a Newton step while it stays inside the bracket, else
        // bisection. The bracket shrinks every iteration, so it converges like bisection
        // at worst and quadratically near a simple root (a handful of steps instead of
        // the ~60 of pure bisection; P3P runs this inside RANSAC).
        let mut x = 0.5 * (lo + hi);
        for _ in 0..200 {
            let f = poly_eval(&c, x);
            if f == 0.0 {
                lo = x;
                hi = x;
                break;
            }
            if f.signum() == f_lo.signum() {
                lo = x;
                f_lo = f;
            } else {
                hi = x;
            }
            let d = poly_eval(&derivative, x);
            let newton = x - f / d;
            let next = if d != 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if next <= lo || next >= hi || (next - x).abs() <= 4.0 * f64::EPSILON * x.abs() {
                lo = next.clamp(lo, hi);
                hi = lo;
                break;
            }
            x = next;
        }
        roots.push(0.5 * (lo + hi));
    }
    if poly_eval(&c, bound) == 0.0 {
        roots.push(bound);
    }
    roots.dedup();
    roots
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use crate::perception::vo::fixtures::{pose_error, random_pose};

    #[test]
    fn real_roots_of_a_quartic_with_four_roots() {
        // (x + 2)(x − 0.5)(x − 1)(x − 3), expanded low to high.
        let p = poly_mul(
            &poly_mul(&[2.0, 1.0], &[-0.5, 1.0]),
            &poly_mul(&[-1.0, 1.0], &[-3.0, 1.0]),
        );
        let roots = real_roots(&p);
        assert_eq!(roots.len(), 4, "{roots:?}");
        for (r, expected) in roots.iter().zip([-2.0, 0.5, 1.0, 3.0]) {
            assert!((r - expected).abs() < 1e-12, "{roots:?}");
        }
        // x² + 1 has none; a constant has none; zeros have none.
        assert!(real_roots(&[1.0, 0.0, 1.0]).is_empty());
        assert!(real_roots(&[3.0]).is_empty());
        assert!(real_roots(&[0.0, 0.0]).is_empty());
    }

    #[test]
    fn p3p_on_exact_data_returns_the_true_pose_among_its_solutions() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for trial in 0..200 {
            let cam_from_world = random_pose(&mut rng);
            let points_in_cam: [Vector3<f64>; 3] = std::array::from_fn(|_| {
                Vector3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(1.0..10.0),
                )
            });
            let bearings = points_in_cam.map(|p| p.normalize());
            let points_in_world = points_in_cam.map(|p| {
                cam_from_world
                    .inverse_transform_point(&Point3::from(p))
                    .coords
            });
            let solutions = p3p(&bearings, &points_in_world);
            assert!(solutions.len() <= 4);
            let best = solutions
                .iter()
                .map(|s| {
                    let (dt, dr) = pose_error(s, &cam_from_world);
                    dt.max(dr)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1e-9,
                "trial {trial}: best error {best:e} of {solutions:?}"
            );
            // Every solution maps each world point onto its bearing.
            for s in &solutions {
                for (x, y) in points_in_world.iter().zip(&bearings) {
                    let p = (s * Point3::from(*x)).coords;
                    assert!(p.z > 0.0 && (p.normalize() - y).norm() < 1e-7);
                }
            }
        }
    }

    #[test]
    fn p3p_degenerate_inputs_give_no_solution() {
        let y = [
            Vector3::z(),
            Vector3::new(0.1, 0.0, 1.0),
            Vector3::new(0.0, 0.1, 1.0),
        ];
        let collinear = [Vector3::zeros(), Vector3::x(), Vector3::x() * 2.0];
        assert!(p3p(&y, &collinear).is_empty());
        let coincident = [Vector3::x(); 3];
        assert!(p3p(&y, &coincident).is_empty());
        let zero_bearings = [Vector3::zeros(); 3];
        assert!(p3p(&zero_bearings, &[Vector3::x(), Vector3::y(), Vector3::z()]).is_empty());
    }
}
