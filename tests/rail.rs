//! The rail experiment at the process boundary: `gaze run experiments/rail.toml` records
//! every topic of docs/architecture.md §5 at its rate, the independent reader accepts the
//! file, the summary prints, and the same seed gives the same messages.
//!
//! Every test here holds the cores lock (`common::cores`) from start to end: the paced runs
//! (their pace and what a kill loses are real time) must not share the 2 cores, and every
//! other test runs the rail, whose image front end renders and tracks images with
//! `--no-images` or without. Even a second of another run at a paced run's start makes its
//! later messages look early (the pace is measured from the first second's most punctual
//! message), so the short runs take it too.

use gaze::record::Recording;
use std::process::Command;

mod common;

use common::{gaze, root, run_and_kill, stderr, validate};

fn rail() -> String {
    root().join("experiments/rail.toml").display().to_string()
}

#[test]
fn the_rail_run_records_every_topic_at_its_rate() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rail.mcap");
    let o = gaze(&["run", &rail(), "--out", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &doc["summary"];
    eprintln!("{}", serde_json::to_string_pretty(s).unwrap());
    assert_eq!(s["duration_s"], 58.0);
    assert_eq!(s["frames"], 58 * 20 + 1);
    for key in [
        "tracking_lost_s",
        "tracked_features_mean",
        "score_mean",
        "final_vo_error_m",
        "rms_vo_error_m",
        "tracks_lost_per_s",
    ] {
        assert!(s[key].is_number(), "{key} in {s}");
    }
    // Issue 15: the shipped experiment tracks corners in the rendered images, and its
    // tracks stay within half a pixel of the truth at the median.
    assert_eq!(s["front_end"], "image");
    let p50 = s["track_error_px"]["p50"].as_f64().unwrap();
    assert!(p50 <= 0.5, "track error p50 {p50} px");
    assert!(s["track_error_px"]["samples"].as_u64().unwrap() > 10_000);
    assert_eq!(doc["images_dropped"], 0);

    let mut rec = Recording::open(&path).unwrap();
    let info = rec.info().unwrap();
    let rate = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .and_then(|t| t.rate_hz)
            .unwrap_or_else(|| panic!("{topic} missing"))
    };
    for (topic, hz) in [
        ("/cam0/image_raw", 20.0),
        ("/cam1/image_raw", 20.0),
        ("/cam0/camera_info", 20.0),
        ("/imu0", 200.0),
        ("/servo/pan", 20.0),
        ("/servo/tilt", 20.0),
        ("/servo/belt", 20.0),
        ("/gaze/features", 20.0),
        ("/gaze/state", 100.0),
        ("/vo/pose", 20.0),
        ("/vo/status", 20.0),
        ("/rail/command", 20.0),
        ("/tf", 100.0),
        ("/ground_truth/base", 100.0),
    ] {
        let r = rate(topic);
        assert!((r - hz).abs() < 0.01 * hz, "{topic}: {r} Hz, expected {hz}");
    }
    let v = validate(&path, false);
    assert_eq!(v["messages"], info.messages);
    // The analysis reads the same truth back from /gaze/features.
    let a = common::analyze_json(&path, &dir.path().join("analysis"));
    let fe = &a["front_end"];
    assert_eq!(fe["kind"], "image");
    assert_eq!(fe["track_error_px"]["p50"], s["track_error_px"]["p50"]);
    assert_eq!(
        fe["track_error_px"]["samples"],
        s["track_error_px"]["samples"]
    );
    let per_s = fe["tracks_lost_per_s"].as_f64().unwrap();
    let run_per_s = s["tracks_lost_per_s"].as_f64().unwrap();
    assert!(
        (per_s - run_per_s).abs() <= 0.01 * run_per_s.max(1.0),
        "{per_s} vs {run_per_s}"
    );
}

