//! Drift-free tracking: each track keeps the patch it was anchored on (where it was
//! detected, or last re-anchored), and every frame its frame-to-frame Lucas–Kanade
//! position is refined against that patch rather than against the last frame's. Tracking
//! from frame to frame alone lets each frame's small error add up (a random walk: in the
//! rail run about a tenth of a pixel a frame, 1.3 px at the median over a run); aligning
//! to a fixed reference patch, as SVO's feature alignment and ROVIO's multilevel patches
//! do, keeps a long track's error that of one alignment.
//!
//! The alignment is inverse-compositional Lucas–Kanade (Baker & Matthews) of an affine
//! warp from the patch to the image, with the patch's brightness offset removed (both
//! windows mean-free): the view of a surface patch changes as the camera moves along it
//! and turns (perspective, to first order affine), and a translation alone, aligned to an
//! old view, drifts with that change (in the rail run it halved the error at best). The
//! template's steepest-descent images and 6 × 6 Hessian are computed once, at anchoring;
//! the warp's linear part is kept from frame to frame, its translation starts at the
//! frame-to-frame position. An alignment that does not converge, moves more than
//! [`AnchorConfig::max_shift_px`] from the frame-to-frame position, distorts the patch
//! beyond a plausible view (area halved or doubled, shear beyond 0.6), or leaves a mean
//! absolute residual above [`AnchorConfig::max_residual_dn`] (blur, occlusion, a view
//! changed too far) re-anchors the track on its current patch at the frame-to-frame
//! position: drift accumulates only at re-anchorings.
//!
//! Coordinates are optical-flow-lk's (the centre of pixel (u, v) at (u, v)). Units:
//! pixels, grey levels (DN).

use nalgebra::{Matrix2, Matrix3, Matrix6, Vector6};

use super::stereo::Plane;

/// How tracks are aligned to their anchor patch (`[tracker.anchor]` of a rail experiment).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct AnchorConfig {
    /// Half the side of the square patch, px (7 → 15 × 15).
    pub half_window_px: usize,
    /// Gauss–Newton iterations at most.
    pub max_iterations: usize,
    /// The refined position may lie at most this far from the frame-to-frame one, px.
    pub max_shift_px: f64,
    /// Largest mean absolute residual after alignment, DN.
    pub max_residual_dn: f64,
}

impl Default for AnchorConfig {
    fn default() -> Self {
        AnchorConfig {
            half_window_px: 7,
            max_iterations: 15,
            max_shift_px: 2.0,
            max_residual_dn: 12.0,
        }
    }
}

/// A track's reference patch with what the alignment needs of it, and the patch's
/// current shape in the image.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct Anchor {
    /// The mean-free patch, row by row.
    template: Vec<f64>,
    /// Per pixel of the patch, its steepest-descent row ∇T · ∂W/∂p for the affine warp's
    /// parameters (a, c, b, d, tx, ty) (module doc).
    steepest: Vec<[f64; 6]>,
    /// The inverse of Σ sdᵀ sd.
    inverse_hessian: Matrix6<f64>,
    /// The linear part of the warp from patch to image (identity when anchored): how the
    /// patch's view has changed since.
    shape: Matrix2<f64>,
}

/// Whether (x, y) leaves room for the patch (spread by `shape`) and its border.
fn fits(plane: Plane, x: f64, y: f64, half: usize, shape: &Matrix2<f64>) -> bool {
    let spread = shape.abs().column_sum().max().max(1.0);
    let reach = half as f64 * spread + 2.0;
    x >= reach
        && y >= reach
        && x <= plane.width as f64 - 1.0 - reach
        && y <= plane.height as f64 - 1.0 - reach
}

