//! The rail experiment's recording: every topic of docs/architecture.md §5 at its native rate.
//!
//! The [`RunSink`] the loop writes to. Per camera frame (20 Hz): both images (as the
//! perception renders or receives them, unless images are off), the calibration, the
//! tracked features with the controller's per-feature terms, with images their overlays
//! on `/cam0/features` and `/cam1/features` (`experiment::overlay`), the VO pose and status
//! (in simulation with its position error against the truth), and once a second the
//! camera's path by the VO and (simulation) in truth (`experiment::paths`). Per
//! control tick (20 Hz): the three servo statuses and the rail command. Per IMU sample
//! (200 Hz): `/imu0`. At the state rate (100 Hz by default): `/gaze/state`, `/tf` (world →
//! base → joints → cam0, cam0 → cam1, cam0 → imu0) and the base pose: `/ground_truth/base`
//! in simulation (where the rig's pose is the truth), `/rig/measured_base` on hardware
//! (backend `dynamixel`), where it is only what the loop believed (the belt servo's last
//! reading, extrapolated and blended between reads): the ground truth of a hardware run is
//! the belt servo's position on `/servo/belt`, which `gaze analyze` reads
//! (docs/architecture.md §4).
//! Metadata and attachments as for the studies (`record::header`), backend `sim`,
//! `dynamixel` on hardware.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::{Isometry3, Vector3};

use super::RailExperiment;
use super::run::world_from_base;
use super::sink::{BeltCommand, CameraImage, FrameRecord, RunSink};
use crate::controller::JointRole;
use crate::perception::camera::Pinhole;
use crate::record::header::{Backend, Provenance, write_run_header};
use crate::record::messages::{
    CameraCalibration, EventKind, FeatureRecord, Features, FrameTransforms, GazeState, Imu,
    PanTiltValue, PoseInFrame, RailCommand, RawImage, ServoStatus, VoStatus, frame_transform,
    pose_in_frame, set_frame_transform, set_pose_in_frame, timestamp,
};
use crate::record::topics::RigChannels;
use crate::record::{RecordError, Recorder, RecorderBuilder, RecorderOptions, RecorderReport};

pub(crate) struct RailRecorder {
    recorder: Recorder,
    /// Whether the images are recorded.
    images: bool,
    channels: RigChannels,
    baseline_m: f64,
    base_height_m: f64,
    chain: crate::geometry::TwoAxisChain,
    roles: [usize; 2],
    gaze_on: bool,
    /// The rig's camera pose is the ground truth (simulation), so `/vo/status` carries the
    /// VO's position error; on hardware it is only measured, and the error is left to
    /// `gaze analyze` (the belt servo's ground truth).
    truth: bool,
    /// The VO's and the true camera path (`experiment::paths`).
    paths: [crate::experiment::paths::PathHistory; 2],
    /// Messages written again and again with new values in the same fields: each is
    /// updated in place, so that its frame names and constant arrays are allocated once
    /// per run, not once per message (`/tf` alone had twelve strings at 100 Hz).
    reused: Reused,
}

/// [`RailRecorder::reused`].
struct Reused {
    calibration: CameraCalibration,
    imu: Imu,
    tf: FrameTransforms,
    base_pose: PoseInFrame,
    vo_pose: PoseInFrame,
}

/// The `gaze` metadata key saying how a run's frames were clocked, present only for a live
/// run on gaze's own perception, whose frames came as the images arrived (its replay
/// steps them so); absent, they followed the schedule.
pub const FRAMES_KEY: &str = "frames";
pub const FRAMES_ON_ARRIVAL: &str = "on arrival";

/// The belt servo's direction (+1 or −1) for the ground truth.
fn belt_direction(profile: &crate::profile::RigProfile) -> i8 {
    profile
        .servo_bus
        .as_ref()
        .and_then(|b| b.by_role(crate::profile::ServoRole::Belt))
        .map_or(1, |s| s.direction)
}

