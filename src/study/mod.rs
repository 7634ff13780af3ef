//! The report's chapter-4 studies: the gaze controller on an ideal pan-tilt unit (the camera
//! is exactly where the setpoints put it, as in the report's 20-sim model) looking at a
//! scene while the base stands still or moves along a straight line with the sinusoidal
//! step profile of §4.5 (`s(τ) = L (τ − sin 2πτ / 2π)`, τ = (t − t₀) / T, T = L / v̄).
//!
//! A study runs once per base speed (one for static scenes, several for the velocity sweeps
//! of figures 4.52, 4.60 and 4.73) and yields a time series, one row per integration step,
//! and a summary of the response (final angles, peak speeds, settling time in a 2 % band,
//! overshoot, the score S of eq. 4.1). Time is the run's own, in seconds from zero; units
//! SI and radians.
//!
//! Rows and perception samples go to a [`Sink`]; [`recording::StudyRecorder`] is the sink
//! that writes them to MCAP.

pub mod recording;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::controller::{
    Controller, ControllerConfig, ControllerError, FeatureInCamera, FeatureTerm, GazeState,
    JointRole, PanTilt,
};
use crate::record::RecordError;
use crate::scene::{Scene, SceneSpec};

#[derive(Debug, thiserror::Error)]
pub enum StudyError {
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Where a study's output goes. A closure over rows is a sink that wants no features.
pub trait Sink {
    /// Whether the per-feature terms of the perception sample at `t_s` are wanted (they
    /// cost a little per feature, so a sink that records them at a lower rate says when).
    fn wants_features(&mut self, _t_s: f64) -> bool {
        false
    }

    /// The features of a perception sample (camera frame) and their terms, one per feature.
    fn features(
        &mut self,
        _t_s: f64,
        _features: &[FeatureInCamera],
        _terms: &[FeatureTerm],
    ) -> Result<(), RecordError> {
        Ok(())
    }

    /// One integration step.
    fn row(&mut self, row: &Row) -> Result<(), RecordError>;
}

impl<F: FnMut(&Row)> Sink for F {
    fn row(&mut self, row: &Row) -> Result<(), RecordError> {
        self(row);
        Ok(())
    }
}

/// How the base moves.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum Motion {
    /// The base stands at `position_m` for `duration_s`.
    Static {
        position_m: Vector3<f64>,
        duration_s: f64,
    },
    /// From `start_m` to `end_m` starting at `start_s`, once per average speed, then
    /// `after_s` standing at the end.
    Line {
        start_m: Vector3<f64>,
        end_m: Vector3<f64>,
        start_s: f64,
        speeds_m_s: Vec<f64>,
        after_s: f64,
    },
}

impl Motion {
    /// The speeds to run: `None` for a static base.
    pub fn speeds(&self) -> Vec<Option<f64>> {
        match self {
            Motion::Static { .. } => vec![None],
            Motion::Line { speeds_m_s, .. } => speeds_m_s.iter().map(|v| Some(*v)).collect(),
        }
    }

    /// Run duration for one speed.
    pub fn duration_s(&self, speed: Option<f64>) -> f64 {
        match (self, speed) {
            (Motion::Static { duration_s, .. }, _) => *duration_s,
            (
                Motion::Line {
                    start_m,
                    end_m,
                    start_s,
                    after_s,
                    ..
                },
                Some(v),
            ) => start_s + (end_m - start_m).norm() / v + after_s,
            (Motion::Line { .. }, None) => 0.0,
        }
    }

    /// Base position and distance travelled along the stroke at `t_s`.
    pub(crate) fn base_at(&self, t_s: f64, speed: Option<f64>) -> (Vector3<f64>, f64) {
        match (self, speed) {
            (Motion::Static { position_m, .. }, _) => (*position_m, 0.0),
            (
                Motion::Line {
                    start_m,
                    end_m,
                    start_s,
                    ..
                },
                Some(v),
            ) => {
                let length = (end_m - start_m).norm();
                let period = length / v;
                let tau = ((t_s - start_s) / period).clamp(0.0, 1.0);
                let s =
                    length * (tau - (std::f64::consts::TAU * tau).sin() / std::f64::consts::TAU);
                (start_m + (end_m - start_m) * (s / length), s)
            }
            (Motion::Line { start_m, .. }, None) => (*start_m, 0.0),
        }
    }

    /// Whether the base is moving (between start and arrival) at `t_s`.
    pub fn moving(&self, t_s: f64, speed: Option<f64>) -> bool {
        match (self, speed) {
            (
                Motion::Line {
                    start_m,
                    end_m,
                    start_s,
                    ..
                },
                Some(v),
            ) => t_s >= *start_s && t_s <= start_s + (end_m - start_m).norm() / v,
            _ => false,
        }
    }
}