impl Anchor {
    /// The anchor at (x, y) of `plane`; `None` near the border or where the patch is too
    /// flat to align.
    pub(super) fn at(plane: Plane, x: f64, y: f64, config: &AnchorConfig) -> Option<Anchor> {
        let half = config.half_window_px;
        if !fits(plane, x, y, half, &Matrix2::identity()) {
            return None;
        }
        let r = half as i64;
        let n = (2 * half + 1).pow(2);
        let mut template = Vec::with_capacity(n);
        let mut steepest = Vec::with_capacity(n);
        let mut hessian = Matrix6::zeros();
        for j in -r..=r {
            for i in -r..=r {
                let (u, v) = (x + i as f64, y + j as f64);
                template.push(plane.sample(u, v));
                let gx = 0.5 * (plane.sample(u + 1.0, v) - plane.sample(u - 1.0, v));
                let gy = 0.5 * (plane.sample(u, v + 1.0) - plane.sample(u, v - 1.0));
                let (fi, fj) = (i as f64, j as f64);
                let sd = [gx * fi, gy * fi, gx * fj, gy * fj, gx, gy];
                let row = Vector6::from_row_slice(&sd);
                hessian += row * row.transpose();
                steepest.push(sd);
            }
        }
        let mean = template.iter().sum::<f64>() / n as f64;
        template.iter_mut().for_each(|t| *t -= mean);
        // A patch too flat in some direction of the warp cannot be aligned in it.
        let eigen = hessian.symmetric_eigenvalues();
        if !(eigen.min() > 1e-9 * eigen.max() && eigen.min() > 0.0) {
            return None;
        }
        Some(Anchor {
            template,
            steepest,
            inverse_hessian: hessian.try_inverse()?,
            shape: Matrix2::identity(),
        })
    }

    /// Aligns the patch in `plane` from (x, y) (the frame-to-frame position) with the shape
    /// of the last alignment; the aligned centre, or `None` when the alignment fails
    /// (module doc). A success keeps the new shape.
    pub(super) fn align(
        &mut self,
        plane: Plane,
        x: f64,
        y: f64,
        config: &AnchorConfig,
    ) -> Option<(f64, f64)> {
        let half = config.half_window_px;
        let r = half as i64;
        let n = self.template.len() as f64;
        // The warp from patch to image: [shape | centre].
        let s = self.shape;
        let mut warp = Matrix3::new(
            s[(0, 0)],
            s[(0, 1)],
            x,
            s[(1, 0)],
            s[(1, 1)],
            y,
            0.0,
            0.0,
            1.0,
        );
        let mut window = Vec::with_capacity(self.template.len());
        // The patch through `warp`, and its mean; `None` when it leaves the image.
        let sample = |warp: &Matrix3<f64>, window: &mut Vec<f64>| -> Option<f64> {
            let shape = warp.fixed_view::<2, 2>(0, 0).into_owned();
            if !fits(plane, warp[(0, 2)], warp[(1, 2)], half, &shape) {
                return None;
            }
            window.clear();
            for j in -r..=r {
                for i in -r..=r {
                    let (fi, fj) = (i as f64, j as f64);
                    let u = warp[(0, 0)] * fi + warp[(0, 1)] * fj + warp[(0, 2)];
                    let v = warp[(1, 0)] * fi + warp[(1, 1)] * fj + warp[(1, 2)];
                    window.push(plane.sample(u, v));
                }
            }
            Some(window.iter().sum::<f64>() / n)
        };
        let mut converged = false;
        for _ in 0..config.max_iterations {
            let mean = sample(&warp, &mut window)?;
            let mut b = Vector6::zeros();
            for ((w, t), sd) in window.iter().zip(&self.template).zip(&self.steepest) {
                let e = w - mean - t;
                for (bk, s) in b.iter_mut().zip(sd) {
                    *bk += s * e;
                }
            }
            let dp = self.inverse_hessian * b;
            // Inverse compositional: W ← W ∘ ΔW⁻¹.
            let delta = Matrix3::new(
                1.0 + dp[0],
                dp[2],
                dp[4],
                dp[1],
                1.0 + dp[3],
                dp[5],
                0.0,
                0.0,
                1.0,
            );
            warp *= delta.try_inverse()?;
            if !warp.iter().all(|v| v.is_finite()) {
                return None;
            }
            if dp[4] * dp[4] + dp[5] * dp[5] < 1e-6 && dp.fixed_rows::<4>(0).norm() < 1e-4 {
                converged = true;
                break;
            }
        }
        let (px, py) = (warp[(0, 2)], warp[(1, 2)]);
        let shape = warp.fixed_view::<2, 2>(0, 0).into_owned();
        let moved = ((px - x).powi(2) + (py - y).powi(2)).sqrt();
        // A patch seen squeezed to half its area or stretched to twice it, or sheared
        // far, is no longer a view the template stands for.
        let det = shape.determinant();
        let plausible =
            (0.5..=2.0).contains(&det) && (shape - Matrix2::identity()).abs().max() < 0.6;
        if !converged || !plausible || moved > config.max_shift_px {
            return None;
        }
        let mean = sample(&warp, &mut window)?;
        let residual = window
            .iter()
            .zip(&self.template)
            .map(|(w, t)| (w - mean - t).abs())
            .sum::<f64>()
            / n;
        if residual > config.max_residual_dn {
            return None;
        }
        self.shape = shape;
        Some((px, py))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::texture::ValueNoise;

    fn plane(pixels: &[u8]) -> Plane<'_> {
        Plane {
            pixels,
            width: 160,
            height: 120,
        }
    }

