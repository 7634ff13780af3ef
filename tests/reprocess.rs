//! `gaze reprocess` as a user runs it: a rail run recorded with images (the image front
//! end chosen on the command line, which the attached file does not say), reprocessed with
//! its own settings and with a changed one, the new recordings analysed and compared with
//! the run, and the requests it must refuse (exit 2, the file or key named, no output left);
//! and a recording gaze did not write, the run's images and IMU as an MCAP converted from a
//! ROS 1 bag holds them.

mod common;
mod ros;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{gaze, root, stderr};

/// The short rail experiment with its images recorded, as a file of the scratch
/// directory (its profile named by absolute path).
fn experiment(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("experiments/rail-hardware-short.toml"))
        .unwrap()
        .replace(
            "profile = \"../profiles/rail-hardware.toml\"",
            &format!(
                "profile = {:?}",
                root()
                    .join("profiles/rail-hardware.toml")
                    .display()
                    .to_string()
            ),
        )
        .replace("images = false", "images = true");
    let path = dir.join("short.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn json(o: &std::process::Output) -> serde_json::Value {
    assert!(o.status.success(), "{}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("one JSON document on stdout")
}

fn record(dir: &Path, name: &str, extra: &[&str]) -> PathBuf {
    let path = dir.join(name);
    let experiment = experiment(dir);
    let mut args = vec!["run", experiment.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    args.extend_from_slice(&["--out", path.to_str().unwrap()]);
    json(&gaze(&args));
    path
}

#[test]
fn a_run_reprocessed_with_sparser_corners_analyses_and_compares_against_the_run() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let run = record(dir.path(), "run.mcap", &["--front-end", "image"]);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let same = dir.path().join("same.mcap");
    let report = json(&gaze(&[
        "reprocess",
        &s(&run),
        "--out",
        &s(&same),
        "--json",
    ]));
    assert!(report["frames"].as_u64().unwrap() > 150, "{report}");
    assert_eq!(report["settings"], serde_json::json!([]));
    let coarse = dir.path().join("coarse.mcap");
    let report = json(&gaze(&[
        "reprocess",
        &s(&run),
        "--out",
        &s(&coarse),
        "--set",
        "tracker.min_distance_px=80",
        "--set",
        "tracker.quality_level=0.3",
        "--json",
    ]));
    assert_eq!(
        report["settings"],
        serde_json::json!([
            "tracker.min_distance_px = 80",
            "tracker.quality_level = 0.3"
        ])
    );
    let analysis = |path: &Path| {
        let out = dir.path().join(format!(
            "{}-report",
            path.file_stem().unwrap().to_str().unwrap()
        ));
        json(&gaze(&[
            "analyze",
            &s(path),
            "--out",
            &s(&out),
            "--no-plots",
            "--json",
        ]))
    };
    let (a_run, a_same, a_coarse) = (analysis(&run), analysis(&same), analysis(&coarse));
    let ape = |a: &serde_json::Value| a["trajectory"]["ape"]["rmse"].as_f64().unwrap();
    let tracked = |a: &serde_json::Value| a["features"]["mean"].as_f64().unwrap();
    // The same settings: the same answer, to the bit.
    assert_eq!(ape(&a_run), ape(&a_same));
    assert_eq!(tracked(&a_run), tracked(&a_same));
    // Corners 80 px apart and of a third of the best one's quality: fewer than the run's.
    assert!(
        tracked(&a_coarse) < tracked(&a_run),
        "{} against {}",
        tracked(&a_coarse),
        tracked(&a_run)
    );
    // An output that exists is never written over.
    let o = gaze(&["reprocess", &s(&run), "--out", &s(&coarse)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("exists"), "{}", stderr(&o));
    let cmp = dir.path().join("cmp");
    let c = json(&gaze(&[
        "compare",
        &s(&run),
        &s(&coarse),
        "--out",
        &s(&cmp),
        "--no-plots",
        "--bootstrap",
        "200",
        "--json",
    ]));
    let metric = |name: &str| {
        c["metrics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["metric"] == name)
            .unwrap_or_else(|| panic!("{name} in {c}"))
            .clone()
    };
    let difference = metric("tracked_mean")["difference"].as_f64().unwrap();
    assert!(
        (difference - (tracked(&a_coarse) - tracked(&a_run))).abs() < 1e-9,
        "{difference}"
    );
}

#[test]
fn requests_reprocessing_cannot_honour_are_refused_naming_what() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let blind = record(dir.path(), "blind.mcap", &["--no-images"]);
    let out = dir.path().join("out.mcap");
    let refused = |args: &[&str], says: &str| {
        let o = gaze(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(says), "{args:?}: {}", stderr(&o));
        assert!(!out.exists(), "{args:?} left an output");
    };
    refused(
        &["reprocess", &s(&blind), "--out", &s(&out)],
        "no stereo images to reprocess (/cam0/image_raw has no messages",
    );
    refused(
        &[
            "reprocess",
            &s(&blind),
            "--out",
            &s(&out),
            "--set",
            "rail.stroke_m=1.0",
        ],
        "--set rail.stroke_m: reprocessing changes perception only",
    );
    refused(
        &[
            "reprocess",
            &s(&blind),
            "--out",
            &s(&out),
            "--set",
            "tracker.window_px",
        ],
        "--set tracker.window_px: expected KEY=VALUE",
    );
    let study = dir.path().join("study.mcap");
    let o = gaze(&[
        "run",
        &common::seed("single-feature-discrete.toml"),
        "--out",
        &s(&study),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    refused(
        &["reprocess", &s(&study), "--out", &s(&out)],
        "no rail experiment in it (a study?)",
    );
}

/// A recording gaze did not write: the run's stereo images and IMU samples as an MCAP file
/// converted from a ROS 1 bag holds them (tests/ros1_mcap.py: mcap-ros1-support's writer,
/// Debian's genpy messages, ROS wall-clock stamps), frame 20's right image missing and a
/// topic gaze does not read. Without --experiment it is refused (exit 2, saying why); with
/// the run's experiment it is tracked and estimated by gaze's own perception (as a live rig
/// runs it), the missing image and the other topic reported, and the VO's camera
/// trajectory (`gaze export`, the only one without a rig) is the run's own VO's, which ran
/// the same front end and VO on the same images, to within millimetres (the IMU samples
/// are integrated in stamp order rather than the run's, and one frame is missing).
#[test]
fn a_ros1_recording_is_reprocessed_with_an_experiment_into_the_runs_vo() {
    if !ros::require("a_ros1_recording_is_reprocessed_with_an_experiment_into_the_runs_vo") {
        return;
    }
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let run = record(dir.path(), "run.mcap", &["--front-end", "image"]);
    let bag = dir.path().join("bag.mcap");
    let o = common::output(
        Command::new(common::python())
            .arg(root().join("tests/ros1_mcap.py"))
            .args([s(&run), s(&bag), "--drop-right".into(), "20".into()])
            .current_dir(dir.path()),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let written: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let frames = written["frames"].as_u64().unwrap();
    assert!(frames > 100, "{written}");

    let out = dir.path().join("bag-reprocessed.mcap");
    let o = gaze(&["reprocess", &s(&bag), "--out", &s(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(
            "not a recording of gaze's (no gaze.config metadata): give --experiment FILE"
        ),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists());

    let experiment = experiment(dir.path());
    let o = gaze(&[
        "reprocess",
        &s(&bag),
        "--experiment",
        &s(&experiment),
        "--out",
        &s(&out),
        "--json",
    ]);
    let report = json(&o);
    eprintln!("{report:#}");
    assert_eq!(report["foreign"], true);
    assert_eq!(report["input_complete"], true);
    assert_eq!(
        report["frames"],
        frames - 1,
        "every pair but the broken one tracked"
    );
    assert_eq!(report["frames_without_images"], 1);
    assert_eq!(report["tracking_lost"], 0);
    assert_eq!(report["topics_left_out"], serde_json::json!(["/notes"]));
    assert!(
        stderr(&o).contains("1 images lack their partner of the same stamp: not tracked"),
        "{}",
        stderr(&o)
    );
    // The output is a recording other tools read (the independent validator), and says
    // what it came from.
    let validated = common::validate(&out, false);
    assert_eq!(
        validated["per_topic"]["/vo/pose"],
        frames - 1,
        "{validated}"
    );
    assert_eq!(validated["per_topic"]["/cam1/image_raw"], frames - 1);
    let rec = gaze::record::Recording::open(&out).unwrap();
    assert_eq!(rec.metadata()["gaze"]["backend"], "recording");
    assert_eq!(rec.metadata()["gaze.reprocess"]["source"], s(&bag));

    // Its VO against the run's own: the TUM files gaze export writes, compared as evo would.
    let (tum_run, tum_bag) = (dir.path().join("tum-run"), dir.path().join("tum-bag"));
    for (recording, tum) in [(&run, &tum_run), (&out, &tum_bag)] {
        let o = gaze(&["export", "--tum", &s(tum), &s(recording)]);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    assert!(
        !tum_bag.join("truth.tum").exists(),
        "no ground truth without a rig"
    );
    let o = gaze(&[
        "analyze",
        "--reference",
        &s(&tum_run.join("vo_camera.tum")),
        "--estimate",
        &s(&tum_bag.join("vo_camera.tum")),
        "--json",
    ]);
    let ape = json(&o)["ape"]["rmse"].as_f64().unwrap();
    eprintln!("the bag's VO against the run's: APE RMSE {ape:.6} m");
    assert!(ape < 0.005, "{ape} m");
}

/// A sweep over recordings (`recordings = [...]` in a sweep file): a baseline and an active
/// run reprocessed with each of two corner spacings, as `gaze sweep` runs a sweep. The
/// cell of the runs' own spacing (20 px) analyses as the runs do, to the bit; the other
/// (80 px) tracks fewer corners; each task keeps its recording's seed and side, and the summary compares
/// the sides per cell. A seed given with the recordings is exit 2, nothing planned.
#[test]
fn a_sweep_reprocesses_each_recording_with_each_cell_of_settings() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let runs = dir.path().join("runs");
    std::fs::create_dir(&runs).unwrap();
    let off = record(
        &runs,
        "off.mcap",
        &["--front-end", "image", "--gaze", "off"],
    );
    let on = record(&runs, "on.mcap", &["--front-end", "image", "--gaze", "on"]);
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let file = dir.path().join("spacing.toml");
    let body = "[sweep]\nname = \"spacing\"\nrecordings = [\"runs\"]\n\
                [sweep.grid]\n\"tracker.min_distance_px\" = [20, 80]\n";
    std::fs::write(&file, body).unwrap();
    let out = dir.path().join("sweep");
    let o = gaze(&["sweep", &s(&file), "--out", &s(&out), "--workers", "2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("4 runs (2 cells × 2 recordings)"),
        "{}",
        stderr(&o)
    );
    let result = |cell: usize, name: &str| -> serde_json::Value {
        let path = out.join(format!("runs/cell-{cell:03}/{name}.json"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        serde_json::from_str(&text).unwrap()
    };
    let ape = |summary: &serde_json::Value| summary["trajectory"]["ape"]["rmse"].as_f64().unwrap();
    let tracked = |summary: &serde_json::Value| summary["features"]["mean"].as_f64().unwrap();
    for (run, name, side) in [(&off, "off", "baseline"), (&on, "on", "active")] {
        let analysed = common::analyze_json(run, &dir.path().join(format!("{name}-report")));
        let (own, coarse) = (result(0, name), result(1, name));
        for r in [&own, &coarse] {
            assert_eq!(r["status"], "ok", "{r}");
            assert_eq!(r["side"], side, "{r}");
            assert_eq!(r["seed"], 1, "{r}");
        }
        let (own, coarse) = (&own["summary"], &coarse["summary"]);
        assert_eq!(ape(own), ape(&analysed), "{name}: the run's own settings");
        assert_eq!(tracked(own), tracked(&analysed), "{name}");
        assert!(
            tracked(coarse) < tracked(own),
            "{name}: 80 px apart {} tracks a frame, 20 px {}",
            tracked(coarse),
            tracked(own)
        );
    }
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let text = summary.to_string();
    assert!(text.contains("tracker.min_distance_px"), "{text}");
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(md.contains("2 cells × 2 recordings reprocessed"), "{md}");
    // What a sweep over recordings does not take.
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        body.replace("[sweep.grid]", "seeds = [1]\n[sweep.grid]"),
    )
    .unwrap();
    let o = gaze(&["sweep", &s(&bad), "--out", &s(&dir.path().join("bad"))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("sweep.seeds"), "{}", stderr(&o));
    assert!(!dir.path().join("bad").exists());
    std::fs::write(
        &bad,
        body.replace("tracker.min_distance_px", "rail.stroke_m"),
    )
    .unwrap();
    let o = gaze(&["sweep", &s(&bad), "--out", &s(&dir.path().join("bad"))]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("perception settings only"),
        "{}",
        stderr(&o)
    );
}
