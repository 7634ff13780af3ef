//! The control loop of the rail experiment, shared by every [`Rig`] and every
//! [`Perceiver`].
//!
//! The loop follows its [`Schedule`]: per step (1 ms) the gaze steps (`GazeStep`, the
//! same function a replay steps) and the rig advances. At the control rate (the camera's,
//! 20 Hz) the servos are read and commanded — pan/tilt to the gaze setpoints (or the neutral
//! pose with gaze off, or the last goals while live perception holds the gaze), the belt to
//! the motion plan's pulley rate. At the camera rate the perception sees from the camera
//! pose that the rig's joint angles and base position give (report eq. 3.25–3.26), the VO
//! estimates, the controller perceives the tracked features and the frame is recorded. At
//! every IMU period the perception is given the camera pose (the simulated IMU samples it).
//! A perception whose frames come when a live camera's images do
//! ([`Perceiver::frame_arrived`]: gaze's own front end on a rig's cameras) sets the frame
//! clock instead: a frame is taken in the step its pair arrived in, the virtual model
//! samples it there, and the goals that sample gives are written in the same tick; without
//! frames, the servos are still read and commanded every two camera periods.
//!
//! An error from the rig ends the run as a fault: an `/events` fault entry naming the cause,
//! then `RunFinished` ("stopped: …"), and the summary carries it (`fault`); the caller
//! finishes the recording as usual. The simulated rig never fails. What a rig survived (a
//! servo's missed reply, [`crate::rig::RigNote`]) is an `/events` fault entry too, written
//! at the tick that saw it; only the last fault of a stopped run is followed by
//! `RunFinished` ("stopped: …"). A live feature stream that goes stale with
//! `on_stale = "stop"` is a fault too.
//!
//! Nothing here reads a clock: the run's time is the step count, and what a perception
//! needs of the wall clock (live latencies) it was given by its caller.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::RailExperiment;
use super::perceiver::{
    PerceivedFrame, Perceiver, SimulatedPerceiver, StreamChange, tracking_event,
};
use super::schedule::FrameClock::Arrival;
use super::schedule::{FrameInput, GazeStep, Schedule, Stepped};
use super::sink::{BeltCommand, FrameRecord, RunSink};
use super::summary::{RailSummary, RunStats};
use crate::controller::{Controller, ControllerError, FeatureInCamera};
use crate::perception::vo::TrackingState;
use crate::profile::OnStale;
use crate::record::RecordError;
use crate::record::messages::{EventKind, ServoStatus};
use crate::rig::{Rig, RigError};