    #[test]
    fn a_shifted_image_is_aligned_to_the_anchor_within_a_twentieth_of_a_pixel() {
        let texture = ValueNoise::textured(5);
        let first = texture.render(160, 120, |u, v| (u, v));
        let config = AnchorConfig::default();
        let mut anchor = Anchor::at(plane(&first), 80.0, 60.0, &config).unwrap();
        for (dx, dy) in [(0.3, -0.2), (1.25, 0.75), (-1.6, 0.4)] {
            // The content moves by (dx, dy): the patch now lies at (80 + dx, 60 + dy).
            let moved = texture.render(160, 120, |u, v| (u - dx, v - dy));
            // Start from a frame-to-frame estimate half a pixel off.
            let (x, y) = anchor
                .align(plane(&moved), 80.0 + dx + 0.4, 60.0 + dy - 0.3, &config)
                .unwrap();
            let error = ((x - 80.0 - dx).powi(2) + (y - 60.0 - dy).powi(2)).sqrt();
            // Both images are 8-bit: quantisation alone moves the optimum by a few
            // hundredths.
            assert!(error < 0.05, "shift ({dx}, {dy}): error {error} px");
        }
    }

    #[test]
    fn a_changed_view_or_a_flat_patch_is_refused() {
        let first = ValueNoise::textured(5).render(160, 120, |u, v| (u, v));
        let other = ValueNoise::textured(6).render(160, 120, |u, v| (u, v));
        let config = AnchorConfig::default();
        let mut anchor = Anchor::at(plane(&first), 80.0, 60.0, &config).unwrap();
        assert_eq!(anchor.align(plane(&other), 80.0, 60.0, &config), None);
        let flat = vec![100u8; 160 * 120];
        assert_eq!(Anchor::at(plane(&flat), 80.0, 60.0, &config), None);
        assert_eq!(Anchor::at(plane(&first), 3.0, 60.0, &config), None);
    }

    #[test]
    fn a_patch_seen_scaled_and_sheared_is_aligned_within_a_twentieth_of_a_pixel() {
        let texture = ValueNoise::textured(8);
        let first = texture.render(160, 120, |u, v| (u, v));
        let config = AnchorConfig::default();
        let mut anchor = Anchor::at(plane(&first), 80.0, 60.0, &config).unwrap();
        // The view: scaled by about 1.1 and sheared about the patch's centre (the texture
        // at (80, 60)), then moved by (0.7, -0.4).
        let (a, b, c, d) = (1.15, 0.08, -0.05, 1.1);
        let det = a * d - b * c;
        let moved = texture.render(160, 120, |u, v| {
            let (x, y) = (u - 80.0 - 0.7, v - 60.0 + 0.4);
            ((d * x - b * y) / det + 80.0, (-c * x + a * y) / det + 60.0)
        });
        let (x, y) = anchor.align(plane(&moved), 80.4, 59.9, &config).unwrap();
        let error = ((x - 80.7).powi(2) + (y - 59.6).powi(2)).sqrt();
        assert!(error < 0.05, "error {error} px");
        // The patch's shape is the view's.
        assert!(
            anchor.shape[(0, 0)] > 1.1 && anchor.shape[(1, 1)] > 1.05,
            "{}",
            anchor.shape
        );
    }
}