/// A fully specified study.
#[derive(Clone, Debug, Serialize)]
pub struct Study {
    pub name: String,
    pub description: String,
    pub seed: u64,
    pub pan_tilt: PanTilt,
    pub inertia_kg_m2: [f64; 3],
    pub controller: ControllerConfig,
    pub scene: SceneSpec,
    pub motion: Motion,
    /// The experiment file and the profile it names (attached to recordings).
    #[serde(skip)]
    pub sources: Vec<crate::record::header::SourceFile>,
}

/// One row of the time series.
#[derive(Clone, Copy, Debug)]
pub struct Row {
    pub base_m: Vector3<f64>,
    pub stroke_m: f64,
    pub moving: bool,
    pub gaze: GazeState,
}

/// A value per joint, by role.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct PerJoint {
    pub pan: f64,
    pub tilt: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Final {
    pub pan_rad: f64,
    pub tilt_rad: f64,
    pub visible: usize,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Score {
    /// S at the last perception sample.
    pub r#final: f64,
    /// Mean of S over all perception samples (time average).
    pub mean: f64,
    pub max: f64,
    /// ∫ S ds / L over the stroke (what figures 4.53, 4.61 and 4.74 plot against stroke
    /// distance); `null` for a static base.
    pub mean_over_stroke: Option<f64>,
}

/// Summary of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StudySummary {
    pub base_speed_m_s: Option<f64>,
    pub duration_s: f64,
    pub r#final: Final,
    /// The angle of largest magnitude over the run, and when it occurred.
    pub peak_rad: PerJoint,
    pub peak_time_s: PerJoint,
    pub max_speed_rad_s: PerJoint,
    pub max_acceleration_rad_s2: PerJoint,
    /// From the spring onset until the angle stays within 2 % of its total change.
    pub settling_time_s: PerJoint,
    /// Largest excursion past the final angle, as a fraction of the total change.
    pub overshoot_frac: PerJoint,
    pub score: Score,
}

/// Runs the study once for each base speed. `seed` and `gaze_on` are already folded into
/// `study`. `sink` receives every row (speed index, row) as it is produced.
pub fn run(
    study: &Study,
    sink: &mut dyn FnMut(usize, &Row),
) -> Result<Vec<StudySummary>, StudyError> {
    let scene = study.scene.generate(study.seed);
    study
        .motion
        .speeds()
        .into_iter()
        .enumerate()
        .map(|(i, speed)| run_one(study, &scene, speed, &mut |row: &Row| sink(i, row)))
        .collect()
}

/// Runs the study at one base speed.
pub fn run_one(
    study: &Study,
    scene: &Scene,
    speed: Option<f64>,
    sink: &mut dyn Sink,
) -> Result<StudySummary, StudyError> {
    let mut controller = Controller::new(
        study.controller.clone(),
        study.pan_tilt.clone(),
        study.inertia_kg_m2,
    )?;
    let duration = study.motion.duration_s(speed);
    let steps = (duration / study.controller.step_s).round() as u64;
    let mut features = Vec::with_capacity(scene.features.len());
    let mut terms = Vec::new();
    let mut metrics = Metrics::new(study.controller.spring_onset_s, controller.setpoints());
    // The base where the step starts: the previous step's end (the motion is evaluated
    // once per step).
    let (mut base, mut stroke) = study.motion.base_at(0.0, speed);
    let mut moving = study.motion.moving(0.0, speed);
    for _ in 0..steps {
        if controller.sample_due() {
            let camera_from_world =
                world_from_camera(&study.pan_tilt, &base, &controller.setpoints()).inverse();
            features.clear();
            features.extend(scene.features.iter().map(|f| {
                FeatureInCamera {
                    id: f.id,
                    position: camera_from_world
                        .transform_point(&f.position_in_world.into())
                        .coords,
                }
            }));
            let t_s = controller.time_s();
            let wanted = sink.wants_features(t_s);
            let sample = controller.perceive(&features, wanted.then_some(&mut terms));
            if wanted {
                sink.features(t_s, &features, &terms)?;
            }
            metrics.sample(sample.score, stroke, moving);
        }
        let gaze = controller.step();
        (base, stroke) = study.motion.base_at(gaze.t_s, speed);
        moving = study.motion.moving(gaze.t_s, speed);
        let row = Row {
            base_m: base,
            stroke_m: stroke,
            moving,
            gaze,
        };
        metrics.row(&row);
        sink.row(&row)?;
    }
    Ok(metrics.summary(&study.pan_tilt, speed, duration, &study.motion))
}

/// The camera pose for a base at `base_m` (no base rotation in the studies) and joint angles.
pub fn world_from_camera(
    pan_tilt: &PanTilt,
    base_m: &Vector3<f64>,
    q: &[f64; 2],
) -> Isometry3<f64> {
    Isometry3::from_parts(Translation3::from(*base_m), UnitQuaternion::identity())
        * pan_tilt.chain.base_from_camera(q)
}

/// Accumulates what the summary needs.
struct Metrics {
    onset_s: f64,
    initial: [f64; 2],
    times: Vec<f64>,
    angles: Vec<[f64; 2]>,
    max_speed: [f64; 2],
    max_accel: [f64; 2],
    scores: Vec<f64>,
    last_visible: usize,
    /// (stroke at the previous moving sample, ∫ S ds so far).
    stroke_integral: Option<(f64, f64)>,
}

