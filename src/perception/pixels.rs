//! Perception from pixels: the simulated stereo camera's images rendered from the scene,
//! undistorted, and tracked by the image front end; each track checked against the truth
//! the renderer knows.
//!
//! Per stereo frame ([`PixelTracker::frame`]):
//! 1. **Render** cam0 and cam1 through the profile's lens during the frame's exposure
//!    ([`StereoRenderer`]; the same images go to the recording).
//! 2. **Undistort** both when the lens has radial distortion (`super::remap`): the
//!    front end's stereo match runs along rows, which holds only for rectified pixels.
//! 3. **Track** with the [`FrontEnd`] on the rectified pair.
//! 4. **Hand over** each track as a [`TrackedFeature`]: its pixels taken back through the
//!    lens (the VO works in the camera's own pixels), its position the rectified ray ×
//!    stereo depth (the controller's view, as ROVIO's filter would hold it).
//! 5. **Truth.** When a track starts, the renderer says which surface point its pixel
//!    shows (nothing for a corner on no surface); every frame after, the track's error is
//!    its distance from that point's true reprojection (px, in the camera's pixels).
//!
//! The exposure: the image integrates the camera's motion over `exposure_s` centred on
//! the frame's stamp, the motion taken as constant over it (from the pose one IMU period
//! earlier, [`exposure_about`]); so a sharp or blurred corner lies where the stamp's pose
//! projects it, and the truth needs no lag. No randomness beyond the renderer's seeded
//! noise: the same scene, seed and poses give the same tracks, bit for bit.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rustc_hash::FxHashMap;

use super::camera::StereoCamera;
use super::front_end::{FrontEnd, FrontEndConfig, FrontEndError};
use super::remap::Remap;
use super::render::{Exposure, RenderOptions, Renderer};
use super::tracker::TrackedFeature;
use crate::scene::Scene;

/// The camera poses at the start and the end of an exposure of `exposure_s` centred on
/// `world_from_cam0`, the motion constant at what it was over the last `dt_s` (from
/// `earlier`, the pose `dt_s` before). Returns `(start, end)`, both `world_from_cam0`.
pub fn exposure_about(
    world_from_cam0: &Isometry3<f64>,
    earlier: &Isometry3<f64>,
    dt_s: f64,
    exposure_s: f64,
) -> (Isometry3<f64>, Isometry3<f64>) {
    if exposure_s <= 0.0 || dt_s <= 0.0 {
        return (*world_from_cam0, *world_from_cam0);
    }
    // The motion over dt in the camera's own frame, scaled to half the exposure.
    let step = earlier.inverse() * world_from_cam0;
    let fraction = exposure_s / 2.0 / dt_s;
    let half = Isometry3::from_parts(
        Translation3::from(step.translation.vector * fraction),
        UnitQuaternion::identity().slerp(&step.rotation, fraction),
    );
    (world_from_cam0 * half.inverse(), world_from_cam0 * half)
}

/// Renders both cameras of a stereo pair (cam1 `baseline_m` along cam0's +x).
pub struct StereoRenderer {
    renderer: Renderer,
    baseline_m: f64,
    images: [Vec<u8>; 2],
}

impl StereoRenderer {
    pub fn new(camera: &StereoCamera, scene: &Scene, seed: u64, exposure_s: f64) -> StereoRenderer {
        let options = RenderOptions {
            exposure_s,
            ..RenderOptions::default()
        };
        StereoRenderer {
            renderer: Renderer::new(&camera.left, scene, seed, options),
            baseline_m: camera.baseline_m,
            images: [Vec::new(), Vec::new()],
        }
    }

