//! The gaze controller: a virtual mass-spring-damper model pulled by the features the VO
//! tracks (report §3.1–3.3, §4.2; docs/architecture.md §3). Its virtual joint angles are
//! the servo setpoints.
//!
//! Per visible feature at `p` in the camera frame: angular errors `ε_x = atan2(−y, z)`,
//! `ε_y = atan2(x, z)` (eq. 3.10), torsional spring torque `K_f ε` about the camera x and y
//! axes with `K_f = diag(α β_x γ δ k_x, α β_y γ δ k_y) / n` (eq. 3.11–3.12, 4.12, 4.17).
//! The torque drives the joint-space dynamics of [`model::Dynamics`], integrated by RK4.
//!
//! Timing: with `Timing::SampleAndHold` the spring torque is computed at the perception
//! rate and applied after `delay_periods` periods, held in between (§4.2.1); with
//! `Timing::Continuous` it is computed at every integration step and applied at once
//! (a 1 ms zero-order hold, the report's "decent approximation of continuous time").
//! With gaze control off the setpoints hold their initial value; the spring torque and S
//! are still computed, so that baseline and active runs record the same quantities.
//!
//! Time is passed in (seconds since the start of the run); nothing here reads a clock.

mod model;
mod penalties;
pub mod policy;

use std::collections::{HashMap, VecDeque};
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::{Matrix3, Matrix6, Vector2, Vector3};

pub use model::{CameraBody, Dynamics, JointRole, JointSpec, JointState, PanTilt, Tuning};
pub use penalties::{Alpha, Beta, Delta, Gamma, Penalties};
use policy::{Policy, Visibility};

/// Controller errors (construction only: the update itself cannot fail).
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error("controller: {field} = {value}: {reason}")]
    Parameter {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
}

/// Bounds that keep a controller's memory and work finite whatever a file says: the delay
/// line holds `delay_periods` samples (100 periods is 5 s at 20 Hz, far beyond any
/// perception latency), the integration step is between 10 µs and 50 ms (the report uses
/// 1 ms; below 10 µs a run takes 100× as long for nothing, above 50 ms it is longer than a
/// perception period), and at most 100 000 features act on the camera (ROVIO tracks 25).
pub const MAX_DELAY_PERIODS: usize = 100;
pub const STEP_RANGE_S: std::ops::RangeInclusive<f64> = 1e-5..=0.05;
pub const MAX_FEATURES: usize = 100_000;

/// When the spring torque is computed and applied.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Timing {
    /// Every integration step, no delay.
    Continuous,
    /// At `rate_hz`, applied `delay_periods` perception periods later and held.
    SampleAndHold { rate_hz: f64, delay_periods: usize },
}

impl Timing {
    /// Integration steps of `step_s` per perception sample: `None` unless the perception
    /// period is a whole number (≥ 1) of steps.
    pub fn steps_per_sample(&self, step_s: f64) -> Option<u64> {
        match *self {
            Timing::Continuous => Some(1),
            Timing::SampleAndHold { rate_hz, .. } => {
                let steps = 1.0 / (rate_hz * step_s);
                let whole = (steps - steps.round()).abs() <= 1e-6 && steps.round() >= 1.0;
                whole.then_some(steps.round() as u64)
            }
        }
    }
}

/// The validated parameters of the gaze controller.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerConfig {
    pub gaze_on: bool,
    pub timing: Timing,
    pub step_s: f64,
    /// n of eq. 4.12: the maximum number of features that can act on the camera.
    pub max_features: usize,
    /// Whether features outside the field of view are ignored (§4.3).
    pub use_field_of_view: bool,
    /// Full field of view (horizontal, vertical), radians.
    pub field_of_view_rad: [f64; 2],
    /// The spring torque is multiplied by a unit step at this time (§4.2.1 uses 0.2 s).
    pub spring_onset_s: f64,
    pub penalties: Penalties,
    /// α used for the score S (eq. 4.1), whether or not α acts on the torque.
    pub score_alpha: Alpha,
    pub tuning: Tuning,
    /// c_comp of eq. 4.14 per camera axis (x, y); 1 for none.
    pub damping_compensation: [f64; 2],
    pub initial_angles_rad: [f64; 2],
    /// What the features' torque rewards ([`policy`]); a configuration with the report's
    /// springs is recorded without the key, as before policies existed.
    #[serde(default, skip_serializing_if = "Policy::is_report")]
    pub policy: Policy,
    /// When the torque acts at all ([`policy::Engage`]); always when absent.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub engage: Option<policy::Engage>,
}

impl ControllerConfig {
    /// Viscous damping per joint of `pan_tilt`: the damping of the camera axis the joint
    /// turns about, times its compensation factor.
    pub fn joint_damping(&self, pan_tilt: &PanTilt) -> [f64; 2] {
        pan_tilt.joints.map(|spec| {
            let axis = spec.role.camera_axis();
            self.tuning.damping_n_m_s_rad[axis] * self.damping_compensation[axis]
        })
    }
}

/// A feature as the controller receives it: an id (stable while tracked) and its position
/// in the camera frame (`cam0`, optical), metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FeatureInCamera {
    pub id: u64,
    pub position: Vector3<f64>,
}

/// What one feature contributed at a perception sample (for recording and tests).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FeatureTerm {
    pub id: u64,
    /// Inside the camera's field of view (v_f of eq. 4.1).
    pub visible: bool,
    /// Acted on the camera (visible, or the field of view is not used).
    pub active: bool,
    pub distance_m: f64,
    pub error_rad: [f64; 2],
    pub age_s: f64,
    pub alpha: f64,
    pub beta: [f64; 2],
    pub gamma: f64,
    pub delta: f64,
    /// Torque of this feature about the camera x and y axes, N·m.
    pub torque_n_m: [f64; 2],
}

