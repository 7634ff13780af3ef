//! One rail run recorded, from set-up to tear-down: the one sequence `gaze run`, a sweep's
//! task and the benchmarks all go through, so that what one runs the others run.
//!
//! The order is the rig's safety and the recording's integrity, and it is this function's
//! code, not its callers' care:
//!
//! 1. Live perception connects first: a ROS master that cannot be reached is refused while
//!    nothing has moved and no file exists.
//! 2. The rig starts (the servos are pinged, configured and torqued, or refuse to be) before
//!    a recording exists: a rig that cannot start leaves no empty recording behind.
//! 3. The recording is created, and its writer threads started.
//! 4. Real-time mode (when asked) is entered after those threads exist, which would
//!    otherwise inherit `SCHED_FIFO`: only the loop's thread runs real-time.
//! 5. The loop runs ([`super::run`]).
//! 6. Live perception is dropped (the ROS bridge unsubscribes) before the servos stop.
//! 7. The rig is dropped (belt stopped, torque off: the hardware guard's drop) before the
//!    recording closes.
//! 8. The recording is finished (its end-of-run marker and drop counts written) when the
//!    loop completed or stopped on a fault; when the loop failed it is closed without the
//!    marker, keeping what was recorded (`gaze info` says it is incomplete, `gaze recover`
//!    rebuilds an index if needed).
//!
//! What differs between callers is passed in: how live perception connects and how the rig
//! starts (closures, so the order above holds whoever calls), the recording's path and
//! options, and [`Hooks`] for what a terminal wants (a pacer, a progress bar, messages).

use std::path::{Path, PathBuf};

use super::RailExperiment;
use super::perceiver::Perceiver;
use super::recording::RailRecorder;
use super::run::ExperimentError;
use super::summary::RailSummary;
use crate::record::header::Provenance;
use crate::record::{RecordError, RecorderOptions, RecorderReport};
use crate::rig::Rig;
use crate::rig::hardware::LoopJitter;
use crate::rig::realtime::RealtimeError;

/// Why a session ended without a finished recording. `E` is the caller's error for what it
/// passed in (connecting live perception, starting the rig).
#[derive(Debug, thiserror::Error)]
pub enum SessionError<E> {
    /// Live perception or the rig could not start: nothing moved, no recording exists.
    #[error("{0}")]
    Setup(E),
    #[error(transparent)]
    Create(RecordError),
    /// The loop failed; the recording keeps what was recorded before the failure.
    #[error(
        "the rail experiment failed ({} keeps what was recorded before the failure: gaze info \
         reads it, gaze recover rebuilds its index): {source}",
        path.display()
    )]
    Run {
        path: PathBuf,
        #[source]
        source: ExperimentError,
    },
    #[error("{}: cannot finish the recording: {source}", path.display())]
    Finish {
        path: PathBuf,
        #[source]
        source: RecordError,
    },
}

/// The recording of a session.
pub struct RecordingSpec<'a> {
    pub path: &'a Path,
    pub options: RecorderOptions,
    /// Simulated perception: render the stereo images and record them. (With live
    /// perception the profile's `ros.images` says whether the live images are recorded.)
    pub images: bool,
    pub info: &'a Provenance,
    /// Enter real-time mode for the loop (a hardware profile's `[bus] realtime`).
    pub realtime: bool,
}

/// What a caller watches of a session; every method has a default that does nothing.
pub trait Hooks {
    /// The recording exists at `path`, with `channels` channels (what a live view's
    /// client can subscribe to); the loop starts when this returns.
    fn recording_started(&mut self, _path: &Path, _channels: usize) {}
    /// Real-time mode was asked for: entered, or refused (the run goes on without it).
    fn realtime(&mut self, _entered: Result<(), RealtimeError>) {}
    /// The loop is about to log messages of run time `t_s` (s): a pacer waits here, so no
    /// message leaves before its time.
    fn progress(&mut self, _t_s: f64) {}
    /// The loop has ended and the rig has stopped, whatever the outcome.
    fn loop_ended(&mut self) {}
}

/// Hooks that watch nothing (a sweep's task, a benchmark).
pub struct Quiet;

impl Hooks for Quiet {}

