//! The metrics of one rail run: trajectory error of the VO base pose against the belt's
//! ground truth (as `evo` computes it: association, alignment, APE, RPE, final drift), and
//! the perception metrics (tracking loss, tracked features, the views' coverage and
//! information and the share of occlusion tracks, S, gimbal travel, base velocity).
//!
//! The VO base pose is the VO camera pose carried back to the base through the forward
//! kinematics at the *measured* joint angles (report eq. 3.25–3.26: `H_b^w = H_c^w H_b^c(q)`),
//! the servo readings linearly interpolated to the frame's stamp. The true base pose is
//! `(x_belt, 0, h)` with the rail along world x and no rotation (the rig's convention).
//!
//! One [`FrameRow`] per VO frame feeds the tables and plots; the [`RunSummary`] holds the
//! scalars. Units: m, s, rad, m/s; `t_s` is seconds since the start of the run.

use nalgebra::{Isometry3, Translation3, UnitQuaternion};

use super::AnalysisError;
use super::series::RunSeries;
use super::trajectory::{
    Alignment, Association, FinalDrift, RpeDelta, RpeOptions, Statistics, Trajectory, align,
    ape_translation, associate_with, final_drift, rpe_translation,
};
use crate::record::messages::{ServoStatus, VoStatus};
use crate::record::reader::Stamped;
use crate::record::stats::{Percentiles, tracks_ended};

/// How a run is analysed.
#[derive(Clone, Debug, PartialEq)]
pub struct AnalyzeOptions {
    pub alignment: Alignment,
    /// How VO frames find their ground-truth partner (evo's nearest time within
    /// `--t_max_diff` by default).
    pub association: Association,
    /// Sub-trajectory lengths for the RPE, m.
    pub rpe_lengths_m: Vec<f64>,
    /// A frame with fewer tracked features counts as "below"; `None`: the VO's minimum
    /// inliers, below which it cannot estimate a pose.
    pub min_tracked: Option<usize>,
}

impl Default for AnalyzeOptions {
    fn default() -> Self {
        AnalyzeOptions {
            // The simulated VO starts at the true pose, so its world frame is the truth's.
            alignment: Alignment::None,
            association: Association::Nearest { max_diff_s: 0.01 },
            rpe_lengths_m: vec![0.5, 1.0, 2.0],
            min_tracked: None,
        }
    }
}

/// One VO frame with everything measured at its stamp.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRow {
    pub t_s: f64,
    /// Ground-truth base position along the rail, m.
    pub truth_x_m: f64,
    /// Distance the base has travelled since the start (out and back adds up), m.
    pub stroke_m: f64,
    /// The VO base position (after alignment), m.
    pub vo_base_m: [f64; 3],
    /// |VO base − truth| of the associated pair, m; `None` if the frame had no partner.
    pub vo_error_m: Option<f64>,
    /// `initialising`, `tracking` or `lost`; `None` without a `/vo/status` at this stamp.
    pub vo_state: Option<String>,
    pub tracked: Option<usize>,
    pub inliers: Option<usize>,
    pub reprojection_rms_px: Option<f64>,
    /// Median and largest truth error of this frame's tracks, px (simulation only).
    pub track_error_p50_px: Option<f64>,
    pub track_error_max_px: Option<f64>,
    /// Share of this frame's tracks whose truth error exceeds [`OCCLUSION_ERROR_PX`], 0–1
    /// (simulation only).
    pub occlusion_share: Option<f64>,
    /// The view measures of this frame's features (`controller::policy::ViewMeasures`): the
    /// coverage `G`, ln rad², and the pose and position information `F`, ln σ_b² units.
    pub coverage: Option<f64>,
    pub pose_information: Option<f64>,
    pub position_information: Option<f64>,
    /// S (eq. 4.1) of the latest gaze state at or before the frame.
    pub score: Option<f64>,
    pub pan_goal_rad: Option<f64>,
    pub pan_rad: f64,
    pub tilt_goal_rad: Option<f64>,
    pub tilt_rad: f64,
    /// Measured base velocity (belt servo velocity × pulley radius), m/s.
    pub base_velocity_m_s: f64,
    /// Commanded base velocity (`/rail/command`), m/s.
    pub base_velocity_command_m_s: Option<f64>,
}

