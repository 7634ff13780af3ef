//! What the rail loop perceives through: the [`Perceiver`] interface (named so that it is
//! not taken for the `perception` room, whose parts a perceiver uses), and the simulated
//! perception of the simulated (and hardware-in-the-loop) rig — the model tracker, the
//! stereo VO with its IMU prediction, the IMU and the rendered images.
//!
//! The loop hands a perception the rig's camera pose at every camera frame and at every
//! IMU period, and asks at every step whether live streams arrived; what a perception
//! produces for the recording (images, IMU samples) it writes to the loop's [`RunSink`].
//! A second implementation is live perception from a ROS rig (`crate::ros::live`, the `ros` feature).
//!
//! Simulated perception, in detail: the features come from the experiment's front end
//! (`[tracker] front_end`): `image`, corners tracked in the images rendered from the
//! camera pose ([`crate::perception::pixels`]), or `model`, the tracker that looks from the
//! camera pose (report eq. 3.25–3.26) at the scene's features directly (an approximation:
//! no texture, blur or occlusion; its images are rendered only when they are recorded).
//! Each frame is exposed for the profile's `exposure_s` centred on its stamp. The VO
//! estimates from the tracked stereo observations, its motion predicted by integrating the
//! IMU samples since the previous frame; the IMU (200 Hz) measures the camera body's motion
//! from central differences of the poses one IMU period either side, so a sample is
//! emitted one period after its stamp; `imu0` coincides with `cam0`. Everything random
//! comes from one seeded generator per stream (tracker, IMU, VO, the renderer's noise), so
//! the same experiment and seed give the same recording, byte for byte. Units: SI, ns of
//! the run's clock.

use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::run::ExperimentError;
use super::schedule::Schedule;
use super::sink::{CameraImage, RunSink};
use super::summary::LiveSummary;
use super::{FrontEndKind, RailExperiment};
use crate::perception::camera::StereoCamera;
use crate::perception::imu::{ImuIntegrator, ImuModel, ImuNoise, ImuSample, ImuTruth};
use crate::perception::pixels::{PixelTracker, StereoRenderer, exposure_about};
use crate::perception::tracker::{TrackedFeature, Tracker};
use crate::perception::vo::{
    Prediction, StereoObservation, StereoVo, TrackingState, VoConfig, VoEstimate,
};
use crate::profile::OnStale;
use crate::record::RecordError;
use crate::record::messages::EventKind;
use crate::scene::Scene;

/// A change of a live feature stream's health, for an `/events` entry.
#[derive(Clone, Debug, PartialEq)]
pub enum StreamChange {
    Stale { topic: String, silent_s: f64 },
    Fresh { topic: String },
}

/// What a perception saw at a camera frame.
pub struct PerceivedFrame {
    pub tracked: Vec<TrackedFeature>,
    pub estimate: VoEstimate,
    /// The VO's verdict on each feature it matched (id, inlier); empty when it gave none
    /// (initialising, lost, or an external VO).
    pub vo_matches: Vec<(u64, bool)>,
    /// The stamp of the images it tracked (their camera's clock: a live rig's ROS stamp),
    /// when that is not the frame's instant on the run's clock; the frame's overlays carry
    /// it, so a viewer draws them on those images.
    pub image_stamp_ns: Option<u64>,
}

/// The loop's source of features, VO poses, IMU samples and images (module doc).
pub trait Perceiver {
    /// Before the step at `t_ns`: what arrived since the last poll (live samples go to
    /// `sink`), and a change of the feature stream's health if there was one.
    fn poll(
        &mut self,
        t_ns: u64,
        sink: &mut dyn RunSink,
    ) -> Result<Option<StreamChange>, RecordError> {
        let _ = (t_ns, sink);
        Ok(None)
    }

    /// `None` when frames follow the schedule (every camera period); `Some(ready)` when
    /// they come as the camera's images do, `ready` that one is there to perceive now.
    fn frame_arrived(&self) -> Option<bool> {
        None
    }

    /// Where the tracked features come from, for the summary: `image`, `model` or `ros`.
    fn front_end(&self) -> &'static str;