/// What a session recorded.
#[derive(Debug)]
pub struct Recorded {
    pub summary: RailSummary,
    pub report: RecorderReport,
    /// Images the disk could not take in time (a run that keeps real time drops them).
    pub images_dropped: u64,
    /// The control ticks' real periods (a rig that keeps real time).
    pub loop_period: Option<LoopJitter>,
    /// Whether the rig's last safe stop reached the servos (module doc of `crate::rig`).
    pub stop_reached: bool,
}

/// The experiment's simulated rig, as [`record`]'s `start_rig` gives it.
pub fn simulated_rig(exp: &RailExperiment) -> Result<Box<dyn Rig>, crate::rig::RigError> {
    Ok(Box::new(exp.simulated_rig()?))
}

/// Records one rail run of `exp` (module doc, steps 1–8). `connect` gives live perception
/// (or `None` for the simulated camera, IMU and VO), `start_rig` the started rig.
pub fn record<E>(
    exp: &RailExperiment,
    connect: impl FnOnce() -> Result<Option<Box<dyn Perceiver>>, E>,
    start_rig: impl FnOnce() -> Result<Box<dyn Rig>, E>,
    spec: RecordingSpec<'_>,
    hooks: &mut dyn Hooks,
) -> Result<Recorded, SessionError<E>> {
    let mut live = connect().map_err(SessionError::Setup)?;
    let mut rig = start_rig().map_err(SessionError::Setup)?;
    let images_recorded = match &live {
        Some(_) => exp.profile.ros.images,
        None => spec.images,
    };
    let mut recorder = RailRecorder::create(
        spec.path,
        spec.options,
        exp,
        images_recorded,
        live.is_some(),
        spec.info,
    )
    .map_err(SessionError::Create)?;
    hooks.recording_started(spec.path, recorder.channel_count());
    if spec.realtime {
        hooks.realtime(crate::rig::realtime::enter());
    }
    let run = {
        let mut progress = |t_s: f64| hooks.progress(t_s);
        match live.as_deref_mut() {
            Some(perception) => {
                super::run::run(exp, rig.as_mut(), perception, &mut recorder, &mut progress)
            }
            None => super::run::run_simulated(
                exp,
                rig.as_mut(),
                spec.images,
                &mut recorder,
                &mut progress,
            ),
        }
    };
    drop(live);
    let loop_period = rig.loop_period();
    let stop_reached = rig.stop_reached();
    drop(rig);
    hooks.loop_ended();
    let summary = match run {
        Ok(summary) => summary,
        Err(source) => {
            // Closed without the end-of-run marker (step 8).
            drop(recorder);
            return Err(SessionError::Run {
                path: spec.path.to_path_buf(),
                source,
            });
        }
    };
    let images_dropped = recorder.images_dropped();
    let report = recorder.finish().map_err(|source| SessionError::Finish {
        path: spec.path.to_path_buf(),
        source,
    })?;
    Ok(Recorded {
        summary,
        report,
        images_dropped,
        loop_period,
        stop_reached,
    })
}

#[cfg(test)]
mod tests {
    use std::cell::RefCell;
    use std::rc::Rc;

    use nalgebra::Isometry3;

    use super::*;
    use crate::experiment::perceiver::{PerceivedFrame, SimulatedPerceiver};
    use crate::experiment::sink::RunSink;
    use crate::record::messages::ServoStatus;
    use crate::rig::{RigError, RigPose};

    /// What happened, in order.
    type Log = Rc<RefCell<Vec<&'static str>>>;

    fn experiment() -> RailExperiment {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail-hardware-short.toml");
        crate::config::load_rail_experiment(&path).unwrap()
    }

    /// The simulated rig, saying when it stops (is dropped).
    struct LoggedRig(crate::rig::sim::SimRig, Log);

    impl Rig for LoggedRig {
        fn command(
            &mut self,
            goals_rad: &[f64; 2],
            pulley_rate_rad_s: f64,
        ) -> Result<(), RigError> {
            self.0.command(goals_rad, pulley_rate_rad_s)
        }
        fn advance_to(&mut self, t_ns: u64) -> Result<(), RigError> {
            self.0.advance_to(t_ns)
        }
        fn status(&mut self) -> Result<[ServoStatus; 3], RigError> {
            self.0.status()
        }
        fn pose(&self) -> RigPose {
            self.0.pose()
        }
    }

