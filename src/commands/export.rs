//! `gaze export RUN.mcap --tum DIR`: a rail run's trajectories as TUM files (`t x y z qx qy
//! qz qw`, t in seconds since the start of the run), for `evo` or any other tool:
//! `truth.tum` (the base from the belt servo, one pose per status), `estimate.tum` (the VO
//! base pose through the forward kinematics at the measured joint angles, one per frame) and
//! `vo_camera.tum` (the VO's cam0 pose as estimated). A ROS recording reprocessed (backend
//! `recording`: no rig, no ground truth) has only `vo_camera.tum`. Existing files are not
//! overwritten without `--force`.

use std::path::PathBuf;

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::analysis::metrics::{base_trajectories, camera_trajectory, stamped_trajectory};
use crate::analysis::series::RunSeries;
use crate::analysis::trajectory::write_tum;
use crate::record::Recording;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A rail run's recording (MCAP).
    #[arg(value_name = "RUN.mcap")]
    pub recording: PathBuf,
    /// Write the trajectories as TUM files into this directory.
    #[arg(long, value_name = "DIR")]
    pub tum: PathBuf,
    /// Replace existing files.
    #[arg(long)]
    pub force: bool,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let names = ["truth.tum", "estimate.tum", "vo_camera.tum"];
    let bad = |e: crate::analysis::AnalysisError| -> anyhow::Error {
        if e.is_bad_input() {
            UsageError(crate::text::error_text(&e)).into()
        } else {
            e.into()
        }
    };
    let mut recording = Recording::open(&args.recording).map_err(|e| bad(e.into()))?;
    // A reprocessed ROS recording has the VO's poses and nothing to measure them by.
    let without_rig = recording
        .metadata()
        .get(crate::record::header::RUN_METADATA)
        .and_then(|m| m.get("backend"))
        .is_some_and(|b| b == crate::record::header::Backend::Recording.as_str());
    let names = if without_rig { &names[2..] } else { &names[..] };
    if args.tum.exists() && !args.tum.is_dir() {
        let message = format!(
            "{}: exists and is not a directory; --tum names the directory for the trajectories",
            args.tum.display()
        );
        return Err(UsageError(message).into());
    }
    let paths: Vec<PathBuf> = names.iter().map(|n| args.tum.join(n)).collect();
    if !args.force
        && let Some(existing) = paths.iter().find(|p| p.exists())
    {
        let message = format!(
            "{}: already exists; not overwritten without --force",
            existing.display()
        );
        return Err(UsageError(message).into());
    }
    if let Some(warning) = recording.warning() {
        eprintln!("gaze: warning: {warning}");
    }
    let trajectories = if without_rig {
        let poses = crate::analysis::series::vo_poses(&mut recording).map_err(bad)?;
        vec![stamped_trajectory(&poses)]
    } else {
        let series = RunSeries::read(&mut recording).map_err(bad)?;
        let (truth, estimate) = base_trajectories(&series).map_err(bad)?;
        vec![truth, estimate, camera_trajectory(&series)]
    };
    std::fs::create_dir_all(&args.tum)
        .with_context(|| format!("{}: cannot create the directory", args.tum.display()))?;
    for (path, trajectory) in paths.iter().zip(&trajectories) {
        write_tum(path, trajectory)?;
    }
    if args.json {
        let files: Vec<_> = paths
            .iter()
            .zip(&trajectories)
            .map(|(p, t)| json!({"path": p.display().to_string(), "poses": t.len()}))
            .collect();
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({ "files": files }))?
        );
    } else {
        for (path, trajectory) in paths.iter().zip(&trajectories) {
            println!("{}: {} poses", path.display(), trajectory.len());
        }
    }
    Ok(Outcome::Success)
}