impl FeatureTerm {
    /// A feature that does not act on the camera (outside the field of view).
    fn inactive(id: u64, visible: bool, distance_m: f64, error_rad: [f64; 2]) -> Self {
        FeatureTerm {
            id,
            visible,
            active: false,
            distance_m,
            error_rad,
            age_s: 0.0,
            alpha: 0.0,
            beta: [0.0; 2],
            gamma: 0.0,
            delta: 0.0,
            torque_n_m: [0.0; 2],
        }
    }
}

/// The result of one perception sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Sample {
    pub t_s: f64,
    /// Spring torque computed at this sample (before delay), camera x and y, N·m.
    pub torque_n_m: Vector2<f64>,
    /// S of eq. 4.1.
    pub score: f64,
    pub visible: usize,
}

/// The controller's state after a step: what goes to the servos and the recording.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct GazeState {
    pub t_s: f64,
    pub joints: JointState,
    pub acceleration_rad_s2: [f64; 2],
    /// The servo setpoints (the virtual angles, inside the joint limits).
    pub setpoints_rad: [f64; 2],
    /// Torque currently applied to the virtual body (after hold and delay), N·m.
    pub applied_torque_n_m: Vector2<f64>,
    pub last_sample: Sample,
}

/// Angular errors of eq. 3.10 for a feature at `p` in the camera frame.
pub fn angular_error(p: &Vector3<f64>) -> [f64; 2] {
    [f64::atan2(-p.y, p.z), f64::atan2(p.x, p.z)]
}

/// A rectangular field of view (a pinhole camera's image rectangle), kept as the tangents
/// of its half angles so that the test per feature needs no trigonometry.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub(crate) struct FieldOfView {
    half_tan: [f64; 2],
}

impl FieldOfView {
    /// From the full horizontal and vertical angles, radians (each below π).
    pub fn new(full_rad: [f64; 2]) -> Self {
        Self {
            half_tan: [(full_rad[0] / 2.0).tan(), (full_rad[1] / 2.0).tan()],
        }
    }

    /// Whether `p` (camera frame) is in view: in front of the camera, inside both angles.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        p.z > 0.0 && p.x.abs() <= p.z * self.half_tan[0] && p.y.abs() <= p.z * self.half_tan[1]
    }
}

/// Whether `p` (camera frame) lies inside a rectangular field of view of full angles `fov`.
pub fn in_field_of_view(p: &Vector3<f64>, fov_rad: &[f64; 2]) -> bool {
    FieldOfView::new(*fov_rad).contains(p)
}

/// Feature ids are small integers handed out in order; hashing them with SipHash would
/// dominate the update at 1000 features. Fibonacci hashing spreads them well enough.
#[derive(Default)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 = (self.0.rotate_left(8) ^ u64::from(*b)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u64(&mut self, n: u64) {
        self.0 = n.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
}

type IdMap<V> = HashMap<u64, V, BuildHasherDefault<IdHasher>>;

/// The gaze controller.
pub struct Controller {
    config: ControllerConfig,
    field_of_view: FieldOfView,
    dynamics: Dynamics,
    state: JointState,
    acceleration: [f64; 2],
    t_s: f64,
    steps_per_sample: u64,
    step_index: u64,
    /// When each active feature was first seen, and the sample it was last seen at.
    first_seen: IdMap<(f64, u64)>,
    sample_index: u64,
    delay_line: VecDeque<Vector2<f64>>,
    applied: Vector2<f64>,
    last_sample: Sample,
    visibility: Visibility,
    scratch: PolicyScratch,
    handover: HandoverState,
}

/// The hand-over policy's memory: the view it holds and the reference that moves toward it,
/// both as gaze angles per camera axis (`sign · q` of the joint that turns the camera about
/// that axis: a camera turn by θ adds θ), rad. `None` before the first sample.
#[derive(Default)]
struct HandoverState {
    target: Option<Vector2<f64>>,
    reference: Vector2<f64>,
    scratch: policy::HandoverScratch,
}

impl HandoverState {
    /// The torque of one sample (module doc of [`policy`]): a new view chosen if one beats
    /// the held one, the reference moved toward it by at most `max_rate · period`, and the
    /// springs' full stiffness pulling the camera toward the reference.
    #[allow(clippy::too_many_arguments)]
    fn torque(
        &mut self,
        handover: &policy::Handover,
        scratch: &mut PolicyScratch,
        visibility: &Visibility,
        gaze: Vector2<f64>,
        stiffness: [f64; 2],
        onset: f64,
        period_s: f64,
    ) -> Vector2<f64> {
        scratch.positions.clear();
        scratch.infos.clear();
        for f in &scratch.acting {
            scratch.positions.push(f.position);
            scratch.infos.push(policy::stereo_information(
                &f.position,
                handover.information.baseline_m,
            ));
        }
        let target = *self.target.get_or_insert_with(|| {
            self.reference = gaze;
            gaze
        });
        if let Some(offset) = policy::handover_choice(
            handover,
            &scratch.positions,
            &scratch.infos,
            visibility,
            &(target - gaze),
            &mut self.scratch,
        ) {
            self.target = Some(gaze + offset);
        }
        let to_target = self.target.unwrap_or(gaze) - self.reference;
        let reach = handover.max_rate_rad_s * period_s;
        self.reference += if to_target.norm() > reach {
            to_target * (reach / to_target.norm())
        } else {
            to_target
        };
        let error = self.reference - gaze;
        Vector2::new(
            stiffness[0] * error.x * onset,
            stiffness[1] * error.y * onset,
        )
    }
}