    impl Drop for LoggedRig {
        fn drop(&mut self) {
            self.1.borrow_mut().push("rig stopped");
        }
    }

    /// The simulated perception, saying when it is dropped (a bridge unsubscribes then).
    struct LoggedPerceiver(SimulatedPerceiver, Log);

    impl Perceiver for LoggedPerceiver {
        fn front_end(&self) -> &'static str {
            self.0.front_end()
        }
        fn frame(
            &mut self,
            t_ns: u64,
            index: u64,
            world_from_cam0: &Isometry3<f64>,
            sink: &mut dyn RunSink,
        ) -> Result<PerceivedFrame, ExperimentError> {
            self.0.frame(t_ns, index, world_from_cam0, sink)
        }
    }

    impl Drop for LoggedPerceiver {
        fn drop(&mut self) {
            self.1.borrow_mut().push("perception dropped");
        }
    }

    struct LoggedHooks(Log);

    impl Hooks for LoggedHooks {
        fn recording_started(&mut self, path: &Path, channels: usize) {
            assert!(path.exists() && channels > 0);
            self.0.borrow_mut().push("recording created");
        }
        fn loop_ended(&mut self) {
            self.0.borrow_mut().push("loop ended");
        }
    }

    fn spec<'a>(path: &'a Path, info: &'a Provenance) -> RecordingSpec<'a> {
        RecordingSpec {
            path,
            options: RecorderOptions::default(),
            images: false,
            info,
            realtime: false,
        }
    }

    #[test]
    fn a_session_keeps_the_safety_order_and_finishes_its_recording() {
        let exp = experiment();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let log = Log::default();
        let connect = || -> Result<Option<Box<dyn Perceiver>>, RigError> {
            log.borrow_mut().push("perception connected");
            let rig = exp.simulated_rig()?;
            let start = crate::experiment::run::camera_pose(&exp, &rig);
            let schedule = crate::experiment::run::schedule(&exp);
            let perception = SimulatedPerceiver::new(&exp, &schedule, start, false).unwrap();
            Ok(Some(Box::new(LoggedPerceiver(perception, log.clone()))))
        };
        let start_rig = || -> Result<Box<dyn Rig>, RigError> {
            log.borrow_mut().push("rig started");
            Ok(Box::new(LoggedRig(exp.simulated_rig()?, log.clone())))
        };
        let info = Provenance::default();
        let recorded = record(
            &exp,
            connect,
            start_rig,
            spec(&path, &info),
            &mut LoggedHooks(log.clone()),
        )
        .unwrap();
        assert_eq!(
            *log.borrow(),
            [
                "perception connected",
                "rig started",
                "recording created",
                "perception dropped",
                "rig stopped",
                "loop ended"
            ]
        );
        assert!(recorded.summary.fault.is_none() && recorded.summary.frames > 0);
        // Finished after the rig stopped: the end-of-run marker is there.
        let recording = crate::record::Recording::open(&path).unwrap();
        let summary = &recording.metadata()[crate::record::SUMMARY_METADATA];
        assert_eq!(summary["complete"], "true");
    }

    #[test]
    fn a_rig_that_cannot_start_leaves_no_recording_and_a_perception_that_cannot_connect_no_rig() {
        let exp = experiment();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("run.mcap");
        let info = Provenance::default();
        let refused = || -> Result<Box<dyn Rig>, &str> { Err("servo 3: no reply") };
        let e = record(&exp, || Ok(None), refused, spec(&path, &info), &mut Quiet).unwrap_err();
        assert!(
            matches!(e, SessionError::Setup("servo 3: no reply")),
            "{e:?}"
        );
        assert!(!path.exists());

        let started = std::cell::Cell::new(false);
        let start_rig = || -> Result<Box<dyn Rig>, &str> {
            started.set(true);
            Err("unreachable")
        };
        let unreachable = || -> Result<Option<Box<dyn Perceiver>>, &str> { Err("no ROS master") };
        let e = record(&exp, unreachable, start_rig, spec(&path, &info), &mut Quiet).unwrap_err();
        assert!(matches!(e, SessionError::Setup("no ROS master")), "{e:?}");
        assert!(!started.get() && !path.exists());
    }
}
