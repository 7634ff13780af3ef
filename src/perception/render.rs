//! Synthetic camera images: what a mono8 camera would see of the scene's features, so that
//! the recording holds images a person can look at (and a future image-based front end can
//! run on). Not photo-realistic, and not what the tracker measures from (the tracker works
//! on the scene directly).
//!
//! Each feature in front of the camera (and on the visible side of its surface) is drawn
//! as a small checker corner whose size falls with distance (a 6 cm target), shaded by its
//! id, on a vertical-gradient background with sensor noise. The noise comes from a tile made once from the seed and offset per frame,
//! so rendering costs a copy and a few hundred stamps, not a random draw per pixel. The
//! same seed, pose and frame give the same image, byte for byte.

use nalgebra::{Isometry3, Point3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::camera::Pinhole;
use crate::scene::Feature;

const TILE: usize = 256;
/// Physical size of a drawn feature, m.
const TARGET_SIZE_M: f64 = 0.06;

pub struct Renderer {
    width: usize,
    height: usize,
    /// Background with noise, one row per image row, `width + TILE` wide so that a frame
    /// offset can slide along it.
    background: Vec<u8>,
}

impl Renderer {
    pub fn new(width: u32, height: u32, seed: u64) -> Renderer {
        let (w, h) = (width as usize, height as usize);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let tile: Vec<i16> = (0..TILE * TILE)
            .map(|_| rng.random_range(-4i16..=4))
            .collect();
        let stride = w + TILE;
        let mut background = vec![0u8; stride * h];
        for y in 0..h {
            let base = 150.0 - 70.0 * y as f64 / h as f64;
            for x in 0..stride {
                let n = tile[(y % TILE) * TILE + x % TILE];
                background[y * stride + x] = (base as i16 + n).clamp(0, 255) as u8;
            }
        }
        Renderer {
            width: w,
            height: h,
            background,
        }
    }

    /// Renders the features seen by `camera` at `camera_from_world` into `out` (resized to
    /// width × height, row-major mono8).
    pub fn render(
        &self,
        camera: &Pinhole,
        camera_from_world: &Isometry3<f64>,
        features: &[Feature],
        frame: u64,
        out: &mut Vec<u8>,
    ) {
        let (w, h) = (self.width, self.height);
        let stride = w + TILE;
        let shift = (frame as usize * 37) % TILE;
        out.clear();
        out.reserve(w * h);
        for y in 0..h {
            out.extend_from_slice(&self.background[y * stride + shift..y * stride + shift + w]);
        }
        let camera_in_world = camera_from_world.inverse().translation.vector;
        for f in features {
            // A surface seen from behind hides its features.
            if let Some(normal) = f.normal_in_world
                && normal.dot(&(camera_in_world - f.position_in_world)) <= 0.0
            {
                continue;
            }
            let p = camera_from_world
                .transform_point(&Point3::from(f.position_in_world))
                .coords;
            let Some(px) = camera.project(&p) else {
                continue;
            };
            let half = (camera.fx * TARGET_SIZE_M / p.z / 2.0).clamp(1.0, 12.0) as i64;
            let shade = 40 + (f.id.wrapping_mul(2_654_435_761) % 180) as u8;
            let (cx, cy) = (px.x as i64, px.y as i64);
            for dy in -half..half {
                let y = cy + dy;
                if y < 0 || y >= h as i64 {
                    continue;
                }
                for dx in -half..half {
                    let x = cx + dx;
                    if x < 0 || x >= w as i64 {
                        continue;
                    }
                    // A checker corner: dark and light quadrants meet at the feature.
                    let light = (dx < 0) == (dy < 0);
                    out[y as usize * w + x as usize] = if light {
                        shade.saturating_add(60)
                    } else {
                        shade / 3
                    };
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn features_appear_where_they_project_and_rendering_is_deterministic() {
        let camera = Pinhole::from_fov(752, 480, [1.7, 1.27]);
        let renderer = Renderer::new(752, 480, 9);
        let features = [Feature {
            id: 3,
            position_in_world: Vector3::new(0.0, 0.0, 2.0),
            normal_in_world: None,
        }];
        let mut a = Vec::new();
        let mut b = Vec::new();
        let mut empty = Vec::new();
        renderer.render(&camera, &Isometry3::identity(), &features, 5, &mut a);
        renderer.render(&camera, &Isometry3::identity(), &features, 5, &mut b);
        renderer.render(&camera, &Isometry3::identity(), &[], 5, &mut empty);
        assert_eq!(a.len(), 752 * 480);
        assert_eq!(a, b);
        // The corner sits at the image centre: its quadrants differ from the background.
        let at = |img: &[u8], x: usize, y: usize| img[y * 752 + x];
        assert_ne!(at(&a, 374, 238), at(&empty, 374, 238));
        assert_ne!(
            at(&a, 374, 238),
            at(&a, 378, 238),
            "dark and light quadrants"
        );
        assert_eq!(at(&a, 10, 10), at(&empty, 10, 10), "background elsewhere");
        // The same feature on a surface facing away is not drawn.
        let mut hidden = Vec::new();
        let away = [Feature {
            normal_in_world: Some(Vector3::new(0.0, 0.0, 1.0)),
            ..features[0]
        }];
        renderer.render(&camera, &Isometry3::identity(), &away, 5, &mut hidden);
        assert_eq!(hidden, empty);
    }
}