    /// Renders frame `index` over the exposure from `start` to `end` (`world_from_cam0`).
    pub fn render(&mut self, start: &Isometry3<f64>, end: &Isometry3<f64>, index: u64) {
        let cam1_from_cam0 = Isometry3::translation(-self.baseline_m, 0.0, 0.0);
        let cam0 = Exposure {
            start: start.inverse(),
            end: end.inverse(),
        };
        let cam1 = Exposure {
            start: cam1_from_cam0 * cam0.start,
            end: cam1_from_cam0 * cam0.end,
        };
        let [left, right] = &mut self.images;
        let renderer = &self.renderer;
        // The two cameras on two threads: rendering is most of an image run's time, and
        // each image depends on nothing but the scene and its pose (the same bytes either
        // way).
        std::thread::scope(|scope| {
            scope.spawn(|| renderer.render(&cam1, index, 1, right));
            renderer.render(&cam0, index, 0, left);
        });
    }

    /// The last rendered images, cam0 and cam1 (mono8, row-major).
    pub fn images(&self) -> [&[u8]; 2] {
        [&self.images[0], &self.images[1]]
    }

    pub fn renderer(&self) -> &Renderer {
        &self.renderer
    }
}

/// The image front end on the rendered stereo camera (module doc).
pub struct PixelTracker {
    renderer: StereoRenderer,
    tracks: PairTracker,
}

/// The image front end on a stereo camera's images, whoever took them: steps 2–5 of the
/// module doc, the truth only where a renderer knows the scene.
pub(crate) struct PairTracker {
    camera: StereoCamera,
    /// The same pair without distortion: the front end's pixels.
    rectified: StereoCamera,
    undistort: Option<Remap>,
    rectified_images: [Vec<u8>; 2],
    front_end: FrontEnd,
    initial_depth_m: f64,
    /// The surface point each live track started on, world frame.
    starts: FxHashMap<u64, Vector3<f64>>,
}

impl PixelTracker {
    /// The front end on `camera` looking at `scene`; `seed` for the renderer's noise,
    /// `initial_depth_m` for a track before its first stereo depth.
    pub fn new(
        camera: StereoCamera,
        scene: &Scene,
        seed: u64,
        exposure_s: f64,
        config: FrontEndConfig,
        initial_depth_m: f64,
    ) -> Result<PixelTracker, FrontEndError> {
        Ok(PixelTracker {
            renderer: StereoRenderer::new(&camera, scene, seed, exposure_s),
            tracks: PairTracker::new(camera, config, initial_depth_m)?,
        })
    }

    /// Frame `index`: the camera at `world_from_cam0` at the stamp, exposed from `start`
    /// to `end` (see [`exposure_about`]). The tracks, with their truth errors.
    pub fn frame(
        &mut self,
        world_from_cam0: &Isometry3<f64>,
        start: &Isometry3<f64>,
        end: &Isometry3<f64>,
        index: u64,
    ) -> Result<Vec<TrackedFeature>, FrontEndError> {
        self.renderer.render(start, end, index);
        let [left, right] = self.renderer.images();
        let truth = Some((world_from_cam0, self.renderer.renderer()));
        self.tracks.process(left, right, truth)
    }

    /// A frame whose images were taken already (a recording's, `gaze reprocess`): tracked
    /// as [`PixelTracker::frame`] tracks the rendered ones, so the same images give the same
    /// tracks. With the camera's true pose at the stamp, the tracks' truth errors are
    /// measured in this tracker's scene; without it they are unknown.
    pub fn frame_of_images(
        &mut self,
        left: &[u8],
        right: &[u8],
        world_from_cam0: Option<&Isometry3<f64>>,
    ) -> Result<Vec<TrackedFeature>, FrontEndError> {
        let truth = world_from_cam0.map(|pose| (pose, self.renderer.renderer()));
        self.tracks.process(left, right, truth)
    }

    /// The rendered images of the last frame (distorted, as the camera took them).
    pub fn images(&self) -> [&[u8]; 2] {
        self.renderer.images()
    }
}

