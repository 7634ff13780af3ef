//! The rail run's summary ([`RailSummary`], printed by `gaze run` and in its `--json`) and
//! the statistics the loop keeps to make it (`RunStats`).
//!
//! Per camera frame: tracked features, whether the VO is lost, its camera position error
//! against the rig's pose (m), the distance the camera travelled; per step: the gimbal's
//! travel (rad); per controller sample: S. Errors are against the pose the rig reports: the
//! truth on the simulated rig, the measured pose on hardware.

use serde::Serialize;

use crate::perception::tracker::TrackedFeature;
use crate::record::stats::{Percentiles, tracks_ended};

/// The run's summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RailSummary {
    pub duration_s: f64,
    pub frames: u64,
    pub tracking_lost_s: f64,
    pub tracking_lost_intervals: u64,
    pub tracked_features_mean: f64,
    pub tracked_features_min: usize,
    pub score_mean: f64,
    /// Camera position error of the VO against the simulated truth at the end, m.
    pub final_vo_error_m: f64,
    /// RMS of that error over all frames, m.
    pub rms_vo_error_m: f64,
    /// Largest error over the run, m.
    pub max_vo_error_m: f64,
    /// Distance the camera travelled, m (for drift in %).
    pub distance_m: f64,
    pub gimbal_travel_rad: f64,
    /// Where the tracked features came from: `image` (corners tracked in the rendered
    /// images), `model` (chosen from the scene's geometry) or `ros` (live perception).
    pub front_end: &'static str,
    /// Simulation truth: each track's distance from the true reprojection of the surface
    /// point it started on, over every track of every frame, px; `None` without truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub track_error_px: Option<Percentiles>,
    /// Tracks that ended (tracked in one frame, gone in the next), per second of the run.
    pub tracks_lost_per_s: f64,
    /// The rig fault that ended the run early (hardware runs), if any.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// Live perception's streams (runs with `--ros`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<LiveSummary>,
}

/// What live perception delivered.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveSummary {
    pub clouds: u64,
    /// From a cloud's ROS stamp to the first goal write after the controller perceived it,
    /// ms (publisher and gaze on one clock).
    pub latency_ms_p50: Option<f64>,
    pub latency_ms_p99: Option<f64>,
    pub latency_samples: usize,
    pub topics: Vec<LiveTopic>,
    /// Messages lagged or rejected over all topics.
    pub lost: u64,
    /// gaze's own perception on the live images (`[live] perception = "images"`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub images: Option<LiveImages>,
}

/// What gaze's own perception made of a stereo camera's image streams
/// (`crate::experiment::own_perception`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct LiveImages {
    /// Left and right images of one stamp.
    pub pairs: u64,
    /// Pairs the front end and the VO took.
    pub tracked: u64,
    /// Pairs dropped for a newer one before the front end took them (it was busy).
    pub skipped: u64,
    /// Images dropped without their partner, per camera.
    pub unpaired_cam0: u64,
    pub unpaired_cam1: u64,
    /// Images not of the profile's size, dropped.
    pub wrong_size: u64,
}

/// One live topic's counts.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LiveTopic {
    pub topic: String,
    pub received: u64,
    pub decoded: u64,
    pub rejected: u64,
    pub lagged: u64,
}

/// What the loop counts while it runs (module doc).
#[derive(Default)]
pub(crate) struct RunStats {
    frames: u64,
    lost_frames: u64,
    lost_s: f64,
    pub lost_intervals: u64,
    tracked_sum: usize,
    tracked_min: Option<usize>,
    score_sum: f64,
    samples: u64,
    error_sq_sum: f64,
    error_max: f64,
    last_error: f64,
    pub distance_m: f64,
    pub gimbal_travel_rad: f64,
    track_errors_px: Vec<f64>,
    /// The track ids of the last frame (and this one's, reused).
    last_ids: Vec<u64>,
    ids: Vec<u64>,
    tracks_lost: u64,
}

impl RunStats {
    /// A camera frame's tracks: their truth errors, and how many of the last frame's are
    /// gone.
    pub fn tracks(&mut self, tracked: &[TrackedFeature]) {
        self.track_errors_px
            .extend(tracked.iter().filter_map(|f| f.track_error_px));
        self.ids.clear();
        self.ids.extend(tracked.iter().map(|f| f.id));
        self.tracks_lost += tracks_ended(&self.last_ids, &self.ids) as u64;
        std::mem::swap(&mut self.ids, &mut self.last_ids);
    }

    /// A camera frame: `tracked` features, the VO lost or not, its error (m), the frame
    /// period (s).
    pub fn frame(&mut self, tracked: usize, lost: bool, error_m: f64, dt_s: f64) {
        self.frames += 1;
        if lost {
            self.lost_frames += 1;
            self.lost_s += dt_s;
        }
        self.tracked_sum += tracked;
        self.tracked_min = Some(self.tracked_min.map_or(tracked, |m| m.min(tracked)));
        self.error_sq_sum += error_m * error_m;
        self.error_max = self.error_max.max(error_m);
        self.last_error = error_m;
    }

    /// A controller sample's score S.
    pub fn sample(&mut self, score: f64) {
        self.samples += 1;
        self.score_sum += score;
    }

    /// The summary of a run of `duration_s` with `frames` camera frames whose features came
    /// from `front_end`.
    pub fn summary(&self, duration_s: f64, frames: u64, front_end: &'static str) -> RailSummary {
        let n = self.frames.max(1) as f64;
        RailSummary {
            duration_s,
            frames,
            tracking_lost_s: self.lost_s,
            tracking_lost_intervals: self.lost_intervals,
            tracked_features_mean: self.tracked_sum as f64 / n,
            tracked_features_min: self.tracked_min.unwrap_or(0),
            score_mean: self.score_sum / self.samples.max(1) as f64,
            final_vo_error_m: self.last_error,
            rms_vo_error_m: (self.error_sq_sum / n).sqrt(),
            max_vo_error_m: self.error_max,
            distance_m: self.distance_m,
            gimbal_travel_rad: self.gimbal_travel_rad,
            front_end,
            track_error_px: Percentiles::of(self.track_errors_px.iter().copied()),
            tracks_lost_per_s: if duration_s > 0.0 {
                self.tracks_lost as f64 / duration_s
            } else {
                0.0
            },
            fault: None,
            live: None,
        }
    }
}