    /// Whether the gaze holds (a live stream went silent).
    fn holding(&self) -> bool {
        false
    }

    /// What to do when the feature stream goes stale.
    fn on_stale(&self) -> OnStale {
        OnStale::Hold
    }

    /// The camera frame `index` at `t_ns`, the rig's camera at `world_from_cam0`.
    fn frame(
        &mut self,
        t_ns: u64,
        index: u64,
        world_from_cam0: &Isometry3<f64>,
        sink: &mut dyn RunSink,
    ) -> Result<PerceivedFrame, ExperimentError>;

    /// An IMU period ended at `t_ns` with the camera at `world_from_cam0`.
    fn imu_period(
        &mut self,
        t_ns: u64,
        world_from_cam0: &Isometry3<f64>,
        sink: &mut dyn RunSink,
    ) -> Result<(), RecordError> {
        let _ = (t_ns, world_from_cam0, sink);
        Ok(())
    }

    /// The controller has just perceived the latest features.
    fn perceived(&mut self) {}

    /// The rig has just been given new goals.
    fn goals_written(&mut self) {}

    /// What the perception reports at the end of the run (live streams), after writing
    /// what it lost to `sink`.
    fn finish(
        &mut self,
        t_ns: u64,
        sink: &mut dyn RunSink,
    ) -> Result<Option<LiveSummary>, RecordError> {
        let _ = (t_ns, sink);
        Ok(None)
    }
}

/// Where the simulated perception's features come from.
enum Features {
    /// The model tracker on the scene; the renderer only when images are recorded.
    Model(Tracker, Option<Box<StereoRenderer>>),
    /// The image front end on the rendered images.
    Image(Box<PixelTracker>),
}

/// The simulated camera, tracker, IMU and VO (module doc).
pub(crate) struct SimulatedPerceiver {
    scene: Scene,
    camera: StereoCamera,
    features: Features,
    /// Whether the rendered images go to the recording.
    record_images: bool,
    exposure_s: f64,
    vo: PredictedVo,
    imu: ImuModel,
    rng_tracker: ChaCha8Rng,
    rng_imu: ChaCha8Rng,
    /// Camera poses one IMU period before, at, and after the IMU stamp.
    imu_poses: [Isometry3<f64>; 3],
}

/// The stereo VO with its motion predicted by integrating the IMU samples since the
/// previous frame, from the VO's last pose and velocity: what simulated perception runs on
/// its tracks, and `gaze reprocess` on a recording's (`crate::reprocess`), so that both
/// estimate alike. Its RANSAC draws come from the experiment seed's VO stream.
pub(crate) struct PredictedVo {
    vo: StereoVo,
    integrator: ImuIntegrator,
    rng: ChaCha8Rng,
    frame_period_s: f64,
    last_imu: Option<ImuSample>,
    velocity: Vector3<f64>,
    last_pose: Isometry3<f64>,
}

impl PredictedVo {
    /// The VO of `exp` on `camera`, the camera at `start_pose` and at rest.
    pub fn new(
        exp: &RailExperiment,
        camera: StereoCamera,
        schedule: &Schedule,
        start_pose: Isometry3<f64>,
    ) -> Result<PredictedVo, crate::perception::vo::VoError> {
        PredictedVo::on(
            camera,
            exp.vo,
            exp.seed,
            schedule.frame_period_s(),
            start_pose,
        )
    }

