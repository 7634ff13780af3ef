//! A rig-like recording made of synthetic data, for the recorder's benchmarks and for the
//! tests that check every topic of docs/architecture.md §5 against an independent reader.
//!
//! Per 50 ms frame (20 Hz): two 752 × 480 mono8 images (optional) and the calibration,
//! three servo statuses, the rail command, the gaze features (25), a VO pose and status,
//! the transforms and the true base pose; per 5 ms: the IMU (200 Hz); per 10 ms the gaze
//! state (100 Hz). Images cycle through a few pre-rendered frames — textured patches on a
//! smooth background with sensor noise, so that they compress about as well as camera
//! images — so that a benchmark measures the recorder and not the renderer.
//!
//! Values are plausible, not physical: nothing here is a simulation.

use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion, Vector3 as V3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::messages::{
    CameraCalibration, EventKind, FeatureRecord, Features, FrameTransforms, GazeState, Imu,
    PanTiltValue, RailCommand, RawImage, ServoStatus, VoStatus, frame_transform, pose_in_frame,
    timestamp,
};
use super::topics::RigChannels;
use super::{RecordError, Recorder, RecorderBuilder, RecorderOptions, RecorderReport};

pub const WIDTH: u32 = 752;
pub const HEIGHT: u32 = 480;
pub const FRAME_RATE_HZ: u64 = 20;

/// Pre-rendered mono8 frames (`count` of them).
pub fn frames(count: usize, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (w, h) = (WIDTH as usize, HEIGHT as usize);
    let patches: Vec<(f64, f64, f64, u8)> = (0..40)
        .map(|_| {
            (
                rng.random_range(0.0..w as f64),
                rng.random_range(0.0..h as f64),
                rng.random_range(10.0..60.0),
                rng.random_range(0..=255u8),
            )
        })
        .collect();
    (0..count)
        .map(|k| {
            let shift = k as f64 * 7.0;
            let mut img = vec![0u8; w * h];
            for y in 0..h {
                for x in 0..w {
                    let mut v = 60.0 + 80.0 * (x as f64 + shift) / w as f64 + 0.1 * y as f64;
                    for &(cx, cy, r, level) in &patches {
                        let (dx, dy) = ((x as f64 + shift) % w as f64 - cx, y as f64 - cy);
                        if dx.abs() < r && dy.abs() < r {
                            // A checker texture inside each patch: corners for the tracker.
                            let checker = ((dx + r) as i64 / 6 + (dy + r) as i64 / 6) % 2 == 0;
                            v = if checker { f64::from(level) } else { 255.0 - v };
                        }
                    }
                    let noise: f64 = rng.random_range(-3.0..3.0);
                    img[y * w + x] = (v + noise).clamp(0.0, 255.0) as u8;
                }
            }
            img
        })
        .collect()
}

/// Writes `duration_s` of rig-like data to `path` (with or without images).
pub fn write(
    path: &Path,
    duration_s: f64,
    images: bool,
    options: RecorderOptions,
) -> Result<RecorderReport, RecordError> {
    let frames = if images { frames(8, 7) } else { Vec::new() };
    write_with_frames(path, duration_s, &frames, options)
}

