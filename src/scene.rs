//! Feature sets for the studies and the simulated rig: explicit points and seeded random
//! clouds — a ball (the report's "sphere"), a torus about the z axis (r1, r2_max, offset;
//! §4.3.1) and a wall of adjacent rectangular patches with given feature counts (§4.5.3).
//!
//! Invariants: features get ids 0, 1, 2, … in generation order (points, then spheres, tori
//! and walls, each in file order), and the same specification with the same seed gives the
//! same features, bit for bit. Positions are in the world frame, metres. Features on a
//! surface carry its outward normal (a wall faces along `u × v`; a ball's features face
//! away from its centre), which the simulated tracker uses to model the viewing-angle
//! limit (concealment); free points and tori have none.
//!
//! A scene also holds the planar [`Surface`]s the renderer paints: one rectangle per wall
//! patch, textured when the patch holds features and plain (matt paint) when it holds none.
//! Surfaces come after the features and draw nothing from the features' generator: each
//! surface's texture seed is a hash of the scene seed and the surface's index, so adding
//! surfaces left the features' ids and positions exactly as they were.

use nalgebra::{Unit, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A point feature in the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Feature {
    pub id: u64,
    pub position_in_world: Vector3<f64>,
    /// The unit normal of the surface the feature lies on, if it lies on one.
    pub normal_in_world: Option<Vector3<f64>>,
}

/// Uniformly random points inside a ball.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Sphere {
    pub count: usize,
    pub radius_m: f64,
    pub center_m: Vector3<f64>,
    /// Moves the first `shift_count` generated points by `shift_m` (the report's §4.3 moves
    /// three features of the cluster by (2, 0, 0)).
    pub shift_count: usize,
    pub shift_m: Vector3<f64>,
}

/// Random points in a torus about the z axis: `r1` the central radius, the tube radius
/// uniform by area up to `r2_max`, translated by `offset_m`.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Torus {
    pub count: usize,
    pub r1_m: f64,
    pub r2_max_m: f64,
    pub offset_m: Vector3<f64>,
}

/// A plane of adjacent `patch_size_m` rectangles laid out along `u_axis`, centred on
/// `center_m`; patch i holds `patch_counts[i]` uniformly random features.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Wall {
    pub center_m: Vector3<f64>,
    pub u_axis: Unit<Vector3<f64>>,
    pub v_axis: Unit<Vector3<f64>>,
    pub patch_size_m: [f64; 2],
    pub patch_counts: Vec<usize>,
}

/// What a scene is made of.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SceneSpec {
    pub points: Vec<Vector3<f64>>,
    pub spheres: Vec<Sphere>,
    pub tori: Vec<Torus>,
    pub walls: Vec<Wall>,
}

/// How a surface is painted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum SurfaceTexture {
    /// A multi-scale texture with corners to track (a patch with features).
    Textured,
    /// Matt paint: uniform grey, nothing to track (a patch without features).
    Plain,
}

/// A planar rectangle in the world: the points `center + a u_axis + b v_axis` with
/// |a| ≤ `half_size_m[0]`, |b| ≤ `half_size_m[1]`, facing along `normal_in_world` = u × v.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Surface {
    pub center_in_world: Vector3<f64>,
    pub u_axis: Unit<Vector3<f64>>,
    pub v_axis: Unit<Vector3<f64>>,
    pub half_size_m: [f64; 2],
    pub normal_in_world: Unit<Vector3<f64>>,
    pub texture: SurfaceTexture,
    /// Seeds the surface's texture: differs per surface, fixed for a scene seed.
    pub texture_seed: u64,
}

/// A generated scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub features: Vec<Feature>,
    /// One per wall patch, walls in file order, patches along `u_axis`.
    pub surfaces: Vec<Surface>,
}

impl SceneSpec {
    pub fn feature_count(&self) -> usize {
        self.points.len()
            + self.spheres.iter().map(|s| s.count).sum::<usize>()
            + self.tori.iter().map(|t| t.count).sum::<usize>()
            + self
                .walls
                .iter()
                .map(|w| w.patch_counts.iter().sum::<usize>())
                .sum::<usize>()
    }