impl RailRecorder {
    /// The recording of one run of `exp` (`experiment::session` creates it); with `live`,
    /// the images are the live cameras' (written as they arrive), none is rendered, and the
    /// metadata says `perception = ros`.
    pub fn create(
        path: &Path,
        options: RecorderOptions,
        exp: &RailExperiment,
        images: bool,
        live: bool,
        info: &Provenance,
    ) -> Result<RailRecorder, RecordError> {
        let rig = exp.profile.rail.expect("a rail experiment has a rail rig");
        let mut b = RecorderBuilder::create(path, options)?;
        // On hardware the base pose is only what the loop measured (module doc).
        let base_topic = if info.backend != Backend::Sim {
            crate::record::topics::MEASURED_BASE
        } else {
            crate::record::topics::GROUND_TRUTH_BASE
        };
        let channels = RigChannels::add(&mut b, base_topic)?;
        let mut run = BTreeMap::from([
            ("seed".to_string(), exp.seed.to_string()),
            ("experiment_name".to_string(), exp.name.clone()),
            (
                "gaze".to_string(),
                if exp.controller.gaze_on { "on" } else { "off" }.to_string(),
            ),
            ("images".to_string(), images.to_string()),
            (
                "perception".to_string(),
                if live { "ros" } else { "simulated" }.to_string(),
            ),
            (
                "pulley_diameter_m".to_string(),
                rig.belt.pulley_diameter_m.to_string(),
            ),
            (
                "ticks_per_rev".to_string(),
                rig.belt.ticks_per_rev.to_string(),
            ),
            // The sign from the belt servo's ticks to the base's +x: the profile's servo
            // direction on hardware; the simulated belt counts along +x.
            (
                "belt_direction".to_string(),
                belt_direction(&exp.profile).to_string(),
            ),
        ]);
        if live && exp.profile.live.perception == crate::profile::LivePerception::Images {
            run.insert(FRAMES_KEY.to_string(), FRAMES_ON_ARRIVAL.to_string());
        }
        write_run_header(&mut b, info, run, ("experiment", exp), &exp.sources)?;
        let recorder = b.start()?;
        let camera = rig.stereo.camera.left;
        let frames = exp.pan_tilt.joints.map(|j| j.role.name());
        let origin = Isometry3::identity();
        let tf_links = [
            ("world", "base"),
            ("base", frames[0]),
            (frames[0], frames[1]),
            (frames[1], "cam0"),
            ("cam0", "cam1"),
            ("cam0", "imu0"),
        ];
        let reused = Reused {
            calibration: calibration(&camera, 0),
            imu: Imu::sample(0, &Vector3::zeros(), &Vector3::zeros()),
            tf: FrameTransforms {
                transforms: tf_links
                    .iter()
                    .map(|(parent, child)| frame_transform(0, parent, child, &origin))
                    .collect(),
            },
            base_pose: pose_in_frame(0, "world", &origin),
            vo_pose: pose_in_frame(0, "world", &origin),
        };
        Ok(RailRecorder {
            reused,
            recorder,
            truth: info.backend == Backend::Sim,
            paths: [
                crate::experiment::paths::PathHistory::new(),
                crate::experiment::paths::PathHistory::new(),
            ],
            images,
            channels,
            baseline_m: rig.stereo.camera.baseline_m,
            base_height_m: rig.base_height_m,
            chain: exp.pan_tilt.chain.clone(),
            roles: [
                exp.pan_tilt.joint(JointRole::Pan),
                exp.pan_tilt.joint(JointRole::Tilt),
            ],
            gaze_on: exp.controller.gaze_on,
        })
    }

    pub fn images_dropped(&self) -> u64 {
        self.recorder.images_dropped()
    }

    /// Whether the recording has a channel named `topic`.
    pub fn has_channel(&self, topic: &str) -> bool {
        self.recorder.has_channel(topic)
    }

    /// A message of another recording, copied as it is (`gaze reprocess`): see
    /// [`Recorder::copy`].
    pub fn copy(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: Vec<u8>,
    ) -> Result<bool, RecordError> {
        self.recorder
            .copy(topic, log_time_ns, publish_time_ns, data)
    }

    /// Channels of the recording (what a live client can subscribe to).
    pub fn channel_count(&self) -> usize {
        self.recorder.channel_count()
    }

