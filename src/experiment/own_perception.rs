//! gaze's own perception on a real stereo camera's images: two image streams paired by
//! stamp, rectified, tracked by the image front end and estimated by the stereo VO — what
//! the simulated rig's image front end does with rendered images, on real ones. A live rig
//! runs it in place of ROVIO's features and odometry (`[live] perception = "images"`,
//! `crate::ros::live`); `gaze reprocess` runs it on a ROS recording's images
//! (`crate::reprocess`). Nothing here knows where the images come from.
//!
//! - **Pairing** ([`Pairing`], pure): a left and a right image make a pair when their ROS
//!   stamps are equal (the VI-sensor triggers both cameras at once and stamps them alike).
//!   Each stream arrives in stamp order, so an image whose partner's stream has already
//!   delivered a later stamp will never be paired: it is counted (`unpaired`, per camera)
//!   and dropped. Streams may lag one another by a few frames (two TCP connections); at most
//!   [`Pairing::WAITING`] images wait per camera. A pair not yet taken when a newer one
//!   completes is dropped and counted (`skipped`): the front end takes the newest, and no
//!   queue grows when it cannot keep up.
//! - **Rectification**: with the profile's `[stereo.calibration]` each image is resampled
//!   into the rectified pair that `[stereo]` holds ([`RectifyMaps`]); without one, `[stereo]`
//!   is the camera the images come from, undistorted as the simulated rig's are
//!   ([`PairTracker`]). The front end and the VO work in the rectified cam0 (`rect0`), turned
//!   from the physical cam0 by `rect0_from_cam0` (identity without a calibration); the
//!   features and poses handed to the loop are the physical cam0's.
//! - **VO**: [`PredictedVo`] (the simulated rig's estimator) started at the rig's measured
//!   camera pose at the first frame, its motion predicted from the IMU samples stamped up
//!   to each frame's stamp, turned into `rect0` by the calibration's `T_cam_imu` (else
//!   `[live] imu_from_cam0`; the lever arm is left out: a few cm at a rail cart's rates).
//!
//! Units: ns of the ROS stamps (the publisher's clock) and of the run's clock, SI.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::experiment::RailExperiment;
use crate::experiment::VoSettings;
use crate::experiment::perceiver::{PerceivedFrame, PredictedVo};
use crate::experiment::run::ExperimentError;
use crate::experiment::sink::RunSink;
use crate::experiment::summary::LiveImages;
use crate::perception::calibration::RectifyMaps;
use crate::perception::camera::StereoCamera;
use crate::perception::front_end::FrontEndError;
use crate::perception::imu::ImuSample;
use crate::perception::pixels::PairTracker;
use crate::perception::vo::VoEstimate;
use crate::record::RecordError;
use crate::record::messages::EventKind;

/// One camera's image waiting for its partner.
#[derive(Debug)]
struct Half {
    stamp_ns: u64,
    data: Vec<u8>,
}

/// A left and a right image of one stamp.
#[derive(Debug)]
pub struct Pair {
    pub stamp_ns: u64,
    /// When the later of the two arrived (run ns).
    pub arrived_ns: u64,
    pub images: [Vec<u8>; 2],
}

/// The pairing of two image streams by stamp (module doc).
#[derive(Debug, Default)]
pub struct Pairing {
    waiting: [VecDeque<Half>; 2],
    /// Each camera's newest stamp.
    newest: [Option<u64>; 2],
    ready: Option<Pair>,
    /// Pairs made.
    pub pairs: u64,
    /// Pairs dropped for a newer one before they were taken.
    pub skipped: u64,
    /// Per camera, images dropped without their partner.
    pub unpaired: [u64; 2],
}

impl Pairing {
    /// Images that wait per camera for a partner.
    pub const WAITING: usize = 8;

