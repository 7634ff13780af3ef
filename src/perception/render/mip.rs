//! A surface's baked texture: the procedural texture sampled on a texel grid in the
//! surface's own (u, v) metres, with a mip chain of 2 × 2 box-filtered levels so that a far
//! or oblique surface is drawn from a level whose texels are about a pixel's footprint
//! (no aliasing), blended between the two nearest levels over the middle 40 % of each
//! level step (continuous in the LOD, one bilinear sample instead of two for most
//! pixels).
//!
//! Texel (i, j) of level 0 covers u ∈ [−hu + i s, −hu + (i + 1) s] (s the texel size, m);
//! sampling clamps at the border. Values in DN, u8.

use crate::perception::texture::ValueNoise;

/// Largest side of level 0, texels: a bigger surface gets coarser texels.
const MAX_SIDE: usize = 2048;

/// One level, stored with a replicated extra column and row so that a bilinear sample's
/// 2 × 2 block never needs clamping.
pub(super) struct Level {
    width: usize,
    height: usize,
    stride: usize,
    /// (width + 1) × (height + 1), row-major.
    texels: Vec<u8>,
    /// Texels per metre at this level.
    per_m: f32,
    /// The largest texel-centre coordinates, (width − 1, height − 1).
    max_xy: [f32; 2],
}

pub(super) struct MipMap {
    levels: Vec<Level>,
    half_size_m: [f32; 2],
    /// log2 of level 0's texel size, m (the LOD is log2(footprint / texel)).
    pub(super) log2_texel_m: f32,
}

impl MipMap {
    /// Bakes `texture` (positions in metres) over a rectangle of `half_size_m` with texels
    /// of about `texel_m`, passing each sample through `tone` (DN → DN).
    pub(super) fn bake(
        texture: &ValueNoise,
        half_size_m: [f64; 2],
        texel_m: f64,
        tone: impl Fn(f32) -> f32,
    ) -> MipMap {
        let [hu, hv] = half_size_m;
        let texel_m = texel_m
            .max(2.0 * hu / MAX_SIDE as f64)
            .max(2.0 * hv / MAX_SIDE as f64);
        let width = ((2.0 * hu / texel_m).ceil() as usize).clamp(1, MAX_SIDE);
        let height = ((2.0 * hv / texel_m).ceil() as usize).clamp(1, MAX_SIDE);
        let samples = texture.sample_grid(
            width,
            height,
            (-hu + texel_m / 2.0, -hv + texel_m / 2.0),
            texel_m,
        );
        let texels: Vec<u8> = samples
            .iter()
            .map(|&s| tone(s).round().clamp(0.0, 255.0) as u8)
            .collect();
        let mut levels = vec![Level::padded(
            width,
            height,
            &texels,
            (1.0 / texel_m) as f32,
        )];
        loop {
            let last = &levels[levels.len() - 1];
            if last.width == 1 && last.height == 1 {
                break;
            }
            let next = last.halved();
            levels.push(next);
        }
        MipMap {
            levels,
            half_size_m: [hu as f32, hv as f32],
            log2_texel_m: texel_m.log2() as f32,
        }
    }

    /// The texture at (u, v) m with level of detail `lod` (log2 of the footprint in
    /// level-0 texels; ≤ 0 samples level 0).
    #[inline]
    pub(super) fn sample(&self, u: f32, v: f32, lod: f32) -> f32 {
        let (su, sv) = (u + self.half_size_m[0], v + self.half_size_m[1]);
        // The last level is 1 × 1 texel: nothing past it. `top` ≥ 1 unless the texture is
        // a single texel.
        let top = self.levels.len() - 1;
        let lod = lod.clamp(0.0, top as f32);
        let l = (lod as i32 as usize).min(top.saturating_sub(1));
        // "Brilinear": blend the two levels only over the middle 40 % of the step (the
        // rest stays on one level), which saves the second sample of most pixels and
        // keeps the blend continuous (no seams).
        let f = ((lod - l as f32 - 0.3) * 2.5).clamp(0.0, 1.0);
        let near = &self.levels[l];
        if f == 0.0 || top == 0 {
            return near.bilinear(su, sv);
        }
        let far = &self.levels[l + 1];
        if f == 1.0 {
            return far.bilinear(su, sv);
        }
        let a = near.bilinear(su, sv);
        let b = far.bilinear(su, sv);
        a + (b - a) * f
    }
}