    pub fn finish(self) -> Result<RecorderReport, RecordError> {
        self.recorder.finish()
    }

    fn per_joint(&self, v: &[f64; 2]) -> PanTiltValue {
        PanTiltValue {
            pan: v[self.roles[0]],
            tilt: v[self.roles[1]],
        }
    }
}

/// `/cam0/camera_info` of `c` at `stamp`.
fn calibration(c: &Pinhole, stamp: u64) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(timestamp(stamp)),
        frame_id: "cam0".into(),
        width: c.width,
        height: c.height,
        distortion_model: "plumb_bob".into(),
        d: vec![c.k1, c.k2, 0.0, 0.0, 0.0],
        k: c.k_matrix().transpose().as_slice().to_vec(),
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            c.fx, 0.0, c.cx, 0.0, 0.0, c.fy, c.cy, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

impl RunSink for RailRecorder {
    fn frame(&mut self, f: &FrameRecord<'_>) -> Result<(), RecordError> {
        let t = f.stamp_ns;
        // The calibration is the camera's; only its stamp changes: its images' stamp, as the
        // overlays', so a viewer draws both on the images they belong to.
        self.reused.calibration.timestamp = Some(timestamp(f.image_stamp_ns));
        let channel = self.channels.camera_info;
        self.recorder.log(&channel, t, &self.reused.calibration)?;
        let records = f
            .tracked
            .iter()
            .enumerate()
            .map(|(i, tr)| {
                let term = f.terms.get(i);
                let p = tr.position_in_cam0_m;
                FeatureRecord {
                    id: tr.id,
                    position_in_camera_m: p.into(),
                    distance_m: p.norm(),
                    error_rad: term.map_or([0.0; 2], |t| t.error_rad),
                    age_s: term.map_or(0.0, |t| t.age_s),
                    alpha: term.map_or(0.0, |t| t.alpha),
                    beta: term.map_or([0.0; 2], |t| t.beta),
                    gamma: term.map_or(0.0, |t| t.gamma),
                    delta: term.map_or(0.0, |t| t.delta),
                    visible: term.is_none_or(|t| t.visible),
                    active: term.is_some_and(|t| t.active),
                    torque_n_m: term.map_or([0.0; 2], |t| t.torque_n_m),
                    track_error_px: tr.track_error_px,
                }
            })
            .collect();
        let features = Features {
            stamp_ns: t,
            frame_id: "cam0".into(),
            total: f.tracked.len(),
            features: records,
        };
        let channel = self.channels.features;
        self.recorder.log(&channel, t, &features)?;
        // Overlays only go with the images they are drawn on.
        if self.images {
            for (camera, channel) in self.channels.overlays.iter().enumerate() {
                let overlay = crate::experiment::overlay::feature_annotations(
                    f.image_stamp_ns,
                    camera as u8,
                    f.tracked,
                    f.vo_matches,
                );
                self.recorder.log(channel, t, &overlay)?;
            }
        }
        set_pose_in_frame(&mut self.reused.vo_pose, t, &f.vo_world_from_cam0);
        let channel = self.channels.vo_pose;
        self.recorder.log(&channel, t, &self.reused.vo_pose)?;
        let status = VoStatus {
            stamp_ns: t,
            state: match f.vo_state {
                crate::perception::vo::TrackingState::Initialising => "initialising",
                crate::perception::vo::TrackingState::Tracking => "tracking",
                crate::perception::vo::TrackingState::Lost => "lost",
            }
            .to_string(),
            tracked: f.tracked.len(),
            inliers: f.vo_inliers,
            reprojection_rms_px: f.vo_rms_px,
            position_error_m: self.truth.then(|| {
                (f.vo_world_from_cam0.translation.vector - f.world_from_cam0.translation.vector)
                    .norm()
            }),
        };
        let channel = self.channels.vo_status;
        self.recorder.log(&channel, t, &status)?;
        let poses = [f.vo_world_from_cam0, f.world_from_cam0];
        let kinds = if self.truth { 2 } else { 1 };
        for (k, pose) in poses.iter().enumerate().take(kinds) {
            if let Some(path) = self.paths[k].frame(t, f.index, pose) {
                let channel = self.channels.paths[k];
                self.recorder.log(&channel, t, &path)?;
            }
        }
        Ok(())
    }

