//! The rail loop's schedule and the gaze's part of each step, in one place for the two
//! callers that must agree to the bit: a run ([`super::run`]) and a replay of its recording
//! ([`super::replay`]).
//!
//! Time advances in integer nanoseconds from 0 in steps of the controller's integration
//! step (1 ms). What is due at a step is a whole-number test on its time: a camera frame
//! (and with it a control tick) when `t` is a multiple of the camera period, an IMU sample
//! when the time *after* the step is a multiple of the IMU period (5 ms), a recorded
//! `/gaze/state` when the time after the step is a multiple of the state period. The run
//! lasts from 0 to `duration_ns` inclusive.
//!
//! `GazeStep::step` is the order the controller sees: at a camera frame the features are
//! replaced and the virtual model perceives if a sample is due; between frames (a perception
//! rate other than the camera's) it perceives the held features when due — at most once a
//! step, so the delay line moves one sample per period; then it integrates one step — or, while live perception holds the gaze, stays where it is.

use crate::controller::{Controller, FeatureInCamera, FeatureTerm, GazeState};

/// The simulated IMU's period (200 Hz), ns.
pub(crate) const IMU_PERIOD_NS: u64 = 5_000_000;

/// The loop's periods, ns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Schedule {
    /// The controller's integration step.
    pub step_ns: u64,
    /// The camera's frame period, also the control period.
    pub frame_period_ns: u64,
    /// The rate of `/gaze/state` and `/tf` (never faster than a step).
    pub state_period_ns: u64,
    pub imu_period_ns: u64,
    /// The last step starts at this time.
    pub duration_ns: u64,
}

impl Schedule {
    /// The schedule from the configuration's rates (s and Hz, as validated).
    pub fn new(step_s: f64, camera_rate_hz: f64, state_rate_hz: f64, duration_s: f64) -> Self {
        let step_ns = (step_s * 1e9).round() as u64;
        Schedule {
            step_ns,
            frame_period_ns: (1e9 / camera_rate_hz).round() as u64,
            state_period_ns: ((1e9 / state_rate_hz).round() as u64).max(step_ns),
            imu_period_ns: IMU_PERIOD_NS,
            duration_ns: (duration_s * 1e9).round() as u64,
        }
    }

    /// A camera frame and a control tick at the step that starts at `t_ns`.
    pub(crate) fn frame_due(&self, t_ns: u64) -> bool {
        t_ns.is_multiple_of(self.frame_period_ns)
    }

    /// An IMU period ends with the step that ends at `next_ns`.
    pub(crate) fn imu_due(&self, next_ns: u64) -> bool {
        next_ns.is_multiple_of(self.imu_period_ns)
    }

    /// A state is recorded after the step that ends at `next_ns`.
    pub(crate) fn state_due(&self, next_ns: u64) -> bool {
        next_ns.is_multiple_of(self.state_period_ns)
    }

    /// The camera's frame period, s.
    pub(crate) fn frame_period_s(&self) -> f64 {
        self.frame_period_ns as f64 * 1e-9
    }
}

/// The gaze controller with the features it follows.
pub(crate) struct GazeStep {
    controller: Controller,
    features: Vec<FeatureInCamera>,
    terms: Vec<FeatureTerm>,
    /// Whether the per-feature terms are kept (for the recording; a replay needs none).
    keep_terms: bool,
}

/// What a step brings the gaze.
pub(crate) enum FrameInput<'a> {
    /// No new features: between camera frames, or a frame whose features are not known
    /// (a replayed recording cut short), where the held ones stand in.
    None,
    /// A camera frame with these features (they replace the held ones).
    New(&'a mut dyn Iterator<Item = FeatureInCamera>),
}

/// When the virtual model samples: on its own clock (the schedule's frames), or at each
/// frame as it arrives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum FrameClock {
    Schedule,
    Arrival,
}

/// What one step of the gaze did.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Stepped {
    pub gaze: GazeState,
    /// The score S of the perception sample taken in the step, if one was due.
    pub score: Option<f64>,
}

impl Stepped {
    /// Whether the controller perceived in this step.
    pub fn perceived(&self) -> bool {
        self.score.is_some()
    }
}

impl GazeStep {
    pub fn new(controller: Controller, keep_terms: bool) -> GazeStep {
        GazeStep {
            controller,
            features: Vec::new(),
            terms: Vec::new(),
            keep_terms,
        }
    }

    /// The setpoints the virtual model holds now, in the profile's joint order, rad.
    pub fn setpoints(&self) -> [f64; 2] {
        self.controller.setpoints()
    }

    /// The features last given at a frame.
    pub fn features(&self) -> &[FeatureInCamera] {
        &self.features
    }