impl Level {
    fn padded(width: usize, height: usize, texels: &[u8], per_m: f32) -> Level {
        let stride = width + 1;
        let mut padded = Vec::with_capacity(stride * (height + 1));
        for j in 0..=height {
            let row = &texels[j.min(height - 1) * width..][..width];
            padded.extend_from_slice(row);
            padded.push(row[width - 1]);
        }
        Level {
            width,
            height,
            stride,
            texels: padded,
            per_m,
            max_xy: [(width - 1) as f32, (height - 1) as f32],
        }
    }

    /// Bilinear sample at (su, sv) m from the texture's corner (texel centres at
    /// (i + 0.5) / per_m), clamped to the border.
    #[inline(always)]
    fn bilinear(&self, su: f32, sv: f32) -> f32 {
        let x = (su * self.per_m - 0.5).clamp(0.0, self.max_xy[0]);
        let y = (sv * self.per_m - 0.5).clamp(0.0, self.max_xy[1]);
        // Through i32: x, y are clamped non-negative and small, and a saturating f32 → i32
        // conversion is cheaper than f32 → usize.
        let (x0, y0) = (x as i32 as usize, y as i32 as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let i = y0 * self.stride + x0;
        let block = &self.texels[i..i + self.stride + 2];
        let t00 = f32::from(block[0]);
        let t10 = f32::from(block[1]);
        let t01 = f32::from(block[self.stride]);
        let t11 = f32::from(block[self.stride + 1]);
        let top = t00 + (t10 - t00) * fx;
        let bottom = t01 + (t11 - t01) * fx;
        top + (bottom - top) * fy
    }

    fn at(&self, x: usize, y: usize) -> u32 {
        u32::from(self.texels[y * self.stride + x])
    }

    /// The next level: each texel the mean of a 2 × 2 block (an odd last row or column
    /// is averaged with itself).
    fn halved(&self) -> Level {
        let width = self.width.div_ceil(2);
        let height = self.height.div_ceil(2);
        let mut texels = Vec::with_capacity(width * height);
        for j in 0..height {
            let (y0, y1) = (2 * j, (2 * j + 1).min(self.height - 1));
            for i in 0..width {
                let (x0, x1) = (2 * i, (2 * i + 1).min(self.width - 1));
                let sum = self.at(x0, y0) + self.at(x1, y0) + self.at(x0, y1) + self.at(x1, y1);
                texels.push(((sum + 2) / 4) as u8);
            }
        }
        Level::padded(width, height, &texels, self.per_m / 2.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_halve_down_to_one_texel_and_keep_the_mean() {
        let texture = ValueNoise::new(3, &[0.01, 0.05], 128.0, 100.0);
        let mip = MipMap::bake(&texture, [0.5, 0.25], 0.0025, |s| s);
        assert_eq!((mip.levels[0].width, mip.levels[0].height), (400, 200));
        let last = mip.levels.last().unwrap();
        assert_eq!((last.width, last.height), (1, 1));
        let mean0 = mip.levels[0]
            .texels
            .iter()
            .map(|&t| f64::from(t))
            .sum::<f64>()
            / mip.levels[0].texels.len() as f64;
        assert!((f64::from(last.texels[0]) - mean0).abs() < 2.0);
        // Trilinear sampling is continuous in the LOD.
        let (a, b) = (mip.sample(0.1, 0.05, 1.999), mip.sample(0.1, 0.05, 2.001));
        assert!((a - b).abs() < 0.5, "{a} vs {b}");
    }
}
