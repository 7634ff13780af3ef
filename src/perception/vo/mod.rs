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
//! radians, pixels (distorted image coordinates of [`Pinhole`]).

use std::collections::{HashMap, HashSet};

use nalgebra::{
    Isometry3, Matrix2x3, Matrix3, Matrix3x6, Matrix6, Point3, Translation3, UnitQuaternion,
    Vector2, Vector3, Vector6,
};
use serde::Serialize;

use super::camera::{MIN_DEPTH_M, Pinhole, StereoCamera};

/// Pairs whose disparity is below this are treated as at infinity: their depth is
/// unmeasurable (pixels).
const MIN_DISPARITY_PX: f64 = 0.5;

/// RANSAC stops early once this probability of having drawn one all-inlier sample is met.
const RANSAC_CONFIDENCE: f64 = 0.999;

/// Refinement stops when the update is below this (rad, m).
const REFINE_STEP_EPS: f64 = 1e-12;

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
            landmarks: HashMap::new(),
            needs_init: true,
        })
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
        let mut inlier_ids = HashSet::new();
        for ((id, _), inlier) in correspondences.iter().zip(&inlier_mask) {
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
    let mut count: HashMap<u64, usize> = HashMap::new();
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

/// Triangulates a rectified stereo pair into `cam0`. `None` for disparity below
/// [`MIN_DISPARITY_PX`] (or negative), depth beyond `max_depth_m`, or rows that disagree by
/// more than the epipolar tolerance (a bad match: the pair is rectified, so a true match
/// lies on the same row up to noise in both pixels, hence the √2).
fn triangulate(
    camera: &StereoCamera,
    left_px: &Vector2<f64>,
    right_px: &Vector2<f64>,
    max_depth_m: f64,
    noise_tolerance_px: f64,
) -> Option<(Vector3<f64>, Matrix3<f64>)> {
    let left = camera.left.normalised_from_pixel(left_px);
    let right = camera.right.normalised_from_pixel(right_px);
    let disparity = left.x - right.x;
    if disparity.is_nan() || disparity * camera.left.fx < MIN_DISPARITY_PX {
        return None;
    }
    if (left.y - right.y).abs() * camera.left.fy > noise_tolerance_px * std::f64::consts::SQRT_2 {
        return None;
    }
    let depth = camera.baseline_m / disparity;
    if !(depth <= max_depth_m && depth >= MIN_DEPTH_M) {
        return None;
    }
    // x from the left image (the reference); y from both rows, which carry equal weight.
    let row = 0.5 * (left.y + right.y);
    let point = Vector3::new(left.x * depth, row * depth, depth);
    Some((point, triangulation_covariance(camera, &point)))
}

/// First-order covariance of [`triangulate`] at `point` (in `cam0`) for 1 px of noise on
/// each pixel coordinate, distortion neglected (m²).
fn triangulation_covariance(camera: &StereoCamera, point: &Vector3<f64>) -> Matrix3<f64> {
    let depth = point.z;
    let disparity = camera.baseline_m / depth;
    let (left_x, row) = (point.x / depth, point.y / depth);
    // Columns are d/d(left x, left y, right x, right y) in pixels.
    let dz_dleft = -depth / disparity / camera.left.fx;
    let dz_dright = depth / disparity / camera.right.fx;
    let jacobian = nalgebra::Matrix3x4::new(
        depth / camera.left.fx + left_x * dz_dleft,
        0.0,
        left_x * dz_dright,
        0.0,
        row * dz_dleft,
        0.5 * depth / camera.left.fy,
        row * dz_dright,
        0.5 * depth / camera.right.fy,
        dz_dleft,
        0.0,
        dz_dright,
        0.0,
    );
    jacobian * jacobian.transpose()
}

/// Projects a point in a camera frame to distorted pixels. Unlike [`Pinhole::project`] it
/// does not clip to the image: residuals of a point just off the border still count.
fn project_px(camera: &Pinhole, p_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
    if p_in_cam.z.is_nan() || p_in_cam.z < MIN_DEPTH_M {
        return None;
    }
    Some(camera.pixel_from_normalised(&Vector2::new(
        p_in_cam.x / p_in_cam.z,
        p_in_cam.y / p_in_cam.z,
    )))
}

/// d(pixel)/d(point in camera) of [`project_px`].
fn projection_jacobian(camera: &Pinhole, p: &Vector3<f64>) -> Matrix2x3<f64> {
    let n = Vector2::new(p.x / p.z, p.y / p.z);
    let r2 = n.norm_squared();
    let d = 1.0 + camera.k1 * r2 + camera.k2 * r2 * r2;
    let dd_dr2 = camera.k1 + 2.0 * camera.k2 * r2;
    // n_d = n d(r²): ∂n_d/∂n = d I + 2 d'(r²) n nᵀ.
    let dnd_dn = nalgebra::Matrix2::identity() * d + n * n.transpose() * (2.0 * dd_dr2);
    let dpx_dnd = nalgebra::Matrix2::new(camera.fx, 0.0, 0.0, camera.fy);
    let dn_dp = Matrix2x3::new(
        1.0 / p.z,
        0.0,
        -p.x / (p.z * p.z),
        0.0,
        1.0 / p.z,
        -p.y / (p.z * p.z),
    );
    dpx_dnd * dnd_dn * dn_dp
}

fn cam1_from_cam0(camera: &StereoCamera) -> Isometry3<f64> {
    camera.cam0_from_cam1().inverse()
}

fn left_error_px(
    left: &Pinhole,
    cam0_from_world: &Isometry3<f64>,
    c: &Correspondence,
) -> Option<f64> {
    let p = cam0_from_world * Point3::from(c.landmark_in_world);
    project_px(left, &p.coords).map(|px| (px - c.left_px).norm())
}

fn right_error_px(
    camera: &StereoCamera,
    cam0_from_world: &Isometry3<f64>,
    c: &Correspondence,
    right_px: &Vector2<f64>,
) -> Option<f64> {
    let p = cam1_from_cam0(camera) * (cam0_from_world * Point3::from(c.landmark_in_world));
    project_px(&camera.right, &p.coords).map(|px| (px - right_px).norm())
}

/// The result of [`ransac_pose`].
#[derive(Clone, Debug)]
struct RansacResult {
    cam0_from_world: Isometry3<f64>,
    inliers: Vec<bool>,
}

/// RANSAC over P3P samples, scored by MSAC (sum of squared left-pixel errors, each capped
/// at the threshold²), so that among hypotheses with equal inlier counts the more accurate
/// wins. The prior pose (the prediction, or the previous pose) is scored first as one more
/// hypothesis: it is the fallback when no sample yields a better one. Stops early once the
/// best inlier ratio w makes `1 − (1 − w³)^k ≥` [`RANSAC_CONFIDENCE`]. `None` with fewer
/// than three correspondences.
fn ransac_pose(
    left: &Pinhole,
    points: &[Correspondence],
    cam0_from_world_prior: &Isometry3<f64>,
    max_iterations: usize,
    threshold_px: f64,
    rng: &mut impl rand::Rng,
) -> Option<RansacResult> {
    use rand::RngExt;
    let n = points.len();
    if n < 3 {
        return None;
    }
    let threshold_sq = threshold_px * threshold_px;
    let score = |cam0_from_world: &Isometry3<f64>| -> (f64, usize) {
        let mut cost = 0.0;
        let mut inliers = 0;
        for c in points {
            let e2 = left_error_px(left, cam0_from_world, c).map_or(f64::INFINITY, |e| e * e);
            if e2 < threshold_sq {
                inliers += 1;
                cost += e2;
            } else {
                cost += threshold_sq;
            }
        }
        (cost, inliers)
    };
    // Samples needed for the confidence at the best inlier ratio so far.
    let needed_for = |inliers: usize| -> usize {
        let w = inliers as f64 / n as f64;
        let no_good_sample = 1.0 - w * w * w;
        if no_good_sample <= 0.0 {
            return 0;
        }
        let k = (1.0 - RANSAC_CONFIDENCE).ln() / no_good_sample.ln();
        if k.is_finite() {
            k.ceil() as usize
        } else {
            max_iterations
        }
    };
    let mut best_pose = *cam0_from_world_prior;
    let (mut best_cost, prior_inliers) = score(&best_pose);
    // The prior counts as a hypothesis for the stopping rule too: when the prediction is
    // already good, a few samples confirm it instead of all `max_iterations`.
    let mut needed = needed_for(prior_inliers);
    let mut iteration = 0;
    while iteration < needed.min(max_iterations) {
        iteration += 1;
        let i = rng.random_range(0..n);
        let mut j = rng.random_range(0..n - 1);
        if j >= i {
            j += 1;
        }
        let mut k = rng.random_range(0..n - 2);
        for taken in [i.min(j), i.max(j)] {
            if k >= taken {
                k += 1;
            }
        }
        let sample = [points[i], points[j], points[k]];
        let solutions = p3p(
            &sample.map(|c| c.left_bearing),
            &sample.map(|c| c.landmark_in_world),
        );
        for cam0_from_world in solutions {
            let (cost, inliers) = score(&cam0_from_world);
            if cost < best_cost {
                best_cost = cost;
                best_pose = cam0_from_world;
                needed = needed.min(needed_for(inliers));
            }
        }
    }
    let inliers = points
        .iter()
        .map(|c| left_error_px(left, &best_pose, c).is_some_and(|e| e * e < threshold_sq))
        .collect();
    Some(RansacResult {
        cam0_from_world: best_pose,
        inliers,
    })
}

/// One landmark's measurements for refinement.
#[derive(Clone, Copy, Debug)]
struct Residual {
    landmark_in_world: Vector3<f64>,
    left_px: Vector2<f64>,
    right_px: Option<Vector2<f64>>,
}

/// The SO(3) log as a rotation vector.
fn so3_log(r: &UnitQuaternion<f64>) -> Vector3<f64> {
    r.scaled_axis()
}

/// The inverse right Jacobian of SO(3): `log(exp(φ) exp(δ)) ≈ φ + J_r⁻¹(φ) δ`.
fn so3_right_jacobian_inverse(phi: &Vector3<f64>) -> Matrix3<f64> {
    let theta = phi.norm();
    let phi_hat = crate::geometry::skew(phi);
    // Series below 1e-4 rad: the closed form cancels catastrophically near zero.
    let coefficient = if theta < 1e-4 {
        1.0 / 12.0 + theta * theta / 720.0
    } else {
        1.0 / (theta * theta) - (1.0 + theta.cos()) / (2.0 * theta * theta.sin())
    };
    Matrix3::identity() + phi_hat * 0.5 + phi_hat * phi_hat * coefficient
}

/// Levenberg–Marquardt on the pixel reprojection errors in both cameras, plus the gyro
/// prior `log(R_pred⁻¹ R_world_from_cam0) / σ` when given. The pose is `cam0_from_world`,
/// perturbed on the left, `exp(δ) · cam0_from_world` with `δ = (ω, v)` (rotation first, as
/// in [`crate::geometry`]). Returns the input pose when nothing improves the cost.
fn refine_pose(
    camera: &StereoCamera,
    residuals: &[Residual],
    cam0_from_world_start: &Isometry3<f64>,
    rotation_prior: Option<(UnitQuaternion<f64>, f64)>,
    iterations: usize,
) -> Isometry3<f64> {
    let cam1_from_cam0 = cam1_from_cam0(camera);
    let r10 = cam1_from_cam0.rotation.to_rotation_matrix().into_inner();
    let cost = |cam0_from_world: &Isometry3<f64>| -> f64 {
        let mut total = 0.0;
        for r in residuals {
            let p0 = (cam0_from_world * Point3::from(r.landmark_in_world)).coords;
            let Some(px) = project_px(&camera.left, &p0) else {
                return f64::INFINITY;
            };
            total += (px - r.left_px).norm_squared();
            if let Some(right_px) = r.right_px {
                let p1 = (cam1_from_cam0 * Point3::from(p0)).coords;
                let Some(px) = project_px(&camera.right, &p1) else {
                    return f64::INFINITY;
                };
                total += (px - right_px).norm_squared();
            }
        }
        if let Some((predicted, sigma)) = rotation_prior {
            let world_from_cam0 = cam0_from_world.rotation.inverse();
            total += (so3_log(&(predicted.inverse() * world_from_cam0)) / sigma).norm_squared();
        }
        total
    };

    let mut pose = *cam0_from_world_start;
    let mut current = cost(&pose);
    if !current.is_finite() {
        return pose;
    }
    let mut lambda = 1e-4;
    for _ in 0..iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let mut accumulate = |j: &nalgebra::Matrix2x6<f64>, e: &Vector2<f64>| {
            h += j.transpose() * j;
            g += j.transpose() * e;
        };
        for r in residuals {
            let p0 = (pose * Point3::from(r.landmark_in_world)).coords;
            // d p0 / d δ = [−p0^, I] for p0' = exp(δ) p0 ≈ p0 + ω × p0 + v.
            let mut dp0 = Matrix3x6::<f64>::zeros();
            dp0.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(-crate::geometry::skew(&p0)));
            dp0.fixed_view_mut::<3, 3>(0, 3)
                .copy_from(&Matrix3::identity());
            let Some(px) = project_px(&camera.left, &p0) else {
                return pose;
            };
            accumulate(
                &(projection_jacobian(&camera.left, &p0) * dp0),
                &(px - r.left_px),
            );
            if let Some(right_px) = r.right_px {
                let p1 = (cam1_from_cam0 * Point3::from(p0)).coords;
                let Some(px) = project_px(&camera.right, &p1) else {
                    return pose;
                };
                accumulate(
                    &(projection_jacobian(&camera.right, &p1) * r10 * dp0),
                    &(px - right_px),
                );
            }
        }
        if let Some((predicted, sigma)) = rotation_prior {
            // R_world_from_cam0' = R_world_from_cam0 exp(−ω).
            let phi = so3_log(&(predicted.inverse() * pose.rotation.inverse()));
            let j = -so3_right_jacobian_inverse(&phi) / sigma;
            let e = phi / sigma;
            let mut h_rotation = h.fixed_view_mut::<3, 3>(0, 0);
            h_rotation += j.transpose() * j;
            let mut g_rotation = g.fixed_rows_mut::<3>(0);
            g_rotation += j.transpose() * e;
        }

        let mut improved = false;
        for _ in 0..10 {
            let mut damped = h;
            for i in 0..6 {
                damped[(i, i)] += lambda * h[(i, i)].max(1e-9);
            }
            let Some(step) = damped.cholesky().map(|c| c.solve(&(-g))) else {
                lambda *= 10.0;
                continue;
            };
            if !step.iter().all(|s| s.is_finite()) {
                return pose;
            }
            let update = Isometry3::new(
                Vector3::new(step[3], step[4], step[5]),
                Vector3::new(step[0], step[1], step[2]),
            );
            let candidate = update * pose;
            let candidate_cost = cost(&candidate);
            if candidate_cost <= current {
                pose = candidate;
                current = candidate_cost;
                lambda = (lambda * 0.1).max(1e-12);
                improved = step.norm() > REFINE_STEP_EPS;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    pose
}

/// P3P by Grunert's method (Haralick et al. 1994, with the quartic built here by polynomial
/// arithmetic rather than from tabulated coefficients): from three unit bearings in the
/// camera and the three world points, the up-to-four `cam_from_world` poses that map each
/// point onto its bearing. Degenerate configurations (collinear points, parallel bearings)
/// give no or fewer solutions, never a panic.
pub fn p3p(
    bearings: &[Vector3<f64>; 3],
    points_in_world: &[Vector3<f64>; 3],
) -> Vec<Isometry3<f64>> {
    let [x1, x2, x3] = *points_in_world;
    let y: Vec<Vector3<f64>> = bearings.iter().map(|b| b.normalize()).collect();
    if y.iter().any(|b| !b.iter().all(|v| v.is_finite())) {
        return Vec::new();
    }
    // Side lengths opposite each camera ray and the cosines of the angles between rays:
    // a = |x2 − x3| ↔ cos α = y2·y3, b = |x1 − x3| ↔ cos β = y1·y3, c = |x1 − x2| ↔ cos γ.
    let a2 = (x2 - x3).norm_squared();
    let b2 = (x1 - x3).norm_squared();
    let c2 = (x1 - x2).norm_squared();
    let (cos_a, cos_b, cos_g) = (y[1].dot(&y[2]), y[0].dot(&y[2]), y[0].dot(&y[1]));
    if b2.is_nan()
        || b2 <= 0.0
        || (x2 - x1).cross(&(x3 - x1)).norm_squared() < 1e-18 * (b2 * c2).max(1e-300)
    {
        return Vec::new();
    }
    // With depths s1, s2 = u s1, s3 = v s1 the law of cosines gives
    //   u² − 2uv cos α + v² = K1 (1 + v² − 2v cos β),   K1 = a²/b²
    //   u² − 2u cos γ + 1  = K2 (1 + v² − 2v cos β),   K2 = c²/b².
    // Their difference is linear in u: u = N(v) / (2 D(v)); substituting into the second
    // gives the quartic N² − 4 cos γ N D + 4 D² M = 0.
    let k1 = a2 / b2;
    let k2 = c2 / b2;
    let k = k1 - k2;
    let n_poly = [1.0 + k, -2.0 * k * cos_b, k - 1.0];
    let d_poly = [cos_g, -cos_a];
    let m_poly = [1.0 - k2, 2.0 * k2 * cos_b, -k2];
    let nn = poly_mul(&n_poly, &n_poly);
    let nd = poly_mul(&n_poly, &d_poly);
    let dd = poly_mul(&d_poly, &d_poly);
    let ddm = poly_mul(&dd, &m_poly);
    let mut quartic = [0.0; 5];
    for (i, q) in quartic.iter_mut().enumerate() {
        *q = nn.get(i).copied().unwrap_or(0.0) - 4.0 * cos_g * nd.get(i).copied().unwrap_or(0.0)
            + 4.0 * ddm.get(i).copied().unwrap_or(0.0);
    }
    let mut solutions = Vec::new();
    for v in real_roots(&quartic) {
        if v.is_nan() || v <= 0.0 {
            continue;
        }
        let d = poly_eval(&d_poly, v);
        if d.abs() < 1e-12 {
            continue;
        }
        let u = poly_eval(&n_poly, v) / (2.0 * d);
        let denominator = 1.0 + v * v - 2.0 * v * cos_b;
        if !(u > 0.0 && denominator > 0.0) {
            continue;
        }
        let s1 = (b2 / denominator).sqrt();
        let depths = polish_depths([s1, u * s1, v * s1], [a2, b2, c2], [cos_a, cos_b, cos_g]);
        if depths.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            continue;
        }
        let in_cam = [y[0] * depths[0], y[1] * depths[1], y[2] * depths[2]];
        if let Some(pose) = align_three_points(points_in_world, &in_cam) {
            solutions.push(pose);
        }
    }
    solutions
}

/// Newton iterations on the three law-of-cosines equations, to recover the accuracy the
/// quartic's root loses when it is ill-conditioned. Keeps the input if Newton does not help.
fn polish_depths(s: [f64; 3], sides_sq: [f64; 3], cosines: [f64; 3]) -> [f64; 3] {
    let [a2, b2, c2] = sides_sq;
    let [ca, cb, cg] = cosines;
    let f = |s: &Vector3<f64>| {
        Vector3::new(
            s[1] * s[1] + s[2] * s[2] - 2.0 * s[1] * s[2] * ca - a2,
            s[0] * s[0] + s[2] * s[2] - 2.0 * s[0] * s[2] * cb - b2,
            s[0] * s[0] + s[1] * s[1] - 2.0 * s[0] * s[1] * cg - c2,
        )
    };
    let mut s = Vector3::from(s);
    let mut residual = f(&s).norm();
    for _ in 0..5 {
        let j = Matrix3::new(
            0.0,
            2.0 * (s[1] - s[2] * ca),
            2.0 * (s[2] - s[1] * ca),
            2.0 * (s[0] - s[2] * cb),
            0.0,
            2.0 * (s[2] - s[0] * cb),
            2.0 * (s[0] - s[1] * cg),
            2.0 * (s[1] - s[0] * cg),
            0.0,
        );
        let Some(step) = j.lu().solve(&f(&s)) else {
            break;
        };
        let candidate = s - step;
        let candidate_residual = f(&candidate).norm();
        if candidate_residual.is_nan() || candidate_residual >= residual {
            break;
        }
        s = candidate;
        residual = candidate_residual;
    }
    [s[0], s[1], s[2]]
}

/// The rigid `cam_from_world` mapping three (non-collinear, exactly congruent) world points
/// onto their camera-frame positions, from the orthonormal frames the triangles span.
fn align_three_points(
    in_world: &[Vector3<f64>; 3],
    in_cam: &[Vector3<f64>; 3],
) -> Option<Isometry3<f64>> {
    let frame = |p: &[Vector3<f64>; 3]| -> Option<Matrix3<f64>> {
        let e1 = (p[1] - p[0]).try_normalize(1e-12)?;
        let e3 = (p[1] - p[0]).cross(&(p[2] - p[0])).try_normalize(1e-12)?;
        let e2 = e3.cross(&e1);
        Some(Matrix3::from_columns(&[e1, e2, e3]))
    };
    let world = frame(in_world)?;
    let cam = frame(in_cam)?;
    let rotation = nalgebra::Rotation3::from_matrix_unchecked(cam * world.transpose());
    let rotation = UnitQuaternion::from_rotation_matrix(&rotation);
    let translation = in_cam[0] - rotation * in_world[0];
    Some(Isometry3::from_parts(
        Translation3::from(translation),
        rotation,
    ))
}

/// Coefficients low to high.
fn poly_mul(a: &[f64], b: &[f64]) -> Vec<f64> {
    let mut out = vec![0.0; a.len() + b.len() - 1];
    for (i, x) in a.iter().enumerate() {
        for (j, y) in b.iter().enumerate() {
            out[i + j] += x * y;
        }
    }
    out
}

fn poly_eval(coefficients: &[f64], x: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, c| acc * x + c)
}