    /// An image of `camera` (0 left, 1 right) with ROS stamp `stamp_ns`, arrived at run
    /// time `arrived_ns`. Returns whether it completed a pair.
    pub fn push(&mut self, camera: usize, stamp_ns: u64, arrived_ns: u64, data: Vec<u8>) -> bool {
        let (own, other) = (camera.min(1), 1 - camera.min(1));
        // A stamp not after this camera's newest: out of its stream's order.
        if self.newest[own].is_some_and(|newest| newest >= stamp_ns) {
            self.unpaired[own] += 1;
            return false;
        }
        // The other camera's images older than this one will never find their partner:
        // this stream is past their stamp.
        while self.waiting[other]
            .front()
            .is_some_and(|h| h.stamp_ns < stamp_ns)
        {
            self.waiting[other].pop_front();
            self.unpaired[other] += 1;
        }
        let newest_other = self.newest[other];
        self.newest[own] = Some(stamp_ns);
        let partner = self.waiting[other]
            .front()
            .is_some_and(|h| h.stamp_ns == stamp_ns);
        if !partner && newest_other.is_some_and(|newest| newest > stamp_ns) {
            // The other stream is past this stamp already: its image of it is not coming.
            self.unpaired[own] += 1;
            return false;
        }
        if !partner {
            if self.waiting[own].len() == Self::WAITING {
                self.waiting[own].pop_front();
                self.unpaired[own] += 1;
            }
            self.waiting[own].push_back(Half { stamp_ns, data });
            return false;
        }
        let partner = self.waiting[other].pop_front().expect("checked").data;
        // This camera's older images: their partners would have come before this one's.
        while self.waiting[own]
            .front()
            .is_some_and(|h| h.stamp_ns < stamp_ns)
        {
            self.waiting[own].pop_front();
            self.unpaired[own] += 1;
        }
        let images = if own == 0 {
            [data, partner]
        } else {
            [partner, data]
        };
        self.pairs += 1;
        let pair = Pair {
            stamp_ns,
            arrived_ns,
            images,
        };
        if self.ready.replace(pair).is_some() {
            self.skipped += 1;
        }
        true
    }

    /// Whether a pair waits to be taken.
    pub fn ready(&self) -> bool {
        self.ready.is_some()
    }

    /// The newest pair, once.
    pub fn take(&mut self) -> Option<Pair> {
        self.ready.take()
    }
}

/// gaze's front end and VO on a live rig's images (module doc).
pub struct OwnPerception {
    pairing: Pairing,
    tracker: PairTracker,
    /// The cameras' own images into `[stereo]`'s rectified pair, with a calibration.
    rectify: Option<RectifyMaps>,
    rectified: [Vec<u8>; 2],
    rect0_from_cam0: UnitQuaternion<f64>,
    rect0_from_imu: UnitQuaternion<f64>,
    /// The camera the front end and the VO see (`rect0`'s pair).
    camera: StereoCamera,
    width: u32,
    height: u32,
    vo_settings: VoSettings,
    seed: u64,
    frame_period_s: f64,
    vo: Option<PredictedVo>,
    /// IMU samples (ROS stamp, in `rect0`) not yet integrated: those after the last frame.
    imu: VecDeque<(u64, ImuSample)>,
    last_imu_stamp_ns: Option<u64>,
    last_frame_stamp_ns: Option<u64>,
    last_estimate: Option<VoEstimate>,
    tracked: u64,
    wrong_size: u64,
}

impl OwnPerception {
    /// IMU samples kept for the next frame.
    const IMU_WAITING: usize = 400;

    /// The front end and VO of `exp` on its profile's cameras; `imu_from_cam0` from
    /// `[live]`, for a profile whose `[stereo.calibration]` has no `T_cam_imu`.
    pub fn new(
        exp: &RailExperiment,
        imu_from_cam0: &Isometry3<f64>,
    ) -> Result<OwnPerception, FrontEndError> {
        let stereo = &exp.rig.stereo;
        let (rectify, rect0_from_cam0) = match &stereo.calibration {
            Some(calibration) => {
                // The profile reader checked that this rectification is `[stereo]`'s pair.
                let rectification =
                    crate::perception::calibration::Rectification::new(&calibration.stereo)
                        .expect("checked when the profile was read");
                let rotation = UnitQuaternion::from_rotation_matrix(&rectification.rect0_from_cam0);
                (Some(rectification.maps()), rotation)
            }
            None => (None, UnitQuaternion::identity()),
        };
        let camera = stereo.camera;
        let lens = match &stereo.calibration {
            Some(calibration) => (
                calibration.stereo.cam0.width,
                calibration.stereo.cam0.height,
            ),
            None => (camera.left.width, camera.left.height),
        };
        // The IMU in cam0: Kalibr's T_cam_imu where the calibration has it, else `[live]`.
        let cam0_from_imu = stereo
            .calibration
            .and_then(|c| c.cam0_from_imu)
            .map_or(imu_from_cam0.rotation.inverse(), |t| t.rotation);
        Ok(OwnPerception {
            pairing: Pairing::default(),
            tracker: PairTracker::new(camera, exp.image_front_end, exp.tracker.initial_depth_m)?,
            rectify,
            rectified: [Vec::new(), Vec::new()],
            rect0_from_cam0,
            rect0_from_imu: rect0_from_cam0 * cam0_from_imu,
            camera,
            width: lens.0,
            height: lens.1,
            vo_settings: exp.vo,
            seed: exp.seed,
            frame_period_s: 1.0 / stereo.rate_hz,
            vo: None,
            imu: VecDeque::new(),
            last_imu_stamp_ns: None,
            last_frame_stamp_ns: None,
            last_estimate: None,
            tracked: 0,
            wrong_size: 0,
        })
    }