/// As [`write()`], with the images cycling through `frames` (none: no image topics' messages).
pub fn write_with_frames(
    path: &Path,
    duration_s: f64,
    frames: &[Vec<u8>],
    options: RecorderOptions,
) -> Result<RecorderReport, RecordError> {
    let mut b = RecorderBuilder::create(path, options)?;
    let ch = RigChannels::add(&mut b, super::topics::GROUND_TRUTH_BASE)?;
    let mut r = b.start()?;
    r.event(0, EventKind::RunStarted, "synthetic rig-like data", None)?;
    let step_ns = 5_000_000u64; // 200 Hz, the fastest topic
    let steps = (duration_s * 200.0).round() as u64;
    for i in 0..steps {
        let t = i * step_ns;
        let t_s = t as f64 * 1e-9;
        let x = 0.5 * t_s.sin();
        r.log(
            &ch.imu,
            t,
            &Imu::sample(
                t,
                &V3::new(0.01, 0.2 * t_s.cos(), 0.0),
                &V3::new(-0.5 * t_s.sin(), 0.0, 9.81),
            ),
        )?;
        if i % 2 == 0 {
            r.log(
                &ch.state,
                t,
                &GazeState {
                    stamp_ns: t,
                    gaze_on: true,
                    angle_rad: PanTiltValue {
                        pan: 0.3 * t_s.sin(),
                        tilt: 0.1,
                    },
                    score: 20.0,
                    visible: 25,
                    ..Default::default()
                },
            )?;
        }
        if i % 10 != 0 {
            continue;
        }
        let frame = (i / 10) as usize;
        log_camera(&mut r, &ch, t, frame, frames)?;
        log_servos(&mut r, &ch, t)?;
        let feature_records = (0..25)
            .map(|id| FeatureRecord {
                id: id + frame as u64 / 10,
                position_in_camera_m: [0.1 * id as f64, -0.2, 3.0],
                distance_m: 3.0,
                age_s: 0.5,
                alpha: 1.0,
                beta: [1.0, 1.0],
                gamma: 1.0,
                delta: 1.0,
                visible: true,
                active: true,
                ..Default::default()
            })
            .collect();
        r.log(
            &ch.features,
            t,
            &Features {
                stamp_ns: t,
                frame_id: "cam0".into(),
                total: 25,
                features: feature_records,
            },
        )?;
        let pose = pose_in_frame(t, "world", &Isometry3::translation(x, 0.0, 0.0));
        r.log(&ch.vo_pose, t, &pose)?;
        r.log(&ch.base_pose, t, &pose)?;
        r.log(
            &ch.vo_status,
            t,
            &VoStatus {
                stamp_ns: t,
                state: "tracking".into(),
                tracked: 25,
                inliers: 22,
                reprojection_rms_px: Some(0.4),
                position_error_m: Some(0.0),
            },
        )?;
        r.log(
            &ch.rail,
            t,
            &RailCommand {
                stamp_ns: t,
                velocity_m_s: 0.5 * t_s.cos(),
                position_m: x,
                phase: "cruise".into(),
            },
        )?;
        let rotation = UnitQuaternion::from_axis_angle(&V3::z_axis(), 0.3 * t_s.sin());
        let transforms = [
            ("world", "base", Isometry3::translation(x, 0.0, 0.0)),
            (
                "base",
                "pan",
                Isometry3::from_parts(Default::default(), rotation),
            ),
            ("pan", "tilt", Isometry3::identity()),
            ("tilt", "cam0", Isometry3::translation(0.0, 0.0, 0.05)),
        ];
        r.log(
            &ch.tf,
            t,
            &FrameTransforms {
                transforms: transforms
                    .iter()
                    .map(|(p, c, pose)| frame_transform(t, p, c, pose))
                    .collect(),
            },
        )?;
    }
    r.event(steps * step_ns, EventKind::RunFinished, "done", None)?;
    r.finish()
}

/// The stereo images (cycling through `frames`) and the calibration of camera frame
/// `frame` at `t` ns.
fn log_camera(
    r: &mut Recorder,
    ch: &RigChannels,
    t: u64,
    frame: usize,
    frames: &[Vec<u8>],
) -> Result<(), RecordError> {
    for (k, channel) in ch.images.iter().enumerate() {
        if let Some(data) = frames.get((frame + k) % frames.len().max(1)) {
            let image = RawImage {
                timestamp: Some(timestamp(t)),
                frame_id: format!("cam{k}"),
                width: WIDTH,
                height: HEIGHT,
                encoding: "mono8".into(),
                step: WIDTH,
                data: data.clone().into(),
            };
            r.log(channel, t, &image)?;
        }
    }
    r.log(
        &ch.camera_info,
        t,
        &CameraCalibration {
            timestamp: Some(timestamp(t)),
            frame_id: "cam0".into(),
            width: WIDTH,
            height: HEIGHT,
            distortion_model: "plumb_bob".into(),
            d: vec![0.0; 5],
            k: vec![458.0, 0.0, 367.0, 0.0, 457.0, 248.0, 0.0, 0.0, 1.0],
            r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: vec![
                458.0, 0.0, 367.0, 0.0, 0.0, 457.0, 248.0, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
        },
    )?;
    Ok(())
}

/// The three servo statuses at `t` ns.
fn log_servos(r: &mut Recorder, ch: &RigChannels, t: u64) -> Result<(), RecordError> {
    let t_s = t as f64 * 1e-9;
    for (k, (channel, name)) in ch.servos.iter().zip(["pan", "tilt", "belt"]).enumerate() {
        r.log(
            channel,
            t,
            &ServoStatus {
                stamp_ns: t,
                name: name.into(),
                motor_id: k as u8 + 1,
                temperature_c: 31.0,
                goal_position_rad: (k < 2).then_some(0.3 * t_s.sin()),
                goal_velocity_rad_s: (k == 2).then_some(1.0),
                present_position_rad: 0.3 * t_s.sin(),
                present_position_ticks: (t_s * 650.0) as i64,
                error: 0.001,
                velocity_rad_s: 0.3 * t_s.cos(),
                load: 0.05,
                moving: true,
                hardware_error_status: 0,
                input_voltage_v: 12.1,
            },
        )?;
    }
    Ok(())
}
