//! Rig profiles (`profiles/*.toml`) read into [`crate::profile::RigProfile`]: the pan-tilt geometry (joints in physical order with
//! their axes at zero configuration, link lengths l1, l2, l3 along the link direction, the
//! camera mount), joint limits, the camera body (cuboid size and mass, parallel-axis
//! offsets) and field of view, and the servo speed the controller is tuned to.
//!
//! Geometry follows report eq. 3.26: joint 1 passes through `l1 · dir`, joint 2 through
//! `(l1 + l2) · dir`, and the camera sits at `(l1 + l2 + l3) · dir`, all in the base frame.
//! The camera mount gives the camera's optical (z) and image-right (x) axes in the base
//! frame at zero configuration; each joint's role must match the camera axis it turns about
//! (tilt: x, pan: y), which is checked here.
//!
//! A hardware rig adds its Dynamixel bus: `[bus]` (baud rate; `missed_replies`, the
//! replies in a row a servo may miss before a run stops, default 3; `reply_timeout_ms`, the
//! wait for each reply, default its wire time + 34 ms; `realtime`, SCHED_FIFO and mlockall
//! for a hardware run's loop, default false) and one `[[servo]]` per servo
//! with its id, model (a compiled-in control table, [`ControlTable::builtin`]), role (pan,
//! tilt or belt), direction (+1: positive joint angle is increasing ticks, −1: the
//! opposite) and zero offset (the Present Position tick at joint zero). Ids and roles are
//! unique. Without `[[servo]]` the profile describes a simulated rig only.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use serde::Deserialize;