    /// A camera's image (mono8, `step` bytes a row), taken as it is when its rows are
    /// packed: paired, or counted when it is not the profile's size. Returns whether it
    /// completed a pair.
    pub fn image(
        &mut self,
        camera: u8,
        stamp_ns: u64,
        arrived_ns: u64,
        (width, height, step): (u32, u32, u32),
        mut data: Vec<u8>,
    ) -> bool {
        let (w, h, step) = (width as usize, height as usize, step as usize);
        if width != self.width || height != self.height || step < w || data.len() < step * h {
            self.wrong_size += 1;
            return false;
        }
        let pixels = if step == w {
            data.truncate(w * h);
            data
        } else {
            data.chunks(step)
                .take(h)
                .flat_map(|row| &row[..w])
                .copied()
                .collect()
        };
        self.pairing
            .push(usize::from(camera), stamp_ns, arrived_ns, pixels)
    }

    /// An IMU sample (the IMU's frame) with its ROS stamp, kept until the frame it
    /// precedes.
    pub fn imu(
        &mut self,
        stamp_ns: u64,
        angular_velocity_rad_s: &Vector3<f64>,
        linear_acceleration_m_s2: &Vector3<f64>,
    ) {
        let sample = ImuSample {
            angular_velocity_rad_s: self.rect0_from_imu * angular_velocity_rad_s,
            linear_acceleration_m_s2: self.rect0_from_imu * linear_acceleration_m_s2,
        };
        // Two seconds at 200 Hz wait at most: a camera that stopped leaves no backlog.
        if self.imu.len() == Self::IMU_WAITING {
            self.imu.pop_front();
        }
        self.imu.push_back((stamp_ns, sample));
    }

    /// Whether a pair waits for the front end.
    pub fn ready(&self) -> bool {
        self.pairing.ready()
    }

    /// The newest pair tracked and estimated, the rig's camera at `world_from_cam0` (the
    /// VO's start at the first frame), with the pair's ROS stamp. When no pair waits (the
    /// loop asks only when one does): no tracks, the last estimate, no stamp.
    pub fn frame(
        &mut self,
        world_from_cam0: &Isometry3<f64>,
    ) -> Result<PerceivedFrame, ExperimentError> {
        let Some(pair) = self.pairing.take() else {
            let estimate = self
                .last_estimate
                .unwrap_or_else(|| VoEstimate::initialising(*world_from_cam0));
            return Ok(PerceivedFrame {
                tracked: Vec::new(),
                estimate,
                vo_matches: Vec::new(),
                image_stamp_ns: None,
            });
        };
        let [left, right] = &pair.images;
        let tracked = match &self.rectify {
            Some(maps) => {
                let [l, r] = &mut self.rectified;
                maps.rectify(0, left, l);
                maps.rectify(1, right, r);
                self.tracker.track(l, r)?
            }
            None => self.tracker.track(left, right)?,
        };
        let rect0_from_cam0 = Isometry3::from_parts(Translation3::identity(), self.rect0_from_cam0);
        if self.vo.is_none() {
            let world_from_rect0 = world_from_cam0 * rect0_from_cam0.inverse();
            self.vo = Some(PredictedVo::on(
                self.camera,
                self.vo_settings,
                self.seed,
                self.frame_period_s,
                world_from_rect0,
            )?);
        }
        let vo = self.vo.as_mut().expect("made above");
        // The IMU up to the frame's stamp predicts its motion; later samples wait.
        while let Some(&(stamp_ns, sample)) = self.imu.front()
            && stamp_ns <= pair.stamp_ns
        {
            self.imu.pop_front();
            let dt_s = self
                .last_imu_stamp_ns
                .filter(|last| *last < stamp_ns)
                .map_or(0.0, |last| (stamp_ns - last) as f64 * 1e-9);
            if dt_s > 0.0 || self.last_imu_stamp_ns.is_none() {
                vo.imu_after(sample, dt_s);
                self.last_imu_stamp_ns = Some(stamp_ns);
            }
        }
        let period_s = self
            .last_frame_stamp_ns
            .map(|last| pair.stamp_ns.saturating_sub(last).max(1) as f64 * 1e-9);
        self.last_frame_stamp_ns = Some(pair.stamp_ns);
        let mut seen = vo.frame_after(period_s, tracked);
        // Back into the physical cam0: the loop's and the controller's frame.
        seen.estimate.world_from_cam0 *= rect0_from_cam0;
        for feature in &mut seen.tracked {
            feature.position_in_cam0_m =
                self.rect0_from_cam0.inverse() * feature.position_in_cam0_m;
        }
        self.tracked += 1;
        self.last_estimate = Some(seen.estimate);
        seen.image_stamp_ns = Some(pair.stamp_ns);
        Ok(seen)
    }

