//! A feature tracker modelled on ROVIO's front end, run on the simulated scene.
//!
//! Per stereo frame: tracks are kept while their feature stays detectable; free slots (at
//! most [`TrackerConfig::max_features`], ROVIO's 25) are filled with new features chosen to
//! be well spread — each new one is the candidate farthest (in pixels) from every feature
//! already tracked, as ROVIO's bucketing prefers. A feature is detectable when it projects
//! into the left image, lies within [`TrackerConfig::max_range_m`] and, if it lies on a
//! surface, is seen at less than [`TrackerConfig::max_viewing_angle_rad`] from the surface
//! normal (concealment: the report's §6.1.5 names its absence in its simulation as a
//! weakness). Measurements get Gaussian pixel noise; a fraction are outliers (a wrong match
//! displaced in both images alike, so the stereo depth still looks plausible).
//!
//! The controller's view of a feature (`position_in_cam0_m`) is what a ROVIO-like filter
//! would hold: the measured bearing times a depth from the measured stereo disparity (the
//! last good one for that track, or [`TrackerConfig::initial_depth_m`] before any).
//! Randomness only from the generator passed in; units metres, radians, pixels.

// FxHash: ids are our own small integers (no hash-flooding), and nothing depends on order.
use rustc_hash::FxHashMap as HashMap;

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use rand::{Rng, RngExt};

use super::camera::StereoCamera;
use crate::scene::Feature;

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrackerConfig {
    pub max_features: usize,
    pub max_range_m: f64,
    pub max_viewing_angle_rad: f64,
    /// Standard deviation of the pixel noise, px.
    pub pixel_noise_px: f64,
    /// Probability that a measurement is an outlier.
    pub outlier_fraction: f64,
    /// Outliers are displaced by up to this much in each axis, px.
    pub outlier_offset_px: f64,
    /// Depth assumed for a track without a stereo measurement yet (ROVIO's initial depth).
    pub initial_depth_m: f64,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        TrackerConfig {
            max_features: 25,
            max_range_m: 30.0,
            max_viewing_angle_rad: 70f64.to_radians(),
            pixel_noise_px: 0.5,
            outlier_fraction: 0.02,
            outlier_offset_px: 20.0,
            initial_depth_m: 5.0,
        }
    }
}

/// One tracked feature in one stereo frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackedFeature {
    pub id: u64,
    /// Measured pixel in the left image.
    pub left_px: Vector2<f64>,
    /// Measured pixel in the right image, if the feature is seen there too.
    pub right_px: Option<Vector2<f64>>,
    /// The tracker's estimate of the feature in `cam0` (bearing × depth), m.
    pub position_in_cam0_m: Vector3<f64>,
    /// Frames this track has lasted (1 on the frame it starts).
    pub age_frames: u32,
    /// Whether this measurement is an injected outlier (for tests and diagnostics only; an
    /// estimator must not look).
    pub outlier: bool,
    /// Truth (simulation only; an estimator must not look): how far `left_px` lies from
    /// the true projection of the surface point the track started on, px. `None` where no
    /// truth is known (live perception) or the point no longer projects into the image.
    pub track_error_px: Option<f64>,
}

impl TrackedFeature {
    /// A feature that another tracker (live perception) gives as a position only: no
    /// pixels (NaN), no age.
    pub fn from_position(id: u64, position_in_cam0_m: Vector3<f64>) -> TrackedFeature {
        TrackedFeature {
            id,
            left_px: Vector2::new(f64::NAN, f64::NAN),
            right_px: None,
            position_in_cam0_m,
            age_frames: 0,
            outlier: false,
            track_error_px: None,
        }
    }
}

/// Tracks across frames.
#[derive(Clone, Debug)]
pub struct Tracker {
    config: TrackerConfig,
    camera: StereoCamera,
    /// Tracked feature ids with their age and last stereo depth.
    tracks: Vec<TrackState>,
}

#[derive(Clone, Copy, Debug)]
struct TrackState {
    id: u64,
    age_frames: u32,
    depth_m: Option<f64>,
}