    /// [`PredictedVo::new`] for frames `frame_period_s` apart (a live camera's nominal
    /// period: its frames say their own with [`PredictedVo::frame_after`]).
    pub fn on(
        camera: StereoCamera,
        settings: super::VoSettings,
        seed: u64,
        frame_period_s: f64,
        start_pose: Isometry3<f64>,
    ) -> Result<PredictedVo, crate::perception::vo::VoError> {
        let config = VoConfig {
            min_inliers: settings.min_inliers,
            ..VoConfig::default()
        };
        Ok(PredictedVo {
            vo: StereoVo::new(camera, config, start_pose)?,
            integrator: ImuIntegrator::new(start_pose, Vector3::zeros()),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x766f_7630),
            frame_period_s,
            last_imu: None,
            velocity: Vector3::zeros(),
            last_pose: start_pose,
        })
    }

    /// An IMU sample, one IMU period after the previous one.
    pub fn imu(&mut self, sample: ImuSample) {
        self.imu_after(sample, super::schedule::IMU_PERIOD_NS as f64 * 1e-9);
    }

    /// An IMU sample `dt_s` after the previous one (a live IMU's stamps).
    pub fn imu_after(&mut self, sample: ImuSample, dt_s: f64) {
        if let Some(previous) = &self.last_imu {
            self.integrator.integrate(previous, &sample, dt_s);
        }
        self.last_imu = Some(sample);
    }

    /// Camera frame `index`'s tracks: the VO's estimate, and its verdict per match.
    pub fn frame(&mut self, index: u64, tracked: Vec<TrackedFeature>) -> PerceivedFrame {
        let period_s = (index > 0).then_some(self.frame_period_s);
        self.frame_after(period_s, tracked)
    }

    /// A frame `period_s` after the previous one (`None` for the first): its tracks, the
    /// VO's estimate and its verdict per match.
    pub fn frame_after(
        &mut self,
        period_s: Option<f64>,
        tracked: Vec<TrackedFeature>,
    ) -> PerceivedFrame {
        let observations: Vec<StereoObservation> = tracked
            .iter()
            .map(|f| StereoObservation {
                id: f.id,
                left_px: f.left_px,
                right_px: f.right_px,
            })
            .collect();
        let prediction = period_s.map(|_| Prediction {
            cam0_prev_from_cam0: self.last_pose.inverse() * self.integrator.world_from_imu(),
            rotation_only: false,
        });
        let estimate = self
            .vo
            .process(&observations, prediction.as_ref(), &mut self.rng);
        if let Some(period_s) = period_s
            && estimate.state == TrackingState::Tracking
        {
            self.velocity = (estimate.world_from_cam0.translation.vector
                - self.last_pose.translation.vector)
                / period_s;
        }
        self.last_pose = estimate.world_from_cam0;
        self.integrator.reset(self.last_pose, self.velocity);
        PerceivedFrame {
            tracked,
            estimate,
            vo_matches: self.vo.last_matches().to_vec(),
            image_stamp_ns: None,
        }
    }
}

impl SimulatedPerceiver {
    /// Perception of `exp`'s scene from a rig whose camera starts at `start_pose`;
    /// `images` records the stereo images (the image front end renders them either way).
    pub fn new(
        exp: &RailExperiment,
        schedule: &Schedule,
        start_pose: Isometry3<f64>,
        images: bool,
    ) -> Result<SimulatedPerceiver, ExperimentError> {
        let rail = &exp.rig;
        let camera = rail.stereo.camera;
        let exposure_s = rail.stereo.exposure_s;
        let imu = rail.imu;
        let scene = exp.scene.generate(exp.seed);
        let render_seed = exp.seed ^ 0x696d_6167;
        let features = match exp.front_end {
            FrontEndKind::Model => Features::Model(
                Tracker::new(camera, exp.tracker),
                images.then(|| {
                    Box::new(StereoRenderer::new(
                        &camera,
                        &scene,
                        render_seed,
                        exposure_s,
                    ))
                }),
            ),
            FrontEndKind::Image => Features::Image(Box::new(PixelTracker::new(
                camera,
                &scene,
                render_seed,
                exposure_s,
                exp.image_front_end,
                exp.tracker.initial_depth_m,
            )?)),
        };
        // Independent streams: changing one model's draws does not shift another's.
        Ok(SimulatedPerceiver {
            scene,
            camera,
            features,
            record_images: images,
            exposure_s,
            vo: PredictedVo::new(exp, camera, schedule, start_pose)?,
            imu: ImuModel::new(ImuNoise {
                gyroscope_noise_density: imu.gyroscope_noise_density,
                gyroscope_random_walk: imu.gyroscope_random_walk,
                accelerometer_noise_density: imu.accelerometer_noise_density,
                accelerometer_random_walk: imu.accelerometer_random_walk,
                rate_hz: imu.rate_hz,
            }),
            rng_tracker: ChaCha8Rng::seed_from_u64(exp.seed ^ 0x7472_6163),
            rng_imu: ChaCha8Rng::seed_from_u64(exp.seed ^ 0x696d_7530),
            imu_poses: [start_pose; 3],
        })
    }