    /// What the pairing and the front end counted.
    pub fn counts(&self) -> LiveImages {
        LiveImages {
            pairs: self.pairing.pairs,
            tracked: self.tracked,
            skipped: self.pairing.skipped,
            unpaired_cam0: self.pairing.unpaired[0],
            unpaired_cam1: self.pairing.unpaired[1],
            wrong_size: self.wrong_size,
        }
    }
}

/// The end of a run's `/events` entries for what the pairing and the front end left out
/// (none when nothing was): a run without a pair is said as a stream that never came.
pub(crate) fn report(
    images: &LiveImages,
    t_ns: u64,
    sink: &mut dyn RunSink,
) -> Result<(), RecordError> {
    if images.pairs == 0 {
        let message = "perception: no stereo pair arrived during the run".to_string();
        sink.event(t_ns, EventKind::PerceptionStale, message)?;
    }
    let unpaired = images.unpaired_cam0 + images.unpaired_cam1;
    let left_out = [
        (
            unpaired,
            format!(
                "perception: {unpaired} images without their partner (cam0 {}, cam1 {}), not tracked",
                images.unpaired_cam0, images.unpaired_cam1
            ),
        ),
        (
            images.skipped,
            format!(
                "perception: {} pairs skipped for a newer one (the front end took the newest)",
                images.skipped
            ),
        ),
        (
            images.wrong_size,
            format!(
                "perception: {} images not of the profile's size, not tracked",
                images.wrong_size
            ),
        ),
    ];
    for (_, message) in left_out.into_iter().filter(|(count, _)| *count > 0) {
        sink.event(t_ns, EventKind::MessagesLost, message)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::vo::TrackingState;
    use nalgebra::Vector2;

    /// Rendered images of a real-looking pair: each camera's view rendered as an ideal
    /// pinhole wide enough for its lens, then resampled through the lens (radtan), so the
    /// image is what that camera with that lens, at its pose, takes.
    struct RawPair {
        renderer: crate::perception::render::Renderer,
        wide: crate::perception::camera::Pinhole,
        calibration: crate::perception::calibration::StereoCalibration,
    }

    impl RawPair {
        fn images(&self, world_from_cam0: &Isometry3<f64>, frame: u64) -> [Vec<u8>; 2] {
            use crate::perception::render::Exposure;
            let cal = &self.calibration;
            let cam0_from_cam1 = cal.cam1_from_cam0.inverse();
            [
                (0u8, cal.cam0, Isometry3::identity()),
                (1, cal.cam1, cam0_from_cam1),
            ]
            .map(|(k, lens, cam0_from_camk)| {
                let world_from_camk = world_from_cam0 * cam0_from_camk;
                let mut wide = Vec::new();
                let exposure = Exposure::still(world_from_camk.inverse());
                self.renderer.render(&exposure, frame, k, &mut wide);
                let (w, h) = (self.wide.width as usize, self.wide.height as usize);
                let at = |x: usize, y: usize| f64::from(wide[y * w + x]);
                let mut raw = Vec::with_capacity((lens.width * lens.height) as usize);
                for v in 0..lens.height {
                    for u in 0..lens.width {
                        let centre = Vector2::new(f64::from(u) + 0.5, f64::from(v) + 0.5);
                        let n = lens.normalised_from_pixel(&centre);
                        let x =
                            (self.wide.fx * n.x + self.wide.cx - 0.5).clamp(0.0, (w - 2) as f64);
                        let y =
                            (self.wide.fy * n.y + self.wide.cy - 0.5).clamp(0.0, (h - 2) as f64);
                        let (x0, y0) = (x.floor() as usize, y.floor() as usize);
                        let (fx, fy) = (x - x0 as f64, y - y0 as f64);
                        let top = at(x0, y0) * (1.0 - fx) + at(x0 + 1, y0) * fx;
                        let bottom = at(x0, y0 + 1) * (1.0 - fx) + at(x0 + 1, y0 + 1) * fx;
                        raw.push((top * (1.0 - fy) + bottom * fy).round() as u8);
                    }
                }
                raw
            })
        }
    }

    /// The VO's final position error (m) following a camera moved 0.2 m along the rail and
    /// panned 0.16 rad over 40 frames, on the raw images of `pair`, perceived by `exp`'s
    /// own perception; and whether it kept track throughout.
    fn follow(exp: &RailExperiment, pair: &RawPair) -> (f64, bool) {
        let mut own = OwnPerception::new(exp, &Isometry3::identity()).unwrap();
        let pose = |k: u64| {
            crate::experiment::run::world_from_base(0.005 * k as f64, exp.rig.base_height_m)
                * exp
                    .pan_tilt
                    .chain
                    .base_from_camera(&[0.004 * k as f64, 0.0])
        };
        let mut kept = true;
        let mut last = None;
        for k in 0..40u64 {
            let stamp_ns = 1_000_000_000 + k * 50_000_000;
            let [left, right] = pair.images(&pose(k), k);
            assert!(!own.image(0, stamp_ns, stamp_ns, (752, 480, 752), left));
            assert!(own.image(1, stamp_ns, stamp_ns, (752, 480, 752), right));
            let seen = own.frame(&pose(0)).unwrap();
            assert_eq!(seen.image_stamp_ns, Some(stamp_ns));
            if k > 0 && seen.estimate.state != TrackingState::Tracking {
                kept = false;
            }
            last = Some(seen.estimate.world_from_cam0);
        }
        let error = last.unwrap().translation.vector - pose(39).translation.vector;
        (error.norm(), kept)
    }

    /// `[stereo.calibration]` on images: a pair through radtan lenses (EuRoC-like), cam1
    /// turned against cam0 by ~0.7° as a real rig's is, its raw images rendered. With the
    /// calibration (the images rectified by its maps, the front end and VO in `rect0`, the
    /// pose handed back in the physical cam0) the VO follows the camera; the same images
    /// taken as the ideal side-by-side pair the simulated rig has (no calibration, no
    /// distortion) are followed far worse — what the rectification is for. Measured: 5.6
    /// mm after 0.2 m calibrated, 130 mm as the ideal pair; for scale, 2.2 mm on raw images
    /// of an ideal pair (no distortion, no turn; the same with or without the calibration's
    /// maps), 1.0 mm with the turn alone, 4.4 mm with the distortion alone (a barrel lens
    /// has fewer pixels a radian at its edges, and the image is resampled twice).
    #[test]
    fn a_calibrated_pair_of_raw_images_is_rectified_and_followed() {
        use crate::perception::calibration::{
            Distortion, Lens, Rectification, RigCalibration, StereoCalibration,
        };
        use crate::perception::camera::{Pinhole, StereoCamera};
        let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let mut exp =
            crate::config::load_rail_experiment(&root.join("experiments/rail.toml")).unwrap();
        exp.front_end = crate::experiment::FrontEndKind::Image;
        let lens = |fx: f64, cx: f64, k: [f64; 4]| Lens {
            width: 752,
            height: 480,
            fx,
            fy: fx * 1.002,
            cx,
            cy: 250.0,
            distortion: Distortion::Radtan(k),
        };
        let calibration = StereoCalibration {
            cam0: lens(458.0, 367.0, [-0.28, 0.07, 0.0002, 0.00002]),
            cam1: lens(457.0, 379.0, [-0.283, 0.074, -0.0001, -0.00004]),
            cam1_from_cam0: Isometry3::from_parts(
                Translation3::new(-0.11, 0.0004, -0.0008),
                UnitQuaternion::from_euler_angles(0.004, -0.012, 0.003),
            ),
        };
        let wide = Pinhole {
            width: 1200,
            height: 800,
            fx: 458.0,
            fy: 458.0,
            cx: 600.0,
            cy: 400.0,
            k1: 0.0,
            k2: 0.0,
        };
        let scene = exp.scene.generate(exp.seed);
        let pair = RawPair {
            renderer: crate::perception::render::Renderer::new(
                &wide,
                &scene,
                7,
                crate::perception::render::RenderOptions::default(),
            ),
            wide,
            calibration,
        };
        let rectification = Rectification::new(&calibration).unwrap();
        let mut calibrated = exp.clone();
        calibrated.rig.stereo.camera = rectification.camera;
        calibrated.rig.stereo.calibration = Some(RigCalibration {
            stereo: calibration,
            cam0_from_imu: None,
        });
        let ideal = Pinhole {
            width: 752,
            height: 480,
            fx: 458.0,
            fy: 458.9,
            cx: 367.0,
            cy: 250.0,
            k1: 0.0,
            k2: 0.0,
        };
        let mut uncalibrated = exp.clone();
        uncalibrated.rig.stereo.camera = StereoCamera::new(ideal, ideal, 0.11);
        uncalibrated.rig.stereo.calibration = None;
        let (error, kept) = follow(&calibrated, &pair);
        let (error_ideal, kept_ideal) = follow(&uncalibrated, &pair);
        eprintln!(
            "calibrated: {error:.4} m, kept {kept}; as an ideal pair: {error_ideal:.4} m, kept {kept_ideal}"
        );
        assert!(kept, "the calibrated pair kept track");
        assert!(error < 0.01, "{error} m after 0.2 m");
        assert!(
            error_ideal > 3.0 * error || !kept_ideal,
            "{error_ideal} against {error}"
        );
    }

    fn image(tag: u8) -> Vec<u8> {
        vec![tag; 4]
    }

    #[test]
    fn images_of_one_stamp_pair_in_either_order() {
        let mut p = Pairing::default();
        assert!(!p.push(0, 100, 1, image(1)));
        assert!(p.push(1, 100, 2, image(2)));
        let pair = p.take().unwrap();
        assert_eq!((pair.stamp_ns, pair.arrived_ns), (100, 2));
        assert_eq!(pair.images, [image(1), image(2)]);
        assert!(!p.push(1, 200, 3, image(4)));
        assert!(p.push(0, 200, 4, image(3)));
        assert_eq!(p.take().unwrap().images, [image(3), image(4)]);
        assert!(p.take().is_none());
        assert_eq!((p.pairs, p.skipped, p.unpaired), (2, 0, [0, 0]));
    }

    #[test]
    fn an_image_whose_partner_never_comes_is_counted_when_its_partners_stream_moves_past() {
        let mut p = Pairing::default();
        // Right 200 is missing: left 200 waits until right 300 shows that stream is past it.
        p.push(0, 100, 0, image(0));
        p.push(1, 100, 0, image(0));
        p.take();
        p.push(0, 200, 0, image(1));
        assert_eq!(p.unpaired, [0, 0]);
        p.push(0, 300, 0, image(2));
        assert_eq!(p.unpaired, [0, 0], "the right stream may lag by frames");
        assert!(p.push(1, 300, 0, image(3)));
        assert_eq!(p.unpaired, [1, 0]);
        assert_eq!(p.take().unwrap().images, [image(2), image(3)]);
        // A right image of a stamp the left stream is past is unpaired at once.
        p.push(0, 500, 0, image(4));
        p.push(1, 400, 0, image(5));
        assert_eq!(p.unpaired, [1, 1]);
        assert!(p.push(1, 500, 0, image(6)));
        assert_eq!(p.unpaired, [1, 1]);
        assert_eq!(p.pairs, 3);
    }

    #[test]
    fn a_pair_not_taken_before_the_next_is_skipped_and_the_newest_wins() {
        let mut p = Pairing::default();
        for k in 0..5u64 {
            p.push(0, k, k, image(k as u8));
            p.push(1, k, k, image(k as u8));
        }
        assert_eq!((p.pairs, p.skipped), (5, 4));
        assert_eq!(p.take().unwrap().stamp_ns, 4);
        assert!(!p.ready());
    }

    #[test]
    fn waiting_is_bounded_and_out_of_order_stamps_are_dropped() {
        let mut p = Pairing::default();
        for k in 0..(Pairing::WAITING as u64 + 3) {
            p.push(0, 10 + k, 0, image(0));
        }
        assert_eq!(p.unpaired, [3, 0]);
        p.push(0, 5, 0, image(0));
        assert_eq!(p.unpaired, [4, 0]);
        assert!(p.push(1, 13, 0, image(1)));
    }
}