impl PairTracker {
    /// The front end on `camera`'s images (undistorted first when its lens has radial
    /// distortion); `initial_depth_m` for a track before its first stereo depth.
    pub(crate) fn new(
        camera: StereoCamera,
        config: FrontEndConfig,
        initial_depth_m: f64,
    ) -> Result<PairTracker, FrontEndError> {
        let rectified = StereoCamera::new(
            camera.left.undistorted(),
            camera.right.undistorted(),
            camera.baseline_m,
        );
        Ok(PairTracker {
            camera,
            rectified,
            undistort: Remap::undistort(&camera.left),
            rectified_images: [Vec::new(), Vec::new()],
            front_end: FrontEnd::new(&rectified, config)?,
            initial_depth_m,
            starts: FxHashMap::default(),
        })
    }

    /// Tracks one stereo pair whose scene nobody knows (a live camera's): no truth errors.
    pub(crate) fn track(
        &mut self,
        left: &[u8],
        right: &[u8],
    ) -> Result<Vec<TrackedFeature>, FrontEndError> {
        self.process(left, right, None)
    }

    /// Tracks one stereo pair (distorted, as the camera took it); `truth`, the camera's
    /// pose at the stamp and a renderer of the scene, measures each track's error.
    fn process(
        &mut self,
        left: &[u8],
        right: &[u8],
        truth: Option<(&Isometry3<f64>, &Renderer)>,
    ) -> Result<Vec<TrackedFeature>, FrontEndError> {
        let frame = match &self.undistort {
            Some(map) => {
                let [l, r] = &mut self.rectified_images;
                map.apply(left, l);
                map.apply(right, r);
                self.front_end.process(l, r)?
            }
            None => self.front_end.process(left, right)?,
        };
        let mut tracked = frame.tracked_features(&self.rectified, self.initial_depth_m);
        let lens = &self.camera.left;
        for feature in &mut tracked {
            // Back through the lens: the VO and the overlays use the camera's own pixels.
            let n = self.rectified.left.normalised_from_pixel(&feature.left_px);
            feature.left_px = lens.pixel_from_normalised(&n);
            feature.right_px = feature.right_px.map(|px| {
                let n = self.rectified.right.normalised_from_pixel(&px);
                self.camera.right.pixel_from_normalised(&n)
            });
        }
        let Some((world_from_cam0, renderer)) = truth else {
            return Ok(tracked);
        };
        let cam0_from_world = world_from_cam0.inverse();
        for feature in &mut tracked {
            if feature.age_frames == 1 {
                let hit = renderer.surface_point(&cam0_from_world, &feature.left_px);
                if let Some(hit) = hit {
                    self.starts.insert(feature.id, hit.point_in_world);
                }
            }
            feature.track_error_px = self.starts.get(&feature.id).and_then(|point| {
                let in_cam0 = cam0_from_world
                    .transform_point(&Point3::from(*point))
                    .coords;
                lens.project(&in_cam0)
                    .map(|truth| (truth - feature.left_px).norm())
            });
        }
        // Ended tracks' starts go: ids are never reused.
        if self.starts.len() > tracked.len() {
            self.starts
                .retain(|id, _| tracked.iter().any(|f| f.id == *id));
        }
        Ok(tracked)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::camera::Pinhole;

    #[test]
    fn the_exposure_is_centred_on_the_stamp_and_spans_the_motion() {
        let earlier = Isometry3::new(Vector3::new(0.0, 0.0, 0.0), Vector3::new(0.0, 0.0, 0.0));
        let now = Isometry3::new(Vector3::new(0.01, 0.0, 0.0), Vector3::new(0.0, 0.02, 0.0));
        let (start, end) = exposure_about(&now, &earlier, 0.005, 0.005);
        // Half the step either side: 5 mm and 0.01 rad.
        let back = now.inverse() * start;
        let ahead = now.inverse() * end;
        assert!(
            (back.rotation.angle() - 0.01).abs() < 1e-9,
            "{}",
            back.rotation.angle()
        );
        assert!((ahead.rotation.angle() - 0.01).abs() < 1e-9);
        assert!((back.translation.vector.norm() - 0.005).abs() < 1e-4);
        assert!((back.translation.vector + ahead.translation.vector).norm() < 1e-4);
        let (s, e) = exposure_about(&now, &earlier, 0.005, 0.0);
        assert_eq!((s, e), (now, now));
    }

    /// A wall of textured patches 1.5 m in front of a camera that slides along it at the
    /// rail's cruise speed while panning slowly: the tracks follow the wall to within the
    /// acceptance's half pixel, and the same inputs give the same tracks.
    fn slide(frames: u64, lens: Pinhole) -> Vec<Vec<TrackedFeature>> {
        use crate::scene::{SceneSpec, Wall};
        let spec = SceneSpec {
            walls: vec![Wall {
                center_m: Vector3::new(1.0, 0.0, 1.5),
                u_axis: Vector3::x_axis(),
                v_axis: nalgebra::Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0)),
                patch_size_m: [1.0, 2.0],
                patch_counts: vec![20, 20, 20, 20, 20],
            }],
            ..SceneSpec::default()
        };
        let scene = spec.generate(3);
        let camera = StereoCamera::new(lens, lens, 0.11);
        let mut tracker =
            PixelTracker::new(camera, &scene, 5, 0.005, FrontEndConfig::default(), 5.0).unwrap();
        // Optical frame: z toward the wall (+z world here), x along the rail.
        let pose = |t: f64| {
            Isometry3::new(
                Vector3::new(0.08 * t, 0.0, 0.0),
                Vector3::new(0.0, 0.05 * t, 0.0),
            )
        };
        (0..frames)
            .map(|i| {
                let t = i as f64 * 0.05;
                let (start, end) = exposure_about(&pose(t), &pose(t - 0.005), 0.005, 0.005);
                tracker.frame(&pose(t), &start, &end, i).unwrap()
            })
            .collect()
    }

    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }

    #[test]
    fn tracks_on_a_textured_wall_stay_within_half_a_pixel_of_the_truth() {
        for lens in [
            Pinhole::from_fov(752, 480, [98f64.to_radians(), 73f64.to_radians()]),
            // The EuRoC lens: the images are undistorted before tracking.
            Pinhole {
                fx: 458.654,
                fy: 457.296,
                cx: 367.215,
                cy: 248.375,
                k1: -0.28340811,
                k2: 0.07395907,
                ..Pinhole::from_fov(752, 480, [1.0, 1.0])
            },
        ] {
            let frames = slide(20, lens);
            let last = frames.last().unwrap();
            assert!(last.len() >= 15, "{} tracks at the end", last.len());
            let errors: Vec<f64> = frames
                .iter()
                .flatten()
                .filter_map(|f| f.track_error_px)
                .collect();
            let truthful = frames.iter().flatten().count();
            assert!(
                errors.len() * 10 >= truthful * 9,
                "{} of {truthful} with truth",
                errors.len()
            );
            let p50 = median(errors.clone());
            eprintln!(
                "k1 {}: {} track-frames, error p50 {p50:.3} px",
                lens.k1,
                errors.len()
            );
            assert!(p50 <= 0.5, "track error p50 {p50} px");
            // The stereo depth of a wall 1.5 m away (straight ahead at the start).
            let depths: Vec<f64> = frames[0]
                .iter()
                .filter(|f| f.right_px.is_some())
                .map(|f| f.position_in_cam0_m.z)
                .collect();
            assert!(depths.len() >= 10, "{} stereo matches", depths.len());
            let depth = median(depths);
            assert!((depth - 1.5).abs() < 0.05, "median depth {depth} m");
        }
    }

    #[test]
    fn the_same_inputs_give_the_same_tracks() {
        let lens = Pinhole::from_fov(752, 480, [98f64.to_radians(), 73f64.to_radians()]);
        assert_eq!(slide(4, lens), slide(4, lens));
    }
}