impl Metrics {
    fn new(onset_s: f64, initial: [f64; 2]) -> Self {
        Self {
            onset_s,
            initial,
            times: Vec::new(),
            angles: Vec::new(),
            max_speed: [0.0; 2],
            max_accel: [0.0; 2],
            scores: Vec::new(),
            last_visible: 0,
            stroke_integral: None,
        }
    }

    fn sample(&mut self, score: f64, stroke: f64, moving: bool) {
        self.scores.push(score);
        if moving {
            let (last, sum) = self.stroke_integral.unwrap_or((stroke, 0.0));
            self.stroke_integral = Some((stroke, sum + score * (stroke - last)));
        }
    }

    fn row(&mut self, row: &Row) {
        let g = &row.gaze;
        self.times.push(g.t_s);
        self.angles.push(g.setpoints_rad);
        for j in 0..2 {
            self.max_speed[j] = self.max_speed[j].max(g.joints.qd[j].abs());
            self.max_accel[j] = self.max_accel[j].max(g.acceleration_rad_s2[j].abs());
        }
        self.last_visible = g.last_sample.visible;
    }

    fn summary(
        &self,
        pan_tilt: &PanTilt,
        speed: Option<f64>,
        duration: f64,
        motion: &Motion,
    ) -> StudySummary {
        let last = self.angles.last().copied().unwrap_or(self.initial);
        let mut settling = [0.0; 2];
        let mut overshoot = [0.0; 2];
        let mut peak = [0.0f64; 2];
        let mut peak_time = [0.0; 2];
        for j in 0..2 {
            for (t, q) in self.times.iter().zip(&self.angles) {
                if q[j].abs() > peak[j].abs() {
                    peak[j] = q[j];
                    peak_time[j] = *t;
                }
            }
            let change = last[j] - self.initial[j];
            if change.abs() < 1e-9 {
                continue;
            }
            let band = 0.02 * change.abs();
            let last_outside = self
                .times
                .iter()
                .zip(&self.angles)
                .filter(|(_, q)| (q[j] - last[j]).abs() > band)
                .map(|(t, _)| *t)
                .fold(self.onset_s, f64::max);
            settling[j] = last_outside - self.onset_s;
            let past = self
                .angles
                .iter()
                .map(|q| (q[j] - last[j]) * change.signum())
                .fold(0.0, f64::max);
            overshoot[j] = past / change.abs();
        }
        let by_role = |v: [f64; 2]| PerJoint {
            pan: v[pan_tilt.joint(JointRole::Pan)],
            tilt: v[pan_tilt.joint(JointRole::Tilt)],
        };
        let n = self.scores.len().max(1) as f64;
        let mean_over_stroke = match motion {
            Motion::Line { start_m, end_m, .. } => self
                .stroke_integral
                .map(|(_, sum)| sum / (end_m - start_m).norm()),
            Motion::Static { .. } => None,
        };
        StudySummary {
            base_speed_m_s: speed,
            duration_s: duration,
            r#final: Final {
                pan_rad: last[pan_tilt.joint(JointRole::Pan)],
                tilt_rad: last[pan_tilt.joint(JointRole::Tilt)],
                visible: self.last_visible,
            },
            peak_rad: by_role(peak),
            peak_time_s: by_role(peak_time),
            max_speed_rad_s: by_role(self.max_speed),
            max_acceleration_rad_s2: by_role(self.max_accel),
            settling_time_s: by_role(settling),
            overshoot_frac: by_role(overshoot),
            score: Score {
                r#final: self.scores.last().copied().unwrap_or(0.0),
                mean: self.scores.iter().sum::<f64>() / n,
                max: self.scores.iter().copied().fold(0.0, f64::max),
                mean_over_stroke,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sinusoidal_step_profile_has_the_average_speed() {
        let m = Motion::Line {
            start_m: Vector3::new(-17.0, 0.0, 0.0),
            end_m: Vector3::new(17.0, 0.0, 0.0),
            start_s: 1.25,
            speeds_m_s: vec![0.5],
            after_s: 1.0,
        };
        let v = Some(0.5);
        assert_eq!(m.duration_s(v), 1.25 + 68.0 + 1.0);
        assert_eq!(m.base_at(0.0, v).0.x, -17.0);
        // Midway at t₀ + T/2 (the report: under the cloud at t = 35.25 s).
        assert!(m.base_at(35.25, v).0.x.abs() < 1e-12);
        assert!((m.base_at(69.25, v).0.x - 17.0).abs() < 1e-12);
        // Peak speed of the profile is twice the average, at the midpoint.
        let h = 1e-5;
        let speed = (m.base_at(35.25 + h, v).1 - m.base_at(35.25 - h, v).1) / (2.0 * h);
        assert!((speed - 1.0).abs() < 1e-6);
    }
}
