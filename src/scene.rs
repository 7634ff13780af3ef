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

/// A generated scene.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Scene {
    pub features: Vec<Feature>,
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

    /// Generates the features with a generator seeded by `seed`.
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
        }
    }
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
}
