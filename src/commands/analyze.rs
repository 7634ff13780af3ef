//! `gaze analyze RUN.mcap`: the analysis of one rail run — VO base error against the belt's
//! ground truth, tracking loss, tracked features, S, gimbal travel, base velocity — written
//! as `summary.json`, `report.md` with PNG plots, and the per-frame series as Parquet and CSV
//! into `--out DIR` (default: `<recording stem>-analysis` beside the recording). An existing
//! report is not overwritten without `--force`.
//!
//! `gaze analyze --reference REF --estimate EST`: absolute and relative trajectory error of
//! an estimate against a reference, computed the way `evo_ape` and `evo_rpe` compute them
//! (nearest-time association within `--t-max-diff`, optional alignment, translation part),
//! plus the final drift. Files are TUM (`t x y z qx qy qz qw`) or EuRoC CSV (`.csv`: `t[ns],
//! p, q` with w first).
//!
//! `--json` prints one JSON document in either mode.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::analysis::metrics::AnalyzeOptions;
use crate::analysis::report::{REPORT, ReportParts, SUMMARY, refuse_existing, write_run_report};
use crate::analysis::trajectory::{
    Alignment, Association, RpeDelta, RpeOptions, Statistics, Trajectory, TrajectoryError, align,
    ape_translation, associate_with, final_drift, read_euroc_csv, read_tum, rpe_translation,
};

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("input").required(true).args(["recording", "reference"])))]
pub struct Args {
    /// A rail run's recording (MCAP).
    #[arg(value_name = "RUN.mcap", conflicts_with_all = ["reference", "estimate"])]
    pub recording: Option<PathBuf>,
    /// The reference (ground-truth) trajectory: TUM, or EuRoC CSV if it ends in `.csv`.
    #[arg(long, value_name = "FILE", requires = "estimate")]
    pub reference: Option<PathBuf>,
    /// The estimated trajectory: TUM, or EuRoC CSV if it ends in `.csv`.
    #[arg(long, value_name = "FILE", requires = "reference")]
    pub estimate: Option<PathBuf>,
    /// Alignment of the estimate to the reference before the errors (for a recording: the
    /// VO base pose to the belt's ground truth; the simulated VO starts at the true pose).
    #[arg(long, value_enum, default_value = "none")]
    pub align: AlignArg,
    /// How estimate poses find their reference: nearest stamp within `--t-max-diff` (as
    /// evo), or the reference interpolated at each estimate stamp.
    #[arg(long, value_enum, default_value = "nearest")]
    pub associate: AssociateArg,
    /// Largest stamp difference for associated poses, s (evo's `--t_max_diff`).
    #[arg(long, default_value_t = 0.01)]
    pub t_max_diff: f64,
    /// Added to the estimate's stamps, s (evo's `--t_offset`; trajectory files only).
    #[arg(long, default_value_t = 0.0)]
    pub t_offset: f64,
    /// RPE step: frames, or metres with `--delta-unit m` (trajectory files only).
    #[arg(long, default_value_t = 1.0)]
    pub delta: f64,
    #[arg(long, value_enum, default_value = "f")]
    pub delta_unit: DeltaUnit,
    /// Sub-trajectory lengths of a recording's RPE, m (repeat or comma-separate).
    #[arg(long = "rpe-length", value_name = "M", value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0])]
    pub rpe_lengths_m: Vec<f64>,
    /// Frames with fewer tracked features count as "below" (default: the VO's minimum inliers).
    #[arg(long, value_name = "N")]
    pub min_tracked: Option<usize>,
    /// Where a recording's report goes (default: `<stem>-analysis` beside the recording).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Replace an existing report in the output directory.
    #[arg(long)]
    pub force: bool,
    /// Skip the plots.
    #[arg(long)]
    pub no_plots: bool,
    /// Skip the Parquet and CSV tables.
    #[arg(long)]
    pub no_tables: bool,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AssociateArg {
    Nearest,
    Interpolate,
}

fn association(args: &Args) -> Association {
    match args.associate {
        AssociateArg::Nearest => Association::Nearest {
            max_diff_s: args.t_max_diff,
        },
        AssociateArg::Interpolate => Association::Interpolate,
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum AlignArg {
    None,
    Se3,
    Sim3,
    Posyaw,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DeltaUnit {
    /// Frames (evo's `--delta_unit f`).
    F,
    /// Metres (evo's `--delta_unit m`).
    M,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let alignment = match args.align {
        AlignArg::None => Alignment::None,
        AlignArg::Se3 => Alignment::Se3,
        AlignArg::Sim3 => Alignment::Sim3,
        AlignArg::Posyaw => Alignment::PosYaw,
    };
    // For recordings and trajectory files alike (association uses both).
    for (flag, value) in [
        ("--t-max-diff", args.t_max_diff),
        ("--t-offset", args.t_offset),
    ] {
        if !value.is_finite() || (flag == "--t-max-diff" && value < 0.0) {
            let message = format!("{flag} {value}: must be a finite number of seconds");
            return Err(UsageError(message).into());
        }
    }
    match (&args.recording, &args.reference, &args.estimate) {
        (Some(recording), _, _) => analyze_recording(recording, alignment, &args),
        (None, Some(reference), Some(estimate)) => {
            analyze_files(reference, estimate, alignment, &args)
        }
        _ => Err(UsageError("give a recording, or --reference and --estimate".into()).into()),
    }
}

/// Where a recording's report goes by default: `<stem>-analysis` beside it.
pub fn default_report_dir(recording: &Path) -> PathBuf {
    let stem = recording
        .file_stem()
        .map_or("run".into(), |s| s.to_string_lossy().into_owned());
    recording.with_file_name(format!("{stem}-analysis"))
}

fn analyze_recording(path: &Path, alignment: Alignment, args: &Args) -> anyhow::Result<Outcome> {
    for (flag, given) in [
        ("--t-offset", args.t_offset != 0.0),
        ("--delta", args.delta != 1.0),
        ("--delta-unit", args.delta_unit != DeltaUnit::F),
    ] {
        if given {
            let message =
                format!("{flag} is for trajectory files; a recording's RPE takes --rpe-length");
            return Err(UsageError(message).into());
        }
    }
    if let Some(bad) = args
        .rpe_lengths_m
        .iter()
        .find(|l| !(l.is_finite() && **l > 0.0))
    {
        return Err(UsageError(format!(
            "--rpe-length {bad}: must be a positive length in metres"
        ))
        .into());
    }
    let options = AnalyzeOptions {
        alignment,
        association: association(args),
        rpe_lengths_m: args.rpe_lengths_m.clone(),
        min_tracked: args.min_tracked,
    };
    let out = args.out.clone().unwrap_or_else(|| default_report_dir(path));
    // Before the analysis, which takes a while: the files every report has. The plots and
    // tables are checked with the rest when the report is written.
    refuse_existing(&out, &[out.join(SUMMARY), out.join(REPORT)], args.force)?;
    let analysis = super::analyze_run(path, &options)?;
    let written = write_run_report(
        &analysis,
        &out,
        ReportParts {
            plots: !args.no_plots,
            tables: !args.no_tables,
            overwrite: args.force,
        },
    )
    .context("cannot write the report")?;
    let s = &analysis.summary;
    if args.json {
        let mut doc = serde_json::to_value(s)?;
        doc["outputs"] = json!(
            written
                .iter()
                .map(|p| p.display().to_string())
                .collect::<Vec<_>>()
        );
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        let t = &s.trajectory;
        println!(
            "{}: {:.1} s, {} frames",
            s.run.path, s.duration_s, s.tracking.frames
        );
        println!(
            "VO base error   APE rmse {:.4} m, max {:.4} m; final {:.4} m ({} of {:.3} m travelled); alignment {}",
            t.ape.rmse,
            t.ape.max,
            t.final_drift.end_error_m,
            t.final_drift_percent_of_distance
                .map_or("–".into(), |p| format!("{p:.2} %")),
            t.distance_travelled_m,
            t.alignment
        );
        println!(
            "tracking lost   {} intervals, {:.2} s",
            s.tracking.lost_intervals, s.tracking.lost_s
        );
        if let Some(f) = &s.features {
            println!(
                "features        mean {:.2}, min {}, {:.1} % of frames below {}",
                f.mean,
                f.min,
                100.0 * f.share_below,
                f.threshold
            );
        }
        if let Some(v) = &s.view {
            let number = |v: Option<f64>, digits: usize| {
                v.map_or("–".to_string(), |v| format!("{v:.digits$}"))
            };
            println!(
                "view            coverage {} ln rad², information {} (position {}) ln σ⁻²; occlusion tracks {}",
                number(v.coverage_mean, 2),
                number(v.pose_information_mean, 1),
                number(v.position_information_mean, 1),
                v.occlusion_share
                    .map_or("not known".to_string(), |s| format!("{:.1} %", 100.0 * s))
            );
        }
        println!("report          {}", out.join("report.md").display());
    }
    Ok(Outcome::Success)
}

fn analyze_files(
    reference_path: &Path,
    estimate_path: &Path,
    alignment: Alignment,
    args: &Args,
) -> anyhow::Result<Outcome> {
    let reference = read(reference_path)?;
    let estimate = read(estimate_path)?;
    // A pair that cannot be compared is bad input, named by both files.
    let pair = format!(
        "{} against {}",
        estimate_path.display(),
        reference_path.display()
    );
    let bad_pair = |e: TrajectoryError, hint: &str| -> anyhow::Error {
        UsageError(format!(
            "{pair}: {} (hint: {hint})",
            crate::text::error_text(&e)
        ))
        .into()
    };
    let (reference, ids) = associate_with(&reference, &estimate, association(args), args.t_offset)
        .map_err(|e| bad_pair(e, "the trajectories do not overlap in time (within --t-max-diff); check the time units and --t-offset"))?;
    let estimate = estimate.select(&ids);
    let (aligned, sim3) = align(&reference, &estimate, alignment)
        .map_err(|e| bad_pair(e, "the alignment needs poses that span more than a line"))?;
    let delta = match args.delta_unit {
        DeltaUnit::F => {
            if !(args.delta >= 1.0 && args.delta.fract() == 0.0) {
                let message = format!("--delta {}: frames must be a whole number ≥ 1", args.delta);
                return Err(UsageError(message).into());
            }
            RpeDelta::Frames(args.delta as usize)
        }
        DeltaUnit::M => RpeDelta::Metres {
            delta_m: args.delta,
            rel_tol: 0.1,
        },
    };
    let ape = Statistics::from_errors(&ape_translation(&reference, &aligned)?)
        .map_err(|e| bad_pair(e, "no associated poses"))?;
    let rpe_errors = rpe_translation(
        &reference,
        &aligned,
        RpeOptions {
            delta,
            ..RpeOptions::default()
        },
    )
    .map_err(|e| {
        bad_pair(
            e,
            "the RPE needs pose pairs --delta apart: more poses, or a smaller --delta",
        )
    })?;
    let rpe = Statistics::from_errors(&rpe_errors)
        .map_err(|e| bad_pair(e, "no pose pairs for this --delta"))?;
    let drift = final_drift(&reference, &aligned)?;
    if args.json {
        let doc = json!({
            "reference": reference_path.display().to_string(),
            "estimate": estimate_path.display().to_string(),
            "associated": reference.len(),
            "alignment": format!("{:?}", args.align).to_lowercase(),
            "scale": sim3.scale,
            "ape": ape,
            "rpe": rpe,
            "rpe_pairs": rpe_errors.len(),
            "final_drift": drift,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "{} poses associated; alignment {:?} (scale {:.6})",
            reference.len(),
            args.align,
            sim3.scale
        );
        for (name, s) in [("APE", &ape), ("RPE", &rpe)] {
            println!(
                "{name} m: rmse {:.6} mean {:.6} median {:.6} std {:.6} min {:.6} max {:.6} sse {:.6}",
                s.rmse, s.mean, s.median, s.std, s.min, s.max, s.sse
            );
        }
        println!(
            "final drift {:.6} m over {:.3} m{}",
            drift.end_error_m,
            drift.reference_path_length_m,
            drift
                .percent_of_path
                .map_or(String::new(), |p| format!(" ({p:.3} %)"))
        );
    }
    Ok(Outcome::Success)
}

/// A trajectory file, with one warning if it repeats stamps (evo reads such files too).
fn read(path: &Path) -> anyhow::Result<Trajectory> {
    let result = if path.extension().is_some_and(|e| e == "csv") {
        read_euroc_csv(path)
    } else {
        read_tum(path)
    };
    let read = result
        .map_err(|e| bad_input(e, "expected TUM (t x y z qx qy qz qw) or EuRoC CSV (.csv)"))?;
    if let Some(repeated) = &read.repeated_stamps {
        eprintln!("gaze: warning: {}: {repeated}", path.display());
    }
    Ok(read.trajectory)
}

/// Bad trajectories are bad input (exit 2), with a hint.
fn bad_input(e: TrajectoryError, hint: &str) -> anyhow::Error {
    UsageError(format!("{} (hint: {hint})", crate::text::error_text(&e))).into()
}
