//! A study's recording: the [`Sink`] that writes a chapter-4 study to MCAP, so that the
//! report's figures can be looked at in Foxglove and re-plotted from the file.
//!
//! Topics: `/gaze/state` (every integration step: angles, rates, accelerations, setpoints,
//! applied and sampled spring torque, S), `/study/base` (every step: base position, stroke,
//! moving), `/tf` (every step: world → base → first joint → second joint → cam0, the
//! joint frames named by role), `/gaze/features` (perception samples, at most
//! `FEATURES_RATE_HZ`: every visible or acting feature with α β γ δ, age and torque), and
//! `/events` (run started and finished). The run's clock is the study's time from zero.
//!
//! Metadata: `gaze` (tool version, git revision, seed, backend, start wall time, study,
//! gaze on/off, base speed) and `gaze.config` (the resolved study as JSON); the experiment
//! and profile files are attached verbatim.

use std::collections::BTreeMap;
use std::path::Path;

use nalgebra::Isometry3;

use super::{Row, Sink, Study, StudyError, StudySummary};
use crate::controller::{FeatureInCamera, FeatureTerm, JointRole};
use crate::record::header::{Provenance, write_run_header};
use crate::record::messages::{
    EventKind, FeatureRecord, Features, FrameTransforms, GazeState, PanTiltValue, StudyBase,
    frame_transform, stamp_ns,
};
use crate::record::topics;
use crate::record::{
    Channel, RecordError, Recorder, RecorderBuilder, RecorderOptions, RecorderReport,
};

/// Feature samples are recorded at most this often (the perception rate of the discrete
/// studies; continuous studies perceive every step).
pub(crate) const FEATURES_RATE_HZ: f64 = 20.0;

/// Writes one run of a study (one base speed).
pub struct StudyRecorder {
    recorder: Recorder,
    state: Channel<GazeState>,
    base: Channel<StudyBase>,
    tf: Channel<FrameTransforms>,
    features: Channel<Features>,
    frames: [&'static str; 2],
    chain: crate::geometry::TwoAxisChain,
    roles: [usize; 2],
    gaze_on: bool,
    speed_m_s: Option<f64>,
    next_features_s: f64,
    last_t_s: f64,
}

impl StudyRecorder {
    pub fn create(
        path: &Path,
        options: RecorderOptions,
        study: &Study,
        speed_m_s: Option<f64>,
        info: &Provenance,
    ) -> Result<StudyRecorder, RecordError> {
        let mut b = RecorderBuilder::create(path, options)?;
        let state = b.add(topics::GAZE_STATE)?;
        let base = b.add(topics::STUDY_BASE)?;
        let tf = b.add(topics::TF)?;
        let features = b.add(topics::GAZE_FEATURES)?;
        let run = BTreeMap::from([
            ("seed".to_string(), study.seed.to_string()),
            ("study".to_string(), study.name.clone()),
            (
                "gaze".to_string(),
                if study.controller.gaze_on {
                    "on"
                } else {
                    "off"
                }
                .to_string(),
            ),
            (
                "base_speed_m_s".to_string(),
                speed_m_s.map_or("none".to_string(), |v| v.to_string()),
            ),
        ]);
        write_run_header(&mut b, info, run, ("study", study), &study.sources)?;
        let mut recorder = b.start()?;
        recorder.event(
            0,
            EventKind::RunStarted,
            format!("study {}", study.name),
            None,
        )?;
        let pan_tilt = &study.pan_tilt;
        let frames = pan_tilt.joints.map(|j| j.role.name());
        Ok(StudyRecorder {
            recorder,
            state,
            base,
            tf,
            features,
            frames,
            chain: pan_tilt.chain.clone(),
            roles: [
                pan_tilt.joint(JointRole::Pan),
                pan_tilt.joint(JointRole::Tilt),
            ],
            gaze_on: study.controller.gaze_on,
            speed_m_s,
            next_features_s: 0.0,
            last_t_s: 0.0,
        })
    }

    /// Ends the run (an `/events` entry) and closes the file with its summary.
    /// Runs `study` at `speed_m_s` into this recording and finishes it: the one sequence
    /// `gaze run STUDY` and a sweep's study task record with. `progress` is called with each
    /// integration step's time (s) before its row is logged (a pacer waits there). When the
    /// run fails the recording is closed without its end-of-run marker, keeping what was
    /// recorded.
    pub fn record(
        mut self,
        study: &Study,
        scene: &crate::scene::Scene,
        speed_m_s: Option<f64>,
        progress: &mut dyn FnMut(f64),
    ) -> Result<(StudySummary, RecorderReport), StudyRunError> {
        let path = self.recorder.path().to_path_buf();
        let mut sink = Progressed {
            inner: &mut self,
            progress,
        };
        let summary = super::run_one(study, scene, speed_m_s, &mut sink)
            .map_err(|source| StudyRunError::Run { source })?;
        let report = self
            .finish()
            .map_err(|source| StudyRunError::Finish { path, source })?;
        Ok((summary, report))
    }

