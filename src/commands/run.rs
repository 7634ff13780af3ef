//! `gaze run EXPERIMENT`: runs a study (one run per base speed) and prints its summary —
//! a table, or with `--json` one JSON document on stdout. `--csv DIR` writes the time
//! series, one row per integration step, one file per run (until the recording lands);
//! it refuses to overwrite an existing file.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::controller::{JointRole, Timing};
use crate::study::{self, Row, RunSummary, Study};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The experiment file (TOML).
    pub experiment: PathBuf,
    /// Gaze control on or off (overrides the file's `controller.gaze`).
    #[arg(long, value_enum)]
    pub gaze: Option<GazeSwitch>,
    /// Seed for the scene's random clouds (overrides the file's `study.seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print one JSON document on stdout instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write the time series as CSV files into this directory.
    #[arg(long, value_name = "DIR")]
    pub csv: Option<PathBuf>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum GazeSwitch {
    On,
    Off,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let mut study =
        crate::config::load_experiment(&args.experiment).context("cannot load the experiment")?;
    if let Some(g) = args.gaze {
        study.controller.gaze_on = g == GazeSwitch::On;
    }
    if let Some(seed) = args.seed {
        study.seed = seed;
    }
    let speeds = study.motion.speeds();
    let mut writers = Vec::new();
    if let Some(dir) = &args.csv {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("{}: cannot create the directory", dir.display()))?;
        for speed in &speeds {
            let path = csv_path(dir, &study, *speed);
            // Never overwrite an earlier run's output.
            if path.exists() {
                let message = format!(
                    "{}: already exists; remove it or choose another --csv directory",
                    path.display()
                );
                return Err(UsageError(message).into());
            }
            let file = File::create_new(&path)
                .with_context(|| format!("{}: cannot create", path.display()))?;
            let mut w = BufWriter::new(file);
            writeln!(w, "{}", CSV_HEADER)?;
            writers.push((path, w));
        }
    }
    let mut write_error = None;
    let summaries = study::run(&study, &mut |i, row| {
        if let Some((path, w)) = writers.get_mut(i)
            && write_error.is_none()
            && let Err(e) = write_row(w, &study, row)
        {
            write_error = Some((path.clone(), e));
        }
    })
    .context("cannot run the study")?;
    if let Some((path, e)) = write_error {
        return Err(e).with_context(|| format!("{}: cannot write", path.display()));
    }
    for (path, mut w) in writers {
        w.flush()
            .with_context(|| format!("{}: cannot write", path.display()))?;
    }
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&document(&args.experiment, &study, &summaries))?
        );
    } else {
        print_table(&args.experiment, &study, &summaries);
    }
    Ok(Outcome::Success)
}

const CSV_HEADER: &str = "t_s,base_x_m,base_y_m,base_z_m,stroke_m,moving,pan_rad,tilt_rad,pan_rate_rad_s,tilt_rate_rad_s,pan_accel_rad_s2,tilt_accel_rad_s2,applied_torque_x_n_m,applied_torque_y_n_m,sampled_torque_x_n_m,sampled_torque_y_n_m,score,visible";

fn csv_path(dir: &Path, study: &Study, speed: Option<f64>) -> PathBuf {
    let gaze = if study.controller.gaze_on {
        "on"
    } else {
        "off"
    };
    match speed {
        Some(v) => dir.join(format!("{}-v{v}-gaze-{gaze}.csv", study.name)),
        None => dir.join(format!("{}-gaze-{gaze}.csv", study.name)),
    }
}

fn write_row(w: &mut impl Write, study: &Study, row: &Row) -> std::io::Result<()> {
    let g = &row.gaze;
    let pan = study.pan_tilt.joint(JointRole::Pan);
    let tilt = study.pan_tilt.joint(JointRole::Tilt);
    writeln!(
        w,
        "{:.6},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        g.t_s,
        row.base_m.x,
        row.base_m.y,
        row.base_m.z,
        row.stroke_m,
        u8::from(row.moving),
        g.setpoints_rad[pan],
        g.setpoints_rad[tilt],
        g.joints.qd[pan],
        g.joints.qd[tilt],
        g.acceleration_rad_s2[pan],
        g.acceleration_rad_s2[tilt],
        g.applied_torque_n_m.x,
        g.applied_torque_n_m.y,
        g.last_sample.torque_n_m.x,
        g.last_sample.torque_n_m.y,
        g.last_sample.score,
        g.last_sample.visible
    )
}

