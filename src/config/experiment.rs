//! Experiment files (`experiments/**/*.toml`) for the chapter-4 studies: the study's name
//! and seed, the rig profile (a path relative to the experiment file), the controller
//! (timing, tuning, penalties, field of view), the scene and the base motion.
//!
//! Every controller field has the report's value as its default, so that a file only needs
//! to say what its study changes; the seed studies nevertheless spell out every setting
//! they depend on. Study coordinates: `coordinates = "neutral-camera"` says the world frame
//! is the camera's frame at zero joint angles (optical: x right, y down, z along the
//! optical axis), the frame the report's chapter 4 uses; the profile's camera mount must
//! then be the identity.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use super::{Checker, ConfigError, load_named_profile, parse_toml, read};
use crate::controller::policy::{
    Coverage, DEFAULT_EPSILON_RAD, DEFAULT_PRIOR, Engage, Handover, Information, MAX_SEARCH_STEPS,
    Objective, Policy,
};
use crate::controller::{
    Alpha, Beta, ControllerConfig, Delta, Gamma, JointRole, Penalties, Timing, Tuning,
};
use crate::profile::RigProfile;
use crate::record::header::SourceFile;
use crate::scene::{SceneSpec, Sphere, Torus, Wall};
use crate::study::{Motion, Study};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExperiment {
    study: RawStudy,
    rig: RawRig,
    #[serde(default)]
    controller: RawController,
    #[serde(default)]
    scene: RawScene,
    motion: RawMotion,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStudy {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    seed: u64,
    coordinates: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRig {
    profile: String,
    #[serde(default)]
    neglect_link_lengths: bool,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawController {
    gaze: Option<String>,
    timing: Option<String>,
    perception_rate_hz: Option<f64>,
    delay_periods: Option<usize>,
    step_s: Option<f64>,
    damping_compensation: Option<[f64; 2]>,
    max_features: Option<usize>,
    field_of_view: Option<bool>,
    spring_onset_s: Option<f64>,
    initial_angles_rad: Option<RawAngles>,
    #[serde(default)]
    tuning: RawTuning,
    alpha: Option<RawAlpha>,
    beta: Option<RawBeta>,
    gamma: Option<RawGamma>,
    delta: Option<RawDelta>,
    policy: Option<String>,
    information: Option<RawInformation>,
    coverage: Option<RawCoverage>,
    handover: Option<RawHandover>,
    engage: Option<RawEngage>,
}

/// `[controller.handover]`: the hand-over policy's parameters (`controller::policy`); it
/// values a view with `[controller.information]`'s objective, prior and baseline.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHandover {
    margin: Option<f64>,
    min_tracks: Option<usize>,
    search_rad: Option<f64>,
    search_steps: Option<usize>,
    klt_px: Option<f64>,
    max_rate_rad_s: Option<f64>,
}

/// `[controller.engage]`: steer only as the view runs out of features (`policy::Engage`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEngage {
    below: usize,
    full: usize,
}

/// `[controller.information]`: the information policy's parameters (`controller::policy`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawInformation {
    objective: Option<String>,
    prior: Option<f64>,
    baseline_m: Option<f64>,
}

