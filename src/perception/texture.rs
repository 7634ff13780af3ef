//! Procedural grey-level texture: seeded value noise summed over several scales, a
//! continuous function of the image plane that can be sampled at any real position, and
//! Gaussian sensor noise. The image front end's tests and benchmark render their warped and
//! stereo-shifted images from it, so a "moved" image is sampled anew at the moved positions
//! rather than interpolated from the first (no interpolation bias shared with the tracker);
//! the renderer can paint surfaces with it too.
//!
//! Value noise: at each scale a lattice of pseudo-random values (a hash of the seed, the
//! octave and the lattice point — no generator state, so any point can be sampled in any
//! order), blended with the quintic fade 6t⁵ − 15t⁴ + 10t³ so that the texture and its
//! gradient are continuous. Units: positions in pixels, values in grey levels (DN, 0–255);
//! the renderer passes positions and scales in metres on a surface instead (any unit
//! works, as long as positions and scales share it). `ValueNoise::sample_grid` fills a
//! regular grid of samples at once (each lattice value hashed once, not four times per
//! sample), which is how the renderer bakes its surface textures.

use rand::Rng;
use rand_distr::{Distribution, Normal};

/// Seeded multi-scale value noise (module doc).
#[derive(Clone, Debug, PartialEq)]
pub struct ValueNoise {
    seed: u64,
    /// Lattice spacing and weight of each octave, px and unitless.
    octaves: Vec<(f64, f64)>,
    mean_dn: f64,
    amplitude_dn: f64,
}

impl ValueNoise {
    /// Noise with lattice spacings `scales_px`, equally weighted (so the finest scale
    /// gives corners as sharp as a surface's grain, the coarse ones its blotches), around
    /// `mean_dn` with values within ± `amplitude_dn`.
    pub fn new(seed: u64, scales_px: &[f64], mean_dn: f64, amplitude_dn: f64) -> ValueNoise {
        let weight = 1.0 / scales_px.len().max(1) as f64;
        ValueNoise {
            seed,
            octaves: scales_px.iter().map(|&s| (s, weight)).collect(),
            mean_dn,
            amplitude_dn,
        }
    }

    /// A texture for corner tracking: scales 4–64 px, mean 128, ± 100 DN.
    pub fn textured(seed: u64) -> ValueNoise {
        ValueNoise::new(seed, &[4.0, 8.0, 16.0, 32.0, 64.0], 128.0, 100.0)
    }

    /// The texture's value at `(x, y)`, DN (not clamped).
    pub fn value(&self, x: f64, y: f64) -> f64 {
        let mut sum = 0.0;
        for (octave, &(scale, weight)) in self.octaves.iter().enumerate() {
            sum += weight * self.lattice_noise(octave as u64, x / scale, y / scale);
        }
        // lattice_noise is in [-1, 1]; the weights sum to 1.
        self.mean_dn + self.amplitude_dn * sum
    }

