//! Stereo correspondence of one cam0 point in cam1 for a rectified pair: the point's match
//! lies on the same image row, `disparity_px` to its left (x₁ = x₀ − d). A ZNCC search
//! over whole-pixel disparities finds the peak (robust to a gain and offset between the
//! cameras), a parabola through the peak and its neighbours gives a first sub-pixel value,
//! and a 1-D Lucas–Kanade refinement along the row (Gauss–Newton on the mean-free window
//! residual, bilinear samples) gives the final disparity. None of the crates evaluated
//! (optical-flow-lk, imageproc, kornia-imgproc) constrains a match to the epipolar line,
//! hence this module.
//!
//! Coordinates here are optical-flow-lk's: the centre of pixel (u, v) is at (u, v); the
//! front end converts to the camera model's convention (centre at (u + 0.5, v + 0.5)).
//! Units: pixels; correlation unitless in [−1, 1].

/// How a cam1 match is searched and accepted (`[tracker.stereo]` of a rail experiment).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct StereoConfig {
    /// Disparity search range, px; the minimum ≥ 0 (a point at infinity has d = 0).
    pub min_disparity_px: f64,
    pub max_disparity_px: f64,
    /// Half the side of the square matching window, px (5 → 11 × 11).
    pub half_window_px: usize,
    /// A match whose ZNCC peak is below this is refused.
    pub min_zncc: f64,
    /// Gauss–Newton iterations of the 1-D refinement at most.
    pub max_iterations: usize,
}

impl Default for StereoConfig {
    fn default() -> Self {
        StereoConfig {
            // 128 px is 0.40 m at f·b = 460 px × 0.11 m: the rail scene's nearest
            // features (0.7 m, 72 px) fit.
            min_disparity_px: 0.0,
            max_disparity_px: 128.0,
            half_window_px: 5,
            min_zncc: 0.8,
            max_iterations: 10,
        }
    }
}

/// Why a cam0 point found no match in cam1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum StereoMiss {
    /// The window does not fit cam0, or no disparity of the range fits cam1.
    OutOfImage,
    /// The cam0 window is flat: no correlation can be measured.
    Flat,
    /// The best correlation is below [`StereoConfig::min_zncc`].
    Weak,
    /// The refinement left the search range or ran away from the peak.
    Unrefined,
}

/// An 8-bit row-major plane.
#[derive(Clone, Copy)]
pub(super) struct Plane<'a> {
    pub pixels: &'a [u8],
    pub width: usize,
    pub height: usize,
}

impl Plane<'_> {
    /// Bilinear sample at (x, y); the caller keeps (x, y) within [0, w − 1] × [0, h − 1].
    pub(super) fn sample(&self, x: f64, y: f64) -> f64 {
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = (x - x0, y - y0);
        let (ix, iy) = (x0 as usize, y0 as usize);
        let ix1 = (ix + 1).min(self.width - 1);
        let iy1 = (iy + 1).min(self.height - 1);
        let p = |u: usize, v: usize| f64::from(self.pixels[v * self.width + u]);
        let top = p(ix, iy) + (p(ix1, iy) - p(ix, iy)) * fx;
        let bottom = p(ix, iy1) + (p(ix1, iy1) - p(ix, iy1)) * fx;
        top + (bottom - top) * fy
    }
}