#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error(transparent)]
    Controller(#[from] ControllerError),
    #[error(transparent)]
    Rig(#[from] RigError),
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error("vo: {0}")]
    Vo(#[from] crate::perception::vo::VoError),
    #[error(transparent)]
    FrontEnd(#[from] crate::perception::front_end::FrontEndError),
}

/// Runs the experiment on `rig` with `perception`, sending everything to `sink`.
/// `progress` is called with the run time (s) of the messages the loop is about to log,
/// before it logs them — at every camera frame and before each IMU sample or state — so
/// that a pacer waiting there never lets a message out ahead of its time.
pub fn run(
    exp: &RailExperiment,
    rig: &mut dyn Rig,
    perception: &mut dyn Perceiver,
    sink: &mut dyn RunSink,
    progress: &mut dyn FnMut(f64),
) -> Result<RailSummary, ExperimentError> {
    let mut rail = RailLoop::new(exp, rig)?;
    sink.event(
        0,
        EventKind::RunStarted,
        format!("rail experiment {}", exp.name),
    )?;
    let mut t_ns = 0;
    // A rig error is a fault: the rig has stopped itself; record it and end the run.
    let mut fault: Option<RigError> = None;
    while t_ns <= rail.schedule.duration_ns {
        match rail.step(t_ns, rig, perception, sink, progress) {
            Ok(next_ns) => t_ns = next_ns,
            Err(ExperimentError::Rig(e)) => {
                fault = Some(e);
                break;
            }
            Err(e) => return Err(e),
        }
    }
    // Live messages lost on the way are reported, never dropped silently.
    let live = perception.finish(t_ns, sink)?;
    let mut summary = match fault {
        Some(e) => {
            // Notes of the tick that failed (another servo's miss) come before its fault.
            for note in rig.take_notes() {
                sink.event(note.stamp_ns, EventKind::Fault, note.message)?;
            }
            let message = e.to_string();
            sink.event(t_ns, EventKind::Fault, message.clone())?;
            sink.event(t_ns, EventKind::RunFinished, format!("stopped: {message}"))?;
            let mut summary =
                rail.stats
                    .summary(t_ns as f64 / 1e9, rail.frame_index, perception.front_end());
            summary.fault = Some(message);
            summary
        }
        None => {
            sink.event(t_ns, EventKind::RunFinished, "completed".to_string())?;
            let duration_s = rail.schedule.duration_ns as f64 / 1e9;
            rail.stats
                .summary(duration_s, rail.frame_index, perception.front_end())
        }
    };
    summary.live = live;
    Ok(summary)
}

/// [`run`] with simulated perception, from the rig's pose at the start; `images` renders
/// the stereo images for the sink.
pub fn run_simulated(
    exp: &RailExperiment,
    rig: &mut dyn Rig,
    images: bool,
    sink: &mut dyn RunSink,
    progress: &mut dyn FnMut(f64),
) -> Result<RailSummary, ExperimentError> {
    let schedule = schedule(exp);
    let start = camera_pose(exp, rig);
    let mut perception = SimulatedPerceiver::new(exp, &schedule, start, images)?;
    run(exp, rig, &mut perception, sink, progress)
}

/// The loop's schedule for `exp`.
pub fn schedule(exp: &RailExperiment) -> Schedule {
    Schedule::new(
        exp.controller.step_s,
        exp.rig.stereo.rate_hz,
        exp.recording.state_rate_hz,
        exp.motion.run_s(),
    )
}

pub(crate) fn camera_pose(exp: &RailExperiment, rig: &dyn Rig) -> Isometry3<f64> {
    let p = rig.pose();
    world_from_base(p.base_m, exp.rig.base_height_m) * exp.pan_tilt.chain.base_from_camera(&p.q_rad)
}

/// The loop's state between steps.
struct RailLoop<'a> {
    exp: &'a RailExperiment,
    schedule: Schedule,
    gaze: GazeStep,
    neutral: [f64; 2],
    /// The goals last written (held while live perception holds the gaze).
    held_goals: [f64; 2],
    last_phase: &'static str,
    vo_state: TrackingState,
    frame_index: u64,
    last_frame_pose: Isometry3<f64>,
    last_q: [f64; 2],
    /// When the servos were last commanded (frames on arrival: the fallback's clock).
    last_control_ns: Option<u64>,
    stats: RunStats,
}

impl<'a> RailLoop<'a> {
    fn new(exp: &'a RailExperiment, rig: &dyn Rig) -> Result<RailLoop<'a>, ExperimentError> {
        let controller = Controller::new(
            exp.controller.clone(),
            exp.pan_tilt.clone(),
            exp.inertia_kg_m2,
        )?;
        let neutral = controller.setpoints();
        Ok(RailLoop {
            exp,
            schedule: schedule(exp),
            gaze: GazeStep::new(controller, true),
            neutral,
            held_goals: neutral,
            last_phase: "",
            vo_state: TrackingState::Initialising,
            frame_index: 0,
            last_frame_pose: camera_pose(exp, rig),
            last_q: rig.pose().q_rad,
            last_control_ns: None,
            stats: RunStats::default(),
        })
    }

    /// The step that starts at `t_ns`; returns the time it ends at.
    fn step(
        &mut self,
        t_ns: u64,
        rig: &mut dyn Rig,
        perception: &mut dyn Perceiver,
        sink: &mut dyn RunSink,
        progress: &mut dyn FnMut(f64),
    ) -> Result<u64, ExperimentError> {
        if let Some(change) = perception.poll(t_ns, sink)? {
            self.stream_changed(t_ns, change, perception.on_stale(), sink)?;
        }
        let holding = perception.holding();
        let stepped = match perception.frame_arrived() {
            None => self.scheduled_step(t_ns, holding, rig, perception, sink, progress)?,
            Some(arrived) => {
                self.arrival_step(t_ns, arrived, holding, rig, perception, sink, progress)?
            }
        };
        if let Some(score) = stepped.score {
            self.stats.sample(score);
        }
        let next_ns = t_ns + self.schedule.step_ns;
        rig.advance_to(next_ns)?;
        let q = rig.pose().q_rad;
        self.stats.gimbal_travel_rad +=
            (q[0] - self.last_q[0]).abs() + (q[1] - self.last_q[1]).abs();
        self.last_q = q;
        let imu_due = self.schedule.imu_due(next_ns);
        let state_due = self.schedule.state_due(next_ns);
        if imu_due || state_due {
            progress(next_ns as f64 / 1e9);
        }
        if imu_due {
            perception.imu_period(next_ns, &camera_pose(self.exp, rig), sink)?;
        }
        if state_due {
            let p = rig.pose();
            let base = world_from_base(p.base_m, self.exp.rig.base_height_m)
                .translation
                .vector;
            sink.state(next_ns, &stepped.gaze, &p.q_rad, &base)?;
        }
        Ok(next_ns)
    }

    /// A step on the schedule's clock: at a camera frame the servos are read and commanded,
    /// then the frame is perceived and the gaze steps with its features.
    fn scheduled_step(
        &mut self,
        t_ns: u64,
        holding: bool,
        rig: &mut dyn Rig,
        perception: &mut dyn Perceiver,
        sink: &mut dyn RunSink,
        progress: &mut dyn FnMut(f64),
    ) -> Result<Stepped, ExperimentError> {
        let stepped = if self.schedule.frame_due(t_ns) {
            progress(t_ns as f64 / 1e9);
            let status = self.read_status(rig, sink)?;
            self.command(t_ns, holding, &status, rig, perception, sink)?;
            let world_from_cam0 = camera_pose(self.exp, rig);
            let seen = perception.frame(t_ns, self.frame_index, &world_from_cam0, sink)?;
            self.vo_events(t_ns, &seen, sink)?;
            let stepped = self
                .gaze
                .step(FrameInput::New(&mut features_of(&seen)), holding);
            self.record_frame(t_ns, world_from_cam0, &seen, sink)?;
            stepped
        } else {
            self.gaze.step(FrameInput::None, holding)
        };
        if stepped.perceived() {
            perception.perceived();
        }
        Ok(stepped)
    }

    /// A step of a perception whose frames come when its camera's do
    /// ([`Perceiver::frame_arrived`]): at a frame the servos are read, the frame perceived,
    /// the gaze steps sampling its features, and the servos are commanded with the setpoints
    /// that sample gives — a frame's goals go out in the step it arrived in. Without frames
    /// the servos are still read and commanded every two camera periods, so the belt
    /// follows its plan while the camera is silent (the watchdog says so).
    #[allow(clippy::too_many_arguments)]
    fn arrival_step(
        &mut self,
        t_ns: u64,
        arrived: bool,
        holding: bool,
        rig: &mut dyn Rig,
        perception: &mut dyn Perceiver,
        sink: &mut dyn RunSink,
        progress: &mut dyn FnMut(f64),
    ) -> Result<Stepped, ExperimentError> {
        let fallback = self
            .last_control_ns
            .is_none_or(|last| t_ns >= last + 2 * self.schedule.frame_period_ns);
        if !(arrived || fallback) {
            return Ok(self.gaze.step_on(Arrival, FrameInput::None, holding));
        }
        progress(t_ns as f64 / 1e9);
        let status = self.read_status(rig, sink)?;
        let frame = if arrived {
            let world_from_cam0 = camera_pose(self.exp, rig);
            let seen = perception.frame(t_ns, self.frame_index, &world_from_cam0, sink)?;
            self.vo_events(t_ns, &seen, sink)?;
            Some((world_from_cam0, seen))
        } else {
            None
        };
        let stepped = match &frame {
            Some((_, seen)) => {
                self.gaze
                    .step_on(Arrival, FrameInput::New(&mut features_of(seen)), holding)
            }
            None => self.gaze.step_on(Arrival, FrameInput::None, holding),
        };
        if stepped.perceived() {
            perception.perceived();
        }
        self.command(t_ns, holding, &status, rig, perception, sink)?;
        if let Some((world_from_cam0, seen)) = frame {
            self.record_frame(t_ns, world_from_cam0, &seen, sink)?;
        }
        Ok(stepped)
    }

    /// A live stream went stale or came back: an `/events` entry; stale with
    /// `on_stale = "stop"` is a fault.
    fn stream_changed(
        &mut self,
        t_ns: u64,
        change: StreamChange,
        on_stale: OnStale,
        sink: &mut dyn RunSink,
    ) -> Result<(), ExperimentError> {
        match change {
            StreamChange::Stale { topic, silent_s } => {
                let stop = on_stale == OnStale::Stop;
                let message = format!(
                    "perception: {topic} silent for {silent_s:.2} s: {}",
                    if stop { "stopping" } else { "gaze held" }
                );
                sink.event(t_ns, EventKind::PerceptionStale, message.clone())?;
                if stop {
                    return Err(RigError::Perception(message).into());
                }
            }
            StreamChange::Fresh { topic } => {
                let message = format!("perception: {topic} back: gaze resumed");
                sink.event(t_ns, EventKind::PerceptionResumed, message)?;
            }
        }
        Ok(())
    }

    /// Reads the servos; what the rig survived (a servo's missed reply) is said, not
    /// repeated silently.
    fn read_status(
        &mut self,
        rig: &mut dyn Rig,
        sink: &mut dyn RunSink,
    ) -> Result<[ServoStatus; 3], ExperimentError> {
        let status = rig.status()?;
        for note in rig.take_notes() {
            sink.event(note.stamp_ns, EventKind::Fault, note.message)?;
        }
        Ok(status)
    }

    /// Commands the servos (the gaze's goals, the belt's rate); the phase and the control
    /// record with `status`, read at this tick.
    fn command(
        &mut self,
        t_ns: u64,
        holding: bool,
        status: &[ServoStatus; 3],
        rig: &mut dyn Rig,
        perception: &mut dyn Perceiver,
        sink: &mut dyn RunSink,
    ) -> Result<(), ExperimentError> {
        let t_s = t_ns as f64 / 1e9;
        let goals = if !self.exp.controller.gaze_on {
            self.neutral
        } else if holding {
            self.held_goals
        } else {
            self.gaze.setpoints()
        };
        self.held_goals = goals;
        let pulley_rate_rad_s = self.exp.motion.pulley_rate_rad_s(t_s);
        rig.command(&goals, pulley_rate_rad_s)?;
        self.last_control_ns = Some(t_ns);
        perception.goals_written();
        let phase = self.exp.motion.phase(t_s).as_str();
        if phase != self.last_phase {
            sink.event(t_ns, EventKind::Phase, phase.to_string())?;
            self.last_phase = phase;
        }
        let belt = BeltCommand {
            velocity_m_s: self.exp.motion.velocity_m_s(t_s),
            position_m: self.exp.motion.position_m(t_s),
            pulley_rate_rad_s,
            phase,
        };
        sink.control(t_ns, status, &belt)?;
        Ok(())
    }

    /// An `/events` entry when the VO's tracking state changes.
    fn vo_events(
        &mut self,
        t_ns: u64,
        seen: &PerceivedFrame,
        sink: &mut dyn RunSink,
    ) -> Result<(), RecordError> {
        if seen.estimate.state == self.vo_state {
            return Ok(());
        }
        let (kind, message) = tracking_event(&seen.estimate, seen.tracked.len());
        sink.event(t_ns, kind, message)?;
        if seen.estimate.state == TrackingState::Lost {
            self.stats.lost_intervals += 1;
        }
        self.vo_state = seen.estimate.state;
        Ok(())
    }

    /// The frame's statistics and record.
    fn record_frame(
        &mut self,
        t_ns: u64,
        world_from_cam0: Isometry3<f64>,
        seen: &PerceivedFrame,
        sink: &mut dyn RunSink,
    ) -> Result<(), RecordError> {
        let estimate = &seen.estimate;
        let error = (estimate.world_from_cam0.translation.vector
            - world_from_cam0.translation.vector)
            .norm();
        self.stats.frame(
            seen.tracked.len(),
            estimate.state == TrackingState::Lost,
            error,
            self.schedule.frame_period_s(),
        );
        self.stats.tracks(&seen.tracked);
        sink.frame(&FrameRecord::new(
            t_ns,
            self.frame_index,
            world_from_cam0,
            seen,
            &self.gaze,
        ))?;
        self.stats.distance_m +=
            (world_from_cam0.translation.vector - self.last_frame_pose.translation.vector).norm();
        self.last_frame_pose = world_from_cam0;
        self.frame_index += 1;
        Ok(())
    }
}

/// A frame's tracked features as the controller takes them.
fn features_of(seen: &PerceivedFrame) -> impl Iterator<Item = FeatureInCamera> + '_ {
    seen.tracked.iter().map(|f| FeatureInCamera {
        id: f.id,
        position: f.position_in_cam0_m,
    })
}

/// The cart's base frame: `base_m` along the rail (world x), `height_m` up, not rotated.
pub fn world_from_base(base_m: f64, height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(base_m, 0.0, height_m),
        UnitQuaternion::identity(),
    )
}

