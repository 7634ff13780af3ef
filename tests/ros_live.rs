//! `gaze run --port … --ros` closed-loop against real ROS nodes and the servo emulator: a
//! rosmaster, a rospy ROVIO-like stream (tests/ros/rovio_stream.py) and `gaze emulate`, each
//! started here and stopped by its PID. The gaze follows the published features, the
//! recording holds every message of the live topics, a publisher killed and restarted mid-run
//! holds the gaze and resumes it, messages lost on the way are exit 3 with the recording
//! kept, and an unreachable master is exit 2 with nothing moved. Every run that moved the
//! servos must end with them stopped and torque off (the emulator's report says).
//!
//! Live topics are checked by counting, not by rates: the stream puts each topic's counter
//! in its stamps (`--seq-in-stamp`), so the recording shows whether every message published
//! from the first on arrived, however slowly a loaded machine ran the publisher. Waits for
//! the stream are on its ready file (written once gaze has subscribed), not fixed sleeps.
//!
//! Without ROS 1 installed these tests fail, unless `GAZE_SKIP_ROS=1` (see `ros::require`).
// The bridge is the `ros` feature (on by default).
#![cfg(feature = "ros")]

mod common;
mod ros;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::Duration;

use common::{root, stderr};
use foxglove::schemas::RawImage;
use gaze::record::Recording;
use gaze::record::messages::{Event, EventKind, Features, GazeState, Imu};
use serde_json::Value;

/// The live runs keep real time on 2 cores with two image streams each: one at a time (the
/// cores lock), so that one run's load does not make another lose messages.
fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    common::cores()
}

/// `gaze emulate` serving the shipped hardware profile, and its link.
fn emulate(dir: &Path) -> (common::Emulator, PathBuf) {
    let emulator = common::emulate(dir, &[]);
    let link = emulator.link.clone();
    (emulator, link)
}

fn stop(emulator: common::Emulator) -> Value {
    common::stop_emulator(emulator)
}

/// The end of every run that moved the servos, from the emulator's register log: each
/// servo's last torque-enable write is 0 (torque off), and the belt's last goal velocity
/// is 0 (the belt stopped before that).
fn assert_stopped_safely(report: &Value) {
    for id in [1, 2, 3] {
        let s = common::emulated_servo(report, id);
        let torque = s["torque_enable_writes"].as_array().unwrap();
        assert_eq!(
            torque.last().map(|w| &w[1]),
            Some(&Value::from(0)),
            "servo {id}: torque not off at the end: {s:#}"
        );
    }
    let belt = common::emulated_servo(report, 3);
    let velocity = belt["goal_velocity_writes"].as_array().unwrap();
    assert_eq!(
        velocity.last().map(|w| &w[1]),
        Some(&Value::from(0)),
        "belt not stopped at the end: {belt:#}"
    );
}

/// The counters `--seq-in-stamp` put in a recorded live topic's header stamps, in the
/// publisher's order (its stamps grow with its counter).
fn recorded_seqs(rec: &mut Recording, topic: &str) -> Vec<u64> {
    let mut stamps: Vec<u64> = if topic == "/imu0" {
        let imu = rec.read::<Imu>(topic, 0..u64::MAX).unwrap();
        imu.iter()
            .map(|m| {
                u64::from(m.message.header.stamp.sec) * 1_000_000_000
                    + u64::from(m.message.header.stamp.nsec)
            })
            .collect()
    } else {
        let images = rec.read::<RawImage>(topic, 0..u64::MAX).unwrap();
        images
            .iter()
            .map(|m| {
                let t = m.message.timestamp.expect("an image stamp");
                u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec())
            })
            .collect()
    };
    stamps.sort_unstable();
    stamps.iter().map(|s| s % 1000).collect()
}

fn run_live(master_uri: &str, link: &Path, out: &Path, master: Option<&ros::Master>) -> Output {
    run_live_with(master_uri, link, out, master, "", false)
}