impl Tracker {
    pub fn new(camera: StereoCamera, config: TrackerConfig) -> Tracker {
        Tracker {
            config,
            camera,
            tracks: Vec::new(),
        }
    }

    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Tracks the scene from the true camera pose `world_from_cam0` for one frame.
    pub fn track(
        &mut self,
        world_from_cam0: &Isometry3<f64>,
        features: &[Feature],
        rng: &mut impl Rng,
    ) -> Vec<TrackedFeature> {
        let cam0_from_world = world_from_cam0.inverse();
        let camera_in_world = world_from_cam0.translation.vector;
        let by_id: HashMap<u64, &Feature> = self
            .tracks
            .iter()
            .filter_map(|t| features.iter().find(|f| f.id == t.id).map(|f| (t.id, f)))
            .collect();
        // Keep the tracks whose feature is still detectable.
        let mut kept = Vec::with_capacity(self.config.max_features);
        let mut taken: Vec<Vector2<f64>> = Vec::new();
        for track in &self.tracks {
            if let Some(f) = by_id.get(&track.id)
                && let Some(px) = self.detectable(&cam0_from_world, &camera_in_world, f)
            {
                taken.push(px);
                kept.push((
                    TrackState {
                        age_frames: track.age_frames + 1,
                        ..*track
                    },
                    **f,
                ));
            }
        }
        // Fill the free slots with well-spread new features.
        if kept.len() < self.config.max_features {
            let tracked: Vec<u64> = kept.iter().map(|(t, _)| t.id).collect();
            let mut candidates: Vec<(Vector2<f64>, &Feature)> = features
                .iter()
                .filter(|f| !tracked.contains(&f.id))
                .filter_map(|f| {
                    self.detectable(&cam0_from_world, &camera_in_world, f)
                        .map(|px| (px, f))
                })
                .collect();
            while kept.len() < self.config.max_features && !candidates.is_empty() {
                let best = if taken.is_empty() {
                    // Nothing tracked yet: start nearest the image centre.
                    let centre = Vector2::new(self.camera.left.cx, self.camera.left.cy);
                    argmax(&candidates, |(px, _)| -(px - centre).norm_squared())
                } else {
                    argmax(&candidates, |(px, _)| {
                        taken
                            .iter()
                            .map(|t| (px - t).norm_squared())
                            .fold(f64::INFINITY, f64::min)
                    })
                };
                let (px, f) = candidates.swap_remove(best);
                taken.push(px);
                kept.push((
                    TrackState {
                        id: f.id,
                        age_frames: 1,
                        depth_m: None,
                    },
                    *f,
                ));
            }
        }
        // Measure.
        let mut out = Vec::with_capacity(kept.len());
        self.tracks.clear();
        for (mut track, f) in kept {
            let p = cam0_from_world
                .transform_point(&Point3::from(f.position_in_world))
                .coords;
            let (left, right) = self.camera.project(&p);
            let Some(left) = left else { continue };
            let mut noise = || {
                Vector2::new(
                    gaussian(rng) * self.config.pixel_noise_px,
                    gaussian(rng) * self.config.pixel_noise_px,
                )
            };
            let mut left_px = left + noise();
            let mut right_px = right.map(|r| r + noise());
            let outlier = rng.random_bool(self.config.outlier_fraction.clamp(0.0, 1.0));
            if outlier {
                let o = self.config.outlier_offset_px;
                let offset = Vector2::new(rng.random_range(-o..o), rng.random_range(-o..o));
                left_px += offset;
                right_px = right_px.map(|r| r + offset);
            }
            if let Some(r) = right_px {
                let disparity = left_px.x - r.x;
                if disparity > 0.5 {
                    track.depth_m = Some(self.camera.left.fx * self.camera.baseline_m / disparity);
                }
            }
            let depth = track.depth_m.unwrap_or(self.config.initial_depth_m);
            let n = self.camera.left.normalised_from_pixel(&left_px);
            out.push(TrackedFeature {
                id: track.id,
                left_px,
                right_px,
                position_in_cam0_m: Vector3::new(n.x, n.y, 1.0) * depth,
                age_frames: track.age_frames,
                outlier,
                // The model re-measures the feature itself every frame: its error is this
                // frame's noise (and outlier offset), never a drift.
                track_error_px: Some((left_px - left).norm()),
            });
            self.tracks.push(track);
        }
        out
    }

    /// The left-image pixel of a feature if the tracker can detect it from here.
    fn detectable(
        &self,
        cam0_from_world: &Isometry3<f64>,
        camera_in_world: &Vector3<f64>,
        f: &Feature,
    ) -> Option<Vector2<f64>> {
        let to_feature = f.position_in_world - camera_in_world;
        let range = to_feature.norm();
        if range > self.config.max_range_m {
            return None;
        }
        if let Some(normal) = f.normal_in_world {
            // The angle between the surface normal and the direction back to the camera.
            let cos = -to_feature.dot(&normal) / range;
            if cos < self.config.max_viewing_angle_rad.cos() {
                return None;
            }
        }
        let p = cam0_from_world
            .transform_point(&Point3::from(f.position_in_world))
            .coords;
        self.camera.left.project(&p)
    }
}

