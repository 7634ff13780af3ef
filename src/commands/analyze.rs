//! `gaze analyze --reference REF --estimate EST`: absolute and relative trajectory error of
//! an estimate against a reference, computed the way `evo_ape` and `evo_rpe` compute them
//! (nearest-time association within `--t-max-diff`, optional alignment, translation part),
//! plus the final drift. Files are TUM (`t x y z qx qy qz qw`) or EuRoC CSV (`.csv`: `t[ns],
//! p, q` with w first). `--json` prints one JSON document.
//!
//! The analysis of recordings (`gaze analyze RUN.mcap`) is not built yet.

use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::analysis::trajectory::{
    Alignment, RpeDelta, RpeOptions, Statistics, Trajectory, TrajectoryError, align,
    ape_translation, associate, final_drift, read_euroc_csv, read_tum, rpe_translation,
};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The reference (ground-truth) trajectory: TUM, or EuRoC CSV if it ends in `.csv`.
    #[arg(long, value_name = "FILE")]
    pub reference: PathBuf,
    /// The estimated trajectory: TUM, or EuRoC CSV if it ends in `.csv`.
    #[arg(long, value_name = "FILE")]
    pub estimate: PathBuf,
    /// Alignment of the estimate to the reference before the errors.
    #[arg(long, value_enum, default_value = "none")]
    pub align: AlignArg,
    /// Largest stamp difference for associated poses, s (evo's `--t_max_diff`).
    #[arg(long, default_value_t = 0.01)]
    pub t_max_diff: f64,
    /// Added to the estimate's stamps, s (evo's `--t_offset`).
    #[arg(long, default_value_t = 0.0)]
    pub t_offset: f64,
    /// RPE step: frames, or metres with `--delta-unit m`.
    #[arg(long, default_value_t = 1.0)]
    pub delta: f64,
    #[arg(long, value_enum, default_value = "f")]
    pub delta_unit: DeltaUnit,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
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
    let reference = read(&args.reference)?;
    let estimate = read(&args.estimate)?;
    let (reference, estimate) = associate(&reference, &estimate, args.t_max_diff, args.t_offset)
        .map_err(|e| bad_input(e, "the trajectories share no stamps within --t-max-diff; check the time units and --t-offset"))?;
    let alignment = match args.align {
        AlignArg::None => Alignment::None,
        AlignArg::Se3 => Alignment::Se3,
        AlignArg::Sim3 => Alignment::Sim3,
        AlignArg::Posyaw => Alignment::PosYaw,
    };
    let (aligned, sim3) = align(&reference, &estimate, alignment)
        .map_err(|e| bad_input(e, "the alignment needs poses that span more than a line"))?;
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
        .context("cannot compute the APE")?;
    let rpe_errors = rpe_translation(
        &reference,
        &aligned,
        RpeOptions {
            delta,
            ..RpeOptions::default()
        },
    )
    .context("cannot compute the RPE")?;
    let rpe = Statistics::from_errors(&rpe_errors)
        .map_err(|e| bad_input(e, "no pose pairs for this --delta"))?;
    let drift = final_drift(&reference, &aligned)?;
    if args.json {
        let doc = json!({
            "reference": args.reference.display().to_string(),
            "estimate": args.estimate.display().to_string(),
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

fn read(path: &Path) -> anyhow::Result<Trajectory> {
    let result = if path.extension().is_some_and(|e| e == "csv") {
        read_euroc_csv(path)
    } else {
        read_tum(path)
    };
    result.map_err(|e| bad_input(e, "expected TUM (t x y z qx qy qz qw) or EuRoC CSV (.csv)"))
}

/// Bad trajectories are bad input (exit 2), with a hint.
fn bad_input(e: TrajectoryError, hint: &str) -> anyhow::Error {
    UsageError(format!("{e} (hint: {hint})")).into()
}