#[cfg(test)]
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::controller::GazeState;
    use crate::experiment::sink::CameraImage;
    use crate::perception::tracker::TrackedFeature;
    use crate::perception::vo::VoEstimate;

    /// When the loop commanded the servos and recorded frames.
    #[derive(Default)]
    struct Ticks {
        controls_ns: Vec<u64>,
        frames_ns: Vec<u64>,
    }

    impl RunSink for Ticks {
        fn frame(&mut self, frame: &FrameRecord<'_>) -> Result<(), RecordError> {
            self.frames_ns.push(frame.stamp_ns);
            Ok(())
        }
        fn image(&mut self, _: u64, _: &CameraImage<'_>) -> Result<(), RecordError> {
            Ok(())
        }
        fn imu(
            &mut self,
            _: u64,
            _: u64,
            _: &Vector3<f64>,
            _: &Vector3<f64>,
        ) -> Result<(), RecordError> {
            Ok(())
        }
        fn control(
            &mut self,
            t_ns: u64,
            _: &[ServoStatus; 3],
            _: &BeltCommand,
        ) -> Result<(), RecordError> {
            self.controls_ns.push(t_ns);
            Ok(())
        }
        fn state(
            &mut self,
            _: u64,
            _: &GazeState,
            _: &[f64; 2],
            _: &Vector3<f64>,
        ) -> Result<(), RecordError> {
            Ok(())
        }
        fn event(&mut self, _: u64, _: EventKind, _: String) -> Result<(), RecordError> {
            Ok(())
        }
    }

    /// A perception whose frames arrive at `arrivals_ns` (a live camera's pairs), with one
    /// feature right of the optical axis; it notes when it was perceived and commanded.
    struct Arrivals {
        arrivals_ns: Vec<u64>,
        now_ns: u64,
        perceived_ns: Vec<u64>,
        goals_ns: Vec<u64>,
    }

    impl Perceiver for Arrivals {
        fn poll(
            &mut self,
            t_ns: u64,
            _: &mut dyn RunSink,
        ) -> Result<Option<StreamChange>, RecordError> {
            self.now_ns = t_ns;
            Ok(None)
        }
        fn frame_arrived(&self) -> Option<bool> {
            Some(self.arrivals_ns.contains(&self.now_ns))
        }
        fn front_end(&self) -> &'static str {
            "image"
        }
        fn frame(
            &mut self,
            _: u64,
            _: u64,
            world_from_cam0: &Isometry3<f64>,
            _: &mut dyn RunSink,
        ) -> Result<PerceivedFrame, ExperimentError> {
            Ok(PerceivedFrame {
                tracked: vec![TrackedFeature::from_position(
                    1,
                    Vector3::new(0.5, 0.0, 2.0),
                )],
                estimate: VoEstimate::initialising(*world_from_cam0),
                vo_matches: Vec::new(),
                image_stamp_ns: None,
            })
        }
        fn perceived(&mut self) {
            self.perceived_ns.push(self.now_ns);
        }
        fn goals_written(&mut self) {
            self.goals_ns.push(self.now_ns);
        }
    }

    #[test]
    fn frames_on_arrival_are_sampled_and_commanded_in_their_step_and_the_belt_without_them() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("experiments/rail-hardware-short.toml");
        let exp = crate::config::load_rail_experiment(&path).unwrap();
        let mut rig = exp.simulated_rig().unwrap();
        let ms = 1_000_000;
        let arrivals_ns = vec![37 * ms, 90 * ms, 141 * ms];
        let mut perception = Arrivals {
            arrivals_ns: arrivals_ns.clone(),
            now_ns: 0,
            perceived_ns: Vec::new(),
            goals_ns: Vec::new(),
        };
        let mut ticks = Ticks::default();
        run(&exp, &mut rig, &mut perception, &mut ticks, &mut |_| {}).unwrap();
        // Each frame is recorded and sampled once, in the step it arrived in, and its
        // goals written there too.
        assert_eq!(ticks.frames_ns, arrivals_ns);
        assert_eq!(perception.perceived_ns, arrivals_ns);
        assert_eq!(perception.goals_ns, ticks.controls_ns);
        // Without frames the servos are commanded every two camera periods (100 ms).
        let expected: Vec<u64> = [0, 37, 90, 141]
            .into_iter()
            .map(|t| t * ms)
            .chain((241..).step_by(100).map(|t| t * ms))
            .take_while(|t| *t <= schedule(&exp).duration_ns)
            .collect();
        assert_eq!(ticks.controls_ns, expected);
        // The one feature right of the axis turned the gaze (this profile's pan turns the
        // optical axis left for a positive angle).
        assert!(rig.pose().q_rad[0] < -0.001, "{:?}", rig.pose().q_rad);
    }
}