use super::{Checker, ConfigError, parse_toml, read};
use crate::controller::{CameraBody, JointRole, JointSpec, PanTilt};
use crate::geometry::{Joint, TwoAxisChain};
use crate::perception::camera::{Pinhole, StereoCamera};
use crate::profile::{
    BeltSpec, ControlTable, DYNAMIXEL_BAUD_RATES, ImuSpec, LivePerception, LiveSettings, OnStale,
    RailRig, RigProfile, ServoBus, ServoRole, ServoSpec, StereoSpec, isometry,
};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProfile {
    name: String,
    #[serde(default)]
    description: String,
    joints: Vec<RawJoint>,
    links: RawLinks,
    camera: RawCamera,
    servos: RawServos,
    /// The rest describes a rail rig (the chapter-5 experiment); studies need none of it.
    stereo: Option<RawStereo>,
    imu: Option<RawImu>,
    belt: Option<RawBelt>,
    mount: Option<RawMount>,
    /// The Dynamixel bus of a hardware rig.
    bus: Option<RawBus>,
    #[serde(default)]
    servo: Vec<RawServo>,
    /// The ROS 1 bridge of a live rig (topic names, master, queues; defaults: ROVIO's).
    ros: Option<crate::profile::ros::RosConfig>,
    /// How the loop uses live perception (watchdog, extrinsics).
    live: Option<RawLive>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLive {
    /// "rovio" (default) or "images" (gaze's own front end and VO on the cameras).
    perception: Option<String>,
    /// A feature stream silent this long holds the gaze (or stops the run), s.
    watchdog_s: Option<f64>,
    /// "hold" (default) or "stop".
    on_stale: Option<String>,
    /// `cam0` in the IMU frame (ROVIO's odometry is the IMU's); default identity.
    imu_from_cam0_translation_m: Option<[f64; 3]>,
    imu_from_cam0_rotation_xyzw: Option<[f64; 4]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBus {
    baud_rate: u32,
    /// Consecutive missed replies of one servo that stop a hardware run.
    missed_replies: Option<u32>,
    /// How long to wait for each reply, ms (default: its wire time + 34 ms).
    reply_timeout_ms: Option<f64>,
    /// SCHED_FIFO and mlockall for a hardware run's loop (default false).
    realtime: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServo {
    id: u8,
    model: String,
    role: String,
    #[serde(default = "default_direction")]
    direction: i8,
    #[serde(default = "default_zero_offset")]
    zero_offset_ticks: i64,
}

/// `[camera] exposure_s` when a profile gives none: 5 ms, an indoor exposure of the
/// VI-sensor's global-shutter MT9V034.
const DEFAULT_EXPOSURE_S: f64 = 0.005;

fn default_direction() -> i8 {
    1
}

fn default_zero_offset() -> i64 {
    2048
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStereo {
    resolution_px: [u32; 2],
    rate_hz: f64,
    baseline_m: f64,
    /// Focal lengths; without them the camera's `fov_deg` decides.
    focal_px: Option<[f64; 2]>,
    principal_point_px: Option<[f64; 2]>,
    #[serde(default)]
    radial_distortion: [f64; 2],
    /// The real pair before rectification, in Kalibr's terms (`config::kalibr`).
    calibration: Option<super::kalibr::RawKalibrChain>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawImu {
    rate_hz: f64,
    gyroscope_noise_density: f64,
    gyroscope_random_walk: f64,
    accelerometer_noise_density: f64,
    accelerometer_random_walk: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBelt {
    pulley_diameter_m: f64,
    max_speed_rad_s: f64,
    max_acceleration_rad_s2: f64,
    ticks_per_rev: u32,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMount {
    /// Height of the pan-tilt base above the world origin (the rail's start), m.
    base_height_m: f64,
    /// Soft limits of the base along the rail, m.
    rail_limits_m: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawJoint {
    role: String,
    axis: [f64; 3],
    limits_rad: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLinks {
    lengths_m: [f64; 3],
    direction: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCamera {
    z_axis: [f64; 3],
    x_axis: [f64; 3],
    fov_deg: [f64; 2],
    /// Exposure time of a frame, s (rail rigs; motion blur in the rendered images).
    exposure_s: Option<f64>,
    body: RawBody,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    size_m: [f64; 3],
    mass_kg: f64,
    pivot_offset_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawServos {
    max_speed_rad_s: f64,
    /// First-order response of the position servos (rail rigs).
    time_constant_s: Option<f64>,
}

/// Reads and validates a rig profile.
pub fn load_profile(path: &Path) -> Result<RigProfile, ConfigError> {
    let text = read(path)?;
    parse_profile(path, &text)
}

/// Validates a rig profile given as text (`path` names it in errors).
pub fn parse_profile(path: &Path, text: &str) -> Result<RigProfile, ConfigError> {
    let raw: RawProfile = parse_toml(path, text)?;
    let c = Checker { file: path };
    if raw.joints.len() != 2 {
        return Err(c.invalid(
            "joints",
            format!("{} entries", raw.joints.len()),
            "a pan-tilt unit has exactly two joints",
        ));
    }
    let z = c.direction("camera.z_axis", raw.camera.z_axis)?;
    let x = c.direction("camera.x_axis", raw.camera.x_axis)?;
    if z.dot(&x).abs() > 1e-6 {
        return Err(c.invalid(
            "camera.x_axis",
            format!("{:?}", raw.camera.x_axis),
            "must be perpendicular to camera.z_axis",
        ));
    }
    let y = z.cross(&x);
    let base_from_camera_rotation = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
        x.into_inner(),
        y,
        z.into_inner(),
    ]));
    let lengths = c.finite_each("links.lengths_m", raw.links.lengths_m)?;
    for (i, l) in lengths.iter().enumerate() {
        c.non_negative(&format!("links.lengths_m[{i}]"), *l)?;
    }
    let dir = c.direction("links.direction", raw.links.direction)?;
    let mut joints = Vec::new();
    let mut specs = Vec::new();
    for (i, rj) in raw.joints.iter().enumerate() {
        let field = |f: &str| format!("joints[{i}].{f}");
        let role = match rj.role.as_str() {
            "pan" => JointRole::Pan,
            "tilt" => JointRole::Tilt,
            other => {
                return Err(c.invalid(
                    &field("role"),
                    format!("{other:?}"),
                    "must be \"pan\" or \"tilt\"",
                ));
            }
        };
        let axis = c.direction(&field("axis"), rj.axis)?;
        // The joint turns the camera about this axis; in the camera frame at zero it must be
        // the camera axis the role names.
        let in_camera = base_from_camera_rotation.inverse() * axis.into_inner();
        let along = in_camera[role.camera_axis()];
        if along.abs() < 1.0 - 1e-6 {
            return Err(c.invalid(
                &field("axis"),
                format!("{:?}", rj.axis),
                &format!(
                    "a {} joint must turn about the camera's {} axis at zero configuration; with this camera mount the axis is {:.3?} in the camera frame",
                    role.name(),
                    if role == JointRole::Tilt { "x" } else { "y" },
                    in_camera.as_slice()
                ),
            ));
        }
        let [lo, hi] = c.finite_each(&field("limits_rad"), rj.limits_rad)?;
        if !(lo < 0.0 && hi > 0.0) {
            return Err(c.invalid(
                &field("limits_rad"),
                format!("[{lo}, {hi}]"),
                "must be [lower, upper] around zero",
            ));
        }
        if !crate::rig::servo::inside_one_turn(lo, hi) {
            return Err(c.invalid(
                &field("limits_rad"),
                format!("[{lo}, {hi}]"),
                "must lie inside one encoder turn, [-π, π) rad (single-turn servos)",
            ));
        }
        let offset = if i == 0 {
            lengths[0]
        } else {
            lengths[0] + lengths[1]
        };
        joints.push(Joint {
            name: role.name().to_string(),
            axis,
            point: dir.into_inner() * offset,
        });
        specs.push(JointSpec {
            role,
            sign: along.signum(),
            limits_rad: [lo, hi],
        });
    }
    if specs[0].role == specs[1].role {
        return Err(c.invalid(
            "joints[1].role",
            format!("{:?}", raw.joints[1].role),
            "the two joints must be one pan and one tilt",
        ));
    }
    let camera_offset = dir.into_inner() * lengths.iter().sum::<f64>();
    let base_from_camera_zero = Isometry3::from_parts(
        Translation3::from(camera_offset),
        UnitQuaternion::from_rotation_matrix(&base_from_camera_rotation),
    );
    let fov = c.positive_each("camera.fov_deg", raw.camera.fov_deg)?;
    for (i, f) in fov.iter().enumerate() {
        if *f >= 180.0 {
            return Err(c.invalid(&format!("camera.fov_deg[{i}]"), f, "must be below 180°"));
        }
    }
    let body = camera_body(&c, &raw)?;
    let rail = rail_rig(&c, &raw, [fov[0].to_radians(), fov[1].to_radians()])?;
    let servo_bus = servo_bus(&c, &raw)?;
    let mut ros = raw.ros.clone().unwrap_or_default();
    ros.validate()
        .map_err(|e| c.invalid(&format!("ros.{}", e.field), "", &e.reason))?;
    let live = live_settings(&c, raw.live.as_ref())?;
    ros.rovio = live.perception.is_rovio();
    if live.perception == LivePerception::Images && !ros.images {
        return Err(c.invalid(
            "live.perception",
            "\"images\"",
            "tracks the cameras' images, so ros.images must be true",
        ));
    }
    Ok(RigProfile {
        path: path.to_path_buf(),
        text: text.to_string(),
        name: raw.name,
        description: raw.description,
        pan_tilt: PanTilt {
            chain: TwoAxisChain {
                joints: [joints[0].clone(), joints[1].clone()],
                base_from_camera_zero,
            },
            joints: [specs[0], specs[1]],
        },
        link_lengths_m: lengths,
        fov_rad: [fov[0].to_radians(), fov[1].to_radians()],
        body,
        servo_max_speed_rad_s: c.positive("servos.max_speed_rad_s", raw.servos.max_speed_rad_s)?,
        rail,
        servo_bus,
        ros,
        live,
    })
}
/// The camera body (`[camera.body]`): its size, mass and pivot offset, bounded.
fn camera_body(c: &Checker, raw: &RawProfile) -> Result<CameraBody, ConfigError> {
    Ok(CameraBody {
        // A camera on a pan-tilt unit: at most 1 m and 100 kg, its pivot at most 1 m
        // away; beyond, the inertia (and the tuning from it) overflows or means a typo.
        size_m: {
            let size = c.positive_each("camera.body.size_m", raw.camera.body.size_m)?;
            for (i, s) in size.iter().enumerate() {
                c.positive_at_most(&format!("camera.body.size_m[{i}]"), *s, 1.0, "m")?;
            }
            size
        },
        mass_kg: c.positive_at_most("camera.body.mass_kg", raw.camera.body.mass_kg, 100.0, "kg")?,
        pivot_offset_m: {
            let offset =
                c.finite_each("camera.body.pivot_offset_m", raw.camera.body.pivot_offset_m)?;
            for (i, x) in offset.iter().enumerate() {
                if x.abs() > 1.0 {
                    let field = format!("camera.body.pivot_offset_m[{i}]");
                    return Err(c.invalid(&field, x, "must be within ±1 m"));
                }
            }
            offset
        },
    })
}

/// The `[bus]` and `[[servo]]` sections: none, or servos with an optional bus.
fn servo_bus(c: &Checker, raw: &RawProfile) -> Result<Option<ServoBus>, ConfigError> {
    if raw.servo.is_empty() {
        if let Some(bus) = &raw.bus {
            return Err(c.invalid(
                "bus",
                format!("baud_rate = {}", bus.baud_rate),
                "a bus needs at least one [[servo]]",
            ));
        }
        return Ok(None);
    }
    let baud_rate = raw.bus.as_ref().map_or(57_600, |b| b.baud_rate);
    if !DYNAMIXEL_BAUD_RATES.contains(&baud_rate) {
        return Err(c.invalid(
            "bus.baud_rate",
            baud_rate,
            &format!("must be one of {DYNAMIXEL_BAUD_RATES:?}"),
        ));
    }
    let mut servos: Vec<ServoSpec> = Vec::new();
    for (i, s) in raw.servo.iter().enumerate() {
        let field = |f: &str| format!("servo[{i}].{f}");
        if s.id > 252 {
            return Err(c.invalid(
                &field("id"),
                s.id,
                "must be 0 … 252 (253 and up are reserved)",
            ));
        }
        if let Some(other) = servos.iter().position(|o| o.id == s.id) {
            return Err(c.invalid(
                &field("id"),
                s.id,
                &format!("servo[{other}] has the same id"),
            ));
        }
        let model = ControlTable::builtin(&s.model).ok_or_else(|| {
            c.invalid(
                &field("model"),
                format!("{:?}", s.model),
                &format!(
                    "unknown model; known: {}",
                    ControlTable::builtin_keys().join(", ")
                ),
            )
        })?;
        let role = match s.role.as_str() {
            "pan" => ServoRole::Pan,
            "tilt" => ServoRole::Tilt,
            "belt" => ServoRole::Belt,
            other => {
                return Err(c.invalid(
                    &field("role"),
                    format!("{other:?}"),
                    "must be \"pan\", \"tilt\" or \"belt\"",
                ));
            }
        };
        if let Some(other) = servos.iter().position(|o| o.role == role) {
            return Err(c.invalid(
                &field("role"),
                format!("{:?}", s.role),
                &format!("servo[{other}] has the same role"),
            ));
        }
        if s.direction != 1 && s.direction != -1 {
            return Err(c.invalid(&field("direction"), s.direction, "must be 1 or -1"));
        }
        if i32::try_from(s.zero_offset_ticks).is_err() {
            return Err(c.invalid(
                &field("zero_offset_ticks"),
                s.zero_offset_ticks,
                "must fit the 32-bit Present Position register",
            ));
        }
        servos.push(ServoSpec {
            id: s.id,
            model,
            role,
            direction: s.direction,
            zero_offset_ticks: s.zero_offset_ticks,
        });
    }
    let missed_replies = raw.bus.as_ref().and_then(|b| b.missed_replies).unwrap_or(3);
    if missed_replies == 0 {
        return Err(c.invalid("bus.missed_replies", missed_replies, "must be at least 1"));
    }
    let reply_timeout_ms = match raw.bus.as_ref().and_then(|b| b.reply_timeout_ms) {
        Some(ms) if !(ms.is_finite() && ms > 0.0 && ms <= 1000.0) => {
            return Err(c.invalid(
                "bus.reply_timeout_ms",
                ms,
                "must be more than 0 and at most 1000",
            ));
        }
        other => other,
    };
    Ok(Some(ServoBus {
        baud_rate,
        missed_replies,
        reply_timeout_ms,
        realtime: raw.bus.as_ref().and_then(|b| b.realtime).unwrap_or(false),
        servos,
    }))
}

/// The rail-rig sections: all four or none.
fn rail_rig(
    c: &Checker,
    raw: &RawProfile,
    fov_rad: [f64; 2],
) -> Result<Option<RailRig>, ConfigError> {
    let (stereo, imu, belt, mount) = match (&raw.stereo, &raw.imu, &raw.belt, &raw.mount) {
        (None, None, None, None) => return Ok(None),
        (Some(s), Some(i), Some(b), Some(m)) => (s, i, b, m),
        _ => {
            return Err(ConfigError::Missing {
                file: c.file.to_path_buf(),
                field: "stereo, imu, belt, mount".to_string(),
                reason: "a rail rig needs all four sections (a study profile none)".to_string(),
            });
        }
    };
    let [w, h] = stereo.resolution_px;
    if w < 16 || h < 16 {
        return Err(c.invalid(
            "stereo.resolution_px",
            format!("{:?}", stereo.resolution_px),
            "must be at least 16 × 16",
        ));
    }
    let mut pinhole = Pinhole::from_fov(w, h, fov_rad);
    if let Some([fx, fy]) = stereo.focal_px {
        pinhole.fx = c.positive("stereo.focal_px[0]", fx)?;
        pinhole.fy = c.positive("stereo.focal_px[1]", fy)?;
    }
    if let Some([cx, cy]) = stereo.principal_point_px {
        pinhole.cx = c.finite("stereo.principal_point_px[0]", cx)?;
        pinhole.cy = c.finite("stereo.principal_point_px[1]", cy)?;
    }
    let [k1, k2] = c.finite_each("stereo.radial_distortion", stereo.radial_distortion)?;
    pinhole.k1 = k1;
    pinhole.k2 = k2;
    let camera = StereoCamera::new(
        pinhole,
        pinhole,
        c.positive("stereo.baseline_m", stereo.baseline_m)?,
    );
    let calibration = match &stereo.calibration {
        Some(chain) => Some(rectified_by(c, chain, &camera)?),
        None => None,
    };
    let rate_hz = c.positive("stereo.rate_hz", stereo.rate_hz)?;
    // An exposure cannot outlast the frame it belongs to.
    let exposure_s = c.non_negative(
        "camera.exposure_s",
        raw.camera.exposure_s.unwrap_or(DEFAULT_EXPOSURE_S),
    )?;
    if exposure_s >= 1.0 / rate_hz {
        return Err(c.invalid(
            "camera.exposure_s",
            exposure_s,
            &format!(
                "must be shorter than the frame period 1 / stereo.rate_hz = {} s",
                1.0 / rate_hz
            ),
        ));
    }
    let [lo, hi] = c.finite_each("mount.rail_limits_m", mount.rail_limits_m)?;
    if !(lo <= 0.0 && hi > 0.0) {
        return Err(c.invalid(
            "mount.rail_limits_m",
            format!("[{lo}, {hi}]"),
            "must be [behind, ahead] around the start (0 m)",
        ));
    }
    Ok(Some(RailRig {
        stereo: StereoSpec {
            camera,
            rate_hz,
            exposure_s,
            calibration,
        },
        imu: ImuSpec {
            rate_hz: c.positive("imu.rate_hz", imu.rate_hz)?,
            gyroscope_noise_density: c
                .non_negative("imu.gyroscope_noise_density", imu.gyroscope_noise_density)?,
            gyroscope_random_walk: c
                .non_negative("imu.gyroscope_random_walk", imu.gyroscope_random_walk)?,
            accelerometer_noise_density: c.non_negative(
                "imu.accelerometer_noise_density",
                imu.accelerometer_noise_density,
            )?,
            accelerometer_random_walk: c.non_negative(
                "imu.accelerometer_random_walk",
                imu.accelerometer_random_walk,
            )?,
        },
        belt: BeltSpec {
            pulley_diameter_m: c.positive("belt.pulley_diameter_m", belt.pulley_diameter_m)?,
            max_speed_rad_s: c.positive("belt.max_speed_rad_s", belt.max_speed_rad_s)?,
            max_acceleration_rad_s2: c
                .positive("belt.max_acceleration_rad_s2", belt.max_acceleration_rad_s2)?,
            ticks_per_rev: belt.ticks_per_rev.max(1),
        },
        base_height_m: c.finite("mount.base_height_m", mount.base_height_m)?,
        rail_limits_m: [lo, hi],
        servo_time_constant_s: c.positive(
            "servos.time_constant_s",
            raw.servos.time_constant_s.unwrap_or(0.05),
        )?,
    }))
}

fn live_settings(c: &Checker<'_>, raw: Option<&RawLive>) -> Result<LiveSettings, ConfigError> {
    let mut live = LiveSettings::default();
    let Some(raw) = raw else {
        return Ok(live);
    };
    live.perception = match raw.perception.as_deref() {
        None | Some("rovio") => LivePerception::Rovio,
        Some("images") => LivePerception::Images,
        Some(other) => {
            return Err(c.invalid(
                "live.perception",
                format!("{other:?}"),
                "must be \"rovio\" or \"images\"",
            ));
        }
    };
    if let Some(w) = raw.watchdog_s {
        live.watchdog_s = c.positive("live.watchdog_s", w)?;
    }
    live.on_stale = match raw.on_stale.as_deref() {
        None | Some("hold") => OnStale::Hold,
        Some("stop") => OnStale::Stop,
        Some(other) => {
            return Err(c.invalid(
                "live.on_stale",
                format!("{other:?}"),
                "must be \"hold\" or \"stop\"",
            ));
        }
    };
    let translation = raw.imu_from_cam0_translation_m.unwrap_or([0.0; 3]);
    let rotation = raw
        .imu_from_cam0_rotation_xyzw
        .unwrap_or([0.0, 0.0, 0.0, 1.0]);
    live.imu_from_cam0 = isometry(translation, rotation).ok_or_else(|| {
        c.invalid(
            "live.imu_from_cam0_rotation_xyzw",
            format!("{rotation:?}"),
            "must be a unit quaternion (x, y, z, w), with a finite translation",
        )
    })?;
    Ok(live)
}

/// `[stereo.calibration]`, which `[stereo]`'s camera must be the rectification of (as
/// `gaze profile from-kalibr` writes them): a profile whose simulated camera is not its
/// real pair's rectified one would render one camera and track another.
fn rectified_by(
    c: &Checker,
    chain: &super::kalibr::RawKalibrChain,
    camera: &StereoCamera,
) -> Result<crate::perception::calibration::RigCalibration, ConfigError> {
    let (calibration, rectified) =
        super::kalibr::rig_calibration(c.file, "stereo.calibration.", chain)?;
    let (want, have) = (&rectified.camera.left, &camera.left);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(1.0);
    let checks = [
        (
            "stereo.resolution_px",
            [f64::from(want.width), f64::from(want.height)],
            [f64::from(have.width), f64::from(have.height)],
        ),
        ("stereo.focal_px", [want.fx, want.fy], [have.fx, have.fy]),
        (
            "stereo.principal_point_px",
            [want.cx, want.cy],
            [have.cx, have.cy],
        ),
        ("stereo.radial_distortion", [0.0, 0.0], [have.k1, have.k2]),
        (
            "stereo.baseline_m",
            [rectified.camera.baseline_m; 2],
            [camera.baseline_m; 2],
        ),
    ];
    for (field, want, have) in checks {
        if !(close(want[0], have[0]) && close(want[1], have[1])) {
            return Err(c.invalid(
                field,
                format!("{have:?}"),
                &format!(
                    "must be the rectified pair of [stereo.calibration]: {want:?} (gaze profile from-kalibr writes both)"
                ),
            ));
        }
    }
    Ok(calibration)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    const PROFILE: &str = r#"
name = "t"
[[joints]]
role = "tilt"
axis = [1.0, 0.0, 0.0]
limits_rad = [-1.5, 1.5]
[[joints]]
role = "pan"
axis = [0.0, 1.0, 0.0]
limits_rad = [-1.5, 1.5]
[links]
lengths_m = [0.052, 0.0645, 0.03]
direction = [0.0, 0.0, 1.0]
[camera]
z_axis = [0.0, 0.0, 1.0]
x_axis = [1.0, 0.0, 0.0]
fov_deg = [98.0, 73.0]
[camera.body]
size_m = [0.145, 0.065, 0.06]
mass_kg = 0.253
pivot_offset_m = [0.1165, 0.052, 0.0]
[servos]
max_speed_rad_s = 6.18
"#;

    #[test]
    fn parses_the_report_chain() {
        let p = parse_profile(Path::new("p.toml"), PROFILE).unwrap();
        assert_eq!(p.pan_tilt.joints[0].role, JointRole::Tilt);
        assert!((p.pan_tilt.chain.joints[1].point.z - 0.1165).abs() < 1e-12);
        assert!((p.pan_tilt.chain.base_from_camera_zero.translation.z - 0.1465).abs() < 1e-12);
        let flat = p.pan_tilt_without_links();
        assert_eq!(
            flat.chain.base_from_camera(&[0.3, 0.2]).translation.vector,
            Vector3::zeros()
        );
    }

    #[test]
    fn rejects_a_mount_that_breaks_the_convention() {
        // A camera mounted with its optical axis along base x: the tilt joint about base x
        // would roll the camera instead (the report's §5.2.1 mistake).
        let text = PROFILE.replace(
            "z_axis = [0.0, 0.0, 1.0]\nx_axis = [1.0, 0.0, 0.0]",
            "z_axis = [1.0, 0.0, 0.0]\nx_axis = [0.0, 0.0, -1.0]",
        );
        let err = parse_profile(Path::new("p.toml"), &text)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("p.toml: joints[0].axis = [1.0, 0.0, 0.0]"),
            "{err}"
        );
        assert!(
            err.contains("tilt joint must turn about the camera's x axis"),
            "{err}"
        );
    }

    #[test]
    fn shipped_rail_profiles_parse_with_their_rail_sections() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles");
        let rail = load_profile(&root.join("vi-sensor-rail.toml")).unwrap();
        let rig = rail.rail.expect("a rail rig");
        assert_eq!(rail.pan_tilt.joints[0].role, JointRole::Pan);
        assert!((rig.stereo.camera.left.fov_rad()[0] - 98f64.to_radians()).abs() < 1e-12);
        assert!((rig.belt.max_speed_m_s() - 0.0920).abs() < 1e-4);
        assert_eq!(rig.stereo.exposure_s, 0.005);
        let euroc = load_profile(&root.join("euroc-rail.toml")).unwrap();
        let cam = euroc.rail.unwrap().stereo.camera.left;
        assert_eq!((cam.fx, cam.k1), (458.654, -0.28340811));
        // The declared field of view is the intrinsics' own.
        assert!((cam.fov_rad()[0] - euroc.fov_rad[0]).abs() < 1e-3);
        assert!(
            load_profile(&root.join("report-tilt-first.toml"))
                .unwrap()
                .rail
                .is_none()
        );
    }

    #[test]
    fn the_hardware_profile_names_its_servos() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles");
        let p = load_profile(&root.join("rail-hardware.toml")).unwrap();
        assert!(p.rail.is_some());
        let bus = p.servo_bus.expect("a servo bus");
        assert_eq!(bus.baud_rate, 1_000_000);
        assert_eq!((bus.missed_replies, bus.reply_timeout_ms), (3, None));
        assert!(
            !bus.realtime,
            "real-time mode is asked for, never the default"
        );
        let path = root.join("rail-hardware.toml");
        let text = std::fs::read_to_string(&path).unwrap().replace(
            "baud_rate = 1000000",
            "baud_rate = 1000000\nrealtime = true",
        );
        let bus = parse_profile(&path, &text).unwrap().servo_bus.unwrap();
        assert!(bus.realtime);
        let bad = text.replace("realtime = true", "realtime = 1");
        assert!(parse_profile(&path, &bad).is_err());
        let ids: Vec<_> = bus
            .servos
            .iter()
            .map(|s| (s.id, s.role, s.model.key.as_str()))
            .collect();
        assert_eq!(
            ids,
            [
                (1, ServoRole::Pan, "xm430-w350"),
                (2, ServoRole::Tilt, "xl430-w250"),
                (3, ServoRole::Belt, "xm430-w350")
            ]
        );
        assert!(
            load_profile(&root.join("vi-sensor-rail.toml"))
                .unwrap()
                .servo_bus
                .is_none()
        );
    }

    #[test]
    fn live_perception_is_rovio_by_default_or_the_images_which_it_subscribes_to() {
        let parse = |extra: &str| parse_profile(Path::new("p.toml"), &format!("{PROFILE}{extra}"));
        let rovio = parse("").unwrap();
        assert_eq!(rovio.live.perception, LivePerception::Rovio);
        assert!(rovio.ros.rovio);
        let own = parse("\n[live]\nperception = \"images\"\n").unwrap();
        assert_eq!(own.live.perception, LivePerception::Images);
        assert!(!own.ros.rovio && own.ros.images);
        let err = |extra: &str| parse(extra).unwrap_err().to_string();
        assert_eq!(
            err("\n[live]\nperception = \"orb\"\n"),
            "p.toml: live.perception = \"orb\": must be \"rovio\" or \"images\""
        );
        let without_images = err("\n[ros]\nimages = false\n[live]\nperception = \"images\"\n");
        assert!(
            without_images
                .starts_with("p.toml: live.perception = \"images\": tracks the cameras' images"),
            "{without_images}"
        );
    }

    #[test]
    fn bad_servo_sections_are_refused_by_field() {
        let servo = |id: u8, model: &str, role: &str| {
            format!("\n[[servo]]\nid = {id}\nmodel = \"{model}\"\nrole = \"{role}\"\n")
        };
        let check = |extra: String, expected: &str| {
            let err = parse_profile(Path::new("p.toml"), &format!("{PROFILE}{extra}"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(expected), "{err}");
        };
        check(
            servo(1, "ax-12a", "pan"),
            "p.toml: servo[0].model = \"ax-12a\": unknown model; known: xm430-w350",
        );
        check(
            servo(1, "xm430-w350", "pan") + &servo(1, "mx-28", "tilt"),
            "p.toml: servo[1].id = 1: servo[0] has the same id",
        );
        check(
            servo(1, "xm430-w350", "pan") + &servo(2, "mx-28", "pan"),
            "p.toml: servo[1].role = \"pan\": servo[0] has the same role",
        );
        check(
            servo(1, "xm430-w350", "roll"),
            "p.toml: servo[0].role = \"roll\"",
        );
        check(
            servo(1, "xm430-w350", "pan") + "direction = 2\n",
            "p.toml: servo[0].direction = 2: must be 1 or -1",
        );
        check(
            format!(
                "\n[bus]\nbaud_rate = 12345\n{}",
                servo(1, "MX-28(2.0)", "belt")
            ),
            "p.toml: bus.baud_rate = 12345",
        );
        let ok = parse_profile(
            Path::new("p.toml"),
            &format!(
                "{PROFILE}{}direction = -1\nzero_offset_ticks = 1000\n",
                servo(7, "MX-28(2.0)", "belt")
            ),
        )
        .unwrap();
        let s = &ok.servo_bus.unwrap().servos[0];
        assert_eq!(
            (s.id, s.model.model_number, s.direction, s.zero_offset_ticks),
            (7, 30, -1, 1000)
        );
    }

    #[test]
    fn an_exposure_is_positive_and_shorter_than_a_frame() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/vi-sensor-rail.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        for (to, expected) in [
            ("exposure_s = -0.001", "camera.exposure_s = -0.001"),
            (
                "exposure_s = 0.05",
                "camera.exposure_s = 0.05: must be shorter than the frame period",
            ),
        ] {
            let edited = text.replace("exposure_s = 0.005", to);
            let err = parse_profile(&path, &edited).unwrap_err().to_string();
            assert!(
                err.contains(expected) && err.contains("vi-sensor-rail.toml"),
                "{err}"
            );
        }
        let unsaid = text.replace("exposure_s = 0.005\n", "");
        let rig = parse_profile(&path, &unsaid).unwrap().rail.unwrap();
        assert_eq!(rig.stereo.exposure_s, DEFAULT_EXPOSURE_S);
    }

    #[test]
    fn a_partial_rail_rig_is_refused() {
        let text = format!(
            "{PROFILE}\n[imu]\nrate_hz = 200.0\ngyroscope_noise_density = 0.0\ngyroscope_random_walk = 0.0\naccelerometer_noise_density = 0.0\naccelerometer_random_walk = 0.0\n"
        );
        let err = parse_profile(Path::new("p.toml"), &text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("p.toml: stereo, imu, belt, mount"), "{err}");
    }

    #[test]
    fn a_pan_first_unit_with_reversed_axis_is_accepted_with_its_sign() {
        let text = PROFILE
            .replace(
                "role = \"tilt\"\naxis = [1.0, 0.0, 0.0]",
                "role = \"PAN\"\naxis = [0.0, -1.0, 0.0]",
            )
            .replace(
                "role = \"pan\"\naxis = [0.0, 1.0, 0.0]",
                "role = \"tilt\"\naxis = [1.0, 0.0, 0.0]",
            )
            .replace("PAN", "pan");
        let p = parse_profile(Path::new("p.toml"), &text).unwrap();
        assert_eq!(p.pan_tilt.joints[0].role, JointRole::Pan);
        assert_eq!(p.pan_tilt.joints[0].sign, -1.0);
    }
}
