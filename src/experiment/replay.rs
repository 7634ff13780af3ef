//! Deterministic replay of a rail recording's gaze: the features recorded at each camera
//! frame (`/gaze/features`) are fed again to a controller built from the recording's own
//! configuration (`gaze.config`), in the loop's order and at its times, and the setpoints
//! that come out are compared with the recorded ones (`/gaze/state`), bit for bit.
//!
//! The replay steps the loop's own [`Schedule`] and `GazeStep`: at each step's time the
//! recorded features of that frame (if one was recorded) go in, and after the step the
//! setpoints are compared with the state recorded then (a live run whose frames came as its
//! images arrived, gaze's own perception on a rig's cameras, is stepped as its loop was: a
//! frame where one was recorded, sampled there). While a live run held the gaze
//! (between an `/events` "gaze held" entry and the next "gaze resumed"), the step holds.
//!
//! Units: ns of the run's clock, rad. Features travel as JSON, which keeps every f64
//! exactly (shortest round-trip printing, and `serde_json`'s exact parsing).

use std::collections::BTreeMap;

use serde::Serialize;

use super::motion::Trapezoid;
use super::schedule::{FrameClock, FrameInput, GazeStep, Schedule};
use crate::controller::{Controller, ControllerError, FeatureInCamera};
use crate::record::messages::{Event, EventKind};
use crate::record::topics;
use crate::record::{RecordError, Recording};
use crate::recorded::RailConfig;

#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(transparent)]
    Recorded(#[from] crate::recorded::RecordedError),
    #[error("{path}: metadata gaze.config: {reason} (is this a rail run?)")]
    Config { path: String, reason: String },
    #[error("{path}: no {topic} messages to replay (is this a rail run?)")]
    Empty { path: String, topic: &'static str },
    #[error(
        "{path}: {topic} has a message logged at {log_time_ns} ns, after the run's end at \
         {run_end_ns} ns (the recorded motion's run plus one step): its log times are not the \
         run's clock"
    )]
    BeyondRun {
        path: String,
        topic: &'static str,
        log_time_ns: u64,
        run_end_ns: u64,
    },
    #[error("{path}: the recorded controller cannot be rebuilt: {source}")]
    Controller {
        path: String,
        #[source]
        source: ControllerError,
    },
}

impl ReplayError {
    /// The recording is not one that can be replayed (exit 2), as against a failure.
    pub fn is_bad_input(&self) -> bool {
        match self {
            ReplayError::Record(e) => e.is_bad_input(),
            // A controller the recorded configuration cannot rebuild is the file's fault.
            ReplayError::Recorded(_)
            | ReplayError::Config { .. }
            | ReplayError::Empty { .. }
            | ReplayError::BeyondRun { .. }
            | ReplayError::Controller { .. } => true,
        }
    }
}

/// How the replayed setpoints compare with the recorded ones.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ReplayReport {
    pub frames: usize,
    pub states: usize,
    /// States whose replayed setpoints equal the recorded ones exactly.
    pub identical: usize,
    pub max_difference_rad: f64,
    /// The first state that differs: (run time s, recorded, replayed).
    pub first_difference: Option<(f64, [f64; 2], [f64; 2])>,
    /// States recorded at a time the replay never reached.
    pub unmatched: usize,
    /// Integration steps in which the gaze was held (live runs whose stream went silent).
    pub held_steps: u64,
}

impl ReplayReport {
    pub fn reproduced(&self) -> bool {
        self.identical == self.states && self.unmatched == 0 && self.states > 0
    }
}