    fn image(&mut self, stamp_ns: u64, image: &CameraImage<'_>) -> Result<(), RecordError> {
        if !self.images {
            return Ok(());
        }
        let channel = self.channels.images[usize::from(image.camera.min(1))];
        let message = RawImage {
            // The camera's stamp; the log time is the run's clock (a live image's arrival).
            timestamp: Some(timestamp(image.header_stamp_ns)),
            frame_id: format!("cam{}", image.camera),
            width: image.width,
            height: image.height,
            encoding: image.encoding.to_string(),
            step: image.step,
            data: image.data.to_vec().into(),
        };
        self.recorder.log(&channel, stamp_ns, &message).map(|_| ())
    }

    fn imu(
        &mut self,
        stamp_ns: u64,
        header_stamp_ns: u64,
        w: &Vector3<f64>,
        a: &Vector3<f64>,
    ) -> Result<(), RecordError> {
        // Logged on the run's clock (a live sample's arrival); the header keeps the sensor's
        // stamp.
        self.reused.imu.set_sample(header_stamp_ns, w, a);
        let channel = self.channels.imu;
        self.recorder
            .log(&channel, stamp_ns, &self.reused.imu)
            .map(|_| ())
    }

    fn control(
        &mut self,
        stamp_ns: u64,
        status: &[ServoStatus; 3],
        rail: &BeltCommand,
    ) -> Result<(), RecordError> {
        for (channel, s) in self.channels.servos.iter().zip(status) {
            let mut s = s.clone();
            s.stamp_ns = stamp_ns;
            self.recorder.log(channel, stamp_ns, &s)?;
        }
        let command = RailCommand {
            stamp_ns,
            velocity_m_s: rail.velocity_m_s,
            position_m: rail.position_m,
            phase: rail.phase.to_string(),
        };
        let channel = self.channels.rail;
        self.recorder.log(&channel, stamp_ns, &command).map(|_| ())
    }

    fn state(
        &mut self,
        stamp_ns: u64,
        g: &crate::controller::GazeState,
        q: &[f64; 2],
        base_m: &Vector3<f64>,
    ) -> Result<(), RecordError> {
        let state = GazeState {
            stamp_ns,
            gaze_on: self.gaze_on,
            angle_rad: self.per_joint(&g.joints.q),
            rate_rad_s: self.per_joint(&g.joints.qd),
            acceleration_rad_s2: self.per_joint(&g.acceleration_rad_s2),
            setpoint_rad: self.per_joint(&g.setpoints_rad),
            applied_torque_n_m: g.applied_torque_n_m.into(),
            sampled_torque_n_m: g.last_sample.torque_n_m.into(),
            score: g.last_sample.score,
            visible: g.last_sample.visible,
        };
        let channel = self.channels.state;
        self.recorder.log(&channel, stamp_ns, &state)?;
        let world_from_base = world_from_base(base_m.x, self.base_height_m);
        // In the order of the links made in `create`.
        let poses = [
            world_from_base,
            self.chain.joints[0].twist().exp(q[0]),
            self.chain.joints[1].twist().exp(q[1]),
            self.chain.base_from_camera_zero,
            Isometry3::translation(self.baseline_m, 0.0, 0.0),
            Isometry3::identity(),
        ];
        for (transform, pose) in self.reused.tf.transforms.iter_mut().zip(&poses) {
            set_frame_transform(transform, stamp_ns, pose);
        }
        let channel = self.channels.tf;
        self.recorder.log(&channel, stamp_ns, &self.reused.tf)?;
        set_pose_in_frame(&mut self.reused.base_pose, stamp_ns, &world_from_base);
        let channel = self.channels.base_pose;
        self.recorder
            .log(&channel, stamp_ns, &self.reused.base_pose)
            .map(|_| ())
    }

    fn event(
        &mut self,
        stamp_ns: u64,
        kind: EventKind,
        message: String,
    ) -> Result<(), RecordError> {
        self.recorder.event(stamp_ns, kind, message, None)
    }
}