/// [`run_live`] with `profile_tail` appended to the profile (a `[live]` section), the
/// camera images recorded if `images`.
fn run_live_with(
    master_uri: &str,
    link: &Path,
    out: &Path,
    master: Option<&ros::Master>,
    profile_tail: &str,
    images: bool,
) -> Output {
    // These tests are about the live stream, not the servos' reply timing: on a machine
    // busy with other builds the emulator (a process like any other) can answer late, so
    // the servos may miss 10 replies of 200 ms in a row here instead of the shipped 3 of
    // wire time + 34 ms (a run once stopped on that: "servo 1 (pan): 3 replies in a row
    // missed"). tests/hardware.rs tests the shipped limits.
    let experiment = common::short_experiment_with_profile(out.parent().unwrap(), |p| {
        p.replace(
            "missed_replies = 3",
            "missed_replies = 10\nreply_timeout_ms = 200",
        ) + profile_tail
    });
    if images {
        let text = std::fs::read_to_string(&experiment).unwrap();
        std::fs::write(&experiment, text.replace("images = false", "images = true")).unwrap();
    }
    let mut command = Command::new(common::binary());
    command
        .args(["run"])
        .arg(experiment)
        .arg("--port")
        .arg(link)
        .args(["--ros", "--ros-master", master_uri, "--json", "--out"])
        .arg(out)
        .current_dir(out.parent().unwrap());
    if let Some(m) = master {
        m.env(&mut command);
    }
    common::output(&mut command)
}

/// A live run against the emulator and `master`'s stream, recorded to `dir/file`: gaze's
/// output, the emulator's report and the recording's path.
fn live_run(
    master: &ros::Master,
    dir: &Path,
    file: &str,
) -> (std::process::Output, Value, PathBuf) {
    let (emulator, link) = emulate(dir);
    let path = dir.join(file);
    let o = run_live(&master.uri, &link, &path, Some(master));
    (o, stop(emulator), path)
}

