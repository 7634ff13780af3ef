//! Test fixtures shared by the VO's unit tests: a EuRoC-like stereo camera, a known camera
//! motion, landmarks in view, their (noisy) observations and pose errors. Deterministic
//! given the RNG; units as in the VO (metres, radians, pixels).

use nalgebra::{Isometry3, Point3, Vector2, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::StereoObservation;
use crate::perception::camera::{Pinhole, StereoCamera};

/// EuRoC-like intrinsics with mild distortion (the fixed-point undistortion of
/// `Pinhole` converges to machine precision for it across the image).
pub(super) fn stereo() -> StereoCamera {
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

pub(super) fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller; 1 − u keeps the log argument in (0, 1].
    let u: f64 = 1.0 - rng.random::<f64>();
    let v: f64 = rng.random::<f64>();
    (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
}

/// Moving along +x (metres per frame) while yawing, pitching and rolling a little.
pub(super) fn true_world_from_cam0(frame: usize, step_m: f64) -> Isometry3<f64> {
    let k = frame as f64;
    Isometry3::new(
        Vector3::new(step_m * k, 0.01 * (0.2 * k).sin(), 0.002 * k),
        Vector3::new(0.001 * k, 0.004 * k, 0.002 * (0.3 * k).sin()),
    )
}

/// Landmarks at depths 2–15 m inside the view of `world_from_cam0`.
pub(super) fn landmarks_in_view(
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

pub(super) fn observe(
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

pub(super) fn pose_error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> (f64, f64) {
    (
        (estimate.translation.vector - truth.translation.vector).norm(),
        estimate.rotation.angle_to(&truth.rotation),
    )
}

pub(super) fn random_pose(rng: &mut ChaCha8Rng) -> Isometry3<f64> {
    let mut v = || rng.random_range(-1.0..1.0);
    Isometry3::new(Vector3::new(v(), v(), v()), Vector3::new(v(), v(), v()))
}