/// The real roots of a polynomial (coefficients low to high), ascending. The roots of the
/// derivative split the line into monotone pieces, each bracketing at most one root, which
/// bisection then finds to full precision. Robust and branch-free of special cases, at the
/// cost of missing roots of even multiplicity (tangent roots: degenerate P3P geometry),
/// unless the derivative's root itself evaluates to zero.
fn real_roots(coefficients: &[f64]) -> Vec<f64> {
    let scale = coefficients.iter().fold(0.0f64, |m, c| m.max(c.abs()));
    if !(scale > 0.0 && scale.is_finite()) {
        return Vec::new();
    }
    let mut c: Vec<f64> = coefficients.iter().map(|x| x / scale).collect();
    // A vanishing leading coefficient lowers the degree (and sends a root to infinity).
    while c.len() > 1 && c[c.len() - 1].abs() < 1e-14 {
        c.pop();
    }
    let degree = c.len() - 1;
    if degree == 0 {
        return Vec::new();
    }
    if degree == 1 {
        return vec![-c[0] / c[1]];
    }
    // Cauchy's bound: every root lies within 1 + max |c_i / c_n|.
    let lead = c[degree];
    let bound = 1.0
        + c[..degree]
            .iter()
            .fold(0.0f64, |m, x| m.max((x / lead).abs()));
    let derivative: Vec<f64> = (1..=degree).map(|i| c[i] * i as f64).collect();
    let mut knots = vec![-bound];
    knots.extend(
        real_roots(&derivative)
            .into_iter()
            .filter(|x| x.abs() < bound),
    );
    knots.push(bound);
    let mut roots = Vec::new();
    for w in knots.windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        let (mut f_lo, f_hi) = (poly_eval(&c, lo), poly_eval(&c, hi));
        if f_lo == 0.0 {
            roots.push(lo);
            continue;
        }
        if f_lo.signum() == f_hi.signum() {
            continue;
        }
        // Safeguarded Newton: a Newton step while it stays inside the bracket, else
        // bisection. The bracket shrinks every iteration, so it converges like bisection
        // at worst and quadratically near a simple root (a handful of steps instead of
        // the ~60 of pure bisection; P3P runs this inside RANSAC).
        let mut x = 0.5 * (lo + hi);
        for _ in 0..200 {
            let f = poly_eval(&c, x);
            if f == 0.0 {
                lo = x;
                hi = x;
                break;
            }
            if f.signum() == f_lo.signum() {
                lo = x;
                f_lo = f;
            } else {
                hi = x;
            }
            let d = poly_eval(&derivative, x);
            let newton = x - f / d;
            let next = if d != 0.0 && newton > lo && newton < hi {
                newton
            } else {
                0.5 * (lo + hi)
            };
            if next <= lo || next >= hi || (next - x).abs() <= 4.0 * f64::EPSILON * x.abs() {
                lo = next.clamp(lo, hi);
                hi = lo;
                break;
            }
            x = next;
        }
        roots.push(0.5 * (lo + hi));
    }
    if poly_eval(&c, bound) == 0.0 {
        roots.push(bound);
    }
    roots.dedup();
    roots
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// EuRoC-like intrinsics with mild distortion (the fixed-point undistortion of
    /// `Pinhole` converges to machine precision for it across the image).
    fn stereo() -> StereoCamera {
        let pinhole = Pinhole {
            width: 752,
            height: 480,
            fx: 458.654,
            fy: 457.296,
            cx: 367.215,
            cy: 248.375,
            k1: -0.1,
            k2: 0.01,
        };
        StereoCamera::new(pinhole, pinhole, 0.11)
    }

    fn normal(rng: &mut ChaCha8Rng) -> f64 {
        // Box–Muller; 1 − u keeps the log argument in (0, 1].
        let u: f64 = 1.0 - rng.random::<f64>();
        let v: f64 = rng.random::<f64>();
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }

    /// Moving along +x (metres per frame) while yawing, pitching and rolling a little.
    fn true_world_from_cam0(frame: usize, step_m: f64) -> Isometry3<f64> {
        let k = frame as f64;
        Isometry3::new(
            Vector3::new(step_m * k, 0.01 * (0.2 * k).sin(), 0.002 * k),
            Vector3::new(0.001 * k, 0.004 * k, 0.002 * (0.3 * k).sin()),
        )
    }

    /// Landmarks at depths 2–15 m inside the view of `world_from_cam0`.
    fn landmarks_in_view(
        camera: &StereoCamera,
        world_from_cam0: &Isometry3<f64>,
        count: usize,
        rng: &mut ChaCha8Rng,
    ) -> Vec<Vector3<f64>> {
        (0..count)
            .map(|_| {
                let px = Vector2::new(rng.random_range(20.0..732.0), rng.random_range(20.0..460.0));
                let n = camera.left.normalised_from_pixel(&px);
                let depth = rng.random_range(2.0..15.0);
                let p = Point3::new(n.x * depth, n.y * depth, depth);
                (world_from_cam0 * p).coords
            })
            .collect()
    }

    fn observe(
        camera: &StereoCamera,
        world_from_cam0: &Isometry3<f64>,
        landmarks: &[Vector3<f64>],
        noise_px: f64,
        rng: &mut ChaCha8Rng,
    ) -> Vec<StereoObservation> {
        let mut observations = Vec::new();
        for (id, landmark) in landmarks.iter().enumerate() {
            let p = world_from_cam0.inverse_transform_point(&Point3::from(*landmark));
            let (left, right) = camera.project(&p.coords);
            let Some(left) = left else { continue };
            let mut noise = || Vector2::new(normal(rng), normal(rng)) * noise_px;
            let left_px = left + noise();
            let right_px = right.map(|r| r + noise());
            observations.push(StereoObservation {
                id: id as u64,
                left_px,
                right_px,
            });
        }
        observations
    }

    fn pose_error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
        (
            (estimate.translation.vector - truth.translation.vector).norm(),
            estimate.rotation.angle_to(&truth.rotation),
        )
    }

    fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
        let mut v = || rng.random_range(-1.0..1.0);
        Isometry3::new(Vector3::new(v(), v(), v()), Vector3::new(v(), v(), v()))
    }

    #[test]
    fn real_roots_of_a_quartic_with_four_roots() {
        // (x + 2)(x − 0.5)(x − 1)(x − 3), expanded low to high.
        let p = poly_mul(
            &poly_mul(&[2.0, 1.0], &[-0.5, 1.0]),
            &poly_mul(&[-1.0, 1.0], &[-3.0, 1.0]),
        );
        let roots = real_roots(&p);
        assert_eq!(roots.len(), 4, "{roots:?}");
        for (r, expected) in roots.iter().zip([-2.0, 0.5, 1.0, 3.0]) {
            assert!((r - expected).abs() < 1e-12, "{roots:?}");
        }
        // x² + 1 has none; a constant has none; zeros have none.
        assert!(real_roots(&[1.0, 0.0, 1.0]).is_empty());
        assert!(real_roots(&[3.0]).is_empty());
        assert!(real_roots(&[0.0, 0.0]).is_empty());
    }

    #[test]
    fn p3p_on_exact_data_returns_the_true_pose_among_its_solutions() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for trial in 0..200 {
            let cam_from_world = random_pose(&mut rng);
            let points_in_cam: [Vector3<f64>; 3] = std::array::from_fn(|_| {
                Vector3::new(
                    rng.random_range(-2.0..2.0),
                    rng.random_range(-2.0..2.0),
                    rng.random_range(1.0..10.0),
                )
            });
            let bearings = points_in_cam.map(|p| p.normalize());
            let points_in_world = points_in_cam.map(|p| {
                cam_from_world
                    .inverse_transform_point(&Point3::from(p))
                    .coords
            });
            let solutions = p3p(&bearings, &points_in_world);
            assert!(solutions.len() <= 4);
            let best = solutions
                .iter()
                .map(|s| {
                    let (dt, dr) = pose_error(s, &cam_from_world);
                    dt.max(dr)
                })
                .fold(f64::INFINITY, f64::min);
            assert!(
                best < 1e-9,
                "trial {trial}: best error {best:e} of {solutions:?}"
            );
            // Every solution maps each world point onto its bearing.
            for s in &solutions {
                for (x, y) in points_in_world.iter().zip(&bearings) {
                    let p = (s * Point3::from(*x)).coords;
                    assert!(p.z > 0.0 && (p.normalize() - y).norm() < 1e-7);
                }
            }
        }
    }

    #[test]
    fn p3p_degenerate_inputs_give_no_solution() {
        let y = [
            Vector3::z(),
            Vector3::new(0.1, 0.0, 1.0),
            Vector3::new(0.0, 0.1, 1.0),
        ];
        let collinear = [Vector3::zeros(), Vector3::x(), Vector3::x() * 2.0];
        assert!(p3p(&y, &collinear).is_empty());
        let coincident = [Vector3::x(); 3];
        assert!(p3p(&y, &coincident).is_empty());
        let zero_bearings = [Vector3::zeros(); 3];
        assert!(p3p(&zero_bearings, &[Vector3::x(), Vector3::y(), Vector3::z()]).is_empty());
    }

    #[test]
    fn ransac_with_30_percent_outliers_finds_the_pose() {
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let world_from_cam0 =
            Isometry3::new(Vector3::new(0.3, -0.1, 0.2), Vector3::new(0.05, 0.2, -0.1));
        let landmarks = landmarks_in_view(&camera, &world_from_cam0, 50, &mut rng);
        let mut truly_inlier = Vec::new();
        let points: Vec<Correspondence> = landmarks
            .iter()
            .enumerate()
            .map(|(i, l)| {
                let p = world_from_cam0.inverse_transform_point(&Point3::from(*l));
                let mut left_px = project_px(&camera.left, &p.coords).unwrap();
                let outlier = i % 10 < 3;
                if outlier {
                    left_px =
                        Vector2::new(rng.random_range(0.0..752.0), rng.random_range(0.0..480.0));
                }
                truly_inlier.push(!outlier);
                Correspondence {
                    landmark_in_world: *l,
                    left_px,
                    right_px: None,
                    left_bearing: camera.left.bearing(&left_px),
                }
            })
            .collect();
        // A prior far from the truth: RANSAC must find the pose itself.
        let prior = Isometry3::new(Vector3::new(5.0, 0.0, 0.0), Vector3::new(0.0, 1.0, 0.0));
        let result = ransac_pose(&camera.left, &points, &prior, 500, 1.0, &mut rng).unwrap();
        let (dt, dr) = pose_error(&result.cam0_from_world, &world_from_cam0.inverse());
        assert!(dt < 1e-8 && dr < 1e-8, "{dt:e} m, {dr:e} rad");
        assert_eq!(result.inliers, truly_inlier);
    }

    #[test]
    fn refinement_jacobian_matches_finite_differences() {
        // LM converging from a perturbed pose to the exact one exercises the Jacobian; a
        // wrong sign or distortion term stalls it far from 1e-9.
        let camera = stereo();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let world_from_cam0 =
            Isometry3::new(Vector3::new(0.1, 0.2, 0.0), Vector3::new(0.1, -0.2, 0.05));
        let landmarks = landmarks_in_view(&camera, &world_from_cam0, 30, &mut rng);
        let observations = observe(&camera, &world_from_cam0, &landmarks, 0.0, &mut rng);
        let residuals: Vec<Residual> = observations
            .iter()
            .map(|o| Residual {
                landmark_in_world: landmarks[o.id as usize],
                left_px: o.left_px,
                right_px: o.right_px,
            })
            .collect();
        let truth = world_from_cam0.inverse();
        let start = Isometry3::new(
            Vector3::new(0.05, -0.03, 0.04),
            Vector3::new(0.01, 0.02, -0.01),
        ) * truth;
        let refined = refine_pose(&camera, &residuals, &start, None, 20);
        let (dt, dr) = pose_error(&refined, &truth);
        assert!(dt < 1e-9 && dr < 1e-9, "{dt:e} m, {dr:e} rad");
        // With a prior at the true rotation the optimum is unchanged.
        let prior = Some((world_from_cam0.rotation, 1e-3));
        let refined = refine_pose(&camera, &residuals, &start, prior, 20);
        let (dt, dr) = pose_error(&refined, &truth);
        assert!(dt < 1e-9 && dr < 1e-9, "with prior: {dt:e} m, {dr:e} rad");
        // With a very tight prior at a wrong rotation the rotation follows the prior.
        let wrong = UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.01, 0.0))
            * world_from_cam0.rotation;
        let refined = refine_pose(&camera, &residuals, &start, Some((wrong, 1e-7)), 20);
        assert!(refined.rotation.inverse().angle_to(&wrong) < 1e-6);
    }

    #[test]
    fn right_jacobian_inverse_matches_finite_differences() {
        for phi in [Vector3::new(0.3, -0.2, 0.5), Vector3::new(1e-6, 0.0, 2e-6)] {
            let a = UnitQuaternion::from_scaled_axis(phi);
            let j = so3_right_jacobian_inverse(&phi);
            for i in 0..3 {
                let mut delta = Vector3::zeros();
                delta[i] = 1e-7;
                let numeric =
                    (so3_log(&(a * UnitQuaternion::from_scaled_axis(delta))) - phi) / 1e-7;
                assert!(
                    (numeric - j.column(i)).norm() < 1e-6,
                    "{numeric} vs {}",
                    j.column(i)
                );
            }
        }
    }

    #[test]
    fn triangulation_recovers_depth_and_rejects_bad_pairs() {
        let camera = stereo();
        let p = Vector3::new(0.4, -0.3, 5.0);
        let (l, r) = camera.project(&p);
        let (l, r) = (l.unwrap(), r.unwrap());
        let (back, covariance) = triangulate(&camera, &l, &r, 20.0, 2.0).unwrap();
        // Depth σ for 1 px on each image: z² / (f b) per pixel, two pixels.
        let depth_sigma = p.z * p.z / (camera.left.fx * camera.baseline_m) * 2f64.sqrt();
        assert!((covariance[(2, 2)].sqrt() / depth_sigma - 1.0).abs() < 1e-9);
        assert!((back - p).norm() < 1e-10, "{back}");
        assert!(
            triangulate(&camera, &l, &l, 20.0, 2.0).is_none(),
            "zero disparity"
        );
        assert!(
            triangulate(&camera, &r, &l, 20.0, 2.0).is_none(),
            "negative disparity"
        );
        assert!(
            triangulate(&camera, &l, &r, 4.0, 2.0).is_none(),
            "beyond max depth"
        );
        let off_row = r + Vector2::new(0.0, 5.0);
        assert!(
            triangulate(&camera, &l, &off_row, 20.0, 2.0).is_none(),
            "off the epipolar row"
        );
    }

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