/// The disparity of cam0's point (x, y) in cam1 and its ZNCC, or why there is none.
pub(super) fn match_along_row(
    cam0: Plane,
    cam1: Plane,
    x: f64,
    y: f64,
    config: &StereoConfig,
) -> Result<(f64, f64), StereoMiss> {
    let r = config.half_window_px as f64;
    // One extra pixel each side for the refinement's central differences.
    let margin = r + 1.0;
    let (w, h) = (cam0.width as f64, cam0.height as f64);
    if x < margin || y < r || x > w - 1.0 - margin || y > h - 1.0 - r {
        return Err(StereoMiss::OutOfImage);
    }
    let template = window(cam0, x, y, config.half_window_px);
    let template = mean_free(&template).ok_or(StereoMiss::Flat)?;
    // Whole-pixel disparities whose window fits cam1 (x − d ± margin inside).
    let d_lo = config
        .min_disparity_px
        .ceil()
        .max(x + margin - (w - 1.0))
        .ceil();
    let d_hi = config.max_disparity_px.floor().min(x - margin).floor();
    if d_lo > d_hi {
        return Err(StereoMiss::OutOfImage);
    }
    let scores = zncc_scores(cam1, x, y, d_lo, d_hi, config.half_window_px, &template);
    let (best_index, &best) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1).then(b.0.cmp(&a.0)))
        .expect("the range holds at least one disparity");
    if best < config.min_zncc {
        return Err(StereoMiss::Weak);
    }
    let peak = d_lo + best_index as f64;
    let mut disparity = peak;
    if best_index > 0 && best_index + 1 < scores.len() {
        let (minus, plus) = (scores[best_index - 1], scores[best_index + 1]);
        let curvature = minus - 2.0 * best + plus;
        if curvature < 0.0 {
            disparity += (0.5 * (minus - plus) / curvature).clamp(-0.5, 0.5);
        }
    }
    let disparity = refine(cam0, cam1, x, y, disparity, config)?;
    let in_range = disparity >= config.min_disparity_px - 0.5
        && disparity <= config.max_disparity_px + 0.5
        && disparity >= d_lo - 1.0
        && disparity <= d_hi + 1.0;
    if !in_range || (disparity - peak).abs() > 1.5 {
        return Err(StereoMiss::Unrefined);
    }
    Ok((disparity, best))
}

/// The ZNCC of the mean-free, unit `template` with cam1's window at every whole-pixel
/// disparity from `d_lo` to `d_hi` (−1 where that window is flat). Every candidate window
/// sits a whole number of pixels from (x, y), so all share one pair of bilinear weights:
/// the strip of cam1 they cover is sampled once (a few hundred samples where a window per
/// disparity would take some fifteen thousand), and each candidate is a slice of it.
fn zncc_scores(
    cam1: Plane,
    x: f64,
    y: f64,
    d_lo: f64,
    d_hi: f64,
    half: usize,
    template: &[f64],
) -> Vec<f64> {
    let n = 2 * half + 1;
    let r = half as f64;
    let candidates = (d_hi - d_lo) as usize + 1;
    let columns = candidates + n - 1;
    // The strip's first column is the window at the largest disparity's left edge.
    let (x0, y0) = (x - d_hi - r, y - r);
    let (ix, iy) = (x0.floor(), y0.floor());
    let (fx, fy) = (x0 - ix, y0 - iy);
    let (ix, iy) = (ix as usize, iy as usize);
    let w = cam1.width;
    let last_x = w - 1;
    let last_y = cam1.height - 1;
    let p = |u: usize, v: usize| f64::from(cam1.pixels[v.min(last_y) * w + u.min(last_x)]);
    let mut strip = vec![0.0; n * columns];
    for j in 0..n {
        let v = iy + j;
        for k in 0..columns {
            let u = ix + k;
            let top = p(u, v) + (p(u + 1, v) - p(u, v)) * fx;
            let bottom = p(u, v + 1) + (p(u + 1, v + 1) - p(u, v + 1)) * fx;
            strip[j * columns + k] = top + (bottom - top) * fy;
        }
    }
    let count = (n * n) as f64;
    // Candidate c is disparity d_lo + c: its window starts d_hi − d columns into the strip.
    (0..candidates)
        .map(|c| {
            let start = candidates - 1 - c;
            let (mut sum, mut sum_sq, mut dot) = (0.0, 0.0, 0.0);
            for j in 0..n {
                let row = &strip[j * columns + start..j * columns + start + n];
                for (value, t) in row.iter().zip(&template[j * n..(j + 1) * n]) {
                    sum += value;
                    sum_sq += value * value;
                    dot += value * t;
                }
            }
            // The template is mean-free: its dot with the candidate's mean is zero.
            let centred_sq = (sum_sq - sum * sum / count).max(0.0);
            let norm = centred_sq.sqrt();
            if norm > 0.01 * count.sqrt() {
                dot / norm
            } else {
                -1.0
            }
        })
        .collect()
}