/// The recorded configuration ([`crate::recorded`]) and the loop's schedule over the
/// recorded motion's run, with the values the schedule is built from checked (the
/// controller checks its own).
fn recorded_config(
    recording: &Recording,
    path: &str,
) -> Result<(RailConfig, Schedule), ReplayError> {
    let path = path.to_string();
    let config = crate::recorded::rail(recording)?;
    // The rates set the schedule's periods.
    for (field, rate_hz) in [
        ("rig.stereo.rate_hz", config.rig.stereo.rate_hz),
        ("recording.state_rate_hz", config.recording.state_rate_hz),
    ] {
        if !(rate_hz > 0.0 && rate_hz <= 1e5) {
            return Err(ReplayError::Config {
                path,
                reason: format!("{field} = {rate_hz}: must be positive and at most 100000 Hz"),
            });
        }
    }
    let run_s = Trapezoid::from(config.motion).run_s();
    if !(0.0..1e7).contains(&run_s) {
        return Err(ReplayError::Config {
            path,
            reason: format!("motion: a run of {run_s} s: must be finite, below 1e7 s"),
        });
    }
    let schedule = Schedule::new(
        config.controller.step_s,
        config.rig.stereo.rate_hz,
        config.recording.state_rate_hz,
        run_s,
    );
    Ok((config, schedule))
}

/// Replays `recording` (module doc).
pub fn replay(recording: &mut Recording) -> Result<ReplayReport, ReplayError> {
    let path = recording.path().display().to_string();
    let (config, schedule) = recorded_config(recording, &path)?;
    let frames: BTreeMap<u64, Vec<FeatureInCamera>> = recording
        .read_topic(topics::GAZE_FEATURES, 0..u64::MAX)?
        .into_iter()
        .map(|f| {
            let features = f
                .message
                .features
                .iter()
                .map(|r| FeatureInCamera {
                    id: r.id,
                    position: r.position_in_camera_m.into(),
                })
                .collect();
            (f.log_time_ns, features)
        })
        .collect();
    let states = recording.read_topic(topics::GAZE_STATE, 0..u64::MAX)?;
    if frames.is_empty() || states.is_empty() {
        let topic = if frames.is_empty() {
            topics::GAZE_FEATURES.name
        } else {
            topics::GAZE_STATE.name
        };
        return Err(ReplayError::Empty { path, topic });
    }
    // A live run on gaze's own perception took its frames as they arrived and sampled each
    // there (`Perceiver::frame_arrived`); every other run on the schedule's clock.
    let on_arrival = recording
        .metadata()
        .get(crate::record::header::RUN_METADATA)
        .and_then(|m| m.get(super::recording::FRAMES_KEY))
        .is_some_and(|v| v == super::recording::FRAMES_ON_ARRIVAL);
    let events = recording.read_topic(topics::EVENTS, 0..u64::MAX)?;
    let held = held_intervals(events.iter().map(|e| &e.message));

    // The replay steps the run's clock to the last recorded state: a log time past the
    // run's end (a corrupt or edited file) would have it step for centuries.
    let run_end_ns = schedule.duration_ns.saturating_add(schedule.step_ns);
    let latest = [
        (
            topics::GAZE_FEATURES.name,
            frames.keys().next_back().copied(),
        ),
        (
            topics::GAZE_STATE.name,
            states.iter().map(|s| s.log_time_ns).max(),
        ),
    ];
    for (topic, latest) in latest {
        if let Some(log_time_ns) = latest
            && log_time_ns > run_end_ns
        {
            return Err(ReplayError::BeyondRun {
                path,
                topic,
                log_time_ns,
                run_end_ns,
            });
        }
    }
    let controller = Controller::new(config.controller, config.pan_tilt, config.inertia_kg_m2)
        .map_err(|source| ReplayError::Controller {
            path: path.clone(),
            source,
        })?;
    let recorded: BTreeMap<u64, [f64; 2]> = states
        .iter()
        .map(|s| {
            let p = &s.message.setpoint_rad;
            // The recording names joints by role; the controller's order is the profile's.
            (s.log_time_ns, [p.pan, p.tilt])
        })
        .collect();
    let roles = controller.pan_tilt().joints.map(|j| j.role);
    let by_role = |q: [f64; 2]| {
        let mut out = [0.0; 2];
        for (k, role) in roles.iter().enumerate() {
            match role {
                crate::controller::JointRole::Pan => out[0] = q[k],
                crate::controller::JointRole::Tilt => out[1] = q[k],
            }
        }
        out
    };
    // The replay runs until the last recorded state.
    let last_ns = *recorded.keys().last().expect("not empty");
    let mut gaze = GazeStep::new(controller, false);
    let mut report = ReplayReport {
        frames: frames.len(),
        states: recorded.len(),
        identical: 0,
        max_difference_rad: 0.0,
        first_difference: None,
        unmatched: 0,
        held_steps: 0,
    };
    let mut matched = 0usize;
    let mut t_ns = 0u64;
    while t_ns < last_ns {
        let holding = held.iter().any(|(a, b)| (*a..*b).contains(&t_ns));
        let mut recorded_features = frames.get(&t_ns).map(|f| f.iter().copied());
        let stepped = if on_arrival {
            let frame = match recorded_features.as_mut() {
                Some(features) => FrameInput::New(features),
                None => FrameInput::None,
            };
            gaze.step_on(FrameClock::Arrival, frame, holding)
        } else {
            // A frame the cut recording lacks perceives the held features, as the loop did.
            let frame = match (schedule.frame_due(t_ns), recorded_features.as_mut()) {
                (true, Some(features)) => FrameInput::New(features),
                _ => FrameInput::None,
            };
            gaze.step(frame, holding)
        };
        if holding {
            report.held_steps += 1;
        }
        let next_ns = t_ns + schedule.step_ns;
        if schedule.state_due(next_ns)
            && let Some(recorded) = recorded.get(&next_ns)
        {
            matched += 1;
            // With gaze off the loop commands the neutral pose, but it records the
            // virtual model's state, which the replay reproduces all the same.
            let replayed = by_role(stepped.gaze.setpoints_rad);
            let difference = (recorded[0] - replayed[0])
                .abs()
                .max((recorded[1] - replayed[1]).abs());
            if recorded == &replayed {
                report.identical += 1;
            } else if report.first_difference.is_none() {
                report.first_difference = Some((next_ns as f64 * 1e-9, *recorded, replayed));
            }
            report.max_difference_rad = report.max_difference_rad.max(difference);
        }
        t_ns = next_ns;
    }
    report.unmatched = recorded.len() - matched;
    Ok(report)
}