/// A feature that acts under a policy other than the report's: where it is and what the
/// penalties that act leave of its torque per camera axis (β, γ and the onset).
#[derive(Clone, Copy, Debug)]
struct Acting {
    position: Vector3<f64>,
    /// Its angular errors (eq. 3.10), from the springs' pass.
    error: [f64; 2],
    gain: [f64; 2],
    /// Its entry in the recorded terms, when they are kept.
    term: Option<usize>,
}

/// The policies' per-sample work space, kept so that an update allocates nothing.
#[derive(Default)]
struct PolicyScratch {
    acting: Vec<Acting>,
    infos: Vec<Matrix6<f64>>,
    visibility: Vec<(f64, Vector2<f64>)>,
    plain: Vec<f64>,
    weights: Vec<f64>,
    positions: Vec<Vector3<f64>>,
    bearings: Vec<Vector2<f64>>,
}

impl PolicyScratch {
    /// The information policy's torque (module doc of [`policy`]), and each acting
    /// feature's share written into `terms`.
    fn information_torque(
        &mut self,
        info: &policy::Information,
        visibility: &Visibility,
        stiffness_per_feature: [f64; 2],
        mut terms: Option<&mut Vec<FeatureTerm>>,
    ) -> Vector2<f64> {
        self.infos.clear();
        self.visibility.clear();
        self.plain.clear();
        for f in &self.acting {
            self.infos
                .push(policy::stereo_information(&f.position, info.baseline_m));
            let at = visibility.at_error(&f.position, &f.error);
            self.plain.push(at.0);
            self.visibility.push(at);
        }
        let solved = policy::information_objective(
            &self.infos,
            &self.plain,
            info.prior,
            info.objective,
            &mut self.weights,
        );
        let mean_weight = self.weights.iter().sum::<f64>() / self.weights.len().max(1) as f64;
        let mut torque = Vector2::zeros();
        if solved.is_none() || !(mean_weight > 0.0) {
            return torque;
        }
        let h = visibility.half_angle_rad();
        for ((f, (_, dv)), w) in self.acting.iter().zip(&self.visibility).zip(&self.weights) {
            let share = w / mean_weight;
            let feature_torque = [0, 1]
                .map(|a| stiffness_per_feature[a] * h[a] * h[a] / 2.0 * share * dv[a] * f.gain[a]);
            torque += Vector2::from(feature_torque);
            if let (Some(t), Some(i)) = (terms.as_deref_mut(), f.term) {
                t[i].torque_n_m = feature_torque;
            }
        }
        torque
    }

    /// The coverage policy's image term `μ K ∂G/∂θ` (module doc of [`policy`]).
    fn coverage_torque(
        &mut self,
        coverage: &policy::Coverage,
        visibility: &Visibility,
        stiffness: [f64; 2],
        onset: f64,
    ) -> Vector2<f64> {
        self.positions.clear();
        self.bearings.clear();
        self.visibility.clear();
        for f in &self.acting {
            self.positions.push(f.position);
            self.bearings.push(Vector2::from(f.error));
            self.visibility
                .push(visibility.at_error(&f.position, &f.error));
        }
        match policy::coverage_objective(
            &self.positions,
            &self.bearings,
            &self.visibility,
            coverage.epsilon_rad,
        ) {
            Some((_, gradient)) => Vector2::new(
                coverage.weight * stiffness[0] * gradient.x * onset,
                coverage.weight * stiffness[1] * gradient.y * onset,
            ),
            None => Vector2::zeros(),
        }
    }
}

/// The chain's geometry as a replayed recording's configuration carries it (a profile is
/// checked when it is parsed): finite, with unit axes and a unit rotation. A rotation with a
/// component of 1e308 made every setpoint NaN on replay (found by the campaign).
fn check_geometry(pan_tilt: &PanTilt) -> Result<(), ControllerError> {
    let zero = &pan_tilt.chain.base_from_camera_zero;
    let q = zero.rotation.quaternion();
    let unit = |norm: f64| (norm - 1.0).abs() <= 1e-9;
    let numbers = zero.translation.vector.iter().chain(q.coords.iter()).chain(
        pan_tilt
            .chain
            .joints
            .iter()
            .flat_map(|j| j.axis.iter().chain(j.point.iter())),
    );
    for &value in numbers {
        if !value.is_finite() {
            return Err(ControllerError::Parameter {
                field: "pan_tilt.chain",
                value,
                reason: "the chain's transforms, axes and points must be finite",
            });
        }
    }
    if !unit(q.norm()) {
        return Err(ControllerError::Parameter {
            field: "pan_tilt.chain.base_from_camera_zero.rotation",
            value: q.norm(),
            reason: "must be a unit quaternion (its norm is the value)",
        });
    }
    for joint in &pan_tilt.chain.joints {
        if !unit(joint.axis.norm()) {
            return Err(ControllerError::Parameter {
                field: "pan_tilt.chain.joints.axis",
                value: joint.axis.norm(),
                reason: "must be a unit vector (its norm is the value)",
            });
        }
    }
    Ok(())
}

