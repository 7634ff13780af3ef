//! One run's report on disk: `summary.json` (every metric), `report.md` (the headline
//! numbers and the plots), `plots/*.png`, and the per-frame series as `frames.parquet` and
//! `frames.csv`.
//!
//! The plots: the base trajectory (truth vs VO); the VO error over time with tracking loss
//! shaded; tracked features and S; the view's coverage, information and occlusion tracks;
//! pan/tilt goals vs measured angles; base velocity vs the command. Every output is written whole or not at all (tables through a temporary name,
//! plots and text the same way).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::AnalysisError;
use super::metrics::{FrameRow, LostInterval, RunAnalysis, RunSummary};
use super::plot::{Band, Figure, Line, Panel, Rgb, render_png};
use super::table::frame_table;

/// The files a run's report consists of, relative to its directory.
pub const SUMMARY: &str = "summary.json";
pub const REPORT: &str = "report.md";
pub(crate) const FRAMES: &str = "frames";

/// Which parts of the report to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReportParts {
    pub plots: bool,
    pub tables: bool,
    /// Replace files of an earlier report (`--force`); without it, any file the report
    /// would write that exists already refuses the whole report, before anything is written.
    pub overwrite: bool,
}

/// Writes a run's report into `dir` (created if needed) and returns the files written.
pub fn write_run_report(
    analysis: &RunAnalysis,
    dir: &Path,
    parts: ReportParts,
) -> Result<Vec<PathBuf>, AnalysisError> {
    let figures = if parts.plots {
        run_figures(analysis)
    } else {
        Vec::new()
    };
    let mut outputs = vec![dir.join(SUMMARY), dir.join(REPORT)];
    if parts.tables {
        outputs.extend(["parquet", "csv"].map(|ext| dir.join(format!("{FRAMES}.{ext}"))));
    }
    outputs.extend(
        figures
            .iter()
            .map(|(name, _)| dir.join("plots").join(format!("{name}.png"))),
    );
    refuse_existing(dir, &outputs, parts.overwrite)?;
    create_dir(dir)?;
    let mut written = Vec::new();
    let summary = serde_json::to_string_pretty(&analysis.summary).expect("summaries serialise");
    written.push(write_text(&dir.join(SUMMARY), &(summary + "\n"))?);
    if parts.tables {
        frame_table(&analysis.frames).write(dir, FRAMES)?;
        written.push(dir.join(format!("{FRAMES}.parquet")));
        written.push(dir.join(format!("{FRAMES}.csv")));
    }
    let mut plots = Vec::new();
    if parts.plots {
        let plot_dir = dir.join("plots");
        create_dir(&plot_dir)?;
        for (name, figure) in figures {
            let path = plot_dir.join(format!("{name}.png"));
            render_png(&figure, &path)?;
            plots.push((name, figure.title.clone()));
            written.push(path);
        }
    }
    written.push(write_text(
        &dir.join(REPORT),
        &markdown(&analysis.summary, &plots, parts.tables),
    )?);
    Ok(written)
}

/// Refuses a report directory that is not a directory, or (unless `overwrite`) in which any
/// of `outputs` exists: an earlier report is never mixed with a new one.
pub fn refuse_existing(
    dir: &Path,
    outputs: &[PathBuf],
    overwrite: bool,
) -> Result<(), AnalysisError> {
    if dir.exists() && !dir.is_dir() {
        return Err(AnalysisError::Input {
            path: dir.to_path_buf(),
            reason: "exists and is not a directory; give a directory for the report".to_string(),
        });
    }
    match outputs.iter().find(|p| p.exists()) {
        Some(path) if !overwrite => Err(AnalysisError::Exists { path: path.clone() }),
        _ => Ok(()),
    }
}

pub(crate) fn create_dir(dir: &Path) -> Result<(), AnalysisError> {
    std::fs::create_dir_all(dir).map_err(|source| AnalysisError::Write {
        path: dir.to_path_buf(),
        source,
    })
}

/// Writes `text` to `path` through a temporary file in the same directory.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<PathBuf, AnalysisError> {
    let partial = path.with_extension("partial");
    let io = |source| AnalysisError::Write {
        path: path.to_path_buf(),
        source,
    };
    std::fs::write(&partial, text).map_err(io)?;
    std::fs::rename(&partial, path).map_err(io)?;
    Ok(path.to_path_buf())
}

pub(crate) const TRUTH: Rgb = Rgb(0, 0, 0);
pub(crate) const BASELINE: Rgb = Rgb(0, 114, 178);
pub(crate) const ACTIVE: Rgb = Rgb(230, 159, 0);
const SECOND: Rgb = Rgb(0, 158, 115);
const LOST: Rgb = Rgb(213, 94, 0);