/// `[controller.coverage]`: the coverage policy's parameters.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCoverage {
    weight: Option<f64>,
    epsilon_rad: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAngles {
    pan: f64,
    tilt: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTuning {
    max_displacement_rad: Option<f64>,
    max_speed_rad_s: Option<f64>,
    stiffness_n_m_rad: Option<[f64; 2]>,
    damping_n_m_s_rad: Option<[f64; 2]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAlpha {
    enabled: bool,
    breakpoints_m: [f64; 3],
    floor: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBeta {
    enabled: bool,
    limit_rad: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGamma {
    enabled: bool,
    maturation_s: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDelta {
    enabled: bool,
    max_distance_m: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawScene {
    #[serde(default)]
    points: Vec<[f64; 3]>,
    #[serde(default)]
    spheres: Vec<RawSphere>,
    #[serde(default)]
    tori: Vec<RawTorus>,
    #[serde(default)]
    walls: Vec<RawWall>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSphere {
    count: usize,
    radius_m: f64,
    center_m: [f64; 3],
    #[serde(default)]
    shift_count: usize,
    #[serde(default)]
    shift_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTorus {
    count: usize,
    r1_m: f64,
    r2_max_m: f64,
    offset_m: [f64; 3],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawWall {
    center_m: [f64; 3],
    u_axis: [f64; 3],
    v_axis: [f64; 3],
    patch_size_m: [f64; 2],
    patch_counts: Vec<usize>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMotion {
    kind: String,
    position_m: Option<[f64; 3]>,
    duration_s: Option<f64>,
    start_m: Option<[f64; 3]>,
    end_m: Option<[f64; 3]>,
    start_s: Option<f64>,
    speeds_m_s: Option<Vec<f64>>,
    after_s: Option<f64>,
}

/// Reads and validates an experiment file and the rig profile it names.
pub fn load_experiment(path: &Path) -> Result<Study, ConfigError> {
    let text = read(path)?;
    parse_experiment(path, &text)
}

/// Validates an experiment given as text; `path` names it in errors and anchors the
/// profile path.
pub fn parse_experiment(path: &Path, text: &str) -> Result<Study, ConfigError> {
    let raw: RawExperiment = parse_toml(path, text)?;
    let c = Checker { file: path };
    if raw.study.coordinates != "neutral-camera" {
        return Err(c.invalid(
            "study.coordinates",
            format!("{:?}", raw.study.coordinates),
            "the studies support \"neutral-camera\"",
        ));
    }
    let profile = load_named_profile(path, &raw.rig.profile)?;
    if profile
        .pan_tilt
        .chain
        .base_from_camera_zero
        .rotation
        .angle()
        > 1e-9
    {
        return Err(c.invalid(
            "rig.profile",
            format!("{:?}", raw.rig.profile),
            "study.coordinates = \"neutral-camera\" needs a profile whose camera mount is the identity (camera.z_axis = [0, 0, 1], camera.x_axis = [1, 0, 0])",
        ));
    }
    let pan_tilt = if raw.rig.neglect_link_lengths {
        profile.pan_tilt_without_links()
    } else {
        profile.pan_tilt.clone()
    };
    let inertia = profile.body.inertia_kg_m2();
    let controller = controller(&c, &raw.controller, &profile, inertia)?;
    Ok(Study {
        name: raw.study.name,
        description: raw.study.description,
        seed: raw.study.seed,
        pan_tilt,
        inertia_kg_m2: inertia,
        controller,
        scene: scene(&c, &raw.scene)?,
        motion: motion(&c, &raw.motion)?,
        sources: sources(path, text, &profile),
    })
}

/// The experiment file and the profile it names, verbatim, for the recording.
pub(super) fn sources(path: &Path, text: &str, profile: &RigProfile) -> Vec<SourceFile> {
    vec![
        SourceFile {
            path: path.to_path_buf(),
            text: text.to_string(),
        },
        SourceFile {
            path: profile.path.clone(),
            text: profile.text.clone(),
        },
    ]
}

/// The `[controller]` table into the controller's settings; every field it leaves out has
/// the report's value (module doc). Shared by the studies and the rail (`config::rail`).
pub(super) fn controller(
    c: &Checker,
    raw: &RawController,
    profile: &RigProfile,
    inertia: [f64; 3],
) -> Result<ControllerConfig, ConfigError> {
    let gaze_on = match raw.gaze.as_deref().unwrap_or("on") {
        "on" => true,
        "off" => false,
        other => {
            return Err(c.invalid(
                "controller.gaze",
                format!("{other:?}"),
                "must be \"on\" or \"off\"",
            ));
        }
    };
    let step_s = c.within(
        "controller.step_s",
        c.positive("controller.step_s", raw.step_s.unwrap_or(1e-3))?,
        crate::controller::STEP_RANGE_S,
        "s; the report integrates at 1 ms",
    )?;
    let timing = timing(c, raw, step_s)?;
    let compensation = c.positive_each(
        "controller.damping_compensation",
        raw.damping_compensation.unwrap_or([3.0, 2.3]),
    )?;
    let max_features = c.at_most(
        "controller.max_features",
        raw.max_features.unwrap_or(25),
        crate::controller::MAX_FEATURES,
        "ROVIO tracks 25",
    )?;
    if max_features == 0 {
        return Err(c.invalid(
            "controller.max_features",
            0,
            "must be at least 1 (it divides the stiffness, eq. 4.12)",
        ));
    }
    let tuning = tuning(c, &raw.tuning, profile, inertia)?;
    let (penalties, score_alpha) = penalties(c, raw)?;
    let initial = initial_angles(c, raw.initial_angles_rad.as_ref(), profile)?;
    let policy = policy(c, raw, profile)?;
    let engage = match &raw.engage {
        None => None,
        Some(e) if e.full < e.below => Some(Engage {
            below: e.below,
            full: e.full,
        }),
        Some(e) => {
            return Err(c.invalid(
                "controller.engage.full",
                e.full,
                &format!("must be below controller.engage.below ({})", e.below),
            ));
        }
    };
    Ok(ControllerConfig {
        gaze_on,
        timing,
        step_s,
        max_features,
        use_field_of_view: raw.field_of_view.unwrap_or(true),
        field_of_view_rad: profile.fov_rad,
        spring_onset_s: c.non_negative(
            "controller.spring_onset_s",
            raw.spring_onset_s.unwrap_or(0.0),
        )?,
        penalties,
        score_alpha,
        tuning,
        damping_compensation: compensation,
        initial_angles_rad: initial,
        policy,
        engage,
    })
}

/// `controller.policy` and its table: the report's springs unless the file names another.
/// The tables of policies not chosen are checked too (a sweep over `controller.policy` keeps
/// them all in one file). The information policy's baseline is the profile's stereo
/// baseline unless the table gives one; a profile without stereo must give one.
fn policy(c: &Checker, raw: &RawController, profile: &RigProfile) -> Result<Policy, ConfigError> {
    let information = {
        let table = raw.information.as_ref();
        let objective = match table.and_then(|t| t.objective.as_deref()).unwrap_or("pose") {
            "pose" => Objective::Pose,
            "position" => Objective::Position,
            other => {
                return Err(c.invalid(
                    "controller.information.objective",
                    format!("{other:?}"),
                    "must be \"pose\" or \"position\"",
                ));
            }
        };
        let prior = c.positive(
            "controller.information.prior",
            table.and_then(|t| t.prior).unwrap_or(DEFAULT_PRIOR),
        )?;
        let stereo = profile.rail.as_ref().map(|r| r.stereo.camera.baseline_m);
        let baseline_m = match table.and_then(|t| t.baseline_m).or(stereo) {
            Some(b) => c.positive("controller.information.baseline_m", b)?,
            None if matches!(raw.policy.as_deref(), Some("information" | "handover")) => {
                return Err(c.missing(
                    "controller.information.baseline_m",
                    "the profile has no stereo camera to take the baseline from",
                ));
            }
            None => 0.0,
        };
        Information {
            objective,
            baseline_m,
            prior,
        }
    };
    let coverage = {
        let table = raw.coverage.as_ref();
        Coverage {
            weight: c.non_negative(
                "controller.coverage.weight",
                table.and_then(|t| t.weight).unwrap_or(0.05),
            )?,
            epsilon_rad: c.positive(
                "controller.coverage.epsilon_rad",
                table
                    .and_then(|t| t.epsilon_rad)
                    .unwrap_or(DEFAULT_EPSILON_RAD),
            )?,
        }
    };
    let handover = handover(c, raw, profile, information)?;
    match raw.policy.as_deref().unwrap_or("report") {
        "report" => Ok(Policy::Report),
        "information" => Ok(Policy::Information(information)),
        "coverage" => Ok(Policy::Coverage(coverage)),
        "handover" => Ok(Policy::Handover(handover)),
        other => Err(c.invalid(
            "controller.policy",
            format!("{other:?}"),
            "must be \"report\", \"information\", \"coverage\" or \"handover\"",
        )),
    }
}

/// `[controller.handover]`. The rate cap is `max_rate_rad_s` when the table gives it, else
/// `klt_px` (default 8 px, a third of the tracker's window) per camera frame at the image's
/// edge: `klt_px · rate / (f (1 + tan² h))` with the profile's focal length, frame rate and
/// the wider half angle `h` (a profile without a stereo camera must give the rate).
fn handover(
    c: &Checker,
    raw: &RawController,
    profile: &RigProfile,
    information: Information,
) -> Result<Handover, ConfigError> {
    let table = raw.handover.as_ref();
    let margin = c.non_negative(
        "controller.handover.margin",
        table.and_then(|t| t.margin).unwrap_or(1.0),
    )?;
    let search_rad = c.positive_at_most(
        "controller.handover.search_rad",
        table.and_then(|t| t.search_rad).unwrap_or(0.6),
        std::f64::consts::FRAC_PI_2,
        "rad; a quarter turn each way",
    )?;
    let search_steps = table.and_then(|t| t.search_steps).unwrap_or(7);
    if search_steps == 0 || search_steps > MAX_SEARCH_STEPS {
        return Err(c.invalid(
            "controller.handover.search_steps",
            search_steps,
            "must be between 1 and 31 (views per axis)",
        ));
    }
    let klt_px = c.positive(
        "controller.handover.klt_px",
        table.and_then(|t| t.klt_px).unwrap_or(8.0),
    )?;
    let max_rate_rad_s = match (table.and_then(|t| t.max_rate_rad_s), &profile.rail) {
        (Some(rate), _) => c.positive("controller.handover.max_rate_rad_s", rate)?,
        (None, Some(rail)) => {
            let half = profile.fov_rad[0].max(profile.fov_rad[1]) / 2.0;
            let px_per_rad = rail.stereo.camera.left.fx / half.cos().powi(2);
            klt_px * rail.stereo.rate_hz / px_per_rad
        }
        (None, None) if raw.policy.as_deref() == Some("handover") => {
            return Err(c.missing(
                "controller.handover.max_rate_rad_s",
                "the profile has no stereo camera to derive it from",
            ));
        }
        (None, None) => 1.0,
    };
    Ok(Handover {
        information,
        margin,
        min_tracks: table.and_then(|t| t.min_tracks).unwrap_or(15),
        search_rad,
        search_steps,
        max_rate_rad_s,
    })
}

/// When the controller sees the features: continuously, or sampled at the perception rate
/// and held, some periods late; a period must be a whole number of steps of `step_s`.
fn timing(c: &Checker, raw: &RawController, step_s: f64) -> Result<Timing, ConfigError> {
    match raw.timing.as_deref().unwrap_or("sample-and-hold") {
        "continuous" => Ok(Timing::Continuous),
        "sample-and-hold" => {
            let rate_hz = c.positive(
                "controller.perception_rate_hz",
                raw.perception_rate_hz.unwrap_or(20.0),
            )?;
            let timing = Timing::SampleAndHold {
                rate_hz,
                delay_periods: c.at_most(
                    "controller.delay_periods",
                    raw.delay_periods.unwrap_or(1),
                    crate::controller::MAX_DELAY_PERIODS,
                    "perception periods of delay; 5 s at 20 Hz",
                )?,
            };
            if timing.steps_per_sample(step_s).is_none() {
                return Err(c.invalid(
                    "controller.perception_rate_hz",
                    rate_hz,
                    "the perception period must be a whole number of controller.step_s",
                ));
            }
            Ok(timing)
        }
        other => Err(c.invalid(
            "controller.timing",
            format!("{other:?}"),
            "must be \"continuous\" or \"sample-and-hold\"",
        )),
    }
}

/// The springs: tuned from the inertia for a peak speed (the profile's servo speed unless
/// given) at an initial error of `max_displacement_rad` (π/2 unless given), then any
/// stiffness or damping the file sets outright.
fn tuning(
    c: &Checker,
    raw: &RawTuning,
    profile: &RigProfile,
    inertia: [f64; 3],
) -> Result<Tuning, ConfigError> {
    let max_speed = c.positive(
        "controller.tuning.max_speed_rad_s",
        raw.max_speed_rad_s.unwrap_or(profile.servo_max_speed_rad_s),
    )?;
    let x0 = c.positive(
        "controller.tuning.max_displacement_rad",
        raw.max_displacement_rad
            .unwrap_or(std::f64::consts::FRAC_PI_2),
    )?;
    let mut tuning = Tuning::from_inertia(inertia, max_speed, x0);
    if let Some(k) = raw.stiffness_n_m_rad {
        tuning.stiffness_n_m_rad = c.positive_each("controller.tuning.stiffness_n_m_rad", k)?;
    }
    if let Some(d) = raw.damping_n_m_s_rad {
        tuning.damping_n_m_s_rad = c.positive_each("controller.tuning.damping_n_m_s_rad", d)?;
    }
    Ok(tuning)
}

/// The penalties α–δ and the α the score uses. Left out, α, β (π/2) and γ (1 s) act with
/// the report's values and δ does not; `enabled = false` turns one off, but α still
/// weighs the score.
fn penalties(c: &Checker, raw: &RawController) -> Result<(Penalties, Alpha), ConfigError> {
    let (alpha_on, alpha) = alpha(c, raw.alpha.as_ref())?;
    let beta = match &raw.beta {
        None => Some(Beta {
            limit_rad: std::f64::consts::FRAC_PI_2,
        }),
        Some(b) => {
            let limit_rad = c.positive("controller.beta.limit_rad", b.limit_rad)?;
            b.enabled.then_some(Beta { limit_rad })
        }
    };
    let gamma = match &raw.gamma {
        None => Some(Gamma { maturation_s: 1.0 }),
        Some(g) => {
            let maturation_s = c.positive("controller.gamma.maturation_s", g.maturation_s)?;
            g.enabled.then_some(Gamma { maturation_s })
        }
    };
    let delta = match &raw.delta {
        None => None,
        Some(d) => {
            let max_distance_m = c.positive("controller.delta.max_distance_m", d.max_distance_m)?;
            d.enabled.then_some(Delta { max_distance_m })
        }
    };
    let penalties = Penalties {
        alpha: alpha_on.then_some(alpha),
        beta,
        gamma,
        delta,
    };
    Ok((penalties, alpha))
}

/// The distance weight α (the report's unless given) and whether it acts on the torque:
/// breakpoints increasing, the floor in (0, 1].
fn alpha(c: &Checker, raw: Option<&RawAlpha>) -> Result<(bool, Alpha), ConfigError> {
    let Some(a) = raw else {
        return Ok((true, Alpha::REPORT));
    };
    let [near, start, end] = c.positive_each("controller.alpha.breakpoints_m", a.breakpoints_m)?;
    if !(near <= start && start < end) {
        return Err(c.invalid(
            "controller.alpha.breakpoints_m",
            format!("{:?}", a.breakpoints_m),
            "must be increasing: [near, far start, far end]",
        ));
    }
    if !(a.floor > 0.0 && a.floor <= 1.0) {
        return Err(c.invalid("controller.alpha.floor", a.floor, "must be in (0, 1]"));
    }
    let alpha = Alpha {
        near_m: near,
        far_start_m: start,
        far_end_m: end,
        floor: a.floor,
    };
    Ok((a.enabled, alpha))
}

/// The joint angles the run starts at, in the profile's joint order: zero unless given,
/// and within the profile's joint limits.
fn initial_angles(
    c: &Checker,
    raw: Option<&RawAngles>,
    profile: &RigProfile,
) -> Result<[f64; 2], ConfigError> {
    let mut initial = [0.0; 2];
    let Some(a) = raw else {
        return Ok(initial);
    };
    for (j, spec) in profile.pan_tilt.joints.iter().enumerate() {
        let (name, v) = match spec.role {
            JointRole::Pan => ("controller.initial_angles_rad.pan", a.pan),
            JointRole::Tilt => ("controller.initial_angles_rad.tilt", a.tilt),
        };
        let v = c.finite(name, v)?;
        if v < spec.limits_rad[0] || v > spec.limits_rad[1] {
            return Err(c.invalid(name, v, "is outside the joint limits of the profile"));
        }
        initial[j] = v;
    }
    Ok(initial)
}

pub(super) fn vector(c: &Checker, field: &str, v: [f64; 3]) -> Result<Vector3<f64>, ConfigError> {
    Ok(Vector3::from(c.finite_each(field, v)?))
}

/// The most features a scene may have.
pub(super) const MAX_SCENE_FEATURES: usize = 1_000_000;

/// The longest run a file may describe, s of run time: the report's runs last under a
/// minute and the rail's about one; an hour is beyond any of them, and a typo (a duration
/// of 4294967296 s) must be an error, not a run that goes on for days.
pub(super) const MAX_RUN_S: f64 = 3600.0;

pub(super) fn scene(c: &Checker, raw: &RawScene) -> Result<SceneSpec, ConfigError> {
    let mut spec = SceneSpec::default();
    for (i, p) in raw.points.iter().enumerate() {
        spec.points
            .push(vector(c, &format!("scene.points[{i}]"), *p)?);
    }
    for (i, s) in raw.spheres.iter().enumerate() {
        let f = |n: &str| format!("scene.spheres[{i}].{n}");
        if s.shift_count > s.count {
            return Err(c.invalid(&f("shift_count"), s.shift_count, "is more than count"));
        }
        let why = "features; a million is minutes per run";
        spec.spheres.push(Sphere {
            count: c.at_most(&f("count"), s.count, MAX_SCENE_FEATURES, why)?,
            radius_m: c.positive(&f("radius_m"), s.radius_m)?,
            center_m: vector(c, &f("center_m"), s.center_m)?,
            shift_count: s.shift_count,
            shift_m: vector(c, &f("shift_m"), s.shift_m)?,
        });
    }
    for (i, t) in raw.tori.iter().enumerate() {
        let f = |n: &str| format!("scene.tori[{i}].{n}");
        let r1 = c.positive(&f("r1_m"), t.r1_m)?;
        let r2 = c.non_negative(&f("r2_max_m"), t.r2_max_m)?;
        if r2 >= r1 {
            return Err(c.invalid(&f("r2_max_m"), r2, "must be smaller than r1_m"));
        }
        spec.tori.push(Torus {
            count: c.at_most(&f("count"), t.count, MAX_SCENE_FEATURES, "features")?,
            r1_m: r1,
            r2_max_m: r2,
            offset_m: vector(c, &f("offset_m"), t.offset_m)?,
        });
    }
    for (i, w) in raw.walls.iter().enumerate() {
        let f = |n: &str| format!("scene.walls[{i}].{n}");
        let u = c.direction(&f("u_axis"), w.u_axis)?;
        let v = c.direction(&f("v_axis"), w.v_axis)?;
        if u.dot(&v).abs() > 1e-6 {
            return Err(c.invalid(
                &f("v_axis"),
                format!("{:?}", w.v_axis),
                "must be perpendicular to u_axis",
            ));
        }
        for (j, n) in w.patch_counts.iter().enumerate() {
            c.at_most(
                &f(&format!("patch_counts[{j}]")),
                *n,
                MAX_SCENE_FEATURES,
                "features",
            )?;
        }
        if w.patch_counts.is_empty() {
            return Err(c.missing(&f("patch_counts"), "a wall needs at least one patch"));
        }
        spec.walls.push(Wall {
            center_m: vector(c, &f("center_m"), w.center_m)?,
            u_axis: u,
            v_axis: v,
            patch_size_m: c.positive_each(&f("patch_size_m"), w.patch_size_m)?,
            patch_counts: w.patch_counts.clone(),
        });
    }
    // Each feature is generated and checked at every frame: a million is minutes of
    // simulation per run; more is a typo (and memory a file should not be able to ask for).
    let counts = raw
        .spheres
        .iter()
        .map(|s| s.count)
        .chain(raw.tori.iter().map(|t| t.count))
        .chain(
            raw.walls
                .iter()
                .flat_map(|w| w.patch_counts.iter().copied()),
        )
        .chain([raw.points.len()]);
    let total = counts.fold(0usize, |sum, n| sum.saturating_add(n));
    c.at_most(
        "scene",
        total,
        MAX_SCENE_FEATURES,
        "features in all; counts add up",
    )?;
    if spec.feature_count() == 0 {
        return Err(c.missing("scene", "the scene has no features"));
    }
    Ok(spec)
}

fn motion(c: &Checker, raw: &RawMotion) -> Result<Motion, ConfigError> {
    let not_for = |field: &str, present: bool, kind: &str| {
        if present {
            Err(c.invalid(
                field,
                "(set)",
                &format!("does not apply to motion.kind = {kind:?}"),
            ))
        } else {
            Ok(())
        }
    };
    match raw.kind.as_str() {
        "static" => {
            not_for("motion.start_m", raw.start_m.is_some(), "static")?;
            not_for("motion.end_m", raw.end_m.is_some(), "static")?;
            not_for("motion.speeds_m_s", raw.speeds_m_s.is_some(), "static")?;
            not_for("motion.after_s", raw.after_s.is_some(), "static")?;
            let duration = raw.duration_s.ok_or_else(|| {
                c.missing("motion.duration_s", "a static study needs its duration")
            })?;
            Ok(Motion::Static {
                position_m: vector(c, "motion.position_m", raw.position_m.unwrap_or([0.0; 3]))?,
                duration_s: c.positive_at_most(
                    "motion.duration_s",
                    duration,
                    MAX_RUN_S,
                    "s; an hour",
                )?,
            })
        }
        "line" => {
            not_for("motion.position_m", raw.position_m.is_some(), "line")?;
            not_for(
                "motion.duration_s",
                raw.duration_s.is_some(),
                "line (the duration follows from start_s, the stroke, the speed and after_s)",
            )?;
            let start = vector(
                c,
                "motion.start_m",
                raw.start_m
                    .ok_or_else(|| c.missing("motion.start_m", "a line motion needs its start"))?,
            )?;
            let end = vector(
                c,
                "motion.end_m",
                raw.end_m
                    .ok_or_else(|| c.missing("motion.end_m", "a line motion needs its end"))?,
            )?;
            if (end - start).norm() < 1e-9 {
                return Err(c.invalid(
                    "motion.end_m",
                    format!("{:?}", raw.end_m.unwrap_or_default()),
                    "must differ from motion.start_m",
                ));
            }
            let speeds = raw.speeds_m_s.clone().ok_or_else(|| {
                c.missing(
                    "motion.speeds_m_s",
                    "a line motion needs at least one average speed",
                )
            })?;
            if speeds.is_empty() {
                return Err(c.missing(
                    "motion.speeds_m_s",
                    "a line motion needs at least one average speed",
                ));
            }
            let start_s = c.non_negative("motion.start_s", raw.start_s.unwrap_or(0.0))?;
            let after_s = c.non_negative("motion.after_s", raw.after_s.unwrap_or(0.0))?;
            let distance_m = (end - start).norm();
            for (i, v) in speeds.iter().enumerate() {
                let field = format!("motion.speeds_m_s[{i}]");
                let v = c.positive(&field, *v)?;
                let run_s = start_s + distance_m / v + after_s;
                if !(run_s <= MAX_RUN_S) {
                    return Err(c.invalid(
                        &field,
                        v,
                        &format!(
                            "the run would last {run_s:.0} s (start_s + {distance_m:.3} m / speed + after_s); at most {MAX_RUN_S} s"
                        ),
                    ));
                }
            }
            Ok(Motion::Line {
                start_m: start,
                end_m: end,
                start_s,
                speeds_m_s: speeds,
                after_s,
            })
        }
        other => Err(c.invalid(
            "motion.kind",
            format!("{other:?}"),
            "must be \"static\" or \"line\"",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `name` from the shipped studies with `from` replaced by `to`, parsed.
    fn study_with(name: &str, from: &str, to: &str) -> Result<Study, ConfigError> {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("experiments/seed")
            .join(name);
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(from), "{from} in {name}");
        parse_experiment(&path, &text.replacen(from, to, 1))
    }

    /// Sizes a file once turned into a crash (a delay line of 2⁶³ samples, a scene of 2³²
    /// features) or a run of a century are refused, naming the field and the value.
    #[test]
    fn counts_and_durations_beyond_their_bounds_are_refused() {
        for (name, from, to, expected) in [
            (
                "asymmetric-cluster.toml",
                "delay_periods = 1 ",
                "delay_periods = 9223372036854775807 ",
                "controller.delay_periods = 9223372036854775807: must be at most 100",
            ),
            (
                "asymmetric-cluster.toml",
                "count = 10",
                "count = 4294967296",
                "scene.spheres[0].count = 4294967296: must be at most 1000000",
            ),
            (
                "asymmetric-cluster.toml",
                "duration_s = 5.0",
                "duration_s = 4294967296",
                "motion.duration_s = 4294967296: must be at most 3600",
            ),
            (
                "motion-sphere-sweep.toml",
                "speeds_m_s = [0.5,",
                "speeds_m_s = [1e-9,",
                "motion.speeds_m_s[0] = 0.000000001: the run would last",
            ),
        ] {
            let message = match study_with(name, from, to) {
                Ok(_) => panic!("{to} was accepted"),
                Err(e) => e.to_string(),
            };
            assert!(message.contains(expected), "{message}");
            assert!(message.contains(name), "{message}");
        }
    }
}