fn argmax<T>(items: &[T], key: impl Fn(&T) -> f64) -> usize {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, item) in items.iter().enumerate() {
        let k = key(item);
        if k > best.1 {
            best = (i, k);
        }
    }
    best.0
}

/// A standard normal sample (Box–Muller; one of the pair is discarded for simplicity).
pub(crate) fn gaussian(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::MIN_POSITIVE..1.0);
    let u2: f64 = rng.random_range(0.0..1.0);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::camera::Pinhole;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn camera() -> StereoCamera {
        let p = Pinhole::from_fov(752, 480, [98f64.to_radians(), 73f64.to_radians()]);
        StereoCamera::new(p, p, 0.11)
    }

    /// A wall 4 m in front of the camera (z), facing it, with a grid of features.
    fn wall(n: usize) -> Vec<Feature> {
        (0..n * n)
            .map(|i| Feature {
                id: i as u64,
                position_in_world: Vector3::new(
                    (i % n) as f64 * 0.4 - 0.2 * n as f64,
                    (i / n) as f64 * 0.3 - 0.15 * n as f64,
                    4.0,
                ),
                normal_in_world: Some(Vector3::new(0.0, 0.0, -1.0)),
            })
            .collect()
    }

    #[test]
    fn at_most_max_features_well_spread_and_kept_across_frames() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut tracker = Tracker::new(camera(), TrackerConfig::default());
        let scene = wall(20);
        let first = tracker.track(&Isometry3::identity(), &scene, &mut rng);
        assert_eq!(first.len(), 25);
        // Well spread: the closest pair is far apart compared with the wall's grid pitch
        // in pixels (~0.4 m at 4 m ≈ 30 px).
        let mut closest = f64::INFINITY;
        for (i, a) in first.iter().enumerate() {
            for b in &first[i + 1..] {
                closest = closest.min((a.left_px - b.left_px).norm());
            }
        }
        assert!(closest > 60.0, "closest pair {closest} px");
        let moved = Isometry3::translation(0.05, 0.0, 0.0);
        let second = tracker.track(&moved, &scene, &mut rng);
        let ids = |v: &[TrackedFeature]| v.iter().map(|f| f.id).collect::<Vec<_>>();
        assert_eq!(ids(&first), ids(&second), "tracks persist while visible");
        assert!(second.iter().all(|f| f.age_frames == 2));
    }

    #[test]
    fn range_and_viewing_angle_limit_detection() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let config = TrackerConfig {
            max_range_m: 3.0,
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::new(camera(), config);
        assert!(
            tracker
                .track(&Isometry3::identity(), &wall(10), &mut rng)
                .is_empty()
        );
        // Seen from behind (the wall faces away): nothing.
        let mut tracker = Tracker::new(camera(), TrackerConfig::default());
        let mut back = wall(10);
        for f in &mut back {
            f.normal_in_world = Some(Vector3::new(0.0, 0.0, 1.0));
        }
        assert!(
            tracker
                .track(&Isometry3::identity(), &back, &mut rng)
                .is_empty()
        );
    }

    #[test]
    fn noise_outliers_and_depth_are_as_configured() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let config = TrackerConfig {
            outlier_fraction: 0.0,
            pixel_noise_px: 0.0,
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::new(camera(), config);
        let scene = wall(20);
        for f in tracker.track(&Isometry3::identity(), &scene, &mut rng) {
            let truth = scene[f.id as usize].position_in_world;
            assert!((f.position_in_cam0_m - truth).norm() < 1e-6, "{f:?}");
            assert!(!f.outlier);
        }
        let config = TrackerConfig {
            outlier_fraction: 0.3,
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::new(camera(), config);
        let mut outliers = 0;
        let mut total = 0;
        for k in 0..40 {
            let pose = Isometry3::translation(0.01 * k as f64, 0.0, 0.0);
            let frame = tracker.track(&pose, &scene, &mut rng);
            total += frame.len();
            outliers += frame.iter().filter(|f| f.outlier).count();
        }
        let share = outliers as f64 / total as f64;
        assert!((share - 0.3).abs() < 0.05, "outlier share {share}");
    }
}