fn series(frames: &[FrameRow], y: impl Fn(&FrameRow) -> Option<f64>) -> Vec<(f64, f64)> {
    frames
        .iter()
        .map(|r| (r.t_s, y(r).unwrap_or(f64::NAN)))
        .collect()
}

pub(crate) fn lost_bands(intervals: &[LostInterval]) -> Vec<Band> {
    intervals
        .iter()
        .map(|i| Band {
            start: i.start_s,
            end: i.end_s,
        })
        .collect()
}

fn with_bands(mut panel: Panel, intervals: &[LostInterval]) -> Panel {
    panel.bands = lost_bands(intervals);
    panel.band_label = (!intervals.is_empty()).then(|| "tracking lost".to_string());
    panel.band_color = LOST;
    panel
}

fn run_title(summary: &RunSummary) -> String {
    let gaze = match summary.run.gaze_on {
        Some(true) => "gaze on",
        Some(false) => "gaze off (baseline)",
        None => "gaze ?",
    };
    let name = summary.run.experiment.as_deref().unwrap_or("run");
    match summary.run.seed {
        Some(seed) => format!("{name}, {gaze}, seed {seed}"),
        None => format!("{name}, {gaze}"),
    }
}

/// The front end's track error against the truth, per frame; `None` without truth (only a
/// simulated run knows where a track should be).
fn track_error_panel(f: &[FrameRow], s: &RunSummary) -> Option<Panel> {
    if f.iter().all(|r| r.track_error_p50_px.is_none()) {
        return None;
    }
    let kind = s
        .front_end
        .as_ref()
        .and_then(|m| m.kind.as_deref())
        .unwrap_or("unknown");
    let mut panel = Panel::new(
        format!("Track error against the truth ({kind} front end)"),
        "time [s]",
        "error [px]",
    );
    panel.lines.push(Line::new(
        "largest of the frame",
        series(f, |r| r.track_error_max_px),
        TRUTH,
    ));
    panel.lines.push(Line::new(
        "median of the frame",
        series(f, |r| r.track_error_p50_px),
        ACTIVE,
    ));
    Some(panel)
}

/// How each frame's view served the VO (`controller::policy::ViewMeasures`): coverage,
/// pose and position information, and the share of occlusion tracks where the truth is
/// known; `None` for a run without `/gaze/features`.
fn view_figure(f: &[FrameRow], s: &RunSummary, title: &str) -> Option<Figure> {
    s.view?;
    let lost = &s.tracking.intervals;
    let mut figure = Figure::new(format!("The view: coverage and information ({title})"));
    let mut coverage = Panel::new(
        "Coverage G = ½ log det(C + ε²I) of the features' bearings",
        "time [s]",
        "G [ln rad²]",
    );
    coverage
        .lines
        .push(Line::new("coverage", series(f, |r| r.coverage), ACTIVE));
    figure.panels.push(with_bands(coverage, lost));
    let mut information = Panel::new(
        "Information F = log det(Λ₀ + Σ v_i Λ_i) of the features on the camera pose",
        "time [s]",
        "F [ln σ⁻²]",
    );
    information
        .lines
        .push(Line::new("pose", series(f, |r| r.pose_information), ACTIVE));
    information.lines.push(Line::new(
        "position (Schur complement)",
        series(f, |r| r.position_information),
        SECOND,
    ));
    figure.panels.push(with_bands(information, lost));
    if f.iter().any(|r| r.occlusion_share.is_some()) {
        let mut occlusion = Panel::new(
            format!(
                "Occlusion tracks: share with a truth error above {} px",
                super::metrics::OCCLUSION_ERROR_PX
            ),
            "time [s]",
            "share [%]",
        );
        occlusion.lines.push(Line::new(
            "occlusion tracks",
            series(f, |r| r.occlusion_share.map(|s| 100.0 * s)),
            TRUTH,
        ));
        figure.panels.push(with_bands(occlusion, lost));
    }
    Some(figure)
}

