//! Stereo visual odometry on feature-tracker measurements: per stereo frame, the left
//! pixel (and, where matched, the right pixel) of each tracked feature goes in, and the
//! estimated `world_from_cam0` pose and a tracking state come out.
//!
//! Each frame: stereo pairs are triangulated in `cam0` (the mount is rectified: `cam1` sits
//! at `+baseline` along `cam0`'s x with the same orientation, so depth is `b / (x₀ − x₁)` in
//! normalised coordinates); the current left pixels of features that already have a
//! landmark give 2D–3D correspondences; a P3P solver (Grunert's quartic) inside MSAC-scored
//! RANSAC finds the pose and its inliers; Levenberg–Marquardt then minimises the pixel
//! reprojection error in both cameras over the inliers, with a gyro prior on the rotation
//! when an IMU prediction is given. New stereo features then become landmarks.
//!
//! Landmark policy: a landmark is created from the stereo triangulation of the frame in
//! which its feature was (re)acquired with a usable stereo pair, placed in the world with
//! that frame's estimated pose. On every later tracked frame in which it is an inlier with a
//! usable stereo pair, the new triangulation (placed with the new pose) is fused in by an
//! information-weighted running mean in world coordinates, the information being the
//! inverse first-order triangulation covariance evaluated at the landmark's current
//! estimate: evaluated at the new measurement, it would favour the draws whose noise made
//! them nearer and bias the map towards the camera. A landmark is dropped when its id is
//! missing from a frame, when it fails the inlier test after refinement, and when tracking
//! is lost. On the noisy test stroke this fusion cut the drift from 1–4 % (keeping the
//! first triangulation) to 0.3–1.1 % of the distance.
//!
//! States: a frame that (re)creates the map is `Initialising` (the first frame after
//! [`StereoVo::new`], and the first after a loss, provided it has at least `min_inliers`
//! usable stereo pairs; otherwise it is `Lost`); its pose is the start pose or the
//! propagated one. A frame with fewer than `min_inliers` inliers (or inliers on a line) is
//! `Lost`: the map is cleared and the pose follows the prediction, or is held without one.
//!
//! Invariants: the output is a deterministic function of the inputs and the RNG stream; no
//! input (empty frames, duplicate ids, features without right pixels, points at infinity,
//! degenerate geometry) panics: those end in [`TrackingState::Lost`]. Units: metres,
//! radians, pixels (distorted image coordinates of [`Pinhole`](super::camera::Pinhole)).
//!
//! Layout: this file is the estimator (configuration, the per-frame state machine, the
//! landmark map and its fusion); `stereo` triangulates and projects, `ransac` finds the
//! pose and its inliers from `p3p` samples, `refine` polishes the pose by
//! Levenberg–Marquardt. Each file holds the unit tests of its code; `fixtures` the test
//! scenes they share.

mod p3p;
mod ransac;
mod refine;
mod stereo;

#[cfg(test)]
mod fixtures;

// Ids are our own small integers: no hash-flooding to defend against, and FxHash is a
// fraction of SipHash's cost (the VO looks landmarks up for every observation). Nothing
// depends on the maps' order.
use rustc_hash::{FxHashMap as HashMap, FxHashSet as HashSet};

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::Serialize;

use super::camera::{MIN_DEPTH_M, StereoCamera};
use ransac::ransac_pose;
use refine::{Residual, refine_pose};
use stereo::{left_error_px, right_error_px, triangulate, triangulation_covariance};

/// Inlier re-classification and refinement rounds after RANSAC.
const REFINE_ROUNDS: usize = 3;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum VoError {
    #[error("config: {field} = {value}: {reason}")]
    InvalidConfig {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("camera: baseline {0} m must be positive and finite")]
    InvalidBaseline(f64),
}

/// One tracked feature in one stereo frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoObservation {
    /// The tracker's feature id: the same id in consecutive frames is the same point.
    pub id: u64,
    pub left_px: Vector2<f64>,
    /// The matched pixel in the right image, if the stereo match succeeded.
    pub right_px: Option<Vector2<f64>>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoConfig {
    /// Fewer RANSAC/refinement inliers than this means the frame is not tracked. At least 3
    /// (the P3P sample size).
    pub min_inliers: usize,
    /// The most RANSAC samples per frame (fewer when the adaptive stop criterion is met).
    pub ransac_iterations: usize,
    /// A correspondence is an inlier when its reprojection error is below this (px).
    pub ransac_threshold_px: f64,
    /// Triangulations deeper than this are not made into landmarks (m).
    pub max_depth_m: f64,
    /// Standard deviation of the IMU's rotation prediction over one frame (rad).
    pub gyro_prior_sigma_rad: f64,
    /// Levenberg–Marquardt iterations per refinement round.
    pub refine_iterations: usize,
}

impl Default for VoConfig {
    fn default() -> Self {
        VoConfig {
            min_inliers: 10,
            ransac_iterations: 200,
            ransac_threshold_px: 2.0,
            // ≈ 2.5 px of disparity on the EuRoC rig (f ≈ 458 px, b = 0.11 m): beyond, the
            // depth error from half a pixel of noise exceeds 20 %.
            max_depth_m: 20.0,
            gyro_prior_sigma_rad: 0.005,
            refine_iterations: 10,
        }
    }
}