    /// This frame's tracks, and its images when they are recorded.
    fn track(
        &mut self,
        t_ns: u64,
        index: u64,
        world_from_cam0: &Isometry3<f64>,
        sink: &mut dyn RunSink,
    ) -> Result<Vec<TrackedFeature>, ExperimentError> {
        // imu_period ran for this stamp: imu_poses[1] is the pose one IMU period earlier.
        let period_s = super::schedule::IMU_PERIOD_NS as f64 * 1e-9;
        let (start, end) = exposure_about(
            world_from_cam0,
            &self.imu_poses[1],
            period_s,
            self.exposure_s,
        );
        let (tracked, images) = match &mut self.features {
            Features::Model(tracker, renderer) => {
                let tracked =
                    tracker.track(world_from_cam0, &self.scene.features, &mut self.rng_tracker);
                let images = renderer.as_mut().map(|r| {
                    r.render(&start, &end, index);
                    r.images()
                });
                (tracked, images)
            }
            Features::Image(pixels) => {
                let tracked = pixels.frame(world_from_cam0, &start, &end, index)?;
                (tracked, self.record_images.then(|| pixels.images()))
            }
        };
        let left = &self.camera.left;
        for (k, data) in images.into_iter().flatten().enumerate() {
            sink.image(
                t_ns,
                &CameraImage {
                    camera: k as u8,
                    header_stamp_ns: t_ns,
                    width: left.width,
                    height: left.height,
                    encoding: "mono8",
                    step: left.width,
                    data,
                },
            )?;
        }
        Ok(tracked)
    }
}

impl Perceiver for SimulatedPerceiver {
    fn front_end(&self) -> &'static str {
        match self.features {
            Features::Model(..) => FrontEndKind::Model.as_str(),
            Features::Image(_) => FrontEndKind::Image.as_str(),
        }
    }

    fn frame(
        &mut self,
        t_ns: u64,
        index: u64,
        world_from_cam0: &Isometry3<f64>,
        sink: &mut dyn RunSink,
    ) -> Result<PerceivedFrame, ExperimentError> {
        let tracked = self.track(t_ns, index, world_from_cam0, sink)?;
        Ok(self.vo.frame(index, tracked))
    }

    fn imu_period(
        &mut self,
        t_ns: u64,
        world_from_cam0: &Isometry3<f64>,
        sink: &mut dyn RunSink,
    ) -> Result<(), RecordError> {
        // imu_poses[1] is the pose one IMU period ago: emit the sample stamped then.
        self.imu_poses = [self.imu_poses[1], self.imu_poses[2], *world_from_cam0];
        let period_ns = super::schedule::IMU_PERIOD_NS;
        let stamp_ns = t_ns.saturating_sub(period_ns);
        if stamp_ns == 0 {
            return Ok(());
        }
        let dt = period_ns as f64 * 1e-9;
        let truth = ImuTruth::from_poses(&self.imu_poses, dt);
        let sample = self.imu.measure(&truth, dt, &mut self.rng_imu);
        self.vo.imu(sample);
        sink.imu(
            stamp_ns,
            stamp_ns,
            &sample.angular_velocity_rad_s,
            &sample.linear_acceleration_m_s2,
        )
    }
}

/// The `/events` entry for a change of the VO's tracking state.
pub(crate) fn tracking_event(estimate: &VoEstimate, tracked: usize) -> (EventKind, String) {
    let (kind, what) = match estimate.state {
        TrackingState::Lost => (EventKind::TrackingLost, "tracking lost"),
        TrackingState::Tracking => (EventKind::TrackingRegained, "tracking"),
        TrackingState::Initialising => (EventKind::TrackingRegained, "initialising"),
    };
    (
        kind,
        format!("vo: {what} ({} inliers of {tracked})", estimate.inliers),
    )
}