/// Whether an `/events` entry says a live run began holding the gaze (`Some(true)`) or
/// resumed it (`Some(false)`): the one rule every reader of a run's holds goes by.
pub(crate) fn hold_change(event: &Event) -> Option<bool> {
    match event.kind {
        EventKind::PerceptionStale if event.message.contains("gaze held") => Some(true),
        EventKind::PerceptionResumed => Some(false),
        _ => None,
    }
}

/// The run-time intervals [held, resumed) in which a live run held the gaze.
fn held_intervals<'a>(events: impl Iterator<Item = &'a Event>) -> Vec<(u64, u64)> {
    let mut out = Vec::new();
    let mut since: Option<u64> = None;
    for e in events {
        match hold_change(e) {
            Some(true) => {
                since.get_or_insert(e.stamp_ns);
            }
            Some(false) => {
                if let Some(a) = since.take() {
                    out.push((a, e.stamp_ns));
                }
            }
            None => {}
        }
    }
    if let Some(a) = since {
        out.push((a, u64::MAX));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn event(stamp_ns: u64, kind: EventKind, message: &str) -> Event {
        Event {
            stamp_ns,
            kind,
            message: message.to_string(),
            count: None,
        }
    }

    #[test]
    fn held_intervals_pair_each_hold_with_its_resume() {
        let events = [
            event(
                5,
                EventKind::PerceptionStale,
                "perception: /rovio/pcl silent for 0.50 s: gaze held",
            ),
            event(9, EventKind::PerceptionResumed, "back"),
            event(
                20,
                EventKind::PerceptionStale,
                "perception: no feature cloud arrived during the run",
            ),
            event(30, EventKind::PerceptionStale, "x: gaze held"),
        ];
        assert_eq!(held_intervals(events.iter()), vec![(5, 9), (30, u64::MAX)]);
    }
}