#[test]
fn same_seed_same_messages_and_gaze_off_holds_the_neutral_pose() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let mut runs = Vec::new();
    for (name, gaze_switch, seed) in [("a", "on", "3"), ("b", "on", "3"), ("c", "off", "3")] {
        let path = dir.path().join(format!("{name}.mcap"));
        let o = gaze(&[
            "run",
            &rail(),
            "--no-images",
            "--gaze",
            gaze_switch,
            "--seed",
            seed,
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let mut rec = Recording::open(&path).unwrap();
        assert_eq!(
            rec.message_count(rec.channel("/cam0/image_raw").unwrap().id),
            0
        );
        let mut all = Vec::new();
        rec.for_each(&[], 0..u64::MAX, &mut |m| {
            all.push((m.channel.topic.clone(), m.header.log_time, m.data.to_vec()));
            Ok(())
        })
        .unwrap();
        runs.push((path, all));
    }
    assert!(runs[0].1 == runs[1].1, "same seed, different messages");
    assert!(runs[0].1 != runs[2].1);
    // Gaze off: the pan and tilt goals never leave the neutral pose.
    let mut off = Recording::open(&runs[2].0).unwrap();
    for topic in ["/servo/pan", "/servo/tilt"] {
        let statuses = off
            .read::<gaze::record::messages::ServoStatus>(topic, 0..u64::MAX)
            .unwrap();
        assert!(!statuses.is_empty());
        assert!(
            statuses
                .iter()
                .all(|s| s.message.goal_position_rad == Some(0.0)),
            "{topic}"
        );
    }
}

#[test]
fn a_killed_rail_run_with_images_loses_at_most_the_last_second() {
    use std::time::Duration;
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let killed = run_and_kill(
        &[&rail(), "--pace", "1", "--out", path.to_str().unwrap()],
        Duration::from_secs(3),
    );
    let o = gaze(&["info", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("recovered"), "{}", stderr(&o));
    // On one clock: a paced run stamps each message's publish_time with the wall time it
    // was logged at, the test took the same clock at the kill. A loop slowed by a busy
    // machine logs less, but what it logged more than a second before the kill is kept.
    for topic in ["/imu0", "/cam0/image_raw", "/gaze/state"] {
        let lost_s = killed.lost_s(&path, topic);
        assert!(lost_s <= 1.0, "{topic}: the last {lost_s} s were lost");
    }
}

/// `--pace F` keeps F × real time, from the wall stamps the run records: no message is
/// logged before its time (a pacer that does nothing fails), and the loop keeps up (a
/// pacer that oversleeps falls behind and fails). The run is a short stroke at 2× real
/// time, a small share of one core even for a debug build beside other tests.
#[test]
fn a_paced_run_keeps_its_pace() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let experiment = common::short_rail(dir.path());
    let path = dir.path().join("paced.mcap");
    let o = common::output(
        common::urgent(&mut Command::new(common::binary()))
            .args(["run", experiment.to_str().unwrap(), "--no-images"])
            .args(["--pace", "2", "--out", path.to_str().unwrap()])
            .current_dir(dir.path()),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let lag = common::PaceLag::of(&path, "/gaze/state", 2.0);
    assert!(lag.sorted_s.len() > 100, "{} states", lag.sorted_s.len());
    lag.print("states");
    lag.assert_kept();

    // Pacing changes when messages are written, never what they say.
    let unpaced = dir.path().join("unpaced.mcap");
    let o = gaze(&[
        "run",
        experiment.to_str().unwrap(),
        "--no-images",
        "--out",
        unpaced.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        common::payloads(&path) == common::payloads(&unpaced),
        "paced and unpaced payloads differ"
    );
}

/// A run in real time whose recorder cannot keep images (a 1 MB budget holds two of them,
/// and the writer keeps them for half a second before a chunk goes to disk) drops images,
/// says so, and exits 3 — and keeps every state message, in a file that reads back whole.
#[test]
fn dropped_images_are_exit_3_and_the_state_is_kept() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let experiment = common::short_rail(dir.path());
    let text = std::fs::read_to_string(&experiment).unwrap().replace(
        "state_rate_hz = 100.0",
        "state_rate_hz = 100.0\nimage_budget_mb = 1",
    );
    std::fs::write(&experiment, text).unwrap();
    let path = dir.path().join("dropped.mcap");
    let o = gaze(&[
        "run",
        experiment.to_str().unwrap(),
        "--pace",
        "2",
        "--json",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("images were dropped (the disk did not keep up)"),
        "{}",
        stderr(&o)
    );
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let dropped = doc["images_dropped"].as_u64().unwrap();
    let frames = doc["summary"]["frames"].as_u64().unwrap();
    eprintln!("{dropped} of {} images dropped", 2 * frames);
    assert!(
        dropped > 0 && dropped < 2 * frames,
        "{dropped} of {frames} pairs"
    );

    validate(&path, false);
    let mut rec = Recording::open(&path).unwrap();
    assert_eq!(rec.images_dropped().unwrap(), Some(dropped));
    let info = rec.info().unwrap();
    let count = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .map_or(0, |t| t.messages)
    };
    let images = count("/cam0/image_raw") + count("/cam1/image_raw");
    assert_eq!(images + dropped, 2 * frames, "every image kept or counted");
    // State is never dropped: every other topic holds as many messages as in the same run
    // unpaced and without images, where nothing is dropped (the state depends on neither).
    let whole = dir.path().join("whole.mcap");
    let o = gaze(&[
        "run",
        experiment.to_str().unwrap(),
        "--no-images",
        "--out",
        whole.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let whole = Recording::open(&whole).unwrap().info().unwrap();
    for t in &whole.topics {
        // The overlays exist only with images (below).
        let overlay = t.topic.starts_with("/cam") && t.topic.ends_with("/features");
        if t.topic.ends_with("/image_raw") || t.topic == "/events" || overlay {
            continue;
        }
        assert_eq!(count(&t.topic), t.messages, "{}", t.topic);
    }
    // The overlays are state: one per frame and camera, though their images were dropped.
    assert_eq!(
        count("/cam0/features") + count("/cam1/features"),
        2 * frames
    );
    assert!(count("/imu0") > 2000 && count("/gaze/state") > 1000);
    let events = rec
        .read::<gaze::record::messages::Event>("/events", 0..u64::MAX)
        .unwrap();
    assert!(
        events
            .iter()
            .any(|e| e.message.kind == gaze::record::messages::EventKind::ImagesDropped),
        "an /events entry for the drops"
    );
}

#[test]
fn ground_truth_from_the_belt_matches_the_simulated_truth() {
    use gaze::analysis::ground_truth::{Belt, base_positions};
    use gaze::record::messages::PoseInFrame;
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rail.mcap");
    let o = gaze(&[
        "run",
        &rail(),
        "--no-images",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut rec = Recording::open(&path).unwrap();
    let belt = Belt::from_recording(&rec).unwrap();
    let from_belt = base_positions(&mut rec).unwrap();
    let truth = rec
        .read::<PoseInFrame>("/ground_truth/base", 0..u64::MAX)
        .unwrap();
    let truth_at = |t: u64| {
        truth.iter().find(|s| s.log_time_ns == t).map(|s| {
            s.message
                .pose
                .as_ref()
                .unwrap()
                .position
                .as_ref()
                .unwrap()
                .x
        })
    };
    let mut compared = 0;
    let mut worst: f64 = 0.0;
    let mut furthest: f64 = 0.0;
    for p in &from_belt {
        if let Some(x) = truth_at(p.stamp_ns) {
            worst = worst.max((p.position_m - x).abs());
            furthest = furthest.max(p.position_m);
            compared += 1;
        }
    }
    eprintln!(
        "{compared} belt statuses: worst |belt − truth| = {worst:.3e} m (half a tick = {:.3e} m); furthest {furthest:.4} m",
        belt.metres_per_tick() / 2.0
    );
    assert!(compared > 1000);
    assert!(
        (furthest - 2.0).abs() < 0.01,
        "the stroke is 2 m: {furthest}"
    );
    assert!(worst <= belt.metres_per_tick() / 2.0 + 1e-12);
}

#[test]
fn ground_truth_needs_the_belt() {
    use gaze::analysis::ground_truth::base_positions;
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("study.mcap");
    let study = root().join("experiments/seed/single-feature-discrete.toml");
    let o = gaze(&[
        "run",
        study.to_str().unwrap(),
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut rec = Recording::open(&path).unwrap();
    let err = base_positions(&mut rec).unwrap_err().to_string();
    assert!(err.contains("pulley_diameter_m"), "{err}");
}

#[test]
fn a_set_of_runs_gaze_both_and_repeated_seeds() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("set");
    let o = common::rail_set(&out, 5);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let runs = doc["runs"].as_array().unwrap();
    let keys: Vec<(String, u64)> = runs
        .iter()
        .map(|r| {
            (
                r["gaze"].as_str().unwrap().to_string(),
                r["seed"].as_u64().unwrap(),
            )
        })
        .collect();
    let expected = [("off", 5), ("on", 5), ("off", 6), ("on", 6)];
    assert_eq!(keys, expected.map(|(g, s)| (g.to_string(), s)).to_vec());
    for (g, s) in [
        ("baseline", 5),
        ("active", 5),
        ("baseline", 6),
        ("active", 6),
    ] {
        assert!(out.join(format!("rail-{g}-seed{s}.mcap")).exists());
    }
    // A set needs a directory; studies run one setting at a time.
    let file = gaze(&["run", &rail(), "--gaze", "both", "--out", "x.mcap"]);
    assert_eq!(file.status.code(), Some(2), "{}", stderr(&file));
    let study = root().join("experiments/seed/beta-on.toml");
    let o = gaze(&["run", study.to_str().unwrap(), "--repeat", "2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("for rail experiments"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_replay_reproduces_the_recorded_setpoints_and_bad_input_is_exit_2() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = common::short_rail_recording(dir.path());
    let o = gaze(&["run", "--replay", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let replay = &doc["replay"];
    eprintln!("{replay}");
    assert_eq!(doc["reproduced"], true, "{doc:#}");
    // 9.7 s at 100 Hz, every one identical; the gaze moved (the check is not of zeros).
    assert!(replay["states"].as_u64().unwrap() > 900, "{replay}");
    assert_eq!(replay["identical"], replay["states"]);
    let mut rec = Recording::open(&path).unwrap();
    let states = rec
        .read::<gaze::record::messages::GazeState>("/gaze/state", 0..u64::MAX)
        .unwrap();
    let pan: Vec<f64> = states.iter().map(|s| s.message.setpoint_rad.pan).collect();
    let span =
        pan.iter().cloned().fold(f64::MIN, f64::max) - pan.iter().cloned().fold(f64::MAX, f64::min);
    assert!(span > 0.05, "the pan setpoint moved {span} rad");

    let text = dir.path().join("not.mcap");
    std::fs::write(&text, "not a recording").unwrap();
    let o = gaze(&["run", "--replay", text.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not.mcap"), "{}", stderr(&o));

    // A recorded configuration with a delay line of 2⁶³ samples (it once crashed the
    // replay) or a camera rate of zero is the file's fault: exit 2, saying what.
    for (from, to, expected) in [
        (
            "\"delay_periods\":1",
            "\"delay_periods\":9223372036854775807",
            "delay_periods = 9223372036854776000: must be at most 100",
        ),
        (
            "\"rate_hz\":20.0,",
            "\"rate_hz\":0.0,",
            "rate_hz = 0: must be positive",
        ),
    ] {
        let bad = dir.path().join("bad-config.mcap");
        let _ = std::fs::remove_file(&bad);
        with_config_edited(&path, &bad, from, to);
        let o = gaze(&["run", "--replay", bad.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        assert!(
            stderr(&o).contains("bad-config.mcap") && stderr(&o).contains(expected),
            "{}",
            stderr(&o)
        );
    }
}

/// Copies the recording `from` to `to` with the first `old` in the resolved configuration
/// (`gaze.config`, key `experiment`) replaced by `new`.
fn with_config_edited(from: &std::path::Path, to: &std::path::Path, old: &str, new: &str) {
    common::with_metadata_edited(from, to, "gaze.config", |m| {
        let text = m.get_mut("experiment").unwrap();
        assert!(text.contains(old), "{old} in the recorded configuration");
        *text = text.replacen(old, new, 1);
    });
}
