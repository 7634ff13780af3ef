//! `gaze analyze RUN.mcap`, `gaze export --tum` and `gaze compare` on real rail recordings
//! (the simulated rig, no images): the report's files, its numbers against the run's own
//! summary and against the exported trajectory files, the forward kinematics against the
//! recorded true transforms, and bad input (exit code 2 with a hint).

mod common;

use std::path::{Path, PathBuf};

use common::{gaze, root, stderr};
use gaze::analysis::metrics::{AnalyzeOptions, analyze};
use gaze::analysis::series::RunSeries;
use gaze::record::Recording;
use gaze::record::messages::{Features, FrameTransforms};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

fn rail() -> String {
    root().join("experiments/rail.toml").display().to_string()
}

/// Records a rail run without images; returns its path and `gaze run --json` summary.
fn record(dir: &Path, extra: &[&str]) -> (PathBuf, serde_json::Value) {
    let path = dir.join("rail.mcap");
    let experiment = rail();
    let mut args = vec!["run", experiment.as_str(), "--no-images", "--json"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", path.to_str().unwrap()]);
    let o = gaze(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    (path, serde_json::from_slice(&o.stdout).unwrap())
}

fn json(o: &std::process::Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("one JSON document on stdout")
}

fn is_png(path: &Path) -> bool {
    std::fs::read(path).is_ok_and(|b| b.len() > 10_000 && b.starts_with(b"\x89PNG\r\n\x1a\n"))
}

#[test]
fn a_rail_run_is_analysed_into_a_report_that_agrees_with_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let (path, run) = record(dir.path(), &[]);
    let out = dir.path().join("report");
    let o = gaze(&[
        "analyze",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    let s = json(&o);
    for file in ["summary.json", "report.md", "frames.parquet", "frames.csv"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    for plot in [
        "trajectory",
        "error",
        "features",
        "view",
        "gimbal",
        "base_velocity",
    ] {
        let png = out.join("plots").join(format!("{plot}.png"));
        assert!(is_png(&png), "{} is not a drawn PNG", png.display());
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        assert!(
            md.contains(&format!("(plots/{plot}.png)")),
            "report.md lacks {plot}"
        );
    }
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk["trajectory"], s["trajectory"]);

    // The run's own summary counts the same frames, losses and features.
    let run = &run["summary"];
    let frames = run["frames"].as_u64().unwrap();
    assert_eq!(s["tracking"]["frames"].as_u64(), Some(frames));
    assert_eq!(s["trajectory"]["associated"].as_u64(), Some(frames));
    let close = |a: &serde_json::Value, b: &serde_json::Value| {
        (a.as_f64().unwrap() - b.as_f64().unwrap()).abs() < 1e-9
    };
    assert!(
        close(&s["tracking"]["lost_s"], &run["tracking_lost_s"]),
        "{s} {run}"
    );
    assert_eq!(
        s["tracking"]["lost_intervals"],
        run["tracking_lost_intervals"]
    );
    assert!(
        close(&s["features"]["mean"], &run["tracked_features_mean"]),
        "{s} {run}"
    );
    assert_eq!(s["features"]["min"], run["tracked_features_min"]);
    // The view: the share of occlusion tracks over every track of every frame, counted
    // again from the recording's /gaze/features. The measures lie well above their floors:
    // one point's coverage (C = 0, G = ln ε²) and the prior's information alone.
    let view = &s["view"];
    let features = Recording::open(&path)
        .unwrap()
        .read::<Features>("/gaze/features", 0..u64::MAX)
        .unwrap();
    let errors: Vec<f64> = features
        .iter()
        .flat_map(|m| m.message.features.iter().filter_map(|f| f.track_error_px))
        .collect();
    assert!(!errors.is_empty());
    let beyond = errors.iter().filter(|e| **e > 3.0).count() as f64 / errors.len() as f64;
    assert!(close(&view["occlusion_share"], &beyond.into()), "{view}");
    use gaze::controller::policy::{DEFAULT_EPSILON_RAD, DEFAULT_PRIOR};
    let coverage = view["coverage_mean"].as_f64().unwrap();
    assert!(coverage > DEFAULT_EPSILON_RAD.powi(2).ln() + 1.0, "{view}");
    let pose = view["pose_information_mean"].as_f64().unwrap();
    assert!(pose > 6.0 * DEFAULT_PRIOR.ln() + 10.0, "{view}");
    let position = view["position_information_mean"].as_f64().unwrap();
    assert!(position > 3.0 * DEFAULT_PRIOR.ln() + 5.0, "{view}");
    // The stroke: 2 m out and back.
    let travelled = s["trajectory"]["distance_travelled_m"].as_f64().unwrap();
    assert!((travelled - 4.0).abs() < 0.02, "{travelled}");
    assert!(
        s["base"]["end_m"].as_f64().unwrap().abs() < 1e-3,
        "{}",
        s["base"]
    );
    eprintln!(
        "APE rmse {} m, final {} m; lost {} s",
        s["trajectory"]["ape"]["rmse"],
        s["trajectory"]["final_drift"]["end_error_m"],
        s["tracking"]["lost_s"]
    );

    // The per-frame table: a header and one row per frame.
    let csv = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(
        header.starts_with("t_s,truth_x_m,stroke_m,vo_base_x_m"),
        "{header}"
    );
    assert!(header.contains("vo_error_m") && header.contains("pan_goal_rad"));
    for column in [
        "occlusion_share",
        "coverage",
        "pose_information",
        "position_information",
    ] {
        assert!(header.split(',').any(|c| c == column), "{column}: {header}");
    }
    assert_eq!(lines.count() as u64, frames);

    // A second analysis into the same directory is refused; --force replaces it.
    let again = gaze(&[
        "analyze",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
    assert!(stderr(&again).contains("--force"), "{}", stderr(&again));
    let forced = gaze(&[
        "analyze",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--force",
        "--no-plots",
    ]);
    assert!(forced.status.success(), "{}", stderr(&forced));
    // Frames and belt statuses share stamps here, so interpolating the ground truth at
    // the frames gives the same pairs and errors as nearest-time association.
    let interpolated = json(&gaze(&[
        "analyze",
        path.to_str().unwrap(),
        "--out",
        dir.path().join("interpolated").to_str().unwrap(),
        "--associate",
        "interpolate",
        "--no-plots",
        "--no-tables",
        "--json",
    ]));
    assert_eq!(interpolated["trajectory"], s["trajectory"]);

    // The exported TUM files give the same errors through the trajectory-file path.
    let tum = dir.path().join("tum");
    let o = gaze(&[
        "export",
        path.to_str().unwrap(),
        "--tum",
        tum.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let files = gaze(&[
        "analyze",
        "--reference",
        tum.join("truth.tum").to_str().unwrap(),
        "--estimate",
        tum.join("estimate.tum").to_str().unwrap(),
        "--json",
    ]);
    let f = json(&files);
    assert_eq!(f["associated"].as_u64(), Some(frames));
    for key in ["rmse", "mean", "median", "std", "max"] {
        assert!(
            close(&f["ape"][key], &s["trajectory"]["ape"][key]),
            "{key}: {} vs {}",
            f["ape"][key],
            s["trajectory"]["ape"][key]
        );
    }
    assert!(close(
        &f["final_drift"]["end_error_m"],
        &s["trajectory"]["final_drift"]["end_error_m"]
    ));
    let again = gaze(&[
        "export",
        path.to_str().unwrap(),
        "--tum",
        tum.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));
}

/// The true camera pose from the recorded `/tf` chain world → base → joints → cam0.
fn true_cameras(rec: &mut Recording) -> Vec<(u64, Isometry3<f64>)> {
    let tf = rec.read::<FrameTransforms>("/tf", 0..u64::MAX).unwrap();
    tf.iter()
        .map(|m| {
            let mut pose = Isometry3::identity();
            for t in &m.message.transforms {
                if t.child_frame_id == "cam1" || t.child_frame_id == "imu0" {
                    continue;
                }
                let (p, q) = (
                    t.translation.as_ref().unwrap(),
                    t.rotation.as_ref().unwrap(),
                );
                pose *= Isometry3::from_parts(
                    Translation3::new(p.x, p.y, p.z),
                    UnitQuaternion::from_quaternion(Quaternion::new(q.w, q.x, q.y, q.z)),
                );
            }
            (m.log_time_ns, pose)
        })
        .collect()
}

#[test]
fn the_base_from_the_true_camera_pose_is_the_ground_truth() {
    // Feed the analysis the true camera poses instead of the VO's: the forward kinematics
    // at the measured joint angles must carry them back onto the belt's ground truth, to
    // within the encoders' resolution (a joint tick of 0.088° moves the camera ~0.2 mm;
    // a belt tick is 29 µm).
    let dir = tempfile::tempdir().unwrap();
    let (path, _) = record(dir.path(), &[]);
    let mut rec = Recording::open(&path).unwrap();
    let mut series = RunSeries::read(&mut rec).unwrap();
    let truth = true_cameras(&mut rec);
    // `/tf` is at 100 Hz from 10 ms on: every frame but the first (t = 0) has one.
    series.vo_pose = series
        .vo_pose
        .iter()
        .filter_map(|(t, _)| truth.iter().find(|(s, _)| s == t).copied())
        .collect();
    let frames = series.vo_pose.len();
    assert!(frames > 1000, "{frames}");
    let analysis = analyze(&series, &AnalyzeOptions::default()).unwrap();
    let ape = analysis.summary.trajectory.ape;
    eprintln!(
        "true camera through the FK: APE max {:.3e} m, rmse {:.3e} m over {frames} frames",
        ape.max, ape.rmse
    );
    assert_eq!(analysis.summary.trajectory.associated, frames);
    assert!(ape.max < 1e-3, "{ape:?}");
    // The same with the joints' roles swapped is far off: the test can tell.
    series.pan_tilt.roles.swap(0, 1);
    let wrong = analyze(&series, &AnalyzeOptions::default()).unwrap();
    assert!(
        wrong.summary.trajectory.ape.max > 10.0 * ape.max.max(1e-4),
        "{:?}",
        wrong.summary.trajectory.ape
    );
}

#[test]
fn a_set_is_compared_paired_by_seed() {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    let o = common::rail_set(&set, 3);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("cmp");
    let c = json(&gaze(&[
        "compare",
        set.to_str().unwrap(),
        set.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(c["pairing"], "seed");
    assert_eq!(c["baseline_runs"].as_array().unwrap().len(), 2);
    assert!(c["baseline_runs"][0].as_str().unwrap().contains("baseline"));
    assert!(c["active_runs"][0].as_str().unwrap().contains("active"));
    for file in ["compare.json", "compare.md", "runs.parquet", "runs.csv"] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    for plot in ["score_over_stroke", "error", "features"] {
        assert!(
            is_png(&out.join("plots").join(format!("{plot}.png"))),
            "{plot}"
        );
    }
    // The table's means are the means of the per-run rows.
    let csv = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "ape_rmse_m").unwrap();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows.len(), 4);
    let side_mean = |side: &str| {
        let v: Vec<f64> = rows
            .iter()
            .filter(|r| r[0] == side)
            .map(|r| r[col].parse::<f64>().unwrap())
            .collect();
        v.iter().sum::<f64>() / v.len() as f64
    };
    let m = c["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["metric"] == "ape_rmse")
        .unwrap();
    assert!((m["baseline"]["mean"].as_f64().unwrap() - side_mean("baseline")).abs() < 1e-9);
    assert!((m["active"]["mean"].as_f64().unwrap() - side_mean("active")).abs() < 1e-9);
    assert_eq!(m["baseline"]["n"], 2);
    let d = m["difference"].as_f64().unwrap();
    let ci = m["ci95"].as_array().unwrap();
    let (lo, hi) = (ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap());
    // With two pairs, that the interval spans the mean says nothing (every interval of two
    // does). What it must be: a resample's mean difference is d1 or d2 (a quarter of the
    // time each) or their mean (half), so of 10 000 resamples the 2.5 % and 97.5 % points
    // are the two per-seed differences themselves. An interval of the sides resampled
    // apart, of unmatched seeds or of another metric would be something else.
    let seed_col = header.iter().position(|h| *h == "seed").unwrap();
    let value = |side: &str, seed: &str| -> f64 {
        let row = rows.iter().find(|r| r[0] == side && r[seed_col] == seed);
        row.unwrap()[col].parse().unwrap()
    };
    let mut per_seed: Vec<f64> = rows
        .iter()
        .filter(|r| r[0] == "baseline")
        .map(|r| value("active", &r[seed_col]) - value("baseline", &r[seed_col]))
        .collect();
    per_seed.sort_by(f64::total_cmp);
    assert_eq!(per_seed.len(), 2);
    assert!(per_seed[1] - per_seed[0] > 1e-6, "{per_seed:?}");
    assert!(
        (lo - per_seed[0]).abs() < 1e-12 && (hi - per_seed[1]).abs() < 1e-12,
        "[{lo}, {hi}] against the per-seed differences {per_seed:?}"
    );
    assert!(
        (d - (per_seed[0] + per_seed[1]) / 2.0).abs() < 1e-12,
        "{d} {per_seed:?}"
    );
}

#[test]
fn bad_recordings_and_directories_are_refused_with_a_hint() {
    let dir = tempfile::tempdir().unwrap();
    // A study recording has no servos: not a rail run.
    let study = dir.path().join("study.mcap");
    let o = gaze(&[
        "run",
        &common::seed("single-feature-discrete.toml"),
        "--out",
        study.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = gaze(&[
        "analyze",
        study.to_str().unwrap(),
        "--out",
        dir.path().join("r").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("study.mcap") && e.contains("/servo/belt") && e.contains("rail run"),
        "{e}"
    );
    assert!(
        !dir.path().join("r").exists(),
        "nothing is written for bad input"
    );

    // An empty directory on either side of a comparison.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let o = gaze(&[
        "compare",
        empty.to_str().unwrap(),
        study.to_str().unwrap(),
        "--out",
        dir.path().join("c").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("empty") && e.contains("no .mcap recordings") && e.contains("--repeat"),
        "{e}"
    );

    // Not a recording at all, and a missing one.
    let text = dir.path().join("notes.mcap");
    std::fs::write(&text, "not a recording\n").unwrap();
    for path in [text, dir.path().join("missing.mcap")] {
        let o = gaze(&[
            "analyze",
            path.to_str().unwrap(),
            "--out",
            dir.path().join("r2").to_str().unwrap(),
        ]);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{}: {}",
            path.display(),
            stderr(&o)
        );
        assert!(
            stderr(&o).contains(path.file_name().unwrap().to_str().unwrap()),
            "{}",
            stderr(&o)
        );
    }

    // Trajectory-file options with a recording, and neither input.
    let o = gaze(&["analyze", study.to_str().unwrap(), "--delta", "2"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let o = gaze(&["analyze"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}