/// The figures of a run's report, with their file stems.
pub(crate) fn run_figures(analysis: &RunAnalysis) -> Vec<(&'static str, Figure)> {
    let f = &analysis.frames;
    let s = &analysis.summary;
    let title = run_title(s);
    let lost = &s.tracking.intervals;
    let mut trajectory = Figure::new(format!("Base trajectory: ground truth vs VO ({title})"));
    let mut along = Panel::new("Position along the rail", "time [s]", "x [m]");
    along.lines.push(Line::new(
        "ground truth (belt)",
        series(f, |r| Some(r.truth_x_m)),
        TRUTH,
    ));
    along.lines.push(Line::new(
        "VO base",
        series(f, |r| Some(r.vo_base_m[0])),
        ACTIVE,
    ));
    trajectory.panels.push(with_bands(along, lost));
    let mut off = Panel::new(
        "VO base off the rail (truth: y = 0, z = start height)",
        "time [s]",
        "offset [m]",
    );
    let z0 = f.first().map_or(0.0, |r| r.vo_base_m[2]);
    off.lines.push(Line::new(
        "y",
        series(f, |r| Some(r.vo_base_m[1])),
        BASELINE,
    ));
    off.lines.push(Line::new(
        "z − z(0)",
        series(f, |r| Some(r.vo_base_m[2] - z0)),
        SECOND,
    ));
    trajectory.panels.push(with_bands(off, lost));

    let mut error = Figure::new(format!("VO error over time ({title})"));
    let mut panel = Panel::new(
        format!(
            "|VO base − truth|, alignment {}: RMS {:.3} m, final {:.3} m",
            s.trajectory.alignment, s.trajectory.ape.rmse, s.trajectory.final_drift.end_error_m
        ),
        "time [s]",
        "error [m]",
    );
    panel.lines.push(Line::new(
        "VO base error",
        series(f, |r| r.vo_error_m),
        ACTIVE,
    ));
    error.panels.push(with_bands(panel, lost));

    let mut features = Figure::new(format!("Tracked features and S ({title})"));
    let mut tracked = Panel::new("Tracked features per frame", "time [s]", "features");
    tracked.lines.push(Line::new(
        "tracked",
        series(f, |r| r.tracked.map(|n| n as f64)),
        ACTIVE,
    ));
    if let Some(m) = &s.features {
        tracked.lines.push(
            Line::new(
                format!("threshold ({})", m.threshold),
                f.iter().map(|r| (r.t_s, m.threshold as f64)).collect(),
                TRUTH,
            )
            .dashed(),
        );
    }
    features.panels.push(with_bands(tracked, lost));
    let mut score = Panel::new("S = Σ v_f α_f (eq. 4.1)", "time [s]", "S");
    score
        .lines
        .push(Line::new("S", series(f, |r| r.score), SECOND));
    features.panels.push(with_bands(score, lost));

    if let Some(panel) = track_error_panel(f, s) {
        features.panels.push(with_bands(panel, lost));
    }

    let view = view_figure(f, s, &title);

    let mut gimbal = Figure::new(format!("Pan and tilt: goal vs measured ({title})"));
    for (name, goal, measured) in [
        (
            "pan",
            series(f, |r| r.pan_goal_rad),
            series(f, |r| Some(r.pan_rad)),
        ),
        (
            "tilt",
            series(f, |r| r.tilt_goal_rad),
            series(f, |r| Some(r.tilt_rad)),
        ),
    ] {
        let mut panel = Panel::new(format!("{name} servo"), "time [s]", "angle [rad]");
        panel
            .lines
            .push(Line::new("goal (setpoint)", goal, TRUTH).dashed());
        panel.lines.push(Line::new("measured", measured, ACTIVE));
        gimbal.panels.push(panel);
    }

    let mut velocity = Figure::new(format!("Base velocity: measured vs commanded ({title})"));
    let mut panel = Panel::new("Base velocity along the rail", "time [s]", "velocity [m/s]");
    panel.lines.push(
        Line::new(
            "commanded (trapezoid)",
            series(f, |r| r.base_velocity_command_m_s),
            TRUTH,
        )
        .dashed(),
    );
    panel.lines.push(Line::new(
        "measured (belt servo)",
        series(f, |r| Some(r.base_velocity_m_s)),
        ACTIVE,
    ));
    velocity.panels.push(panel);

    let mut figures = vec![
        ("trajectory", trajectory),
        ("error", error),
        ("features", features),
    ];
    if let Some(view) = view {
        figures.push(("view", view));
    }
    figures.extend([("gimbal", gimbal), ("base_velocity", velocity)]);
    // One time axis for every panel: the run's, not each series' finite span (S has no
    // value before the first gaze state, for instance).
    if let (Some(first), Some(last)) = (f.first(), f.last())
        && last.t_s > first.t_s
    {
        for panel in figures
            .iter_mut()
            .flat_map(|(_, fig)| fig.panels.iter_mut())
        {
            panel.x_range = Some((first.t_s, last.t_s));
        }
    }
    figures
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
}