    /// Generates the features with a generator seeded by `seed`, and the wall patches'
    /// surfaces (module doc).
    pub fn generate(&self, seed: u64) -> Scene {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut positions: Vec<(Vector3<f64>, Option<Vector3<f64>>)> =
            self.points.iter().map(|p| (*p, None)).collect();
        for s in &self.spheres {
            for i in 0..s.count {
                let offset = random_in_ball(&mut rng) * s.radius_m;
                let p = s.center_m + offset;
                let normal = offset.try_normalize(1e-12);
                positions.push((if i < s.shift_count { p + s.shift_m } else { p }, normal));
            }
        }
        for t in &self.tori {
            for _ in 0..t.count {
                let u = rng.random_range(0.0..std::f64::consts::TAU);
                let v = rng.random_range(0.0..std::f64::consts::TAU);
                let rho = t.r2_max_m * rng.random_range(0.0f64..1.0).sqrt();
                let radial = t.r1_m + rho * v.cos();
                positions.push((
                    t.offset_m + Vector3::new(radial * u.cos(), radial * u.sin(), rho * v.sin()),
                    None,
                ));
            }
        }
        for w in &self.walls {
            let normal = w.u_axis.cross(&w.v_axis).try_normalize(1e-12);
            let [pu, pv] = w.patch_size_m;
            let total_u = pu * w.patch_counts.len() as f64;
            for (i, &count) in w.patch_counts.iter().enumerate() {
                let u0 = -total_u / 2.0 + pu * i as f64;
                for _ in 0..count {
                    let u = u0 + rng.random_range(0.0..pu);
                    let v = rng.random_range(-pv / 2.0..pv / 2.0);
                    let p = w.center_m + w.u_axis.into_inner() * u + w.v_axis.into_inner() * v;
                    positions.push((p, normal));
                }
            }
        }
        Scene {
            features: positions
                .into_iter()
                .enumerate()
                .map(|(i, (p, normal))| Feature {
                    id: i as u64,
                    position_in_world: p,
                    normal_in_world: normal,
                })
                .collect(),
            surfaces: self.surfaces(seed),
        }
    }

    /// The wall patches as surfaces; a degenerate wall (u ∥ v) has none.
    fn surfaces(&self, seed: u64) -> Vec<Surface> {
        let mut surfaces = Vec::new();
        for w in &self.walls {
            let Some(normal) = Unit::try_new(w.u_axis.cross(&w.v_axis), 1e-12) else {
                continue;
            };
            let [pu, pv] = w.patch_size_m;
            let total_u = pu * w.patch_counts.len() as f64;
            for (i, &count) in w.patch_counts.iter().enumerate() {
                let u_center = -total_u / 2.0 + pu * (i as f64 + 0.5);
                let index = surfaces.len() as u64;
                surfaces.push(Surface {
                    center_in_world: w.center_m + w.u_axis.into_inner() * u_center,
                    u_axis: w.u_axis,
                    v_axis: w.v_axis,
                    half_size_m: [pu / 2.0, pv / 2.0],
                    normal_in_world: normal,
                    texture: if count > 0 {
                        SurfaceTexture::Textured
                    } else {
                        SurfaceTexture::Plain
                    },
                    texture_seed: splitmix64(seed ^ splitmix64(index ^ 0x7375_7266_6163_6573)),
                });
            }
        }
        surfaces
    }
}