impl VoConfig {
    pub fn validate(&self) -> Result<(), VoError> {
        let positive = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(VoError::InvalidConfig {
                    field,
                    value,
                    reason: "must be positive and finite",
                })
            }
        };
        if self.min_inliers < 3 {
            return Err(VoError::InvalidConfig {
                field: "min_inliers",
                value: self.min_inliers as f64,
                reason: "must be at least 3 (the P3P sample)",
            });
        }
        if self.ransac_iterations == 0 {
            return Err(VoError::InvalidConfig {
                field: "ransac_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        positive("ransac_threshold_px", self.ransac_threshold_px)?;
        positive("max_depth_m", self.max_depth_m)?;
        positive("gyro_prior_sigma_rad", self.gyro_prior_sigma_rad)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum TrackingState {
    /// Landmarks were (re)created in this frame; the pose is the previous (or propagated)
    /// one.
    Initialising,
    /// The pose was estimated from the landmarks.
    Tracking,
    /// Too few inliers: the pose follows the prediction (or is held).
    Lost,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct VoEstimate {
    pub state: TrackingState,
    pub world_from_cam0: Isometry3<f64>,
    /// Observations matched to an existing landmark (2D–3D correspondences); on an
    /// `Initialising` frame, the landmarks created.
    pub tracked: usize,
    /// Correspondences that passed RANSAC and refinement (0 unless `Tracking`).
    pub inliers: usize,
    /// RMS over the inliers' left and right pixel errors, after refinement (px).
    pub reprojection_rms_px: Option<f64>,
}

impl VoEstimate {
    /// Before an external VO (live perception) has given a pose: the given one.
    pub fn initialising(world_from_cam0: Isometry3<f64>) -> VoEstimate {
        VoEstimate {
            state: TrackingState::Initialising,
            world_from_cam0,
            tracked: 0,
            inliers: 0,
            reprojection_rms_px: None,
        }
    }

    /// An external VO's pose: tracking while its poses are fresh, lost when they stopped.
    pub fn external(world_from_cam0: Isometry3<f64>, fresh: bool, tracked: usize) -> VoEstimate {
        VoEstimate {
            state: if fresh {
                TrackingState::Tracking
            } else {
                TrackingState::Lost
            },
            world_from_cam0,
            tracked,
            inliers: if fresh { tracked } else { 0 },
            reprojection_rms_px: None,
        }
    }
}

/// The motion since the previous frame, from the IMU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prediction {
    /// The current `cam0` pose in the previous frame's `cam0`.
    pub cam0_prev_from_cam0: Isometry3<f64>,
    /// Only the rotation is meaningful (gyro only): the translation is ignored and the
    /// position is predicted to stay put.
    pub rotation_only: bool,
}

/// The stereo VO state: the current pose, the landmark map and the tracking state.
#[derive(Clone, Debug)]
pub struct StereoVo {
    camera: StereoCamera,
    config: VoConfig,
    world_from_cam0: Isometry3<f64>,
    /// Landmarks by feature id.
    landmarks: HashMap<u64, Landmark>,
    /// No landmarks to track against: the next frame with enough stereo features
    /// (re)initialises.
    needs_init: bool,
    /// The last frame's correspondences (feature id, inlier) when it was tracked; empty
    /// after an initialisation or a loss (no verdict on any feature).
    matches: Vec<(u64, bool)>,
}

/// A landmark: the information-weighted mean of its stereo triangulations in the world.
#[derive(Clone, Copy, Debug)]
struct Landmark {
    in_world: Vector3<f64>,
    /// Sum of the triangulations' information matrices (for 1 px of pixel noise), world
    /// frame, 1/m².
    information: Matrix3<f64>,
    /// Sum of information × triangulated position.
    information_times_position: Vector3<f64>,
}

impl Landmark {
    fn new(in_world: Vector3<f64>, information: Matrix3<f64>) -> Landmark {
        Landmark {
            in_world,
            information,
            information_times_position: information * in_world,
        }
    }

    fn fuse(&mut self, in_world: Vector3<f64>, information: Matrix3<f64>) {
        let total = self.information + information;
        let total_times_position = self.information_times_position + information * in_world;
        if let Some(position) = total.cholesky().map(|c| c.solve(&total_times_position)) {
            self.in_world = position;
            self.information = total;
            self.information_times_position = total_times_position;
        }
    }
}

/// A 2D–3D correspondence for pose estimation.
#[derive(Clone, Copy, Debug)]
struct Correspondence {
    landmark_in_world: Vector3<f64>,
    left_px: Vector2<f64>,
    right_px: Option<Vector2<f64>>,
    /// Unit bearing of the left pixel in `cam0` (undistorted).
    left_bearing: Vector3<f64>,
}

impl StereoVo {
    /// Fails on an invalid config or a non-positive baseline (triangulation needs one).
    pub fn new(
        camera: StereoCamera,
        config: VoConfig,
        world_from_cam0_start: Isometry3<f64>,
    ) -> Result<Self, VoError> {
        config.validate()?;
        if !(camera.baseline_m.is_finite() && camera.baseline_m > 0.0) {
            return Err(VoError::InvalidBaseline(camera.baseline_m));
        }
        Ok(StereoVo {
            camera,
            config,
            world_from_cam0: world_from_cam0_start,
            landmarks: HashMap::default(),
            needs_init: true,
            matches: Vec::new(),
        })
    }

    /// The last processed frame's correspondences: each matched feature's id and whether
    /// it was an inlier of the pose (empty unless that frame was `Tracking`).
    pub fn last_matches(&self) -> &[(u64, bool)] {
        &self.matches
    }

    pub fn world_from_cam0(&self) -> Isometry3<f64> {
        self.world_from_cam0
    }

    /// The number of landmarks in the map.
    pub fn landmark_count(&self) -> usize {
        self.landmarks.len()
    }

    /// Processes one stereo frame. Observations with non-finite pixels are ignored (a
    /// non-finite right pixel only loses the stereo match); ids that occur more than once
    /// in a frame are ambiguous and all their observations are ignored.
    pub fn process(
        &mut self,
        observations: &[StereoObservation],
        prediction: Option<&Prediction>,
        rng: &mut impl rand::Rng,
    ) -> VoEstimate {
        let observations = sanitise(observations);
        self.matches.clear();
        let world_from_cam0_predicted = match prediction {
            Some(p) if p.rotation_only => {
                self.world_from_cam0
                    * Isometry3::from_parts(
                        Translation3::identity(),
                        p.cam0_prev_from_cam0.rotation,
                    )
            }
            Some(p) => self.world_from_cam0 * p.cam0_prev_from_cam0,
            None => self.world_from_cam0,
        };
        // Renormalised: while lost, poses are chained frame after frame, and a caller that
        // forms the prediction as `previous⁻¹ · predicted` squares any norm error of the
        // quaternion per frame (found on a 45 s loss: the norm reached 1e2 and then NaN).
        let world_from_cam0_predicted = Isometry3::from_parts(
            world_from_cam0_predicted.translation,
            UnitQuaternion::new_normalize(*world_from_cam0_predicted.rotation.quaternion()),
        );
        let rotation_prior = prediction.map(|_| world_from_cam0_predicted.rotation);

        let present: HashSet<u64> = observations.iter().map(|o| o.id).collect();
        self.landmarks.retain(|id, _| present.contains(id));

        if self.needs_init {
            return self.initialise(&observations, world_from_cam0_predicted);
        }

        let correspondences: Vec<(u64, Correspondence)> = observations
            .iter()
            .filter_map(|o| {
                let landmark_in_world = self.landmarks.get(&o.id)?.in_world;
                Some((
                    o.id,
                    Correspondence {
                        landmark_in_world,
                        left_px: o.left_px,
                        right_px: o.right_px,
                        left_bearing: self.camera.left.bearing(&o.left_px),
                    },
                ))
            })
            .collect();
        let tracked = correspondences.len();
        let points: Vec<Correspondence> = correspondences.iter().map(|(_, c)| *c).collect();

        let estimate = if tracked >= self.config.min_inliers {
            self.estimate_pose(&points, &world_from_cam0_predicted, rotation_prior, rng)
        } else {
            None
        };
        let Some((cam0_from_world, inlier_mask, rms)) = estimate else {
            return self.lose(world_from_cam0_predicted, tracked);
        };

        self.world_from_cam0 = cam0_from_world.inverse();
        // Outlying landmarks are probably wrong (a bad match at creation or a tracker
        // jump): forget them, so that the feature is re-triangulated below.
        let mut inlier_ids = HashSet::default();
        for ((id, _), inlier) in correspondences.iter().zip(&inlier_mask) {
            self.matches.push((*id, *inlier));
            if *inlier {
                inlier_ids.insert(*id);
            } else {
                self.landmarks.remove(id);
            }
        }
        self.fuse_landmarks(&observations, &inlier_ids);
        self.add_landmarks(&observations);
        VoEstimate {
            state: TrackingState::Tracking,
            world_from_cam0: self.world_from_cam0,
            tracked,
            inliers: inlier_mask.iter().filter(|&&i| i).count(),
            reprojection_rms_px: Some(rms),
        }
    }

    fn initialise(
        &mut self,
        observations: &[StereoObservation],
        world_from_cam0: Isometry3<f64>,
    ) -> VoEstimate {
        self.world_from_cam0 = world_from_cam0;
        self.landmarks.clear();
        let created = self.add_landmarks(observations);
        if created < self.config.min_inliers {
            return self.lose(world_from_cam0, 0);
        }
        self.needs_init = false;
        VoEstimate {
            state: TrackingState::Initialising,
            world_from_cam0,
            tracked: created,
            inliers: 0,
            reprojection_rms_px: None,
        }
    }

    fn lose(&mut self, world_from_cam0: Isometry3<f64>, tracked: usize) -> VoEstimate {
        self.world_from_cam0 = world_from_cam0;
        self.landmarks.clear();
        self.needs_init = true;
        VoEstimate {
            state: TrackingState::Lost,
            world_from_cam0,
            tracked,
            inliers: 0,
            reprojection_rms_px: None,
        }
    }

    /// The triangulation of a stereo observation, in the world at the current pose, with
    /// its information matrix (world frame).
    fn triangulate_in_world(
        &self,
        observation: &StereoObservation,
    ) -> Option<(Vector3<f64>, Matrix3<f64>)> {
        let (p_in_cam0, covariance_in_cam0) = triangulate(
            &self.camera,
            &observation.left_px,
            &observation.right_px?,
            self.config.max_depth_m,
            self.config.ransac_threshold_px,
        )?;
        let rotation = self
            .world_from_cam0
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let information = (rotation * covariance_in_cam0 * rotation.transpose())
            .try_inverse()
            .filter(|m| m.iter().all(|v| v.is_finite()))?;
        let landmark_in_world = self.world_from_cam0 * Point3::from(p_in_cam0);
        Some((landmark_in_world.coords, information))
    }

    /// Creates landmarks, at the current pose, for stereo observations without one.
    /// Returns how many were created.
    fn add_landmarks(&mut self, observations: &[StereoObservation]) -> usize {
        let mut created = 0;
        for o in observations {
            if self.landmarks.contains_key(&o.id) {
                continue;
            }
            let Some((in_world, information)) = self.triangulate_in_world(o) else {
                continue;
            };
            self.landmarks
                .insert(o.id, Landmark::new(in_world, information));
            created += 1;
        }
        created
    }

    /// Fuses this frame's triangulations into the inlier landmarks. The weight comes from
    /// the landmark's current estimate, not from the new triangulation: weighting by the
    /// measured depth would favour the measurements whose noise made them nearer, and
    /// bias the map towards the camera.
    fn fuse_landmarks(&mut self, observations: &[StereoObservation], inlier_ids: &HashSet<u64>) {
        let cam0_from_world = self.world_from_cam0.inverse();
        let rotation = self
            .world_from_cam0
            .rotation
            .to_rotation_matrix()
            .into_inner();
        for o in observations.iter().filter(|o| inlier_ids.contains(&o.id)) {
            let Some((in_world, _)) = self.triangulate_in_world(o) else {
                continue;
            };
            let Some(landmark) = self.landmarks.get_mut(&o.id) else {
                continue;
            };
            let expected_in_cam0 = cam0_from_world * Point3::from(landmark.in_world);
            if expected_in_cam0.z < MIN_DEPTH_M {
                continue;
            }
            let covariance = triangulation_covariance(&self.camera, &expected_in_cam0.coords);
            let Some(information) = (rotation * covariance * rotation.transpose()).try_inverse()
            else {
                continue;
            };
            landmark.fuse(in_world, information);
        }
    }

    /// RANSAC + refinement. Returns `cam0_from_world`, the inlier mask and the inlier RMS,
    /// or `None` with fewer than `min_inliers` inliers.
    fn estimate_pose(
        &self,
        points: &[Correspondence],
        world_from_cam0_predicted: &Isometry3<f64>,
        rotation_prior: Option<UnitQuaternion<f64>>,
        rng: &mut impl rand::Rng,
    ) -> Option<(Isometry3<f64>, Vec<bool>, f64)> {
        let threshold = self.config.ransac_threshold_px;
        let ransac = ransac_pose(
            &self.camera.left,
            points,
            &world_from_cam0_predicted.inverse(),
            self.config.ransac_iterations,
            threshold,
            rng,
        )?;
        let mut cam0_from_world = ransac.cam0_from_world;
        let mut inliers = ransac.inliers;
        let prior = rotation_prior.map(|r| (r, self.config.gyro_prior_sigma_rad));
        for _ in 0..REFINE_ROUNDS {
            if inliers.iter().filter(|&&i| i).count() < self.config.min_inliers {
                return None;
            }
            let used: Vec<Residual> = points
                .iter()
                .zip(&inliers)
                .filter(|(_, i)| **i)
                .map(|(c, _)| {
                    // A right pixel that disagrees with the pose is a bad stereo match,
                    // not a bad landmark: use the left pixel only.
                    let right_px = c.right_px.filter(|r| {
                        right_error_px(&self.camera, &cam0_from_world, c, r)
                            .is_some_and(|e| e < threshold)
                    });
                    Residual {
                        landmark_in_world: c.landmark_in_world,
                        left_px: c.left_px,
                        right_px,
                    }
                })
                .collect();
            cam0_from_world = refine_pose(
                &self.camera,
                &used,
                &cam0_from_world,
                prior,
                self.config.refine_iterations,
            );
            let reclassified: Vec<bool> = points
                .iter()
                .map(|c| {
                    left_error_px(&self.camera.left, &cam0_from_world, c)
                        .is_some_and(|e| e < threshold)
                })
                .collect();
            let changed = reclassified != inliers;
            inliers = reclassified;
            if !changed {
                break;
            }
        }
        let count = inliers.iter().filter(|&&i| i).count();
        if count < self.config.min_inliers {
            return None;
        }
        let inlier_landmarks: Vec<Vector3<f64>> = points
            .iter()
            .zip(&inliers)
            .filter(|(_, i)| **i)
            .map(|(c, _)| c.landmark_in_world)
            .collect();
        if !spans_a_plane(&inlier_landmarks) {
            return None;
        }
        let (mut sum_sq, mut n) = (0.0, 0usize);
        for (c, _) in points.iter().zip(&inliers).filter(|(_, i)| **i) {
            if let Some(e) = left_error_px(&self.camera.left, &cam0_from_world, c) {
                sum_sq += e * e;
                n += 1;
            }
            if let Some(e) = c
                .right_px
                .and_then(|r| right_error_px(&self.camera, &cam0_from_world, c, &r))
                .filter(|&e| e < threshold)
            {
                sum_sq += e * e;
                n += 1;
            }
        }
        let rms = (sum_sq / n.max(1) as f64).sqrt();
        Some((cam0_from_world, inliers, rms))
    }
}

/// Whether points are spread in at least two directions: on a line (or at one point) the
/// rotation about that line is unobservable even if every residual vanishes. The second
/// principal spread must exceed 1 mm and 10⁻³ of the first.
fn spans_a_plane(points: &[Vector3<f64>]) -> bool {
    if points.len() < 3 {
        return false;
    }
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let covariance = points
        .iter()
        .map(|p| (p - mean) * (p - mean).transpose())
        .sum::<Matrix3<f64>>()
        / points.len() as f64;
    let mut spread: Vec<f64> = covariance.symmetric_eigenvalues().iter().copied().collect();
    spread.sort_by(|a, b| b.total_cmp(a));
    spread[1] > 1e-6 && spread[1] > 1e-6 * spread[0]
}

/// Drops observations with non-finite left pixels and ids seen more than once; clears
/// non-finite right pixels.
fn sanitise(observations: &[StereoObservation]) -> Vec<StereoObservation> {
    let mut count: HashMap<u64, usize> = HashMap::default();
    for o in observations {
        *count.entry(o.id).or_default() += 1;
    }
    let finite = |p: &Vector2<f64>| p.x.is_finite() && p.y.is_finite();
    observations
        .iter()
        .filter(|o| count[&o.id] == 1 && finite(&o.left_px))
        .map(|o| StereoObservation {
            right_px: o.right_px.filter(finite),
            ..*o
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    use super::fixtures::{
        landmarks_in_view, normal, observe, pose_error, stereo, true_world_from_cam0,
    };

    /// Acceptance: noiseless observations of a known motion are tracked to 1e-6 m and
    /// 1e-6 rad at every frame, without and with an exact IMU prediction.
    #[test]
    fn noiseless_trajectory_matches_the_truth() {
        let camera = stereo();
        for with_prediction in [false, true] {
            let mut rng = ChaCha8Rng::seed_from_u64(4);
            let landmarks =
                landmarks_in_view(&camera, &true_world_from_cam0(0, 0.025), 40, &mut rng);
            let mut vo =
                StereoVo::new(camera, VoConfig::default(), true_world_from_cam0(0, 0.025)).unwrap();
            for frame in 0..=20 {
                let truth = true_world_from_cam0(frame, 0.025);
                let observations = observe(&camera, &truth, &landmarks, 0.0, &mut rng);
                let prediction = (with_prediction && frame > 0).then(|| Prediction {
                    cam0_prev_from_cam0: true_world_from_cam0(frame - 1, 0.025).inverse() * truth,
                    rotation_only: false,
                });
                let estimate = vo.process(&observations, prediction.as_ref(), &mut rng);
                let expected = if frame == 0 {
                    TrackingState::Initialising
                } else {
                    TrackingState::Tracking
                };
                assert_eq!(estimate.state, expected, "frame {frame}");
                let (dt, dr) = pose_error(&estimate.world_from_cam0, &truth);
                assert!(
                    dt < 1e-6 && dr < 1e-6,
                    "prediction {with_prediction}, frame {frame}: {dt:e} m, {dr:e} rad"
                );
                if frame > 0 {
                    assert!(estimate.inliers >= 30, "frame {frame}: {estimate:?}");
                    assert!(estimate.reprojection_rms_px.unwrap() < 1e-6);
                }
            }
            // The camera moved about 0.5 m.
            assert!((true_world_from_cam0(20, 0.025).translation.vector.x - 0.5).abs() < 1e-12);
        }
    }

    /// Runs the noisy 4 m stroke and returns (final translation error m, distance m, final
    /// rotation error rad).
    fn noisy_stroke(seed: u64, gyro: bool) -> (f64, f64, f64) {
        let camera = stereo();
        let step_m = 0.05;
        let frames = 80;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut landmarks = Vec::new();
        for key in (0..=frames).step_by(5) {
            landmarks.extend(landmarks_in_view(
                &camera,
                &true_world_from_cam0(key, step_m),
                20,
                &mut rng,
            ));
        }
        let mut vo =
            StereoVo::new(camera, VoConfig::default(), true_world_from_cam0(0, step_m)).unwrap();
        let mut distance = 0.0;
        for frame in 0..=frames {
            let truth = true_world_from_cam0(frame, step_m);
            let observations = observe(&camera, &truth, &landmarks, 0.5, &mut rng);
            let prediction = (gyro && frame > 0).then(|| {
                // A gyro with 0.5 mrad of error per frame, well inside the prior's σ.
                let error = UnitQuaternion::from_scaled_axis(
                    Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * 5e-4,
                );
                let relative = true_world_from_cam0(frame - 1, step_m).inverse() * truth;
                Prediction {
                    cam0_prev_from_cam0: Isometry3::from_parts(
                        Translation3::identity(),
                        error * relative.rotation,
                    ),
                    rotation_only: true,
                }
            });
            let estimate = vo.process(&observations, prediction.as_ref(), &mut rng);
            if frame > 0 {
                assert_eq!(
                    estimate.state,
                    TrackingState::Tracking,
                    "frame {frame}: {estimate:?}"
                );
                // Half a pixel of noise on each axis of the current pixel (2-D RMS ≈ 0.7 px)
                // plus about as much from the landmark's own triangulation noise, which
                // reprojects into the image with the same pixels: ≈ 1 px. A wrong pose
                // shows as several pixels; a residual far below the noise as fitting to it.
                let rms = estimate.reprojection_rms_px.unwrap();
                assert!(rms > 0.5 && rms < 1.5, "frame {frame}: rms {rms}");
                distance += (truth.translation.vector
                    - true_world_from_cam0(frame - 1, step_m).translation.vector)
                    .norm();
            }
        }
        let (dt, dr) = pose_error(&vo.world_from_cam0(), &true_world_from_cam0(frames, step_m));
        (dt, distance, dr)
    }

    #[test]
    fn noisy_stroke_drift_is_small() {
        for gyro in [false, true] {
            let mut worst: f64 = 0.0;
            for seed in 10..15 {
                let (dt, distance, dr) = noisy_stroke(seed, gyro);
                println!(
                    "gyro prior {gyro}, seed {seed}: final drift {dt:.4} m over {distance:.3} m = {:.2} %, rotation {:.3} mrad",
                    100.0 * dt / distance,
                    dr * 1e3
                );
                worst = worst.max(dt / distance);
            }
            // Observed: at most 1.2 % over these seeds. 3 % leaves room for other seeds but
            // not for a map that is not fused (up to 3.9 % in development) or is biased.
            assert!(worst < 0.03, "worst drift {:.2} %", 100.0 * worst);
        }
    }

    /// Frames 10–14 keep only 5 observations (< min_inliers): Lost, and the pose follows
    /// the prediction, which here carries a 1 cm per frame bias so that following it is
    /// distinguishable from following the truth. Frame 15 re-creates landmarks from the
    /// propagated pose (Initialising), and from 16 on the motion is tracked again, offset
    /// by exactly the drift accumulated while lost.
    #[test]
    fn lost_frames_follow_the_prediction_and_tracking_recovers() {
        let camera = stereo();
        let step_m = 0.025;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let landmarks = landmarks_in_view(&camera, &true_world_from_cam0(10, step_m), 60, &mut rng);
        let mut vo =
            StereoVo::new(camera, VoConfig::default(), true_world_from_cam0(0, step_m)).unwrap();
        let bias = Isometry3::translation(0.01, 0.0, 0.0);
        let mut previous = vo.world_from_cam0();
        let mut offset_at_reinit = None;
        for frame in 0..30 {
            let truth = true_world_from_cam0(frame, step_m);
            let mut observations = observe(&camera, &truth, &landmarks, 0.0, &mut rng);
            let lost_frame = (10..15).contains(&frame);
            if lost_frame {
                observations.truncate(5);
            }
            let prediction = (frame > 0).then(|| {
                let relative = true_world_from_cam0(frame - 1, step_m).inverse() * truth;
                Prediction {
                    cam0_prev_from_cam0: if lost_frame {
                        relative * bias
                    } else {
                        relative
                    },
                    rotation_only: false,
                }
            });
            let estimate = vo.process(&observations, prediction.as_ref(), &mut rng);
            let expected_state = match frame {
                0 | 15 => TrackingState::Initialising,
                10..15 => TrackingState::Lost,
                _ => TrackingState::Tracking,
            };
            assert_eq!(
                estimate.state, expected_state,
                "frame {frame}: {estimate:?}"
            );
            match estimate.state {
                TrackingState::Lost | TrackingState::Initialising if frame > 0 => {
                    // The propagated pose: exactly the previous one times the prediction.
                    let propagated = previous * prediction.unwrap().cam0_prev_from_cam0;
                    let (dt, dr) = pose_error(&estimate.world_from_cam0, &propagated);
                    assert!(
                        dt < 1e-12 && dr < 1e-12,
                        "frame {frame}: {dt:e} m, {dr:e} rad"
                    );
                    assert_eq!(estimate.inliers, 0);
                    assert!(estimate.reprojection_rms_px.is_none());
                }
                _ => {}
            }
            if frame == 15 {
                offset_at_reinit = Some(estimate.world_from_cam0 * truth.inverse());
            }
            let expected = match offset_at_reinit {
                Some(offset) => offset * truth,
                None if lost_frame => estimate.world_from_cam0,
                None => truth,
            };
            let (dt, dr) = pose_error(&estimate.world_from_cam0, &expected);
            assert!(
                dt < 1e-6 && dr < 1e-6,
                "frame {frame}: {dt:e} m, {dr:e} rad"
            );
            previous = estimate.world_from_cam0;
        }
        // The offset is the bias: 5 frames of 1 cm along each frame's x, so ≈ 5 cm.
        let offset = offset_at_reinit.unwrap().translation.vector.norm();
        assert!((offset - 0.05).abs() < 2e-3, "{offset}");
    }

    #[test]
    fn lost_without_prediction_holds_the_pose() {
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(6);
        let start = true_world_from_cam0(0, 0.025);
        let landmarks = landmarks_in_view(&camera, &start, 40, &mut rng);
        let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
        let first = vo.process(
            &observe(&camera, &start, &landmarks, 0.0, &mut rng),
            None,
            &mut rng,
        );
        assert_eq!(first.state, TrackingState::Initialising);
        let truth = true_world_from_cam0(3, 0.025);
        let few = observe(&camera, &truth, &landmarks, 0.0, &mut rng)[..4].to_vec();
        let lost = vo.process(&few, None, &mut rng);
        assert_eq!(lost.state, TrackingState::Lost);
        assert_eq!(lost.world_from_cam0, start);
        assert_eq!(vo.landmark_count(), 0);
    }

    /// A long loss with the prediction formed as `previous⁻¹ · predicted` (as the rail loop
    /// does from its IMU integrator): the pose stays a rigid motion. Before the pose was
    /// renormalised, the quaternion's norm error squared every frame and the pose became
    /// NaN after about 50 lost frames.
    #[test]
    fn a_long_loss_keeps_the_pose_rigid() {
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let start = true_world_from_cam0(0, 0.025);
        let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
        let step = Isometry3::from_parts(
            Translation3::new(0.004, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.001, -0.002, 0.0007),
        );
        let mut truth = start;
        for _ in 0..2000 {
            let previous = vo.world_from_cam0();
            truth *= step;
            let prediction = Prediction {
                cam0_prev_from_cam0: previous.inverse() * truth,
                rotation_only: false,
            };
            let estimate = vo.process(&[], Some(&prediction), &mut rng);
            assert_eq!(estimate.state, TrackingState::Lost);
        }
        let pose = vo.world_from_cam0();
        assert!((pose.rotation.quaternion().norm() - 1.0).abs() < 1e-12);
        assert!((pose.translation.vector - truth.translation.vector).norm() < 1e-9);
    }

    /// Degenerate inputs end in Lost (or never leave it), never in a panic.
    #[test]
    fn degenerate_inputs_are_lost_not_panics() {
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let start = Isometry3::identity();
        let landmarks = landmarks_in_view(&camera, &start, 40, &mut rng);
        let good = observe(&camera, &start, &landmarks, 0.0, &mut rng);
        let left_only: Vec<StereoObservation> = good
            .iter()
            .map(|o| StereoObservation {
                right_px: None,
                ..*o
            })
            .collect();
        // At infinity the two images coincide: zero disparity.
        let at_infinity: Vec<StereoObservation> = good
            .iter()
            .map(|o| StereoObservation {
                right_px: Some(o.left_px),
                ..*o
            })
            .collect();
        // Every observation twice: all ids are ambiguous.
        let duplicated: Vec<StereoObservation> = good.iter().chain(&good).copied().collect();
        let non_finite: Vec<StereoObservation> = good
            .iter()
            .map(|o| StereoObservation {
                left_px: Vector2::new(f64::NAN, o.left_px.y),
                ..*o
            })
            .collect();
        let frames: [&[StereoObservation]; 5] =
            [&[], &left_only, &at_infinity, &duplicated, &non_finite];
        for (i, frame) in frames.iter().enumerate() {
            let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
            for _ in 0..3 {
                let estimate = vo.process(frame, None, &mut rng);
                assert_eq!(estimate.state, TrackingState::Lost, "input {i}");
                assert_eq!(estimate.world_from_cam0, start);
            }
            // After tracking, frames without usable left pixels lose tracking too; frames
            // whose left pixels are fine keep tracking on the existing landmarks (the bad
            // right pixels fail the right-image residual test and are left out).
            let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
            assert_eq!(
                vo.process(&good, None, &mut rng).state,
                TrackingState::Initialising
            );
            let tracked = vo.process(&good, None, &mut rng);
            assert_eq!(tracked.state, TrackingState::Tracking);
            let landmarks_before = vo.landmark_count();
            let estimate = vo.process(frame, None, &mut rng);
            if frame == &left_only || frame == &at_infinity {
                assert_eq!(
                    estimate.state,
                    TrackingState::Tracking,
                    "input {i} after tracking"
                );
                let (dt, dr) = pose_error(&estimate.world_from_cam0, &start);
                assert!(dt < 1e-9 && dr < 1e-9, "input {i}: {dt:e} m, {dr:e} rad");
                assert_eq!(vo.landmark_count(), landmarks_before);
            } else {
                assert_eq!(
                    estimate.state,
                    TrackingState::Lost,
                    "input {i} after tracking"
                );
                // Held: no prediction.
                assert_eq!(estimate.world_from_cam0, tracked.world_from_cam0);
            }
        }

        // All features on one line through the camera centre region: the landmarks are
        // collinear, so the rotation about the line is unobservable.
        let line: Vec<Vector3<f64>> = (0..30)
            .map(|i| Vector3::new(-1.0 + 0.07 * i as f64, 0.2, 6.0))
            .collect();
        let on_line = observe(&camera, &start, &line, 0.0, &mut rng);
        assert!(on_line.len() >= 20);
        let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
        assert_eq!(
            vo.process(&on_line, None, &mut rng).state,
            TrackingState::Initialising
        );
        assert_eq!(
            vo.process(&on_line, None, &mut rng).state,
            TrackingState::Lost
        );

        // A prediction that puts every landmark behind the camera: the predicted pose scores
        // no inliers, but the images still show the landmarks where they were, so RANSAC
        // recovers the pose (the predicted rotation is right, so the prior agrees).
        let mut vo = StereoVo::new(camera, VoConfig::default(), start).unwrap();
        vo.process(&good, None, &mut rng);
        let far = Prediction {
            cam0_prev_from_cam0: Isometry3::translation(0.0, 0.0, 100.0),
            rotation_only: false,
        };
        let estimate = vo.process(&good, Some(&far), &mut rng);
        assert_eq!(estimate.state, TrackingState::Tracking);
        let (dt, dr) = pose_error(&estimate.world_from_cam0, &start);
        assert!(dt < 1e-6 && dr < 1e-6, "{dt:e} m, {dr:e} rad");
        // A gyro claiming a 3 rad turn that the images contradict: the tight prior (σ =
        // 5 mrad, 600 σ away) and the images cannot both be met, so the frame is Lost and
        // the pose follows the prediction.
        let turn = Prediction {
            cam0_prev_from_cam0: Isometry3::rotation(Vector3::new(0.0, 3.0, 0.0)),
            rotation_only: true,
        };
        let before = vo.world_from_cam0();
        let estimate = vo.process(&good, Some(&turn), &mut rng);
        assert_eq!(estimate.state, TrackingState::Lost);
        let (dt, dr) = pose_error(
            &estimate.world_from_cam0,
            &(before * turn.cam0_prev_from_cam0),
        );
        assert!(dt < 1e-12 && dr < 1e-12);
    }

    #[test]
    fn invalid_configs_are_rejected() {
        let camera = stereo();
        let start = Isometry3::identity();
        let bad = [
            VoConfig {
                min_inliers: 2,
                ..VoConfig::default()
            },
            VoConfig {
                ransac_iterations: 0,
                ..VoConfig::default()
            },
            VoConfig {
                ransac_threshold_px: 0.0,
                ..VoConfig::default()
            },
            VoConfig {
                max_depth_m: f64::NAN,
                ..VoConfig::default()
            },
            VoConfig {
                gyro_prior_sigma_rad: -1.0,
                ..VoConfig::default()
            },
        ];
        for config in bad {
            assert!(StereoVo::new(camera, config, start).is_err(), "{config:?}");
        }
        let no_baseline = StereoCamera {
            baseline_m: 0.0,
            ..camera
        };
        assert_eq!(
            StereoVo::new(no_baseline, VoConfig::default(), start).unwrap_err(),
            VoError::InvalidBaseline(0.0)
        );
    }

    #[test]
    fn same_seed_same_output_and_state_serialises_snake_case() {
        let run = || {
            let camera = stereo();
            let mut rng = ChaCha8Rng::seed_from_u64(8);
            let landmarks = landmarks_in_view(&camera, &Isometry3::identity(), 40, &mut rng);
            let mut vo = StereoVo::new(camera, VoConfig::default(), Isometry3::identity()).unwrap();
            (0..5)
                .map(|frame| {
                    let truth = true_world_from_cam0(frame, 0.025);
                    vo.process(
                        &observe(&camera, &truth, &landmarks, 0.5, &mut rng),
                        None,
                        &mut rng,
                    )
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(), run());
        assert_eq!(
            serde_json::to_string(&TrackingState::Initialising).unwrap(),
            "\"initialising\""
        );
        assert_eq!(
            serde_json::to_string(&TrackingState::Lost).unwrap(),
            "\"lost\""
        );
    }
}