    pub fn finish(mut self) -> Result<RecorderReport, RecordError> {
        let t = stamp_ns(self.last_t_s);
        self.recorder
            .event(t, EventKind::RunFinished, "completed", None)?;
        self.recorder.finish()
    }

    fn per_joint(&self, v: &[f64; 2]) -> PanTiltValue {
        PanTiltValue {
            pan: v[self.roles[0]],
            tilt: v[self.roles[1]],
        }
    }

    fn transforms(&self, stamp: u64, row: &Row) -> FrameTransforms {
        let q = row.gaze.setpoints_rad;
        let joint_0 = self.chain.joints[0].twist().exp(q[0]);
        let joint_1 = self.chain.joints[1].twist().exp(q[1]);
        let world_from_base = Isometry3::translation(row.base_m.x, row.base_m.y, row.base_m.z);
        let links = [
            ("world", "base", world_from_base),
            ("base", self.frames[0], joint_0),
            (self.frames[0], self.frames[1], joint_1),
            (self.frames[1], "cam0", self.chain.base_from_camera_zero),
        ];
        FrameTransforms {
            transforms: links
                .iter()
                .map(|(parent, child, pose)| frame_transform(stamp, parent, child, pose))
                .collect(),
        }
    }
}

/// Why a recorded study run ended without a finished recording.
#[derive(Debug, thiserror::Error)]
pub enum StudyRunError {
    #[error("the study failed: {source}")]
    Run {
        #[source]
        source: StudyError,
    },
    #[error("{}: cannot finish the recording: {source}", path.display())]
    Finish {
        path: std::path::PathBuf,
        #[source]
        source: RecordError,
    },
}

/// The recorder, with `progress` told each row's time before the row is logged.
struct Progressed<'a> {
    inner: &'a mut StudyRecorder,
    progress: &'a mut dyn FnMut(f64),
}

impl Sink for Progressed<'_> {
    fn wants_features(&mut self, t_s: f64) -> bool {
        self.inner.wants_features(t_s)
    }

    fn features(
        &mut self,
        t_s: f64,
        features: &[FeatureInCamera],
        terms: &[FeatureTerm],
    ) -> Result<(), RecordError> {
        self.inner.features(t_s, features, terms)
    }

    fn row(&mut self, row: &Row) -> Result<(), RecordError> {
        (self.progress)(row.gaze.t_s);
        self.inner.row(row)
    }
}

impl Sink for StudyRecorder {
    fn wants_features(&mut self, t_s: f64) -> bool {
        // Half a step of slack so that a 20 Hz perception rate is recorded at every sample.
        t_s + 5e-4 >= self.next_features_s
    }

    fn features(
        &mut self,
        t_s: f64,
        features: &[FeatureInCamera],
        terms: &[FeatureTerm],
    ) -> Result<(), RecordError> {
        self.next_features_s = t_s + 1.0 / FEATURES_RATE_HZ;
        let stamp = stamp_ns(t_s);
        let records = features
            .iter()
            .zip(terms)
            .filter(|(_, term)| term.visible || term.active)
            .map(|(f, term)| FeatureRecord {
                id: f.id,
                position_in_camera_m: f.position.into(),
                distance_m: term.distance_m,
                error_rad: term.error_rad,
                age_s: term.age_s,
                alpha: term.alpha,
                beta: term.beta,
                gamma: term.gamma,
                delta: term.delta,
                visible: term.visible,
                active: term.active,
                torque_n_m: term.torque_n_m,
                track_error_px: None,
            })
            .collect();
        let message = Features {
            stamp_ns: stamp,
            frame_id: "cam0".to_string(),
            total: features.len(),
            features: records,
        };
        let channel = self.features;
        self.recorder.log(&channel, stamp, &message).map(|_| ())
    }

    fn row(&mut self, row: &Row) -> Result<(), RecordError> {
        let g = &row.gaze;
        self.last_t_s = g.t_s;
        let stamp = stamp_ns(g.t_s);
        let state = GazeState {
            stamp_ns: stamp,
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
        let base = StudyBase {
            stamp_ns: stamp,
            position_m: row.base_m.into(),
            stroke_m: row.stroke_m,
            moving: row.moving,
            speed_m_s: self.speed_m_s,
        };
        let tf = self.transforms(stamp, row);
        let (c_state, c_base, c_tf) = (self.state, self.base, self.tf);
        self.recorder.log(&c_state, stamp, &state)?;
        self.recorder.log(&c_base, stamp, &base)?;
        self.recorder.log(&c_tf, stamp, &tf)?;
        Ok(())
    }
}
