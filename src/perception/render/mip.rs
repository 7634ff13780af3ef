//! A surface's baked texture: the procedural texture sampled on a texel grid in the
//! surface's own (u, v) metres, with a mip chain of 2 × 2 box-filtered levels so that a far
//! or oblique surface is drawn from a level whose texels are about a pixel's footprint
//! (no aliasing), blended trilinearly between the two nearest levels.
//!
//! Texel (i, j) of level 0 covers u ∈ [−hu + i s, −hu + (i + 1) s] (s the texel size, m);
//! sampling clamps at the border. Values in DN, u8.

use crate::perception::texture::ValueNoise;

/// Largest side of level 0, texels: a bigger surface gets coarser texels.
const MAX_SIDE: usize = 2048;

pub(super) struct Level {
    width: usize,
    height: usize,
    texels: Vec<u8>,
    /// Texels per metre at this level.
    per_m: f32,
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
        let texels = samples
            .iter()
            .map(|&s| tone(s).round().clamp(0.0, 255.0) as u8)
            .collect();
        let mut levels = vec![Level {
            width,
            height,
            texels,
            per_m: (1.0 / texel_m) as f32,
        }];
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
        let top = self.levels.len() - 1;
        if lod <= 0.0 {
            return self.sample_level(0, u, v);
        }
        let l = lod as usize;
        if l >= top {
            return self.sample_level(top, u, v);
        }
        let f = lod - l as f32;
        let a = self.sample_level(l, u, v);
        let b = self.sample_level(l + 1, u, v);
        a + (b - a) * f
    }

    #[inline]
    fn sample_level(&self, level: usize, u: f32, v: f32) -> f32 {
        let level = &self.levels[level];
        // Texel centres at (i + 0.5) / per_m from the corner.
        let x =
            ((u + self.half_size_m[0]) * level.per_m - 0.5).clamp(0.0, (level.width - 1) as f32);
        let y =
            ((v + self.half_size_m[1]) * level.per_m - 0.5).clamp(0.0, (level.height - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let x1 = (x0 + 1).min(level.width - 1);
        let y1 = (y0 + 1).min(level.height - 1);
        let row0 = &level.texels[y0 * level.width..];
        let row1 = &level.texels[y1 * level.width..];
        let t00 = f32::from(row0[x0]);
        let t10 = f32::from(row0[x1]);
        let t01 = f32::from(row1[x0]);
        let t11 = f32::from(row1[x1]);
        let top = t00 + (t10 - t00) * fx;
        let bottom = t01 + (t11 - t01) * fx;
        top + (bottom - top) * fy
    }
}

impl Level {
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
                let at = |x: usize, y: usize| u32::from(self.texels[y * self.width + x]);
                let sum = at(x0, y0) + at(x1, y0) + at(x0, y1) + at(x1, y1);
                texels.push(((sum + 2) / 4) as u8);
            }
        }
        Level {
            width,
            height,
            texels,
            per_m: self.per_m / 2.0,
        }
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