#[test]
fn the_gaze_follows_a_live_rovio_stream_and_every_message_is_recorded() {
    if !ros::require("the_gaze_follows_a_live_rovio_stream_and_every_message_is_recorded") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    // The cluster starts 0.2 rad left of the optical axis and drifts right at 0.05 rad/s;
    // it streams once gaze has subscribed.
    let stream_args = [
        "--duration",
        "60",
        "--drift",
        "0.05",
        "--seq-in-stamp",
        "--wait-subscribers",
        "1",
    ];
    let _stream = master.rovio_stream("rovio", &stream_args, false);
    let (o, report, path) = live_run(&master, dir.path(), "live.mcap");
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    let live = &doc["summary"]["live"];
    eprintln!("{}", serde_json::to_string_pretty(live).unwrap());
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(live["lost"], 0, "{live:#}");
    let topic_stats = |name: &str| {
        live["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == name)
            .unwrap_or_else(|| panic!("{name} in {live:#}"))
            .clone()
    };
    // Every cloud decoded reached the loop (no more: the bridge may decode one after the
    // loop's last poll).
    let clouds = live["clouds"].as_u64().unwrap();
    let pcl = topic_stats("/rovio/pcl");
    assert!(
        clouds > 0 && clouds <= pcl["decoded"].as_u64().unwrap(),
        "{live:#}"
    );

    let mut rec = Recording::open(&path).unwrap();
    assert_eq!(rec.metadata()["gaze"]["perception"], "ros");
    let info = rec.info().unwrap();
    // Our reader sees every message the independent one (tests/validate_mcap.py) does.
    let independent = common::validate(&path, false);
    for t in &info.topics {
        assert_eq!(
            Some(t.messages),
            independent["per_topic"][&t.topic].as_u64(),
            "{}: gaze's reader vs the independent validator",
            t.topic
        );
    }
    let rate = |topic: &str| {
        info.topics
            .iter()
            .find(|t| t.topic == topic)
            .and_then(|t| t.rate_hz)
            .unwrap_or_else(|| panic!("{topic} is missing"))
    };
    // gaze's own topics, at the rates of its loop's schedule.
    for (topic, nominal) in [
        ("/servo/pan", 20.0),
        ("/servo/belt", 20.0),
        ("/vo/pose", 20.0),
        ("/gaze/features", 20.0),
    ] {
        let hz = rate(topic);
        eprintln!("{topic}: {hz:.1} Hz (nominal {nominal})");
        assert!(hz > 0.85 * nominal, "{topic}: {hz} Hz");
    }
    // The live streams, by counting: the k-th message recorded is the k-th published (the
    // stream starts once gaze has subscribed), so every message from the first on was
    // recorded; their rate is rospy's under load, printed only.
    for topic in ["/imu0", "/cam0/image_raw", "/cam1/image_raw"] {
        let seqs = recorded_seqs(&mut rec, topic);
        let decoded = topic_stats(topic)["decoded"].as_u64().unwrap();
        eprintln!(
            "{topic}: {} recorded ({:.1} Hz), {decoded} decoded",
            seqs.len(),
            rate(topic)
        );
        assert!(!seqs.is_empty(), "{topic}: nothing recorded");
        let wrong = seqs
            .iter()
            .enumerate()
            .find(|(i, s)| **s != *i as u64 % 1000);
        assert_eq!(
            wrong, None,
            "{topic}: (recorded, counter) out of sequence: a message lost"
        );
        assert!(
            seqs.len() as u64 <= decoded,
            "{topic}: more recorded than decoded"
        );
    }

    // The setpoints follow the features: while the cluster is left of the optical axis
    // (camera x < 0) the spring torque about the camera's y axis is negative, right of it
    // positive, and the pan goal turns toward it (this profile's pan turns the optical
    // axis left for a positive angle).
    let features = rec.read::<Features>("/gaze/features", 0..u64::MAX).unwrap();
    let states = rec.read::<GazeState>("/gaze/state", 0..u64::MAX).unwrap();
    let Sides {
        agree,
        disagree,
        left,
        right,
    } = torque_sides(&features, &states);
    eprintln!(
        "torque agrees with the cluster's side {agree}×, not {disagree}× (left {left}, right {right})"
    );
    assert!(
        left > 10 && right > 10,
        "both sides seen: left {left}, right {right}"
    );
    assert!(agree > 9 * disagree, "agree {agree}, disagree {disagree}");
    // Until the cluster first crosses to the right, the pan goal has turned left (up).
    let crossed = features
        .iter()
        .find(|f| mean_x(&f.message).is_some_and(|x| x > 0.0))
        .expect("the cluster crossed the optical axis");
    let pan_at = |t_ns: u64| {
        states
            .iter()
            .find(|s| s.log_time_ns >= t_ns)
            .map(|s| s.message.setpoint_rad.pan)
            .unwrap()
    };
    let (pan_start, pan_crossed) = (pan_at(0), pan_at(crossed.log_time_ns));
    eprintln!(
        "pan goal {pan_start:.3} rad at the start, {pan_crossed:.3} rad when the cluster crossed"
    );
    assert!(
        pan_crossed > pan_start + 0.01,
        "{pan_start} → {pan_crossed}"
    );
    let pan: Vec<f64> = states.iter().map(|s| s.message.setpoint_rad.pan).collect();
    let span =
        pan.iter().cloned().fold(f64::MIN, f64::max) - pan.iter().cloned().fold(f64::MAX, f64::min);
    assert!(span > 0.02, "the pan goal moved: {span} rad");

    // The analysis reads a live recording like any other: ground truth from the belt.
    let summary = common::analyze_json(&path, &dir.path().join("analysis"));
    let furthest = summary["base"]["furthest_m"].as_f64().unwrap();
    eprintln!(
        "analyze: furthest {furthest:.4} m, {} frames",
        summary["tracking"]["frames"]
    );
    assert!((furthest - 0.3).abs() < 0.01, "{furthest}");

    // The emulator saw the goals, and the servos were stopped at the end.
    assert_stopped_safely(&report);
}

/// The mean horizontal image coordinate (x / z, camera frame) of a frame's features, if
/// it has any.
fn mean_x(features: &Features) -> Option<f64> {
    let n = features.features.len();
    (n > 0).then(|| {
        features
            .features
            .iter()
            .map(|r| r.position_in_camera_m[0] / r.position_in_camera_m[2])
            .sum::<f64>()
            / n as f64
    })
}

/// How often the controller's sampled torque about the camera's y axis took the side of
/// the frame's features (`agree`) or not, over the frames whose features sit off the optical
/// axis (left or right of it by more than 0.05 in x / z).
#[derive(Debug, Default)]
struct Sides {
    agree: u32,
    disagree: u32,
    left: u32,
    right: u32,
}

fn torque_sides(
    features: &[gaze::record::reader::Stamped<Features>],
    states: &[gaze::record::reader::Stamped<GazeState>],
) -> Sides {
    let mut sides = Sides::default();
    for f in features {
        let Some(x) = mean_x(&f.message).filter(|x| x.abs() > 0.05) else {
            continue;
        };
        // The sample a little later (the controller's delay of one period).
        let Some(s) = states
            .iter()
            .find(|s| s.log_time_ns >= f.log_time_ns + 60_000_000)
        else {
            continue;
        };
        let torque = s.message.sampled_torque_n_m[1];
        if torque == 0.0 {
            continue;
        }
        if (torque > 0.0) == (x > 0.0) {
            sides.agree += 1;
        } else {
            sides.disagree += 1;
        }
        if x < 0.0 {
            sides.left += 1;
        } else {
            sides.right += 1;
        }
    }
    sides
}

/// Writes `recording`'s stereo images and IMU samples in tests/ros/camera_stream.py's input
/// format into `dir`: the frames file and the IMU file.
fn stream_files(recording: &Path, dir: &Path) -> (PathBuf, PathBuf) {
    let mut rec = Recording::open(recording).unwrap();
    let left = rec
        .read::<RawImage>("/cam0/image_raw", 0..u64::MAX)
        .unwrap();
    let right = rec
        .read::<RawImage>("/cam1/image_raw", 0..u64::MAX)
        .unwrap();
    assert!(
        left.len() > 40 && left.len() == right.len(),
        "{} {}",
        left.len(),
        right.len()
    );
    let (width, height) = (left[0].message.width, left[0].message.height);
    let mut frames = Vec::new();
    for v in [left.len() as u32, width, height] {
        frames.extend_from_slice(&v.to_le_bytes());
    }
    for (l, r) in left.iter().zip(&right) {
        assert_eq!(l.log_time_ns, r.log_time_ns, "a recorded pair");
        frames.extend_from_slice(&l.message.data);
        frames.extend_from_slice(&r.message.data);
    }
    let mut imu = Vec::new();
    for m in rec.read::<Imu>("/imu0", 0..u64::MAX).unwrap() {
        let (w, a) = (&m.message.angular_velocity, &m.message.linear_acceleration);
        for v in [w.x, w.y, w.z, a.x, a.y, a.z] {
            imu.extend_from_slice(&v.to_le_bytes());
        }
    }
    let (frames_path, imu_path) = (dir.join("frames.bin"), dir.join("imu.bin"));
    std::fs::write(&frames_path, frames).unwrap();
    std::fs::write(&imu_path, imu).unwrap();
    (frames_path, imu_path)
}

/// A live run with `[live] perception = "images"` against the emulated servos, while
/// tests/ros/camera_stream.py plays a simulated run's stereo images and IMU with
/// `stream_args` (faults): gaze's exit status and JSON document, the emulator's report, the
/// recording's path.
fn live_images_run(
    master: &ros::Master,
    dir: &Path,
    stream_args: &[&str],
    images: bool,
) -> (Output, Value, Value, PathBuf) {
    // The images: the short hardware experiment on the simulated rig, recorded with them.
    let sim_dir = dir.join("sim");
    std::fs::create_dir(&sim_dir).unwrap();
    let experiment = common::short_experiment_with_profile(&sim_dir, |p| p.to_string() + "\n");
    let text = std::fs::read_to_string(&experiment).unwrap();
    std::fs::write(&experiment, text.replace("images = false", "images = true")).unwrap();
    let sim = sim_dir.join("sim.mcap");
    let o = common::output(
        Command::new(common::binary())
            .args([
                "run",
                experiment.to_str().unwrap(),
                "--out",
                sim.to_str().unwrap(),
            ])
            .current_dir(&sim_dir),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let (frames, imu) = stream_files(&sim, dir);
    let (frames, imu) = (frames.to_str().unwrap(), imu.to_str().unwrap());
    let mut args = vec!["--frames", frames, "--imu", imu, "--wait-subscribers", "1"];
    args.extend_from_slice(stream_args);
    let _stream = master.stream("camera_stream.py", "cameras", &args, false);
    let (emulator, link) = emulate(dir);
    let path = dir.join("live.mcap");
    let tail = "\n[live]\nperception = \"images\"\n";
    let o = run_live_with(&master.uri, &link, &path, Some(master), tail, images);
    let report = stop(emulator);
    let doc = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
    (o, doc, report, path)
}

/// `[live] perception = "images"`: gaze's own front end and VO on a rig's cameras. rospy
/// publishes a simulated run's stereo images and IMU as the VI-sensor driver does (one stamp
/// per pair, mono8, 20 Hz; IMU 200 Hz), with frame 30's right image missing and a burst of
/// 8 frames back to back at frame 50. gaze, against the emulated servos, tracks the images,
/// its VO keeps track, it turns the pan toward the tracked features (the torque's sign
/// agrees with their side, as with ROVIO's), counts the missing image and the skipped
/// frames without failing, and records the run. The latency from an image's stamp to the
/// first goal write after the controller perceived it is printed
/// (`live_images_latency` below, scripts/bench-live-images.sh, measures it without faults).
#[test]
fn gaze_tracks_a_live_rigs_own_images_and_turns_toward_their_features() {
    let name = "gaze_tracks_a_live_rigs_own_images_and_turns_toward_their_features";
    if !ros::require(name) {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    let faults = ["--duration", "60", "--drop-right", "30", "--burst", "50:8"];
    let (o, doc, report, path) = live_images_run(&master, dir.path(), &faults, true);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let summary = &doc["summary"];
    let live = &summary["live"];
    eprintln!("{}", serde_json::to_string_pretty(live).unwrap());
    for line in stderr(&o).lines().filter(|l| l.contains("live perception")) {
        eprintln!("{line}");
    }
    assert_eq!(live["lost"], 0, "{live:#}");
    assert_eq!(summary["front_end"], "image", "{summary:#}");
    let seconds = |key: &str| summary[key].as_f64().unwrap();
    eprintln!(
        "VO lost {} s of {} s",
        seconds("tracking_lost_s"),
        seconds("duration_s")
    );
    assert!(
        seconds("tracking_lost_s") <= 0.1 * seconds("duration_s"),
        "the VO kept track: {summary:#}"
    );
    let images = &live["images"];
    let count = |key: &str| {
        images[key]
            .as_u64()
            .unwrap_or_else(|| panic!("{key} in {images:#}"))
    };
    // Frame 30's left image never found its partner; nothing else went unpaired.
    assert_eq!(
        (count("unpaired_cam0"), count("unpaired_cam1")),
        (1, 0),
        "{images:#}"
    );
    assert_eq!(count("wrong_size"), 0);
    // The burst: the front end took the newest pair, the others were skipped, not queued.
    assert!(count("skipped") >= 1, "{images:#}");
    assert!(count("tracked") > 40, "{images:#}");
    assert!(
        count("pairs") >= count("tracked") + count("skipped")
            && count("pairs") <= count("tracked") + count("skipped") + 1,
        "every pair tracked or skipped: {images:#}"
    );
    assert!(live["latency_samples"].as_u64().unwrap() > 20, "{live:#}");

    let mut rec = Recording::open(&path).unwrap();
    assert_eq!(rec.metadata()["gaze"]["perception"], "ros");
    let features = rec.read::<Features>("/gaze/features", 0..u64::MAX).unwrap();
    let states = rec.read::<GazeState>("/gaze/state", 0..u64::MAX).unwrap();
    let tracked: Vec<usize> = features.iter().map(|f| f.message.features.len()).collect();
    assert!(
        tracked.iter().filter(|n| **n >= 10).count() > 30,
        "{tracked:?}"
    );
    // The torque turns toward the features' side (this profile's pan turns the optical
    // axis left for a positive angle, as in the ROVIO test).
    let Sides {
        agree, disagree, ..
    } = torque_sides(&features, &states);
    eprintln!("torque agrees with the features' side {agree}×, not {disagree}×");
    assert!(
        agree > 10 && agree > 4 * disagree,
        "agree {agree}, disagree {disagree}"
    );
    let pan: Vec<f64> = states.iter().map(|s| s.message.setpoint_rad.pan).collect();
    let span =
        pan.iter().cloned().fold(f64::MIN, f64::max) - pan.iter().cloned().fold(f64::MAX, f64::min);
    eprintln!("pan goal span {span:.3} rad");
    assert!(span > 0.02, "the pan goal moved: {span} rad");
    // The events say what was left out.
    let events = rec.read::<Event>("/events", 0..u64::MAX).unwrap();
    let said = |text: &str| {
        events
            .iter()
            .any(|e| e.message.kind == EventKind::MessagesLost && e.message.message.contains(text))
    };
    assert!(said("without their partner (cam0 1, cam1 0)"), "{events:?}");
    assert!(said("skipped for a newer one"), "{events:?}");
    assert_stopped_safely(&report);
    // The replay steps the frames as they arrived and reproduces every setpoint.
    assert_eq!(rec.metadata()["gaze"]["frames"], "on arrival");
    let o = common::output(
        Command::new(common::binary())
            .args(["run", "--replay", path.to_str().unwrap(), "--json"])
            .current_dir(dir.path()),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["reproduced"], true, "{doc:#}");
    assert_eq!(
        doc["replay"]["identical"], doc["replay"]["states"],
        "{doc:#}"
    );
    // Each frame's overlays and camera info carry its images' ROS stamp (a viewer draws
    // them on those images).
    let ns = |t: Option<foxglove::schemas::Timestamp>| {
        t.map(|t| u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec()))
    };
    let image_stamps: std::collections::BTreeSet<Option<u64>> = rec
        .read::<RawImage>("/cam0/image_raw", 0..u64::MAX)
        .unwrap()
        .into_iter()
        .map(|m| ns(m.message.timestamp))
        .collect();
    let overlay_stamps: Vec<Option<u64>> = rec
        .read::<foxglove::schemas::ImageAnnotations>("/cam0/features", 0..u64::MAX)
        .unwrap()
        .into_iter()
        .map(|m| ns(m.message.timestamp))
        .collect();
    let info_stamps: Vec<Option<u64>> = rec
        .read::<foxglove::schemas::CameraCalibration>("/cam0/camera_info", 0..u64::MAX)
        .unwrap()
        .into_iter()
        .map(|m| ns(m.message.timestamp))
        .collect();
    assert_eq!(overlay_stamps.len(), features.len());
    assert!(
        overlay_stamps.iter().all(|s| image_stamps.contains(s)),
        "{overlay_stamps:?}"
    );
    assert_eq!(info_stamps, overlay_stamps);
    // Reprocessed with the run's own settings: the same pairs taken at the same instants
    // (the skipped skipped again, the unpaired counted), the same tracks and VO.
    let again = dir.path().join("again.mcap");
    let o = common::gaze(&[
        "reprocess",
        path.to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: Value = serde_json::from_slice(&o.stdout).unwrap();
    eprintln!("reprocessed: {report}");
    assert_eq!(report["frames"], features.len(), "{report}");
    assert_eq!(report["frames_without_images"], 1, "{report}");
    for topic in ["/gaze/features", "/vo/pose", "/cam0/features"] {
        let (run, reprocessed) = (common::payloads(&path), common::payloads(&again));
        let of = |p: &[(String, u64, Vec<u8>)]| -> Vec<(u64, Vec<u8>)> {
            p.iter()
                .filter(|(t, _, _)| t == topic)
                .map(|(_, time, data)| (*time, data.clone()))
                .collect()
        };
        assert!(
            of(&run) == of(&reprocessed),
            "{topic}: the run's payloads and log times"
        );
    }
}

/// The benchmark of scripts/bench-live-images.sh, not a test (ignored): the live run of
/// [`gaze_tracks_a_live_rigs_own_images_and_turns_toward_their_features`] without faults,
/// images at 20 Hz; prints the latency from an image's stamp to the first goal write
/// after the controller perceived it (p50, p99) and what was skipped.
#[test]
#[ignore = "a benchmark: scripts/bench-live-images.sh"]
fn live_images_latency() {
    if !ros::require("live_images_latency") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    let (o, doc, _, _) = live_images_run(&master, dir.path(), &["--duration", "60"], false);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let live = &doc["summary"]["live"];
    println!(
        "live images at 20 Hz: {} pairs, {} tracked, {} skipped; image stamp → goal write latency p50 {:.1} ms, p99 {:.1} ms over {} frames",
        live["images"]["pairs"],
        live["images"]["tracked"],
        live["images"]["skipped"],
        live["latency_ms_p50"].as_f64().unwrap(),
        live["latency_ms_p99"].as_f64().unwrap(),
        live["latency_samples"]
    );
}

#[test]
fn a_publisher_killed_and_restarted_mid_run_holds_the_gaze_then_resumes_it() {
    if !ros::require("a_publisher_killed_and_restarted_mid_run_holds_the_gaze_then_resumes_it") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    let stream_args = ["--duration", "60", "--wait-subscribers", "1", "--no-images"];
    let mut stream = master.rovio_stream("rovio", &stream_args, false);
    let (emulator, link) = emulate(dir.path());
    let path = dir.path().join("restart.mcap");
    // Kill the publisher mid-run and start a new node (its ids start again).
    let (o, _again) = std::thread::scope(|scope| {
        let handle = scope.spawn(|| run_live(&master.uri, &link, &path, Some(&master)));
        // Once gaze has subscribed the stream starts; a second of features, then the kill.
        master.wait_ready("rovio", &mut stream, Duration::from_secs(60));
        std::thread::sleep(Duration::from_secs(1));
        stream.kill();
        // Silent for at least a second: longer than the watchdog, whatever rospy's start-up.
        std::thread::sleep(Duration::from_secs(1));
        let again = master.rovio_stream("rovio2", &stream_args, false);
        (handle.join().unwrap(), again)
    });
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_stopped_safely(&report);
    let mut rec = Recording::open(&path).unwrap();
    let events: Vec<Event> = common::events(&path);
    for e in &events {
        eprintln!(
            "event {:.3} s {:?}: {}",
            e.stamp_ns as f64 * 1e-9,
            e.kind,
            e.message
        );
    }
    let stale: Vec<&Event> = events
        .iter()
        .filter(|e| e.kind == EventKind::PerceptionStale)
        .collect();
    let resumed: Vec<&Event> = events
        .iter()
        .filter(|e| e.kind == EventKind::PerceptionResumed)
        .collect();
    assert_eq!(stale.len(), 1, "{events:#?}");
    assert!(
        stale[0].message.contains("gaze held"),
        "{}",
        stale[0].message
    );
    assert_eq!(resumed.len(), 1, "{events:#?}");
    assert!(resumed[0].stamp_ns > stale[0].stamp_ns);
    // While held, the virtual model stood still: the pan goal did not move.
    let states = rec.read::<GazeState>("/gaze/state", 0..u64::MAX).unwrap();
    let held: Vec<f64> = states
        .iter()
        .filter(|s| s.log_time_ns > stale[0].stamp_ns && s.log_time_ns < resumed[0].stamp_ns)
        .map(|s| s.message.setpoint_rad.pan)
        .collect();
    assert!(held.len() > 10, "{} states while held", held.len());
    let moved = held.iter().cloned().fold(f64::MIN, f64::max)
        - held.iter().cloned().fold(f64::MAX, f64::min);
    assert!(moved < 1e-12, "the pan goal moved {moved} rad while held");
    // The replay reproduces the setpoints exactly, holds included.
    let o = common::gaze(&["run", "--replay", path.to_str().unwrap(), "--json"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let replay: Value = serde_json::from_slice(&o.stdout).unwrap();
    eprintln!("replay: {}", replay["replay"]);
    assert_eq!(replay["reproduced"], true, "{replay:#}");
    assert!(
        replay["replay"]["held_steps"].as_u64().unwrap() > 100,
        "{replay:#}"
    );
    eprintln!(
        "held from {:.2} s to {:.2} s",
        stale[0].stamp_ns as f64 * 1e-9,
        resumed[0].stamp_ns as f64 * 1e-9
    );
}

#[test]
fn an_unreachable_master_is_exit_2_and_nothing_moves() {
    // Needs no ROS installation: nothing listens on the port, and the bridge is ours.
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let (emulator, link) = emulate(dir.path());
    let port = ros::free_port();
    let path = dir.path().join("never.mcap");
    let o = run_live(&format!("http://127.0.0.1:{port}"), &link, &path, None);
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("not reachable"), "{}", stderr(&o));
    for id in [1, 2, 3] {
        let s = common::emulated_servo(&report, id);
        assert_eq!(s["writes"], 0, "nothing written: {s:#}");
    }
    assert!(!path.exists(), "no recording without perception");
}

#[test]
fn a_profile_that_says_stop_ends_the_run_safely_when_the_stream_stops() {
    if !ros::require("a_profile_that_says_stop_ends_the_run_safely_when_the_stream_stops") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    // The shipped profile, told to stop (not hold) when the features stop.
    let exp_path = common::short_experiment_with_profile(dir.path(), |p| {
        format!("{p}\n[live]\nwatchdog_s = 0.3\non_stale = \"stop\"\n")
    });
    let master = ros::Master::start();
    let stream_args = ["--duration", "60", "--wait-subscribers", "1", "--no-images"];
    let mut stream = master.rovio_stream("rovio", &stream_args, false);
    let (emulator, link) = emulate(dir.path());
    let path = dir.path().join("stop.mcap");
    let o = std::thread::scope(|scope| {
        let handle = scope.spawn(|| {
            let mut command = Command::new(common::binary());
            command
                .arg("run")
                .arg(&exp_path)
                .arg("--port")
                .arg(&link)
                .args(["--ros", "--ros-master", &master.uri, "--out"])
                .arg(&path)
                .current_dir(dir.path());
            master.env(&mut command);
            common::output(&mut command)
        });
        master.wait_ready("rovio", &mut stream, Duration::from_secs(60));
        std::thread::sleep(Duration::from_secs(1));
        stream.kill();
        handle.join().unwrap()
    });
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let mut rec = Recording::open(&path).expect("the recording is intact");
    let events: Vec<Event> = common::events(&path);
    let fault = events
        .iter()
        .find(|e| e.kind == EventKind::Fault)
        .unwrap_or_else(|| panic!("a fault event: {events:#?}"));
    eprintln!(
        "fault at {:.3} s: {}",
        fault.stamp_ns as f64 * 1e-9,
        fault.message
    );
    assert!(fault.message.contains("stopping"), "{}", fault.message);
    let duration_s = rec.info().unwrap().duration_s;
    assert!(duration_s < 8.0, "stopped early: {duration_s} s");
    assert_stopped_safely(&report);
}

/// docs/architecture.md §6: exit 3 is "completed, but data was lost". Three of the stream's
/// clouds are undecodable (`--bad-clouds 3`: they lack ROVIO's fields from `d` on), so the
/// bridge rejects them: the run completes, says on stderr that live messages were lost,
/// records which in `/events`, keeps the recording, stops the servos safely, and exits 3.
#[test]
fn live_messages_lost_on_the_way_are_exit_3_and_the_recording_is_kept() {
    if !ros::require("live_messages_lost_on_the_way_are_exit_3_and_the_recording_is_kept") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    let stream_args = [
        "--duration",
        "60",
        "--wait-subscribers",
        "1",
        "--no-images",
        "--bad-clouds",
        "3",
    ];
    let _stream = master.rovio_stream("rovio", &stream_args, false);
    let (o, report, path) = live_run(&master, dir.path(), "lossy.mcap");
    let err = stderr(&o);
    eprintln!("{err}");
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert_stopped_safely(&report);
    let doc: Value = serde_json::from_slice(&o.stdout).expect("--json prints the summary");
    let live = &doc["summary"]["live"];
    let pcl = live["topics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|t| t["topic"] == "/rovio/pcl")
        .unwrap_or_else(|| panic!("/rovio/pcl in {live:#}"));
    // The three bad clouds were all that was undecodable; under load some lag may add to
    // the total, never take from it.
    assert_eq!(pcl["rejected"], 3, "{live:#}");
    let lost = live["lost"].as_u64().unwrap();
    assert!(lost >= 3, "{live:#}");
    assert!(
        err.contains(&format!(
            "gaze: {lost} live messages were lost on the way (see /events)"
        )),
        "{err}"
    );
    // The recording is kept, whole: it opens with its summary and holds the run to its end.
    let mut rec = Recording::open(&path).expect("the recording is kept");
    let info = rec.info().unwrap();
    let run_s = doc["summary"]["duration_s"].as_f64().unwrap();
    eprintln!("recording: {:.2} s of a {run_s:.2} s run", info.duration_s);
    assert!(
        info.duration_s > 0.9 * run_s,
        "{} s of {run_s} s",
        info.duration_s
    );
    let events: Vec<Event> = common::events(&path);
    let lost_events: Vec<&Event> = events
        .iter()
        .filter(|e| e.kind == EventKind::MessagesLost)
        .collect();
    let on_pcl = lost_events
        .iter()
        .find(|e| e.message.contains("/rovio/pcl"))
        .unwrap_or_else(|| panic!("a MessagesLost event for /rovio/pcl: {events:#?}"));
    assert!(
        on_pcl.message.ends_with(", 3 undecodable"),
        "{}",
        on_pcl.message
    );
    let finished = events.last().expect("events");
    assert_eq!(finished.kind, EventKind::RunFinished, "{events:#?}");
    assert_eq!(finished.message, "completed");
}

#[test]
fn check_rig_integrates_the_live_imu_over_each_move() {
    if !ros::require("check_rig_integrates_the_live_imu_over_each_move") {
        return;
    }
    let _serial = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let master = ros::Master::start();
    // The fixture's gyro turns steadily at 0.1 rad/s about the IMU's z, whatever the servos
    // do (it cannot see them): each move must report that rotation, integrated over the move.
    let _stream = master.rovio_stream(
        "rovio",
        &["--duration", "60", "--wait-subscribers", "1", "--no-images"],
        false,
    );
    let (emulator, link) = emulate(dir.path());
    let profile = root().join("profiles/rail-hardware.toml");
    let mut command = Command::new(common::binary());
    command
        .args(["check-rig", profile.to_str().unwrap(), "--port"])
        .arg(&link)
        .args([
            "--settle-s",
            "1",
            "--ros",
            "--ros-master",
            &master.uri,
            "--json",
        ])
        .current_dir(dir.path());
    master.env(&mut command);
    let o = common::output(&mut command);
    let report = stop(emulator);
    assert_stopped_safely(&report);
    // The fixture's rotation is not the joints': the check fails, and says how.
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    for m in doc["moves"].as_array().unwrap().iter().take(4) {
        let imu = &m["imu"];
        let seen: Vec<f64> = imu["seen_rad"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let samples = imu["samples"].as_u64().unwrap();
        eprintln!(
            "{} {}: IMU {seen:?} over {samples} samples, agreement {}: {}",
            m["role"], m["leg"], imu["agreement"], m["problem"]
        );
        // One second at 0.1 rad/s about z: 0.1 rad, give or take the samples that straddle
        // the move's ends. The gyro is integrated between the samples' stamps, so the
        // integral does not depend on rospy's rate under load; the count only has to show
        // that the move's samples were used (nominal 200; 20 is a tenth of it).
        assert!(samples >= 20, "{samples} samples");
        assert!((seen[2] - 0.1).abs() < 0.025, "{seen:?}");
        assert!(seen[0].abs() < 1e-6 && seen[1].abs() < 1e-6, "{seen:?}");
        assert!(m["problem"].as_str().is_some(), "{m:#}");
    }
}