/// 1-D Lucas–Kanade along the row from `disparity` (module doc).
fn refine(
    cam0: Plane,
    cam1: Plane,
    x: f64,
    y: f64,
    mut disparity: f64,
    config: &StereoConfig,
) -> Result<f64, StereoMiss> {
    let r = config.half_window_px as i64;
    let template = window(cam0, x, y, config.half_window_px);
    let template_mean = template.iter().sum::<f64>() / template.len() as f64;
    let max_x = cam1.width as f64 - 2.0;
    for _ in 0..config.max_iterations {
        let x1 = x - disparity;
        if x1 - r as f64 - 1.0 < 0.0 || x1 + r as f64 + 1.0 > max_x + 1.0 {
            return Err(StereoMiss::Unrefined);
        }
        let candidate = window(cam1, x1, y, config.half_window_px);
        let candidate_mean = candidate.iter().sum::<f64>() / candidate.len() as f64;
        let (mut gg, mut ge) = (0.0, 0.0);
        let mut k = 0;
        for j in -r..=r {
            for i in -r..=r {
                let (u, v) = (x1 + i as f64, y + j as f64);
                let g = 0.5 * (cam1.sample(u + 1.0, v) - cam1.sample(u - 1.0, v));
                let e = (candidate[k] - candidate_mean) - (template[k] - template_mean);
                gg += g * g;
                ge += g * e;
                k += 1;
            }
        }
        if gg <= f64::EPSILON {
            return Err(StereoMiss::Flat);
        }
        // The cam1 position moves by −ge/gg; the disparity the other way.
        let step = ge / gg;
        disparity += step;
        if !disparity.is_finite() {
            return Err(StereoMiss::Unrefined);
        }
        if step.abs() < 1e-4 {
            break;
        }
    }
    Ok(disparity)
}

/// The (2r + 1)² bilinear samples around (x, y), row by row.
fn window(plane: Plane, x: f64, y: f64, half: usize) -> Vec<f64> {
    let r = half as i64;
    let mut out = Vec::with_capacity((2 * half + 1).pow(2));
    for j in -r..=r {
        for i in -r..=r {
            out.push(plane.sample(x + i as f64, y + j as f64));
        }
    }
    out
}

/// The window less its mean, scaled to unit norm; `None` when it is flat.
fn mean_free(samples: &[f64]) -> Option<Vec<f64>> {
    let mean = samples.iter().sum::<f64>() / samples.len() as f64;
    let centred: Vec<f64> = samples.iter().map(|s| s - mean).collect();
    let norm = dot(&centred, &centred).sqrt();
    // Below a hundredth of a grey level per pixel there is nothing to correlate.
    (norm > 0.01 * (samples.len() as f64).sqrt())
        .then(|| centred.iter().map(|c| c / norm).collect())
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::texture::ValueNoise;

    fn pair(disparity_px: f64) -> (Vec<u8>, Vec<u8>) {
        let texture = ValueNoise::textured(11);
        (
            texture.render(200, 60, |u, v| (u, v)),
            texture.render(200, 60, |u, v| (u + disparity_px, v)),
        )
    }

    fn plane(pixels: &[u8]) -> Plane<'_> {
        Plane {
            pixels,
            width: 200,
            height: 60,
        }
    }

    #[test]
    fn sub_pixel_disparity_is_found_along_the_row() {
        for &d in &[0.3, 7.25, 25.3, 60.8] {
            let (left, right) = pair(d);
            let (found, zncc) = match_along_row(
                plane(&left),
                plane(&right),
                120.0,
                30.0,
                &StereoConfig::default(),
            )
            .unwrap();
            assert!((found - d).abs() < 0.05, "disparity {d}: found {found}");
            assert!(zncc > 0.95, "zncc {zncc}");
        }
    }

    #[test]
    fn unrelated_or_flat_windows_find_no_match() {
        let (left, _) = pair(0.0);
        let other = ValueNoise::textured(12).render(200, 60, |u, v| (u, v));
        let config = StereoConfig {
            max_disparity_px: 20.0,
            ..StereoConfig::default()
        };
        let miss = match_along_row(plane(&left), plane(&other), 120.0, 30.0, &config);
        assert_eq!(miss, Err(StereoMiss::Weak));
        let flat = vec![128u8; 200 * 60];
        let miss = match_along_row(plane(&flat), plane(&left), 120.0, 30.0, &config);
        assert_eq!(miss, Err(StereoMiss::Flat));
        let miss = match_along_row(plane(&left), plane(&left), 2.0, 30.0, &config);
        assert_eq!(miss, Err(StereoMiss::OutOfImage));
    }
}