    /// Renders `width` × `height` pixels, row-major, the pixel (u, v) showing the texture at
    /// `position_of(u, v)`: pass the inverse of a warp to render the warped image.
    pub fn render(
        &self,
        width: usize,
        height: usize,
        position_of: impl Fn(f64, f64) -> (f64, f64),
    ) -> Vec<u8> {
        let mut out = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                let (x, y) = position_of(u as f64, v as f64);
                out.push(self.value(x, y).round().clamp(0.0, 255.0) as u8);
            }
        }
        out
    }

    /// The texture at the grid `(x0 + i step, y0 + j step)` for i < `width`, j < `height`,
    /// row-major (j the row): the same values as [`ValueNoise::value`] there (to rounding),
    /// about ten times faster.
    pub(crate) fn sample_grid(
        &self,
        width: usize,
        height: usize,
        origin: (f64, f64),
        step: f64,
    ) -> Vec<f32> {
        let mut sum = vec![0.0f64; width * height];
        if width == 0 || height == 0 {
            return Vec::new();
        }
        // Per octave: each sample's lattice cell and fade along each axis, then the
        // lattice values of the cells the grid covers, then the blend.
        let cells = |n: usize, start: f64, scale: f64| -> (Vec<i64>, Vec<f64>) {
            (0..n)
                .map(|i| {
                    let x = (start + i as f64 * step) / scale;
                    let x0 = x.floor();
                    (x0 as i64, fade(x - x0))
                })
                .unzip()
        };
        for (octave, &(scale, weight)) in self.octaves.iter().enumerate() {
            let octave = octave as u64;
            let (ix, tx) = cells(width, origin.0, scale);
            let (iy, ty) = cells(height, origin.1, scale);
            let (ix_min, iy_min) = (ix[0].min(ix[width - 1]), iy[0].min(iy[height - 1]));
            let lattice_w = (ix[0].max(ix[width - 1]) - ix_min + 2) as usize;
            let lattice_h = (iy[0].max(iy[height - 1]) - iy_min + 2) as usize;
            let mut lattice = Vec::with_capacity(lattice_w * lattice_h);
            for ly in 0..lattice_h as i64 {
                for lx in 0..lattice_w as i64 {
                    lattice.push(self.lattice_value(octave, ix_min + lx, iy_min + ly));
                }
            }
            for (j, (&cy, &fy)) in iy.iter().zip(&ty).enumerate() {
                let top = &lattice[(cy - iy_min) as usize * lattice_w..];
                let bottom = &top[lattice_w..];
                let row = &mut sum[j * width..(j + 1) * width];
                for ((out, &cx), &fx) in row.iter_mut().zip(&ix).zip(&tx) {
                    let c = (cx - ix_min) as usize;
                    let upper = top[c] + (top[c + 1] - top[c]) * fx;
                    let lower = bottom[c] + (bottom[c + 1] - bottom[c]) * fx;
                    *out += weight * (upper + (lower - upper) * fy);
                }
            }
        }
        sum.iter()
            .map(|&s| (self.mean_dn + self.amplitude_dn * s) as f32)
            .collect()
    }

    fn lattice_noise(&self, octave: u64, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (tx, ty) = (fade(x - x0), fade(y - y0));
        let (ix, iy) = (x0 as i64, y0 as i64);
        let v = |dx: i64, dy: i64| self.lattice_value(octave, ix + dx, iy + dy);
        let top = v(0, 0) + (v(1, 0) - v(0, 0)) * tx;
        let bottom = v(0, 1) + (v(1, 1) - v(0, 1)) * tx;
        top + (bottom - top) * ty
    }

    /// A value in [-1, 1] for one lattice point.
    fn lattice_value(&self, octave: u64, ix: i64, iy: i64) -> f64 {
        let h = splitmix64(
            self.seed
                ^ splitmix64(octave.wrapping_add(0x9e37))
                ^ splitmix64(ix as u64).rotate_left(21)
                ^ splitmix64(iy as u64 ^ 0x5bd1_e995).rotate_left(42),
        );
        (h >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

fn fade(t: f64) -> f64 {
    t * t * t * (t * (t * 6.0 - 15.0) + 10.0)
}

fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Adds Gaussian sensor noise of `sigma_dn` grey levels to `pixels` (rounded, clamped to
/// 0–255), drawing from `rng`. A `sigma_dn` that is not finite and positive adds nothing.
pub fn add_sensor_noise(pixels: &mut [u8], sigma_dn: f64, rng: &mut impl Rng) {
    let Ok(normal) = Normal::new(0.0, sigma_dn) else {
        return;
    };
    if sigma_dn <= 0.0 {
        return;
    }
    for p in pixels {
        let noisy = f64::from(*p) + normal.sample(rng);
        *p = noisy.round().clamp(0.0, 255.0) as u8;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn texture_is_continuous_and_seeded() {
        let a = ValueNoise::textured(1);
        let b = ValueNoise::textured(2);
        // Continuous: a step of 1e-6 px changes the value by far less than a grey level.
        for &(x, y) in &[(10.0, 20.0), (64.0, 64.0), (123.456, 7.89)] {
            assert!((a.value(x, y) - a.value(x + 1e-6, y)).abs() < 1e-3);
        }
        assert_eq!(a.value(3.3, 4.4), ValueNoise::textured(1).value(3.3, 4.4));
        let differ = (0..100)
            .filter(|&i| (a.value(i as f64 * 7.1, 3.0) - b.value(i as f64 * 7.1, 3.0)).abs() > 1.0)
            .count();
        assert!(
            differ > 80,
            "seeds 1 and 2 agree at {} of 100 points",
            100 - differ
        );
    }

    #[test]
    fn grid_samples_equal_point_samples() {
        let noise = ValueNoise::new(5, &[0.01, 0.04, 0.3], 120.0, 90.0);
        let (w, h, origin, step) = (37, 23, (-0.4, 0.123), 0.0025);
        let grid = noise.sample_grid(w, h, origin, step);
        assert_eq!(grid.len(), w * h);
        for j in 0..h {
            for i in 0..w {
                let exact = noise.value(origin.0 + i as f64 * step, origin.1 + j as f64 * step);
                let got = f64::from(grid[j * w + i]);
                assert!((got - exact).abs() < 1e-3, "({i}, {j}): {got} vs {exact}");
            }
        }
    }

    #[test]
    fn rendered_texture_has_contrast_within_range() {
        let image = ValueNoise::textured(7).render(200, 100, |u, v| (u, v));
        let mean = image.iter().map(|&p| f64::from(p)).sum::<f64>() / image.len() as f64;
        let var = image
            .iter()
            .map(|&p| (f64::from(p) - mean).powi(2))
            .sum::<f64>()
            / image.len() as f64;
        assert!((mean - 128.0).abs() < 25.0, "mean {mean}");
        assert!(var.sqrt() > 15.0, "std {}", var.sqrt());
    }

    #[test]
    fn sensor_noise_has_the_requested_spread() {
        let mut pixels = vec![128u8; 10_000];
        add_sensor_noise(&mut pixels, 2.0, &mut ChaCha8Rng::seed_from_u64(3));
        let var = pixels
            .iter()
            .map(|&p| (f64::from(p) - 128.0).powi(2))
            .sum::<f64>()
            / pixels.len() as f64;
        // Rounding adds 1/12 DN² of variance.
        assert!((var.sqrt() - 2.0).abs() < 0.1, "std {}", var.sqrt());
    }
}