/// An interval of lost tracking, s since the start.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LostInterval {
    pub start_s: f64,
    pub end_s: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RpeAtLength {
    pub delta_m: f64,
    pub pairs: usize,
    /// `None` when the trajectory is too short for a pair at this length.
    pub statistics: Option<Statistics>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrajectoryMetrics {
    pub alignment: String,
    pub associated: usize,
    pub scale: f64,
    pub ape: Statistics,
    pub rpe: Vec<RpeAtLength>,
    pub final_drift: FinalDrift,
    /// Distance the base travelled by the ground truth, m.
    pub distance_travelled_m: f64,
    /// `final_drift.end_error_m` as a percentage of `distance_travelled_m`.
    pub final_drift_percent_of_distance: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TrackingMetrics {
    pub frames: usize,
    pub lost_frames: usize,
    pub lost_intervals: usize,
    pub lost_s: f64,
    pub intervals: Vec<LostInterval>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FeatureMetrics {
    pub mean: f64,
    pub min: usize,
    pub max: usize,
    pub threshold: usize,
    /// Share of frames with fewer than `threshold` tracked features, 0–1.
    pub share_below: f64,
}

/// The front end's tracks over the run, from `/gaze/features`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrontEndMetrics {
    /// `image` or `model`, as the recorded configuration says (`None` in older files).
    pub kind: Option<String>,
    /// Each track's distance from the true reprojection of the surface point it started
    /// on, over every track of every frame (simulation only), px.
    pub track_error_px: Option<Percentiles>,
    /// Tracks that ended (in one frame, gone in the next), in all and per second.
    pub tracks_lost: usize,
    pub tracks_lost_per_s: f64,
}

/// A track further than this from the true reprojection of its surface point has left it:
/// it follows an occluding edge or another surface (a KLT drift of a few tenths of a pixel
/// is not one), px.
pub const OCCLUSION_ERROR_PX: f64 = 3.0;

/// How the views served the VO over the run (issue 25, item 2): the means over the frames
/// with features of each frame's view measures (`FrameRow`), and the share of occlusion
/// tracks.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ViewMetrics {
    /// Mean coverage `G`, ln rad² (higher: features spread wider over the image).
    pub coverage_mean: Option<f64>,
    /// Mean pose information `F`, ln of σ_b² units (higher: a better constrained pose).
    pub pose_information_mean: Option<f64>,
    /// Mean position information (the translation's Schur complement), ln σ_b² units.
    pub position_information_mean: Option<f64>,
    /// Share of all tracks of all frames with a truth error above
    /// `occlusion_threshold_px`, 0–1 (simulation only).
    pub occlusion_share: Option<f64>,
    pub occlusion_threshold_px: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScoreMetrics {
    pub mean: f64,
    pub min: f64,
    pub max: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointMetrics {
    /// Σ |Δq| of the measured angle, rad.
    pub travel_rad: f64,
    pub min_rad: f64,
    pub max_rad: f64,
    /// RMS of goal − measured over the statuses with a goal, rad.
    pub following_rms_rad: Option<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct BaseMetrics {
    pub max_speed_m_s: f64,
    /// RMS of measured − commanded velocity, m/s.
    pub velocity_rms_error_m_s: Option<f64>,
    /// Furthest ground-truth position from the start, m.
    pub furthest_m: f64,
    /// Ground-truth position at the end, m (the profile returns to 0).
    pub end_m: f64,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RunSummary {
    pub run: super::series::RunInfo,
    pub duration_s: f64,
    pub trajectory: TrajectoryMetrics,
    pub tracking: TrackingMetrics,
    pub features: Option<FeatureMetrics>,
    /// The front end's tracks: truth errors and losses (absent in older summaries).
    #[serde(default)]
    pub front_end: Option<FrontEndMetrics>,
    /// The views' coverage, information and occlusion tracks (absent in older summaries).
    #[serde(default)]
    pub view: Option<ViewMetrics>,
    pub score: Option<ScoreMetrics>,
    pub pan: JointMetrics,
    pub tilt: JointMetrics,
    pub base: BaseMetrics,
}

/// A run's analysis: the summary and the per-frame rows.
#[derive(Clone, Debug)]
pub struct RunAnalysis {
    pub summary: RunSummary,
    pub frames: Vec<FrameRow>,
}

fn seconds(stamp_ns: u64) -> f64 {
    stamp_ns as f64 / 1e9
}

/// The value of `f` at `stamp_ns`, linearly interpolated between the bracketing samples
/// and held beyond the ends. `samples` must be in stamp order and not empty.
fn interpolate<T>(
    samples: &[T],
    stamp_of: impl Fn(&T) -> u64,
    f: impl Fn(&T) -> f64,
    stamp_ns: u64,
) -> f64 {
    let i = samples.partition_point(|s| stamp_of(s) <= stamp_ns);
    if i == 0 {
        return f(&samples[0]);
    }
    if i == samples.len() {
        return f(&samples[i - 1]);
    }
    let (a, b) = (&samples[i - 1], &samples[i]);
    let (ta, tb) = (stamp_of(a), stamp_of(b));
    if tb == ta {
        return f(b);
    }
    let w = (stamp_ns - ta) as f64 / (tb - ta) as f64;
    f(a) + w * (f(b) - f(a))
}

/// The latest sample at or before `stamp_ns`.
fn latest<T>(samples: &[Stamped<T>], stamp_ns: u64) -> Option<&T> {
    let i = samples.partition_point(|s| s.log_time_ns <= stamp_ns);
    (i > 0).then(|| &samples[i - 1].message)
}

/// The sample at exactly `stamp_ns`, else the latest before it within `tolerance_ns`.
fn at<T>(samples: &[Stamped<T>], stamp_ns: u64, tolerance_ns: u64) -> Option<&T> {
    let i = samples.partition_point(|s| s.log_time_ns <= stamp_ns);
    (i > 0 && stamp_ns - samples[i - 1].log_time_ns <= tolerance_ns)
        .then(|| &samples[i - 1].message)
}

fn servo_angle(series: &[Stamped<ServoStatus>], stamp_ns: u64) -> f64 {
    interpolate(
        series,
        |s| s.log_time_ns,
        |s| s.message.present_position_rad,
        stamp_ns,
    )
}

pub(crate) fn world_from_true_base(x_m: f64, height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(x_m, 0.0, height_m),
        UnitQuaternion::identity(),
    )
}

/// The ground-truth base trajectory (one pose per belt status) and the VO base trajectory
/// (one pose per VO frame, through the forward kinematics at the measured joint angles),
/// stamps in seconds since the start of the run.
pub fn base_trajectories(series: &RunSeries) -> Result<(Trajectory, Trajectory), AnalysisError> {
    let path = &series.info.path;
    let trajectory_error = |what: &'static str, source| AnalysisError::Trajectory {
        path: path.clone(),
        what,
        source,
    };
    let height = series.base_height_m;
    let reference = Trajectory::new(
        series.base.iter().map(|b| seconds(b.stamp_ns)).collect(),
        series
            .base
            .iter()
            .map(|b| world_from_true_base(b.position_m, height))
            .collect(),
    )
    .map_err(|e| trajectory_error("the ground truth", e))?;
    let chain = &series.pan_tilt.chain;
    let joint_angles = |stamp_ns: u64| {
        [
            servo_angle(series.joint_series(0), stamp_ns),
            servo_angle(series.joint_series(1), stamp_ns),
        ]
    };
    let estimate = Trajectory::new(
        series.vo_pose.iter().map(|(t, _)| seconds(*t)).collect(),
        series
            .vo_pose
            .iter()
            .map(|(t, world_from_cam0)| chain.world_from_base(world_from_cam0, &joint_angles(*t)))
            .collect(),
    )
    .map_err(|e| trajectory_error("the VO base poses", e))?;
    Ok((reference, estimate))
}

/// The VO camera (cam0) trajectory as estimated, stamps in seconds.
pub fn camera_trajectory(series: &RunSeries) -> Trajectory {
    stamped_trajectory(&series.vo_pose)
}

/// Poses stamped in ns of the run's clock, as a trajectory stamped in s.
pub fn stamped_trajectory(poses: &[(u64, Isometry3<f64>)]) -> Trajectory {
    Trajectory {
        stamps_s: poses.iter().map(|(t, _)| seconds(*t)).collect(),
        poses: poses.iter().map(|(_, p)| *p).collect(),
    }
}

/// Analyses a run's series.
pub fn analyze(series: &RunSeries, options: &AnalyzeOptions) -> Result<RunAnalysis, AnalysisError> {
    let path = series.info.path.clone();
    let trajectory_error = |what: &'static str, source| AnalysisError::Trajectory {
        path: path.clone(),
        what,
        source,
    };
    let (reference, estimate) = base_trajectories(series)?;
    let (reference_a, ids_estimate) =
        associate_with(&reference, &estimate, options.association, 0.0)
            .map_err(|e| trajectory_error("association of VO and ground truth", e))?;
    let estimate_a = estimate.select(&ids_estimate);
    let (aligned, sim3) = align(&reference_a, &estimate_a, options.alignment)
        .map_err(|e| trajectory_error("alignment", e))?;
    let ape_errors =
        ape_translation(&reference_a, &aligned).map_err(|e| trajectory_error("the APE", e))?;
    let ape = Statistics::from_errors(&ape_errors).map_err(|e| trajectory_error("the APE", e))?;
    let mut rpe = Vec::new();
    for &delta_m in &options.rpe_lengths_m {
        let errors = rpe_translation(
            &reference_a,
            &aligned,
            RpeOptions {
                delta: RpeDelta::Metres {
                    delta_m,
                    rel_tol: 0.1,
                },
                ..RpeOptions::default()
            },
        );
        // A run shorter than the length gives no pairs: reported as such, not an error.
        let errors = errors.unwrap_or_default();
        rpe.push(RpeAtLength {
            delta_m,
            pairs: errors.len(),
            statistics: Statistics::from_errors(&errors).ok(),
        });
    }
    let drift =
        final_drift(&reference_a, &aligned).map_err(|e| trajectory_error("the final drift", e))?;
    let distance_travelled_m = reference.path_length_m();

    // Per-frame rows. The estimate's index i is the VO frame i.
    let mut error_of_frame = vec![None; estimate.len()];
    let mut aligned_of_frame: Vec<Isometry3<f64>> =
        estimate.poses.iter().map(|p| sim3.apply(p)).collect();
    for (k, &i) in ids_estimate.iter().enumerate() {
        error_of_frame[i] = Some(ape_errors[k]);
        aligned_of_frame[i] = aligned.poses[k];
    }
    let stroke = cumulative_distance(series);
    let period_ns = median_period_ns(series.vo_pose.iter().map(|(t, _)| *t));
    let tolerance_ns = period_ns / 2;
    let radius = series.belt.pulley_diameter_m / 2.0;
    let frames: Vec<FrameRow> = series
        .vo_pose
        .iter()
        .enumerate()
        .map(|(i, (t, _))| {
            let t = *t;
            let status = at(&series.vo_status, t, tolerance_ns);
            let frame_tracks = series
                .tracks
                .binary_search_by_key(&t, |f| f.stamp_ns)
                .ok()
                .map(|k| &series.tracks[k]);
            let errors = frame_tracks.and_then(|f| Percentiles::of(f.errors_px.iter().copied()));
            let view = frame_tracks.map(|f| series.view.of(&f.positions_in_camera_m));
            let p = aligned_of_frame[i].translation.vector;
            FrameRow {
                t_s: seconds(t),
                truth_x_m: interpolate(&series.base, |b| b.stamp_ns, |b| b.position_m, t),
                stroke_m: interpolate(&stroke, |s| s.0, |s| s.1, t),
                vo_base_m: [p.x, p.y, p.z],
                vo_error_m: error_of_frame[i],
                vo_state: status.map(|s| s.state.clone()),
                tracked: status.map(|s| s.tracked),
                inliers: status.map(|s| s.inliers),
                reprojection_rms_px: status.and_then(|s| s.reprojection_rms_px),
                track_error_p50_px: errors.map(|e| e.p50),
                track_error_max_px: errors.map(|e| e.max),
                occlusion_share: frame_tracks.and_then(|f| occlusion_share(&f.errors_px)),
                coverage: view.and_then(|v| v.coverage),
                pose_information: view.and_then(|v| v.pose_information),
                position_information: view.and_then(|v| v.position_information),
                score: latest(&series.gaze, t).map(|g| g.score),
                pan_goal_rad: at(&series.pan, t, tolerance_ns).and_then(|s| s.goal_position_rad),
                pan_rad: servo_angle(&series.pan, t),
                tilt_goal_rad: at(&series.tilt, t, tolerance_ns).and_then(|s| s.goal_position_rad),
                tilt_rad: servo_angle(&series.tilt, t),
                base_velocity_m_s: interpolate(
                    &series.belt_status,
                    |s| s.log_time_ns,
                    |s| s.message.velocity_rad_s * radius,
                    t,
                ),
                base_velocity_command_m_s: at(&series.rail, t, tolerance_ns)
                    .map(|r| r.velocity_m_s),
            }
        })
        .collect();

    let summary = RunSummary {
        run: series.info.clone(),
        duration_s: series
            .base
            .last()
            .zip(series.base.first())
            .map_or(0.0, |(l, f)| seconds(l.stamp_ns - f.stamp_ns)),
        trajectory: TrajectoryMetrics {
            alignment: format!("{:?}", options.alignment).to_lowercase(),
            associated: ids_estimate.len(),
            scale: sim3.scale,
            ape,
            rpe,
            final_drift: drift,
            distance_travelled_m,
            final_drift_percent_of_distance: (distance_travelled_m > 0.0)
                .then(|| 100.0 * drift.end_error_m / distance_travelled_m),
        },
        tracking: tracking(&series.vo_status, period_ns),
        features: features(series, options),
        front_end: front_end(series),
        view: view(series, &frames),
        score: score(series),
        pan: joint(&series.pan),
        tilt: joint(&series.tilt),
        base: base(series, radius),
    };
    Ok(RunAnalysis { summary, frames })
}

/// `(stamp, distance travelled so far)` at every belt status.
fn cumulative_distance(series: &RunSeries) -> Vec<(u64, f64)> {
    let mut total = 0.0;
    let mut last = series.base.first().map_or(0.0, |b| b.position_m);
    series
        .base
        .iter()
        .map(|b| {
            total += (b.position_m - last).abs();
            last = b.position_m;
            (b.stamp_ns, total)
        })
        .collect()
}

fn median_period_ns(stamps: impl Iterator<Item = u64>) -> u64 {
    let stamps: Vec<u64> = stamps.collect();
    let mut gaps: Vec<u64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    if gaps.is_empty() {
        return 0;
    }
    gaps.sort_unstable();
    gaps[gaps.len() / 2]
}

/// Lost intervals from `/vo/status`: maximal runs of `lost` frames, each from its first lost
/// frame to the next frame (or one period after the last).
fn tracking(statuses: &[Stamped<VoStatus>], period_ns: u64) -> TrackingMetrics {
    let mut intervals = Vec::new();
    let mut start: Option<u64> = None;
    let mut lost_frames = 0;
    for s in statuses {
        let lost = s.message.state == "lost";
        lost_frames += usize::from(lost);
        match (lost, start) {
            (true, None) => start = Some(s.log_time_ns),
            (false, Some(t0)) => {
                intervals.push(LostInterval {
                    start_s: seconds(t0),
                    end_s: seconds(s.log_time_ns),
                });
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(t0), Some(last)) = (start, statuses.last()) {
        intervals.push(LostInterval {
            start_s: seconds(t0),
            end_s: seconds(last.log_time_ns + period_ns),
        });
    }
    TrackingMetrics {
        frames: statuses.len(),
        lost_frames,
        lost_intervals: intervals.len(),
        // fold, not sum: an empty f64 sum is −0.0.
        lost_s: intervals.iter().fold(0.0, |a, i| a + (i.end_s - i.start_s)),
        intervals,
    }
}

fn features(series: &RunSeries, options: &AnalyzeOptions) -> Option<FeatureMetrics> {
    let tracked: Vec<usize> = series.vo_status.iter().map(|s| s.message.tracked).collect();
    let threshold = options.min_tracked.unwrap_or(series.vo_min_inliers);
    (!tracked.is_empty()).then(|| FeatureMetrics {
        mean: tracked.iter().sum::<usize>() as f64 / tracked.len() as f64,
        min: *tracked.iter().min().expect("not empty"),
        max: *tracked.iter().max().expect("not empty"),
        threshold,
        share_below: tracked.iter().filter(|&&n| n < threshold).count() as f64
            / tracked.len() as f64,
    })
}

fn front_end(series: &RunSeries) -> Option<FrontEndMetrics> {
    let (first, last) = (series.tracks.first()?, series.tracks.last()?);
    let lost: usize = series
        .tracks
        .windows(2)
        .map(|w| tracks_ended(&w[0].ids, &w[1].ids))
        .sum();
    // The run's span of frames plus one frame period: the same seconds the run's own
    // summary divides by.
    let frames = series.tracks.len() as f64;
    let span_s = seconds(last.stamp_ns - first.stamp_ns) * frames / (frames - 1.0).max(1.0);
    Some(FrontEndMetrics {
        kind: series.front_end.clone(),
        track_error_px: Percentiles::of(
            series
                .tracks
                .iter()
                .flat_map(|f| f.errors_px.iter().copied()),
        ),
        tracks_lost: lost,
        tracks_lost_per_s: if span_s > 0.0 {
            lost as f64 / span_s
        } else {
            0.0
        },
    })
}

/// The share of `errors_px` above [`OCCLUSION_ERROR_PX`]; `None` without truth.
fn occlusion_share(errors_px: &[f64]) -> Option<f64> {
    (!errors_px.is_empty()).then(|| {
        errors_px
            .iter()
            .filter(|e| **e > OCCLUSION_ERROR_PX)
            .count() as f64
            / errors_px.len() as f64
    })
}

/// The run's view metrics: the frames' measures averaged, the occlusion share over every
/// track of every frame (not a mean of the frames' shares, which would weigh a frame of
/// three tracks as one of thirty). `None` for a run without `/gaze/features`.
fn view(series: &RunSeries, frames: &[FrameRow]) -> Option<ViewMetrics> {
    if series.tracks.is_empty() {
        return None;
    }
    let mean = |value: fn(&FrameRow) -> Option<f64>| {
        let values: Vec<f64> = frames
            .iter()
            .filter_map(value)
            .filter(|v| v.is_finite())
            .collect();
        (!values.is_empty()).then(|| values.iter().sum::<f64>() / values.len() as f64)
    };
    let errors: Vec<f64> = series
        .tracks
        .iter()
        .flat_map(|f| f.errors_px.iter().copied())
        .collect();
    Some(ViewMetrics {
        coverage_mean: mean(|r| r.coverage),
        pose_information_mean: mean(|r| r.pose_information),
        position_information_mean: mean(|r| r.position_information),
        occlusion_share: occlusion_share(&errors),
        occlusion_threshold_px: OCCLUSION_ERROR_PX,
    })
}

fn score(series: &RunSeries) -> Option<ScoreMetrics> {
    let s: Vec<f64> = series.gaze.iter().map(|g| g.message.score).collect();
    (!s.is_empty()).then(|| ScoreMetrics {
        mean: s.iter().sum::<f64>() / s.len() as f64,
        min: s.iter().copied().fold(f64::INFINITY, f64::min),
        max: s.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    })
}

fn joint(series: &[Stamped<ServoStatus>]) -> JointMetrics {
    let q: Vec<f64> = series
        .iter()
        .map(|s| s.message.present_position_rad)
        .collect();
    let following: Vec<f64> = series
        .iter()
        .filter_map(|s| {
            s.message
                .goal_position_rad
                .map(|g| g - s.message.present_position_rad)
        })
        .collect();
    JointMetrics {
        travel_rad: q.windows(2).fold(0.0, |a, w| a + (w[1] - w[0]).abs()),
        min_rad: q.iter().copied().fold(f64::INFINITY, f64::min),
        max_rad: q.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        following_rms_rad: rms(&following),
    }
}

fn rms(values: &[f64]) -> Option<f64> {
    (!values.is_empty())
        .then(|| (values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt())
}

fn base(series: &RunSeries, radius_m: f64) -> BaseMetrics {
    let tolerance_ns = median_period_ns(series.belt_status.iter().map(|s| s.log_time_ns)) / 2;
    let velocity_errors: Vec<f64> = series
        .belt_status
        .iter()
        .filter_map(|s| {
            at(&series.rail, s.log_time_ns, tolerance_ns)
                .map(|r| s.message.velocity_rad_s * radius_m - r.velocity_m_s)
        })
        .collect();
    BaseMetrics {
        max_speed_m_s: series
            .belt_status
            .iter()
            .map(|s| (s.message.velocity_rad_s * radius_m).abs())
            .fold(0.0, f64::max),
        velocity_rms_error_m_s: rms(&velocity_errors),
        furthest_m: series
            .base
            .iter()
            .map(|b| b.position_m)
            .fold(0.0, |a: f64, b| if b.abs() > a.abs() { b } else { a }),
        end_m: series.base.last().map_or(0.0, |b| b.position_m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stamped<T>(t: u64, message: T) -> Stamped<T> {
        Stamped {
            log_time_ns: t,
            message,
        }
    }

    #[test]
    fn interpolation_is_linear_inside_and_held_outside() {
        let s = [(10u64, 1.0), (20, 3.0), (40, -1.0)];
        let f = |t| interpolate(&s, |p| p.0, |p| p.1, t);
        assert_eq!(f(0), 1.0);
        assert_eq!(f(10), 1.0);
        assert_eq!(f(15), 2.0);
        assert_eq!(f(30), 1.0);
        assert_eq!(f(99), -1.0);
    }

    #[test]
    fn exact_or_recent_samples_only() {
        let s = [stamped(100, 'a'), stamped(200, 'b')];
        assert_eq!(at(&s, 200, 0), Some(&'b'));
        assert_eq!(at(&s, 220, 25), Some(&'b'));
        assert_eq!(at(&s, 230, 25), None);
        assert_eq!(at(&s, 50, 25), None);
        assert_eq!(latest(&s, 150), Some(&'a'));
        assert_eq!(latest(&s, 99), None);
    }

    #[test]
    fn lost_intervals_run_from_the_first_lost_frame_to_the_next_good_one() {
        let states = [
            "tracking", "lost", "lost", "tracking", "lost", "tracking", "lost", "lost",
        ];
        let statuses: Vec<Stamped<VoStatus>> = states
            .iter()
            .enumerate()
            .map(|(i, state)| {
                stamped(
                    i as u64 * 50_000_000,
                    VoStatus {
                        stamp_ns: i as u64 * 50_000_000,
                        state: state.to_string(),
                        tracked: 0,
                        inliers: 0,
                        reprojection_rms_px: None,
                        position_error_m: None,
                    },
                )
            })
            .collect();
        let m = tracking(&statuses, 50_000_000);
        assert_eq!(m.frames, 8);
        assert_eq!(m.lost_frames, 5);
        assert_eq!(m.lost_intervals, 3);
        let spans: Vec<(f64, f64)> = m.intervals.iter().map(|i| (i.start_s, i.end_s)).collect();
        assert_eq!(spans, vec![(0.05, 0.15), (0.2, 0.25), (0.3, 0.4)]);
        // Five lost frames of 50 ms each.
        assert!((m.lost_s - 0.25).abs() < 1e-12, "{}", m.lost_s);
    }

    #[test]
    fn occlusion_tracks_are_those_beyond_the_threshold() {
        assert_eq!(occlusion_share(&[]), None);
        assert_eq!(occlusion_share(&[0.1, 3.0, 3.01, 10.0]), Some(0.5));
        assert_eq!(occlusion_share(&[0.2; 7]), Some(0.0));
    }

    #[test]
    fn median_period_ignores_one_long_gap() {
        assert_eq!(
            median_period_ns([0, 50, 100, 150, 900, 950].into_iter()),
            50
        );
        assert_eq!(median_period_ns([7].into_iter()), 0);
    }
}
