//! The rail experiment at the process boundary: `gaze run experiments/rail.toml` records
//! every topic of DESIGN.md §5 at its rate, the independent reader accepts the file, the
//! summary prints, and the same seed gives the same messages.

use gaze::record::Recording;

mod common;

use common::{gaze, root, run_and_kill, stderr, validate};

fn rail() -> String {
    root().join("experiments/rail.toml").display().to_string()
}

#[test]
fn the_rail_run_records_every_topic_at_its_rate() {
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
    ] {
        assert!(s[key].is_number(), "{key} in {s}");
    }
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
}

#[test]
fn same_seed_same_messages_and_gaze_off_holds_the_neutral_pose() {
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
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("killed.mcap");
    let elapsed_s = run_and_kill(
        &[&rail(), "--pace", "1", "--out", path.to_str().unwrap()],
        Duration::from_secs(3),
    );
    let o = gaze(&["info", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("recovered"), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let count = |topic: &str| {
        info["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == topic)
            .map_or(0.0, |t| t["messages"].as_f64().unwrap())
    };
    let imu_s = count("/imu0") / 200.0;
    let images_s = count("/cam0/image_raw") / 20.0;
    eprintln!("killed after {elapsed_s:.3} s: {imu_s:.3} s of IMU, {images_s:.3} s of images");
    assert!(
        imu_s >= elapsed_s - 1.0,
        "{imu_s} s of IMU after {elapsed_s} s"
    );
    assert!(
        images_s >= elapsed_s - 1.0,
        "{images_s} s of images after {elapsed_s} s"
    );
}

#[test]
fn ground_truth_from_the_belt_matches_the_simulated_truth() {
    use gaze::analysis::ground_truth::{Belt, base_positions};
    use gaze::record::messages::PoseInFrame;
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
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short.mcap");
    let exp = root().join("experiments/rail-hardware-short.toml");
    let o = gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--no-images",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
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
}