    /// The per-feature terms of the latest sample (empty unless kept).
    pub fn terms(&self) -> &[FeatureTerm] {
        &self.terms
    }

    /// One integration step (module doc) with what the step brings (`frame`); `holding`
    /// pauses the virtual model.
    ///
    /// The model perceives at most once per step, when its sample is due: at a camera frame
    /// with the frame's features, between frames (a perception rate above the camera's)
    /// with the features the last frame gave. Perceiving twice in one step would push the
    /// same torque through the delay line twice and so skip the one-period delay of
    /// docs/architecture.md §3 (the loop did that at frames until the fix that came with
    /// this note).
    pub fn step(&mut self, frame: FrameInput<'_>, holding: bool) -> Stepped {
        self.step_on(FrameClock::Schedule, frame, holding)
    }

    /// [`GazeStep::step`] on `clock`: on the schedule's the model samples when its own
    /// clock says; on arrival (frames that come when a live camera's images do,
    /// `Perceiver::frame_arrived`) it samples each new frame as it comes and never between,
    /// so that it perceives each frame once, without waiting out a clock of its own.
    pub fn step_on(&mut self, clock: FrameClock, frame: FrameInput<'_>, holding: bool) -> Stepped {
        let sample = match clock {
            FrameClock::Schedule => self.controller.sample_due(),
            FrameClock::Arrival => matches!(frame, FrameInput::New(_)),
        };
        if let FrameInput::New(features) = frame {
            self.features.clear();
            self.features.extend(features);
        }
        let mut score = None;
        if sample && !holding {
            let terms = self.keep_terms.then_some(&mut self.terms);
            score = Some(self.controller.perceive(&self.features, terms).score);
        }
        let gaze = if holding {
            self.controller.gaze_state()
        } else {
            self.controller.step()
        };
        Stepped { gaze, score }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// The shipped rail experiment's controller (20 Hz sample-and-hold, one period of
    /// delay), and a schedule at the camera's 20 Hz.
    fn rail_gaze() -> (GazeStep, Schedule) {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail.toml");
        let exp = crate::config::load_rail_experiment(&path).unwrap();
        let controller = Controller::new(
            exp.controller.clone(),
            exp.pan_tilt.clone(),
            exp.inertia_kg_m2,
        )
        .unwrap();
        (
            GazeStep::new(controller, false),
            super::super::run::schedule(&exp),
        )
    }

    #[test]
    fn a_frame_is_perceived_once_and_its_torque_applied_one_period_later() {
        let (mut gaze, schedule) = rail_gaze();
        // One feature off the optical axis: a torque as soon as the sample is applied.
        let feature = FeatureInCamera {
            id: 1,
            position: Vector3::new(1.0, 0.5, 3.0),
        };
        let mut samples = 0;
        let mut first_torque_ns = None;
        let mut t_ns = 0;
        while t_ns < 3 * schedule.frame_period_ns {
            let mut features = std::iter::once(feature);
            let frame = if schedule.frame_due(t_ns) {
                FrameInput::New(&mut features)
            } else {
                FrameInput::None
            };
            let stepped = gaze.step(frame, false);
            samples += usize::from(stepped.perceived());
            if first_torque_ns.is_none() && stepped.gaze.applied_torque_n_m.norm() > 0.0 {
                first_torque_ns = Some(t_ns);
            }
            t_ns += schedule.step_ns;
        }
        assert_eq!(samples, 3, "one sample per frame");
        // The sample at t = 0 has no torque (γ = 0 for a feature of age 0, eq. 3.16); the
        // one at the second frame has, and it is applied one period later, from the third
        // frame on (docs/architecture.md §3). Sampling twice per frame applied it at once.
        assert_eq!(first_torque_ns, Some(2 * schedule.frame_period_ns));
    }

    #[test]
    fn the_schedule_rounds_periods_to_whole_nanoseconds() {
        let s = Schedule::new(1e-3, 20.0, 100.0, 12.3456789);
        assert_eq!(s.step_ns, 1_000_000);
        assert_eq!(s.frame_period_ns, 50_000_000);
        assert_eq!(s.state_period_ns, 10_000_000);
        assert_eq!(s.duration_ns, 12_345_678_900);
        assert!(s.frame_due(0) && s.frame_due(100_000_000) && !s.frame_due(1_000_000));
        assert!(s.imu_due(5_000_000) && !s.imu_due(6_000_000));
        // A state rate above the integration rate records once per step.
        assert_eq!(
            Schedule::new(1e-3, 20.0, 5000.0, 1.0).state_period_ns,
            1_000_000
        );
    }
}