/// SplitMix64's finaliser: a well-mixed hash of one word (for seeds derived without
/// drawing from a generator).
fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A point uniformly distributed in the unit ball (rejection sampling: exact and cheap).
fn random_in_ball(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    loop {
        let p = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        if p.norm_squared() <= 1.0 {
            return p;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SceneSpec {
        SceneSpec {
            points: vec![Vector3::new(0.0, 0.0, 3.0)],
            spheres: vec![Sphere {
                count: 10,
                radius_m: 0.5,
                center_m: Vector3::new(3.0, 0.0, 3.0),
                shift_count: 3,
                shift_m: Vector3::new(2.0, 0.0, 0.0),
            }],
            tori: vec![Torus {
                count: 200,
                r1_m: 6.35,
                r2_max_m: 0.4,
                offset_m: Vector3::new(0.0, 0.0, 3.5),
            }],
            walls: vec![Wall {
                center_m: Vector3::new(0.0, 0.0, 1.0),
                u_axis: Vector3::x_axis(),
                v_axis: Vector3::y_axis(),
                patch_size_m: [2.0, 2.0],
                patch_counts: vec![45, 10, 45],
            }],
        }
    }

    #[test]
    fn same_seed_same_scene_other_seed_other_scene() {
        let s = spec();
        assert_eq!(s.generate(7), s.generate(7));
        assert_ne!(s.generate(7), s.generate(8));
        assert_eq!(s.generate(7).features.len(), s.feature_count());
    }

    #[test]
    fn generated_points_lie_in_their_shapes() {
        let scene = spec().generate(1);
        let f = &scene.features;
        assert_eq!(f[0].position_in_world, Vector3::new(0.0, 0.0, 3.0));
        // Sphere: the first three shifted by (2, 0, 0).
        for (i, feature) in f[1..11].iter().enumerate() {
            let center = if i < 3 {
                Vector3::new(5.0, 0.0, 3.0)
            } else {
                Vector3::new(3.0, 0.0, 3.0)
            };
            assert!((feature.position_in_world - center).norm() <= 0.5);
        }
        // Torus: distance from the central circle at most r2_max.
        for feature in &f[11..211] {
            let p = feature.position_in_world - Vector3::new(0.0, 0.0, 3.5);
            let radial = (p.x * p.x + p.y * p.y).sqrt();
            assert!(((radial - 6.35).powi(2) + p.z * p.z).sqrt() <= 0.4 + 1e-12);
        }
        // Wall: patch i spans u in [-3 + 2i, -1 + 2i].
        let wall = &f[211..];
        assert_eq!(wall.len(), 100);
        for (i, feature) in wall.iter().enumerate() {
            let patch = if i < 45 {
                0.0
            } else if i < 55 {
                1.0
            } else {
                2.0
            };
            let u = feature.position_in_world.x;
            assert!(
                u >= -3.0 + 2.0 * patch && u <= -1.0 + 2.0 * patch,
                "feature {i} at u = {u}"
            );
            assert_eq!(feature.position_in_world.z, 1.0);
        }
        // Ids in order.
        assert!(f.iter().enumerate().all(|(i, x)| x.id == i as u64));
    }

    #[test]
    fn wall_patches_become_surfaces_without_moving_the_features() {
        let s = spec();
        let scene = s.generate(1);
        // The features are what the generator gives without surfaces (the first feature
        // draws of seed 1 are unchanged: compare with a wall-less spec's prefix).
        let without_walls = SceneSpec {
            walls: vec![],
            ..s.clone()
        }
        .generate(1);
        assert_eq!(
            scene.features[..211],
            without_walls.features[..],
            "features before the wall"
        );
        assert!(without_walls.surfaces.is_empty());
        let surfaces = &scene.surfaces;
        assert_eq!(surfaces.len(), 3);
        for (i, surface) in surfaces.iter().enumerate() {
            assert_eq!(
                surface.center_in_world,
                Vector3::new(-2.0 + 2.0 * i as f64, 0.0, 1.0)
            );
            assert_eq!(surface.half_size_m, [1.0, 1.0]);
            assert_eq!(surface.normal_in_world.into_inner(), Vector3::z());
            assert_eq!(surface.texture, SurfaceTexture::Textured);
        }
        // Seeds differ per surface and per scene seed, and repeat for the same seed.
        assert_ne!(surfaces[0].texture_seed, surfaces[1].texture_seed);
        assert_ne!(
            surfaces[0].texture_seed,
            s.generate(2).surfaces[0].texture_seed
        );
        assert_eq!(surfaces, &s.generate(1).surfaces);
        // A patch without features is plain.
        let mut plain = s.clone();
        plain.walls[0].patch_counts = vec![45, 0, 45];
        let surfaces = plain.generate(1).surfaces;
        assert_eq!(surfaces[1].texture, SurfaceTexture::Plain);
        assert_eq!(surfaces[0].texture, SurfaceTexture::Textured);
    }
}