/// A policy's parameters as a replayed configuration carries them (an experiment file is
/// checked when it is parsed): finite, and positive where they divide or regularise.
fn check_policy(policy: &Policy) -> Result<(), ControllerError> {
    let numbers: &[(&'static str, f64, bool)] = match policy {
        Policy::Report => &[],
        Policy::Information(i) => &[
            ("policy.baseline_m", i.baseline_m, true),
            ("policy.prior", i.prior, true),
        ],
        Policy::Coverage(c) => &[
            ("policy.weight", c.weight, false),
            ("policy.epsilon_rad", c.epsilon_rad, true),
        ],
        Policy::Handover(h) => &[
            (
                "policy.information.baseline_m",
                h.information.baseline_m,
                true,
            ),
            ("policy.information.prior", h.information.prior, true),
            ("policy.margin", h.margin, false),
            ("policy.search_rad", h.search_rad, true),
            ("policy.max_rate_rad_s", h.max_rate_rad_s, true),
        ],
    };
    if let Policy::Handover(h) = policy {
        if !(h.search_rad <= std::f64::consts::FRAC_PI_2) {
            return Err(ControllerError::Parameter {
                field: "policy.search_rad",
                value: h.search_rad,
                reason: "must be at most π/2",
            });
        }
        if !(1..=policy::MAX_SEARCH_STEPS).contains(&h.search_steps) {
            return Err(ControllerError::Parameter {
                field: "policy.search_steps",
                value: h.search_steps as f64,
                reason: "must be between 1 and 31",
            });
        }
    }
    for &(field, value, positive) in numbers {
        let ok = value.is_finite() && (value > 0.0 || (!positive && value == 0.0));
        if !ok {
            return Err(ControllerError::Parameter {
                field,
                value,
                reason: if positive {
                    "must be positive"
                } else {
                    "must be zero or positive"
                },
            });
        }
    }
    Ok(())
}

impl Controller {
    /// Builds the controller for `pan_tilt` with the camera inertia `inertia_kg_m2` (about
    /// the camera axes through the joint centre).
    pub fn new(
        config: ControllerConfig,
        pan_tilt: PanTilt,
        inertia_kg_m2: [f64; 3],
    ) -> Result<Self, ControllerError> {
        let check = |field, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(ControllerError::Parameter {
                    field,
                    value,
                    reason: "must be positive",
                })
            }
        };
        check("step_s", config.step_s)?;
        if !STEP_RANGE_S.contains(&config.step_s) {
            return Err(ControllerError::Parameter {
                field: "step_s",
                value: config.step_s,
                reason: "must be between 1e-5 and 0.05 s",
            });
        }
        if config.max_features > MAX_FEATURES {
            return Err(ControllerError::Parameter {
                field: "max_features",
                value: config.max_features as f64,
                reason: "must be at most 100000",
            });
        }
        if let Timing::SampleAndHold { delay_periods, .. } = config.timing
            && delay_periods > MAX_DELAY_PERIODS
        {
            return Err(ControllerError::Parameter {
                field: "delay_periods",
                value: delay_periods as f64,
                reason: "must be at most 100 perception periods",
            });
        }
        // Every number the dynamics divide or multiply by (a recorded configuration on
        // replay is checked here too: a NaN there made the replay NaN, not an error).
        for (field, value) in [
            ("damping_n_m_s_rad[0]", config.tuning.damping_n_m_s_rad[0]),
            ("damping_n_m_s_rad[1]", config.tuning.damping_n_m_s_rad[1]),
            ("damping_compensation[0]", config.damping_compensation[0]),
            ("damping_compensation[1]", config.damping_compensation[1]),
            ("inertia_kg_m2[0]", inertia_kg_m2[0]),
            ("inertia_kg_m2[1]", inertia_kg_m2[1]),
            ("inertia_kg_m2[2]", inertia_kg_m2[2]),
        ] {
            check(field, value)?;
        }
        for (field, value) in [
            ("initial_angles_rad[0]", config.initial_angles_rad[0]),
            ("initial_angles_rad[1]", config.initial_angles_rad[1]),
        ] {
            if !(value.abs() <= std::f64::consts::TAU) {
                return Err(ControllerError::Parameter {
                    field,
                    value,
                    reason: "must be an angle within one turn",
                });
            }
        }
        check_geometry(&pan_tilt)?;
        check_policy(&config.policy)?;
        if let Some(engage) = &config.engage
            && engage.full >= engage.below
        {
            return Err(ControllerError::Parameter {
                field: "engage.full",
                value: engage.full as f64,
                reason: "must be below engage.below",
            });
        }
        check("stiffness_n_m_rad[0]", config.tuning.stiffness_n_m_rad[0])?;
        check("stiffness_n_m_rad[1]", config.tuning.stiffness_n_m_rad[1])?;
        check("max_features", config.max_features as f64)?;
        if let Timing::SampleAndHold { rate_hz, .. } = config.timing {
            check("perception_rate_hz", rate_hz)?;
        }
        let steps_per_sample =
            config
                .timing
                .steps_per_sample(config.step_s)
                .ok_or(ControllerError::Parameter {
                    field: "perception_rate_hz",
                    value: config.step_s,
                    reason: "the perception period must be a whole number of integration steps",
                })?;
        let joint_damping = config.joint_damping(&pan_tilt);
        let delay = match config.timing {
            Timing::Continuous => 0,
            Timing::SampleAndHold { delay_periods, .. } => delay_periods,
        };
        let state = JointState {
            q: config.initial_angles_rad,
            qd: [0.0; 2],
        };
        Ok(Self {
            dynamics: Dynamics {
                pan_tilt,
                inertia: Matrix3::from_diagonal(&Vector3::from(inertia_kg_m2)),
                joint_damping,
            },
            state,
            acceleration: [0.0; 2],
            t_s: 0.0,
            steps_per_sample,
            step_index: 0,
            first_seen: IdMap::default(),
            sample_index: 0,
            delay_line: std::iter::repeat_n(Vector2::zeros(), delay).collect(),
            applied: Vector2::zeros(),
            last_sample: Sample::default(),
            field_of_view: FieldOfView::new(config.field_of_view_rad),
            visibility: Visibility::from_field_of_view(config.field_of_view_rad),
            scratch: PolicyScratch::default(),
            handover: HandoverState::default(),
            config,
        })
    }

    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    pub fn pan_tilt(&self) -> &PanTilt {
        &self.dynamics.pan_tilt
    }

    /// Joint damping actually used (compensation included), per joint.
    pub fn joint_damping(&self) -> [f64; 2] {
        self.dynamics.joint_damping
    }

    /// Time of the controller, seconds since the start of the run.
    pub fn time_s(&self) -> f64 {
        self.t_s
    }

    /// The current servo setpoints.
    pub fn setpoints(&self) -> [f64; 2] {
        self.state.q
    }

    /// Whether a perception sample is due before the next step.
    pub fn sample_due(&self) -> bool {
        self.step_index.is_multiple_of(self.steps_per_sample)
    }

    /// The spring torque, S and per-feature terms for features at the current setpoints.
    /// `terms`, when given, is cleared and filled with one entry per input feature.
    pub fn perceive(
        &mut self,
        features: &[FeatureInCamera],
        mut terms: Option<&mut Vec<FeatureTerm>>,
    ) -> Sample {
        let cfg = &self.config;
        let n = cfg.max_features as f64;
        let k = [
            cfg.tuning.stiffness_n_m_rad[0] / n,
            cfg.tuning.stiffness_n_m_rad[1] / n,
        ];
        let q = self.state.q;
        // Compound angle η of a feature per camera axis: the joint angle plus the error in
        // that joint's coordinates (eq. 3.14, generalised to any joint order and sign).
        let mut joint_of_axis = [(0.0, 1.0); 2];
        for (j, spec) in self.dynamics.pan_tilt.joints.iter().enumerate() {
            joint_of_axis[spec.role.camera_axis()] = (q[j], spec.sign);
        }
        self.sample_index += 1;
        let tick = self.sample_index;
        let onset = if self.t_s + 1e-12 >= cfg.spring_onset_s {
            1.0
        } else {
            0.0
        };
        let mut torque = Vector2::zeros();
        let mut score = 0.0;
        let mut visible_count = 0;
        if let Some(t) = terms.as_deref_mut() {
            t.clear();
        }
        let springs = cfg.policy.is_report() || matches!(cfg.policy, Policy::Coverage(_));
        self.scratch.acting.clear();
        for f in features {
            let p = &f.position;
            let distance = p.norm();
            let visible = self.field_of_view.contains(p);
            let active = visible || !cfg.use_field_of_view;
            if visible {
                visible_count += 1;
                score += cfg.score_alpha.weight(distance);
            }
            if !active {
                if let Some(t) = terms.as_deref_mut() {
                    t.push(FeatureTerm::inactive(
                        f.id,
                        visible,
                        distance,
                        angular_error(p),
                    ));
                }
                continue;
            }
            let first = self.first_seen.entry(f.id).or_insert((self.t_s, tick));
            first.1 = tick;
            let age = self.t_s - first.0;
            let error = angular_error(p);
            let pen = &cfg.penalties;
            let alpha = pen.alpha.map_or(1.0, |a| a.weight(distance));
            let gamma = pen.gamma.map_or(1.0, |g| g.weight(age));
            let delta = pen.delta.map_or(1.0, |d| d.weight(distance));
            let mut beta = [1.0; 2];
            if let Some(b) = pen.beta {
                for axis in 0..2 {
                    let (q_j, sign) = joint_of_axis[axis];
                    beta[axis] = b.weight(q_j + sign * error[axis]);
                }
            }
            let (alpha, delta) = if springs {
                (alpha, delta)
            } else {
                // The information policy weighs distance itself (module doc of `policy`).
                self.scratch.acting.push(Acting {
                    position: *p,
                    error,
                    gain: [0, 1].map(|a| beta[a] * gamma * onset),
                    term: terms.as_deref().map(Vec::len),
                });
                (1.0, 1.0)
            };
            if matches!(cfg.policy, Policy::Coverage(_)) {
                self.scratch.acting.push(Acting {
                    position: *p,
                    error,
                    gain: [1.0; 2],
                    term: None,
                });
            }
            let common = alpha * gamma * delta * onset;
            let feature_torque = if springs {
                [
                    common * beta[0] * k[0] * error[0],
                    common * beta[1] * k[1] * error[1],
                ]
            } else {
                [0.0; 2]
            };
            torque.x += feature_torque[0];
            torque.y += feature_torque[1];
            if let Some(t) = terms.as_deref_mut() {
                t.push(FeatureTerm {
                    id: f.id,
                    visible,
                    active,
                    distance_m: distance,
                    error_rad: error,
                    age_s: age,
                    alpha,
                    beta,
                    gamma,
                    delta,
                    torque_n_m: feature_torque,
                });
            }
        }
        let gaze = joint_of_axis.map(|(q, sign)| sign * q);
        torque = self.policy_torque(torque, k, Vector2::from(gaze), onset, terms);
        // A feature's age resets when it leaves the field of view.
        self.first_seen.retain(|_, (_, last)| *last == tick);
        if let Some(engage) = &self.config.engage {
            torque *= engage.gate(visible_count);
        }
        self.delay_line.push_back(torque);
        self.applied = self.delay_line.pop_front().unwrap_or(torque);
        self.last_sample = Sample {
            t_s: self.t_s,
            torque_n_m: torque,
            score,
            visible: visible_count,
        };
        self.last_sample
    }

    /// The torque of the policy from the springs' pass (`springs`, the report's torque;
    /// the acting features in the scratch). `gaze`: the gaze angle per camera axis.
    fn policy_torque(
        &mut self,
        springs: Vector2<f64>,
        stiffness_per_feature: [f64; 2],
        gaze: Vector2<f64>,
        onset: f64,
        terms: Option<&mut Vec<FeatureTerm>>,
    ) -> Vector2<f64> {
        let cfg = &self.config;
        match &cfg.policy {
            Policy::Report => springs,
            Policy::Information(info) => self.scratch.information_torque(
                info,
                &self.visibility,
                stiffness_per_feature,
                terms,
            ),
            Policy::Coverage(coverage) => {
                springs
                    + self.scratch.coverage_torque(
                        coverage,
                        &self.visibility,
                        cfg.tuning.stiffness_n_m_rad,
                        onset,
                    )
            }
            Policy::Handover(handover) => self.handover.torque(
                handover,
                &mut self.scratch,
                &self.visibility,
                gaze,
                cfg.tuning.stiffness_n_m_rad,
                onset,
                self.steps_per_sample as f64 * cfg.step_s,
            ),
        }
    }

    /// Advances the virtual model by one integration step.
    pub fn step(&mut self) -> GazeState {
        let dt = self.config.step_s;
        if self.config.gaze_on {
            let torque = Vector3::new(self.applied.x, self.applied.y, 0.0);
            self.acceleration = self.dynamics.rk4_step(&mut self.state, &torque, dt);
        }
        self.step_index += 1;
        self.t_s = self.step_index as f64 * dt;
        self.gaze_state()
    }

    pub fn gaze_state(&self) -> GazeState {
        GazeState {
            t_s: self.t_s,
            joints: self.state,
            acceleration_rad_s2: self.acceleration,
            setpoints_rad: self.state.q,
            applied_torque_n_m: if self.config.gaze_on {
                self.applied
            } else {
                Vector2::zeros()
            },
            last_sample: self.last_sample,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::model::tests::{report_body, tilt_first_pan_tilt};
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn config(timing: Timing) -> ControllerConfig {
        let inertia = report_body().inertia_kg_m2();
        ControllerConfig {
            gaze_on: true,
            timing,
            step_s: 1e-3,
            max_features: 1,
            use_field_of_view: false,
            field_of_view_rad: [98f64.to_radians(), 73f64.to_radians()],
            spring_onset_s: 0.0,
            penalties: Penalties::NONE,
            score_alpha: Alpha::REPORT,
            tuning: Tuning::from_inertia(inertia, 6.18, FRAC_PI_2),
            damping_compensation: [1.0, 1.0],
            initial_angles_rad: [0.0, 0.0],
            policy: Policy::Report,
            engage: None,
        }
    }

    fn controller(cfg: ControllerConfig) -> Controller {
        Controller::new(
            cfg,
            tilt_first_pan_tilt(FRAC_PI_2),
            report_body().inertia_kg_m2(),
        )
        .unwrap()
    }

    /// The controller in closed loop on world-fixed points (neutral-camera coordinates) for
    /// `seconds`, seeing those inside the field of view as a tracker would; the final
    /// (tilt, pan) in degrees.
    fn settle(policy: Policy, world: &[Vector3<f64>], seconds: f64) -> [f64; 2] {
        settle_engaged(policy, None, world, seconds)
    }

    fn settle_engaged(
        policy: Policy,
        engage: Option<policy::Engage>,
        world: &[Vector3<f64>],
        seconds: f64,
    ) -> [f64; 2] {
        closed_loop(policy, engage, world, seconds, |_, _| {})
            .setpoints()
            .map(f64::to_degrees)
    }

    /// The closed loop of [`settle`]; `watch` sees every step's state and, after each
    /// sample, how many features were in view.
    fn closed_loop(
        policy: Policy,
        engage: Option<policy::Engage>,
        world: &[Vector3<f64>],
        seconds: f64,
        mut watch: impl FnMut(&GazeState, Option<usize>),
    ) -> Controller {
        let mut cfg = config(Timing::SampleAndHold {
            rate_hz: 20.0,
            delay_periods: 1,
        });
        cfg.max_features = 25;
        cfg.use_field_of_view = true;
        cfg.policy = policy;
        cfg.engage = engage;
        let mut c = controller(cfg);
        let fov = FieldOfView::new(c.config().field_of_view_rad);
        for _ in 0..(seconds * 1e3) as usize {
            let mut in_view = None;
            if c.sample_due() {
                let camera = c.pan_tilt().chain.base_from_camera(&c.setpoints());
                let seen: Vec<_> = (0..world.len() as u64)
                    .map(|id| FeatureInCamera {
                        id,
                        position: camera
                            .inverse_transform_point(&world[id as usize].into())
                            .coords,
                    })
                    .filter(|f| fov.contains(&f.position))
                    .collect();
                in_view = Some(seen.len());
                c.perceive(&seen, None);
            }
            let state = c.step();
            watch(&state, in_view);
        }
        c
    }

    /// Points on a square grid of `side` points, `size_m` wide, centred at `yaw_deg` (pan
    /// direction, positive to the camera's right) and `distance_m`.
    fn patch(yaw_deg: f64, distance_m: f64, size_m: f64, side: usize) -> Vec<Vector3<f64>> {
        let yaw = yaw_deg.to_radians();
        let centre = Vector3::new(yaw.sin(), 0.0, yaw.cos()) * distance_m;
        let across = Vector3::new(yaw.cos(), 0.0, -yaw.sin());
        let step = size_m / (side.max(2) - 1) as f64;
        (0..side * side)
            .map(|k| {
                let (i, j) = ((k % side) as f64, (k / side) as f64);
                let offset = -size_m / 2.0;
                centre + across * (offset + step * i) + Vector3::y() * (offset + step * j)
            })
            .collect()
    }

    /// Information turns toward near, spread points rather than a dense far patch that
    /// the report's springs, counting features, follow.
    #[test]
    fn information_turns_toward_near_spread_points() {
        let mut world = patch(20.0, 6.0, 0.3, 5);
        for (yaw, d) in [(-35.0, 1.5), (-25.0, 2.5), (-15.0, 1.8), (-30.0, 2.0)] {
            world.extend(patch(yaw, d, 0.8, 2));
        }
        let report = settle(Policy::Report, &world, 6.0);
        let information = Policy::Information(policy::Information {
            objective: policy::Objective::Pose,
            baseline_m: 0.11,
            prior: 1e-3,
        });
        let turned = settle(information, &world, 6.0);
        // Where the pan ends against the two groups' directions (the near points' mean yaw
        // is −26.25°, the patch's +20°).
        let nearer_spread = |pan: f64| (pan + 26.25).abs() < (pan - 20.0).abs();
        assert!(
            !nearer_spread(report[1]),
            "the springs follow the patch: {report:?}"
        );
        assert!(
            nearer_spread(turned[1]),
            "information: {turned:?} (report {report:?})"
        );
    }

    use policy::test_handover as handover;

    /// The hand-over holds a view that nothing beats by its margin — exactly still, as the
    /// baseline — and turns toward a patch the view holds at its edge, no faster than its
    /// rate cap; a turn on which fewer than `min_tracks` stay in view is not taken.
    #[test]
    fn handover_holds_a_good_view_and_turns_under_its_rate_cap() {
        let centred = patch(0.0, 3.0, 1.0, 5);
        let held = settle(Policy::Handover(handover(1.0, 15)), &centred, 4.0);
        assert_eq!(held, [0.0, 0.0], "{held:?}");

        // A lone patch at 38° of the 49° half angle. (Points in a second direction, even
        // far ones, would hold the view: they constrain the rotation the patch leaves
        // open, worth more than centring it.)
        let world = patch(38.0, 3.0, 0.6, 5);
        let mut fastest: f64 = 0.0;
        let mut fewest = usize::MAX;
        let c = closed_loop(
            Policy::Handover(handover(1.0, 15)),
            None,
            &world,
            6.0,
            |state, in_view| {
                fastest = fastest.max(state.joints.qd[0].hypot(state.joints.qd[1]));
                fewest = fewest.min(in_view.unwrap_or(usize::MAX));
            },
        );
        let pan = c.setpoints()[1].to_degrees();
        eprintln!("hand-over: pan {pan:.1}°, fastest {fastest:.3} rad/s, fewest {fewest} in view");
        assert!(pan > 10.0, "the hand-over turned toward the patch: {pan}°");
        // The reference moves at 0.3 rad/s; the model follows it with a lag, not faster
        // by more than its overshoot.
        assert!(fastest < 0.3 * 1.25, "{fastest} rad/s");
        assert!(fewest >= 15, "{fewest} features in view at the fewest");

        // A patch at the very edge and one point at the other: centring the patch loses
        // the point on the way. With all 26 asked to stay the view is kept; with 25 the
        // gaze turns.
        let edge = policy::edge_and_lone_point();
        let kept = settle(Policy::Handover(handover(1.0, 26)), &edge, 4.0);
        assert_eq!(kept, [0.0, 0.0], "{kept:?}");
        let turned = settle(Policy::Handover(handover(1.0, 25)), &edge, 4.0);
        assert!(turned[1] > 10.0, "{turned:?}");
    }

    /// Coverage turns from the cluster the springs hold toward the middle of two clusters.
    #[test]
    fn coverage_turns_toward_the_middle_of_two_clusters() {
        let mut world = patch(0.0, 3.0, 0.4, 5);
        world.extend(patch(40.0, 3.0, 0.4, 2));
        let report = settle(Policy::Report, &world, 6.0);
        let coverage = Policy::Coverage(policy::Coverage {
            weight: 0.2,
            epsilon_rad: 0.05,
        });
        let turned = settle(coverage, &world, 6.0);
        // The middle of the two is 20°; the springs end at the clusters' mean (about 5°).
        assert!(
            report[1] < 10.0,
            "the springs stay near the big cluster: {report:?}"
        );
        assert!(
            turned[1] > report[1] + 5.0 && turned[1] < 35.0,
            "coverage: {turned:?} (report {report:?})"
        );
    }

    /// With `engage`, a view holding at least `below` features leaves the gaze where it is;
    /// one that runs short turns it as without.
    #[test]
    fn engage_holds_the_gaze_until_the_view_runs_short() {
        let engage = Some(policy::Engage {
            below: 20,
            full: 10,
        });
        let full_view = patch(20.0, 3.0, 0.6, 5);
        assert_eq!(
            settle_engaged(Policy::Report, engage, &full_view, 3.0),
            [0.0, 0.0]
        );
        let short_view = patch(20.0, 3.0, 0.6, 3);
        let turned = settle_engaged(Policy::Report, engage, &short_view, 3.0);
        assert!(turned[1] > 15.0, "{turned:?}");
    }

    #[test]
    fn angular_error_signs_follow_eq_3_10() {
        let e = angular_error(&Vector3::new(1.0, 1.0, 1.0));
        assert!((e[0] + FRAC_PI_2 / 2.0).abs() < 1e-12 && (e[1] - FRAC_PI_2 / 2.0).abs() < 1e-12);
    }

    #[test]
    fn field_of_view_corner_is_the_reports_single_feature() {
        // (4.02, 2.58, 3.5) is "just within" 98° × 73° (report §4.2.1).
        let fov = [98f64.to_radians(), 73f64.to_radians()];
        assert!(in_field_of_view(&Vector3::new(4.02, 2.58, 3.5), &fov));
        assert!(!in_field_of_view(&Vector3::new(4.1, 2.58, 3.5), &fov));
        assert!(!in_field_of_view(&Vector3::new(0.0, 0.0, -1.0), &fov));
    }

    #[test]
    fn torque_is_normalised_by_n() {
        let mut cfg = config(Timing::Continuous);
        cfg.max_features = 4;
        let k = cfg.tuning.stiffness_n_m_rad;
        let mut c = controller(cfg);
        let f = FeatureInCamera {
            id: 7,
            position: Vector3::new(1.0, 0.0, 1.0),
        };
        let s = c.perceive(&[f], None);
        assert!((s.torque_n_m.y - k[1] / 4.0 * FRAC_PI_2 / 2.0).abs() < 1e-12);
        assert_eq!(s.torque_n_m.x, 0.0);
    }

    #[test]
    fn sample_and_hold_delays_by_one_period() {
        let mut c = controller(config(Timing::SampleAndHold {
            rate_hz: 20.0,
            delay_periods: 1,
        }));
        let f = [FeatureInCamera {
            id: 1,
            position: Vector3::new(1.0, 0.0, 1.0),
        }];
        let mut samples = 0;
        for step in 0..120 {
            if c.sample_due() {
                c.perceive(&f, None);
                samples += 1;
            }
            let g = c.step();
            // The first 50 steps apply the torque of "before the run" (zero); then the
            // torque sampled at t = 0 is applied.
            if step < 50 {
                assert_eq!(g.applied_torque_n_m, Vector2::zeros(), "step {step}");
            } else {
                assert!(g.applied_torque_n_m.y > 0.0, "step {step}");
            }
        }
        assert_eq!(samples, 3);
    }

    #[test]
    fn gamma_age_resets_when_feature_leaves_view() {
        let mut cfg = config(Timing::Continuous);
        cfg.use_field_of_view = true;
        cfg.penalties.gamma = Some(Gamma { maturation_s: 1.0 });
        cfg.gaze_on = false;
        let mut c = controller(cfg);
        let inside = [FeatureInCamera {
            id: 3,
            position: Vector3::new(0.1, 0.0, 2.0),
        }];
        let outside = [FeatureInCamera {
            id: 3,
            position: Vector3::new(0.0, 0.0, -2.0),
        }];
        let mut terms = Vec::new();
        for _ in 0..500 {
            c.perceive(&inside, Some(&mut terms));
            c.step();
        }
        assert!((terms[0].age_s - 0.499).abs() < 1e-9 && (terms[0].gamma - 0.499).abs() < 1e-9);
        c.perceive(&outside, Some(&mut terms));
        c.step();
        c.perceive(&inside, Some(&mut terms));
        assert_eq!(terms[0].age_s, 0.0);
    }

    #[test]
    fn gaze_off_holds_the_initial_setpoints() {
        let mut cfg = config(Timing::Continuous);
        cfg.gaze_on = false;
        cfg.initial_angles_rad = [0.2, 0.2];
        let mut c = controller(cfg);
        let f = [FeatureInCamera {
            id: 1,
            position: Vector3::new(1.0, 1.0, 1.0),
        }];
        for _ in 0..100 {
            c.perceive(&f, None);
            c.step();
        }
        assert_eq!(c.setpoints(), [0.2, 0.2]);
    }

    #[test]
    fn beta_uses_compound_angle() {
        let mut cfg = config(Timing::Continuous);
        cfg.penalties.beta = Some(Beta {
            limit_rad: FRAC_PI_2,
        });
        cfg.initial_angles_rad = [0.0, 1.0];
        let mut c = controller(cfg);
        // A feature 0.6 rad further along pan: η = 1.6 > π/2, so β_y = 0.
        let f = FeatureInCamera {
            id: 1,
            position: Vector3::new(0.6f64.sin(), 0.0, 0.6f64.cos()),
        };
        let mut terms = Vec::new();
        c.perceive(&[f], Some(&mut terms));
        assert_eq!(terms[0].beta[1], 0.0);
        assert_eq!(terms[0].beta[0], 1.0);
    }

    #[test]
    fn rejects_a_period_that_is_not_whole_steps() {
        let mut cfg = config(Timing::SampleAndHold {
            rate_hz: 30.0,
            delay_periods: 1,
        });
        cfg.step_s = 1e-3;
        assert!(
            Controller::new(cfg, tilt_first_pan_tilt(1.0), report_body().inertia_kg_m2()).is_err()
        );
    }

    /// A replayed configuration's chain with a rotation component of 1e308 (the campaign's
    /// mutation) or a non-finite point is refused, naming the part; the shipped one is not.
    #[test]
    fn rejects_a_chain_that_is_not_rigid() {
        let build = |pan_tilt: PanTilt| {
            Controller::new(
                config(Timing::Continuous),
                pan_tilt,
                report_body().inertia_kg_m2(),
            )
        };
        assert!(build(tilt_first_pan_tilt(FRAC_PI_2)).is_ok());
        let mut huge = tilt_first_pan_tilt(FRAC_PI_2);
        let mut q = *huge.chain.base_from_camera_zero.rotation.quaternion();
        q.coords[2] = 1e308;
        huge.chain.base_from_camera_zero.rotation = nalgebra::Unit::new_unchecked(q);
        let e = build(huge).err().expect("refused").to_string();
        assert!(
            e.contains("base_from_camera_zero.rotation") && e.contains("unit quaternion"),
            "{e}"
        );
        let mut nan = tilt_first_pan_tilt(FRAC_PI_2);
        nan.chain.joints[1].point.x = f64::NAN;
        let e = build(nan).err().expect("refused").to_string();
        assert!(e.contains("pan_tilt.chain") && e.contains("finite"), "{e}");
    }
}
