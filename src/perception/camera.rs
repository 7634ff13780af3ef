//! Camera models: a pinhole with optional two-term radial distortion, and a rectified-mount
//! stereo pair (the ETH VI-sensor as in EuRoC: 752 × 480, baseline 0.11 m).
//!
//! Frames are optical (z along the optical axis, x right, y down). Pixel coordinates have
//! their origin at the top-left corner of the top-left pixel, so the centre of pixel (u, v)
//! is at (u + 0.5, v + 0.5). "Normalised" coordinates are (x/z, y/z) before distortion.
//! Distortion: `x_d = x (1 + k1 r² + k2 r⁴)` with r² = x² + y² on normalised coordinates.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector2, Vector3};
use serde::Serialize;

/// Points closer than this in front of the camera are not imaged (m).
pub(crate) const MIN_DEPTH_M: f64 = 0.05;

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Pinhole {
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Radial distortion coefficients (0 for an ideal pinhole).
    pub k1: f64,
    pub k2: f64,
}

impl Pinhole {
    /// An ideal pinhole whose image spans the full field of view `fov_rad` (horizontal,
    /// vertical), principal point at the image centre.
    pub fn from_fov(width: u32, height: u32, fov_rad: [f64; 2]) -> Pinhole {
        let (w, h) = (f64::from(width), f64::from(height));
        Pinhole {
            width,
            height,
            fx: w / 2.0 / (fov_rad[0] / 2.0).tan(),
            fy: h / 2.0 / (fov_rad[1] / 2.0).tan(),
            cx: w / 2.0,
            cy: h / 2.0,
            k1: 0.0,
            k2: 0.0,
        }
    }

    /// The same intrinsics without distortion: the camera the rectified (undistorted)
    /// image belongs to.
    pub(crate) fn undistorted(&self) -> Pinhole {
        Pinhole {
            k1: 0.0,
            k2: 0.0,
            ..*self
        }
    }

    /// The full field of view (horizontal, vertical) of the undistorted model, rad.
    pub fn fov_rad(&self) -> [f64; 2] {
        [
            2.0 * (f64::from(self.width) / 2.0 / self.fx).atan(),
            2.0 * (f64::from(self.height) / 2.0 / self.fy).atan(),
        ]
    }

    /// The intrinsic matrix K.
    pub fn k_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    fn distortion_factor(&self, r2: f64) -> f64 {
        1.0 + self.k1 * r2 + self.k2 * r2 * r2
    }

    /// Normalised (undistorted) coordinates to pixels.
    pub(crate) fn pixel_from_normalised(&self, n: &Vector2<f64>) -> Vector2<f64> {
        let d = self.distortion_factor(n.norm_squared());
        Vector2::new(self.fx * n.x * d + self.cx, self.fy * n.y * d + self.cy)
    }

    /// Pixels to normalised (undistorted) coordinates (fixed-point inversion of the
    /// distortion; exact for an ideal pinhole).
    pub(crate) fn normalised_from_pixel(&self, px: &Vector2<f64>) -> Vector2<f64> {
        let distorted = Vector2::new((px.x - self.cx) / self.fx, (px.y - self.cy) / self.fy);
        if self.k1 == 0.0 && self.k2 == 0.0 {
            return distorted;
        }
        let mut n = distorted;
        for _ in 0..20 {
            n = distorted / self.distortion_factor(n.norm_squared());
        }
        n
    }

    /// Projects a point in the camera frame; `None` behind the camera (closer than
    /// `MIN_DEPTH_M`) or outside the image.
    pub fn project(&self, p: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p.z < MIN_DEPTH_M {
            return None;
        }
        let n = Vector2::new(p.x / p.z, p.y / p.z);
        // Far outside the view the distortion polynomial folds back; refuse those first:
        // beyond 1.5 × the tangent of the half field of view, tan(atan(w / 2 / fx)) =
        // w / 2 / fx (written so: this runs for every feature of every frame, and the
        // trigonometry was a few per cent of a rail run).
        let half_tan_x = f64::from(self.width) / 2.0 / self.fx;
        let half_tan_y = f64::from(self.height) / 2.0 / self.fy;
        if n.x.abs() > half_tan_x * 1.5 || n.y.abs() > half_tan_y * 1.5 {
            return None;
        }
        let px = self.pixel_from_normalised(&n);
        self.contains(&px).then_some(px)
    }

    /// Whether a pixel position lies on the image.
    pub fn contains(&self, px: &Vector2<f64>) -> bool {
        px.x >= 0.0 && px.y >= 0.0 && px.x < f64::from(self.width) && px.y < f64::from(self.height)
    }

    /// The unit bearing of a pixel in the camera frame.
    pub fn bearing(&self, px: &Vector2<f64>) -> Vector3<f64> {
        let n = self.normalised_from_pixel(px);
        Vector3::new(n.x, n.y, 1.0).normalize()
    }
}

/// A stereo pair: two cameras with parallel optical axes, `cam1` displaced along `cam0`'s
/// +x by the baseline.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StereoCamera {
    pub left: Pinhole,
    pub right: Pinhole,
    pub baseline_m: f64,
}

impl StereoCamera {
    pub fn new(left: Pinhole, right: Pinhole, baseline_m: f64) -> StereoCamera {
        StereoCamera {
            left,
            right,
            baseline_m,
        }
    }

    /// `cam0_from_cam1`: the right camera's pose in the left camera's frame.
    pub(crate) fn cam0_from_cam1(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.baseline_m, 0.0, 0.0),
            UnitQuaternion::identity(),
        )
    }

    /// Projects a point given in `cam0` into both images.
    pub fn project(
        &self,
        p_in_cam0: &Vector3<f64>,
    ) -> (Option<Vector2<f64>>, Option<Vector2<f64>>) {
        let p_in_cam1 = self
            .cam0_from_cam1()
            .inverse_transform_point(&Point3::from(*p_in_cam0))
            .coords;
        (self.left.project(p_in_cam0), self.right.project(&p_in_cam1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fov_round_trips_and_image_corners_are_at_the_fov_edges() {
        let fov = [98f64.to_radians(), 73f64.to_radians()];
        let cam = Pinhole::from_fov(752, 480, fov);
        let back = cam.fov_rad();
        assert!((back[0] - fov[0]).abs() < 1e-12 && (back[1] - fov[1]).abs() < 1e-12);
        let edge = Vector3::new((fov[0] / 2.0).tan() * 0.999, 0.0, 1.0);
        let px = cam.project(&edge).unwrap();
        assert!((px.x - 752.0).abs() < 1.0, "{px}");
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn distortion_inverts() {
        let cam = Pinhole {
            k1: -0.28,
            k2: 0.074,
            ..Pinhole::from_fov(752, 480, [1.4, 1.0])
        };
        for (x, y) in [(0.0, 0.0), (0.3, -0.2), (-0.6, 0.4)] {
            let n = Vector2::new(x, y);
            let px = cam.pixel_from_normalised(&n);
            let back = cam.normalised_from_pixel(&px);
            assert!((back - n).norm() < 1e-9, "{n} -> {px} -> {back}");
        }
    }

    #[test]
    fn stereo_disparity_is_f_b_over_z() {
        let cam = Pinhole::from_fov(752, 480, [1.4, 1.0]);
        let stereo = StereoCamera::new(cam, cam, 0.11);
        let (l, r) = stereo.project(&Vector3::new(0.1, 0.0, 2.0));
        let disparity = l.unwrap().x - r.unwrap().x;
        assert!((disparity - cam.fx * 0.11 / 2.0).abs() < 1e-9);
    }
}
