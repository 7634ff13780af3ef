//! The rectified stereo pair's geometry for the VO: triangulation of a left–right pixel
//! pair into `cam0`, its first-order covariance, projection into either camera without
//! clipping, and the reprojection error of a 2D–3D correspondence in each image.
//!
//! The mount is rectified: `cam1` sits at `+baseline` along `cam0`'s x with the same
//! orientation, so depth is `b / (x₀ − x₁)` in normalised coordinates and a true match lies
//! on the same row up to noise. Covariances are for 1 px of noise on each pixel coordinate,
//! distortion neglected. Units: metres, m², pixels (distorted image coordinates of
//! [`Pinhole`]).

use nalgebra::{Isometry3, Matrix3, Point3, Vector2, Vector3};

use super::Correspondence;
use crate::perception::camera::{MIN_DEPTH_M, Pinhole, StereoCamera};

/// Pairs whose disparity is below this are treated as at infinity: their depth is
/// unmeasurable (pixels).
const MIN_DISPARITY_PX: f64 = 0.5;

/// Triangulates a rectified stereo pair into `cam0`. `None` for disparity below
/// [`MIN_DISPARITY_PX`] (or negative), depth beyond `max_depth_m`, or rows that disagree by
/// more than the epipolar tolerance (a bad match: the pair is rectified, so a true match
/// lies on the same row up to noise in both pixels, hence the √2).
pub(super) fn triangulate(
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
pub(super) fn triangulation_covariance(
    camera: &StereoCamera,
    point: &Vector3<f64>,
) -> Matrix3<f64> {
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
pub(super) fn project_px(camera: &Pinhole, p_in_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
    if p_in_cam.z.is_nan() || p_in_cam.z < MIN_DEPTH_M {
        return None;
    }
    Some(camera.pixel_from_normalised(&Vector2::new(
        p_in_cam.x / p_in_cam.z,
        p_in_cam.y / p_in_cam.z,
    )))
}

/// The left camera in the right camera's frame (the rig stores the inverse).
pub(super) fn cam1_from_cam0(camera: &StereoCamera) -> Isometry3<f64> {
    camera.cam0_from_cam1().inverse()
}

/// Pixel distance between `c`'s left pixel and its landmark projected at
/// `cam0_from_world`; `None` when the landmark is behind the camera.
pub(super) fn left_error_px(
    left: &Pinhole,
    cam0_from_world: &Isometry3<f64>,
    c: &Correspondence,
) -> Option<f64> {
    let p = cam0_from_world * Point3::from(c.landmark_in_world);
    project_px(left, &p.coords).map(|px| (px - c.left_px).norm())
}

/// As [`left_error_px`] for the right image and its pixel `right_px`.
pub(super) fn right_error_px(
    camera: &StereoCamera,
    cam0_from_world: &Isometry3<f64>,
    c: &Correspondence,
    right_px: &Vector2<f64>,
) -> Option<f64> {
    let p = cam1_from_cam0(camera) * (cam0_from_world * Point3::from(c.landmark_in_world));
    project_px(&camera.right, &p.coords).map(|px| (px - right_px).norm())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::vo::fixtures::stereo;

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
}