fn markdown(s: &RunSummary, plots: &[(&str, String)], tables: bool) -> String {
    let mut md = String::new();
    let t = &s.trajectory;
    let _ = writeln!(md, "# Run report: {}\n", run_title(s));
    let _ = writeln!(md, "Recording: `{}`", s.run.path);
    let _ = writeln!(
        md,
        "({} backend, {:.1} s, images {}).\n",
        s.run.backend.as_deref().unwrap_or("unknown"),
        s.duration_s,
        match (s.run.images_recorded, s.run.images_dropped) {
            (Some(false), _) => "not recorded".to_string(),
            (_, Some(n)) => format!("recorded, {n} dropped"),
            _ => "unknown".to_string(),
        }
    );
    let _ = writeln!(md, "## VO error (base, against the belt's ground truth)\n");
    let _ = writeln!(md, "| metric | value |\n|---|---|");
    let _ = writeln!(md, "| alignment | {} (scale {:.4}) |", t.alignment, t.scale);
    let _ = writeln!(md, "| associated frames | {} |", t.associated);
    let _ = writeln!(
        md,
        "| APE m: rmse / mean / median / std / min / max | {:.4} / {:.4} / {:.4} / {:.4} / {:.4} / {:.4} |",
        t.ape.rmse, t.ape.mean, t.ape.median, t.ape.std, t.ape.min, t.ape.max
    );
    for r in &t.rpe {
        let _ = writeln!(
            md,
            "| RPE over {} m: rmse / mean / max (pairs) | {} / {} / {} ({}) |",
            r.delta_m,
            opt(r.statistics.map(|s| s.rmse), 4),
            opt(r.statistics.map(|s| s.mean), 4),
            opt(r.statistics.map(|s| s.max), 4),
            r.pairs
        );
    }
    let _ = writeln!(
        md,
        "| final error (end point) m | {:.4} |",
        t.final_drift.end_error_m
    );
    let _ = writeln!(
        md,
        "| final error, % of distance travelled ({:.3} m) | {} |",
        t.distance_travelled_m,
        opt(t.final_drift_percent_of_distance, 3)
    );
    let _ = writeln!(md, "\n## Perception\n");
    let _ = writeln!(md, "| metric | value |\n|---|---|");
    let k = &s.tracking;
    let _ = writeln!(
        md,
        "| tracking lost | {} intervals, {:.2} s ({} of {} frames) |",
        k.lost_intervals, k.lost_s, k.lost_frames, k.frames
    );
    if let Some(m) = &s.features {
        let _ = writeln!(
            md,
            "| tracked features per frame | mean {:.2}, min {}, max {}; {:.1} % of frames below {} |",
            m.mean,
            m.min,
            m.max,
            100.0 * m.share_below,
            m.threshold
        );
    }
    if let Some(m) = &s.front_end {
        let errors = m
            .track_error_px
            .map_or("no truth recorded".to_string(), |e| {
                format!(
                    "p50 {:.3}, p95 {:.3}, max {:.2} px ({} track-frames)",
                    e.p50, e.p95, e.max, e.samples
                )
            });
        let _ = writeln!(
            md,
            "| front end | {}; track error {errors}; {} tracks lost ({:.2} /s) |",
            m.kind.as_deref().unwrap_or("not recorded"),
            m.tracks_lost,
            m.tracks_lost_per_s
        );
    }
    if let Some(v) = &s.view {
        let _ = writeln!(
            md,
            "| view (means over frames) | coverage {} ln rad², pose information {}, position information {} ln σ⁻²; occlusion tracks (> {} px) {} |",
            opt(v.coverage_mean, 3),
            opt(v.pose_information_mean, 2),
            opt(v.position_information_mean, 2),
            v.occlusion_threshold_px,
            v.occlusion_share
                .map_or("no truth recorded".to_string(), |s| format!(
                    "{:.2} %",
                    100.0 * s
                ))
        );
    }
    if let Some(m) = &s.score {
        let _ = writeln!(
            md,
            "| S | mean {:.3}, min {:.3}, max {:.3} |",
            m.mean, m.min, m.max
        );
    }
    for (name, j) in [("pan", &s.pan), ("tilt", &s.tilt)] {
        let _ = writeln!(
            md,
            "| {name} | travel {:.3} rad, range [{:.3}, {:.3}] rad, goal − measured RMS {} rad |",
            j.travel_rad,
            j.min_rad,
            j.max_rad,
            opt(j.following_rms_rad, 4)
        );
    }
    let _ = writeln!(
        md,
        "| base | max speed {:.4} m/s, measured − commanded RMS {} m/s, furthest {:.4} m, end {:.4} m |",
        s.base.max_speed_m_s,
        opt(s.base.velocity_rms_error_m_s, 4),
        s.base.furthest_m,
        s.base.end_m
    );
    if !plots.is_empty() {
        let _ = writeln!(md, "\n## Plots\n");
        for (name, title) in plots {
            let _ = writeln!(md, "![{title}](plots/{name}.png)\n");
        }
    }
    let _ = writeln!(
        md,
        "\nEvery metric: `{SUMMARY}`.{}",
        if tables {
            format!(" Per-frame series: `{FRAMES}.parquet`, `{FRAMES}.csv`.")
        } else {
            String::new()
        }
    );
    md
}