/// The JSON summary: study identity, the controller as tuned, and the run's response (at
/// the top level for one run, as `sweep` with one entry per base speed otherwise).
pub fn document(experiment: &Path, study: &Study, summaries: &[RunSummary]) -> serde_json::Value {
    let c = &study.controller;
    let pan = study.pan_tilt.joint(JointRole::Pan);
    let tilt = study.pan_tilt.joint(JointRole::Tilt);
    let timing = match c.timing {
        Timing::Continuous => json!({"kind": "continuous"}),
        Timing::SampleAndHold {
            rate_hz,
            delay_periods,
        } => {
            json!({"kind": "sample-and-hold", "rate_hz": rate_hz, "delay_periods": delay_periods})
        }
    };
    let joint_damping = c.joint_damping(&study.pan_tilt);
    let mut doc = json!({
        "experiment": experiment.display().to_string(),
        "study": study.name,
        "description": study.description,
        "gaze": if c.gaze_on { "on" } else { "off" },
        "seed": study.seed,
        "features": study.scene.feature_count(),
        "controller": {
            "timing": timing,
            "step_s": c.step_s,
            "max_features": c.max_features,
            "field_of_view": c.use_field_of_view,
            "inertia_kg_m2": study.inertia_kg_m2,
            "stiffness_n_m_rad": c.tuning.stiffness_n_m_rad,
            "damping_n_m_s_rad": c.tuning.damping_n_m_s_rad,
            "damping_compensation": c.damping_compensation,
            "joint_damping_n_m_s_rad": {
                "pan": joint_damping[pan],
                "tilt": joint_damping[tilt],
            },
            "penalties": {
                "alpha": c.penalties.alpha.is_some(),
                "beta": c.penalties.beta.is_some(),
                "gamma": c.penalties.gamma.is_some(),
                "delta": c.penalties.delta.is_some(),
            },
        },
    });
    let body = match summaries {
        [one] if one.base_speed_m_s.is_none() || study.motion.speeds().len() == 1 => {
            serde_json::to_value(one)
        }
        many => serde_json::to_value(json!({ "sweep": many })),
    }
    .expect("summaries serialise");
    if let (Some(doc), Some(body)) = (doc.as_object_mut(), body.as_object()) {
        doc.extend(body.clone());
    }
    doc
}

fn print_table(experiment: &Path, study: &Study, summaries: &[RunSummary]) {
    let gaze = if study.controller.gaze_on {
        "on"
    } else {
        "off"
    };
    println!(
        "{} — {} (gaze {gaze}, seed {}, {} features)",
        experiment.display(),
        study.name,
        study.seed,
        study.scene.feature_count()
    );
    println!(
        "{:>8} {:>9} {:>9} {:>13} {:>15} {:>15} {:>8} {:>8} {:>9}",
        "v m/s",
        "pan rad",
        "tilt rad",
        "max rad/s p/t",
        "settle s p/t",
        "overshoot p/t",
        "S final",
        "S mean",
        "S stroke"
    );
    for s in summaries {
        let speed = s.base_speed_m_s.map_or("-".to_string(), |v| format!("{v}"));
        let stroke = s
            .score
            .mean_over_stroke
            .map_or("-".to_string(), |v| format!("{v:.3}"));
        println!(
            "{:>8} {:>9.4} {:>9.4} {:>6.3}/{:<6.3} {:>7.3}/{:<7.3} {:>7.3}/{:<7.3} {:>8.3} {:>8.3} {:>9}",
            speed,
            s.r#final.pan_rad,
            s.r#final.tilt_rad,
            s.max_speed_rad_s.pan,
            s.max_speed_rad_s.tilt,
            s.settling_time_s.pan,
            s.settling_time_s.tilt,
            s.overshoot_frac.pan,
            s.overshoot_frac.tilt,
            s.score.r#final,
            s.score.mean,
            stroke
        );
    }
}
