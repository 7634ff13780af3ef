//! Recordings at the process boundary: an independent reader (PyPI `mcap`,
//! `mcap-protobuf-support`, `jsonschema`; see `tests/validate_mcap.py`) agrees with what we
//! write; a run killed with SIGKILL loses at most the last second and `gaze recover`
//! rebuilds its index; bad files give clear errors or warnings, never a panic.
//!
//! The Python tests need `GAZE_PYTHON`, the interpreter of a virtualenv with those packages;
//! `scripts/test.sh` (the README's test command) makes one in a temporary directory.

use std::path::{Path, PathBuf};
use std::time::Duration;

use gaze::record::messages::GazeState;
use gaze::record::{RecorderOptions, Recording, synthetic};

mod common;

use common::{gaze, root, run_and_kill, seed, stamps, stderr, validate};

#[test]
fn every_topic_passes_the_independent_reader() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.mcap");
    let report = synthetic::write(&path, 2.0, true, RecorderOptions::default()).unwrap();
    assert_eq!(report.images_dropped, 0);
    let v = validate(&path, false);
    let topics = [
        "/cam0/image_raw",
        "/cam1/image_raw",
        "/cam0/camera_info",
        "/imu0",
        "/servo/pan",
        "/servo/tilt",
        "/servo/belt",
        "/gaze/features",
        "/gaze/state",
        "/vo/pose",
        "/vo/status",
        "/rail/command",
        "/tf",
        "/ground_truth/base",
        "/events",
    ];
    for topic in topics {
        let python = v["per_topic"][topic].as_u64().unwrap_or(0);
        assert!(python > 0, "{topic} missing: {v}");
        assert_eq!(Some(&python), report.messages.get(topic), "{topic}");
    }
    assert_eq!(v["per_topic"]["/imu0"], 400);
    assert_eq!(v["per_topic"]["/cam0/image_raw"], 40);
    assert!(v["protobuf_decoded"].as_u64().unwrap() > 0);
    assert!(v["json_validated"].as_u64().unwrap() > 0);
    let total: u64 = report.messages.values().sum();
    assert_eq!(v["messages"], total);
}

#[test]
fn study_recording_passes_the_independent_reader_and_matches_the_summary() {
    // Heavy (a 30 000-state study and the Python reader over it): not beside the paced run.
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("wall.mcap");
    let o = gaze(&[
        "run",
        &seed("motion-wall-delta.toml"),
        "--json",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let v = validate(&path, false);
    assert_eq!(v["per_topic"]["/gaze/state"], 30_000);
    assert_eq!(v["per_topic"]["/tf"], 30_000);
    assert_eq!(v["per_topic"]["/gaze/features"], 600);
    assert_eq!(
        v["metadata"],
        serde_json::json!(["gaze", "gaze.config", "gaze.recording"])
    );
    assert_eq!(v["attachments"].as_array().unwrap().len(), 2);

    // Re-plotting from the file gives the summary's numbers.
    let mut rec = Recording::open(&path).unwrap();
    assert!(rec.warning().is_none());
    let states = rec.read::<GazeState>("/gaze/state", 0..u64::MAX).unwrap();
    let last = &states.last().unwrap().message;
    assert_eq!(
        last.setpoint_rad.pan,
        doc["final"]["pan_rad"].as_f64().unwrap()
    );
    let max_pan_speed = states
        .iter()
        .map(|s| s.message.rate_rad_s.pan.abs())
        .fold(0.0, f64::max);
    assert_eq!(
        max_pan_speed,
        doc["max_speed_rad_s"]["pan"].as_f64().unwrap()
    );
    let experiment = rec.attachment(&seed("motion-wall-delta.toml")).unwrap();
    assert_eq!(
        experiment.unwrap(),
        std::fs::read(seed("motion-wall-delta.toml")).unwrap()
    );
    let config = &rec.metadata()["gaze.config"]["study"];
    let config: serde_json::Value = serde_json::from_str(config).unwrap();
    assert_eq!(config["name"], "motion-wall-delta");
    assert_eq!(rec.metadata()["gaze"]["seed"], "1");
}

#[test]
fn same_seed_same_recorded_messages() {
    let dir = tempfile::tempdir().unwrap();
    let mut contents = Vec::new();
    for (name, seed_value) in [("a", "3"), ("b", "3"), ("c", "4")] {
        let path = dir.path().join(format!("{name}.mcap"));
        let o = gaze(&[
            "run",
            &seed("torus-fov-offset.toml"),
            "--seed",
            seed_value,
            "--out",
            path.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let mut rec = Recording::open(&path).unwrap();
        let mut all = Vec::new();
        rec.for_each(&[], 0..u64::MAX, &mut |m| {
            all.push((m.channel.topic.clone(), m.header.log_time, m.data.to_vec()));
            Ok(())
        })
        .unwrap();
        contents.push(all);
    }
    assert!(!contents[0].is_empty());
    assert!(contents[0] == contents[1], "same seed, different messages");
    assert!(contents[0] != contents[2], "another seed, same messages");
}

/// A static study long enough never to finish before the kill.
fn long_experiment(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(seed("single-feature-discrete.toml")).unwrap();
    let profile = root().join("profiles/report-tilt-first.toml");
    let text = text
        .replace(
            "\"../../profiles/report-tilt-first.toml\"",
            &format!("{:?}", profile.display().to_string()),
        )
        .replace("duration_s = 5.0", "duration_s = 600.0");
    assert!(text.contains("duration_s = 600.0"));
    let path = dir.join("long.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn a_killed_run_loses_at_most_the_last_second() {
    // Real time (a paced run, what the kill loses): the cores to itself.
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("runs");
    // An earlier recording in the same directory.
    let earlier = out.join("earlier.mcap");
    let o = gaze(&[
        "run",
        &seed("single-feature-discrete.toml"),
        "--out",
        earlier.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let earlier_bytes = std::fs::read(&earlier).unwrap();

    let killed = out.join("killed.mcap");
    let long = long_experiment(dir.path());
    let run = run_and_kill(
        &[
            long.to_str().unwrap(),
            "--out",
            killed.to_str().unwrap(),
            "--pace",
            "1",
        ],
        Duration::from_secs(3),
    );

    let o = gaze(&["info", killed.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("warning") && stderr(&o).contains("recovered"),
        "{}",
        stderr(&o)
    );
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["indexed"], false);
    assert_eq!(info["complete"], false);
    // On one clock (the paced run's publish_time is the wall time it logged at, the test
    // took the same clock at the kill): what was logged more than a second before the kill
    // is in the file, however fast a busy machine let the run go.
    let lost_s = run.lost_s(&killed, "/gaze/state");
    assert!(lost_s <= 1.0, "the last {lost_s} s of state were lost");
    validate(&killed, true);

    let fixed = out.join("fixed.mcap");
    let o = gaze(&[
        "recover",
        killed.to_str().unwrap(),
        fixed.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut rec = Recording::open(&fixed).unwrap();
    assert!(rec.indexed() && rec.warning().is_none());
    let fixed_info = rec.info().unwrap();
    assert_eq!(fixed_info.messages, info["messages"].as_u64().unwrap());
    validate(&fixed, false);
    // `recover` never writes over an existing file.
    let again = gaze(&["recover", killed.to_str().unwrap(), fixed.to_str().unwrap()]);
    assert_eq!(again.status.code(), Some(2), "{}", stderr(&again));

    assert_eq!(std::fs::read(&earlier).unwrap(), earlier_bytes);
    assert!(Recording::open(&earlier).unwrap().indexed());
}

#[test]
fn bad_files_give_clear_errors_or_warnings() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let o = gaze(&["info", empty.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("empty.mcap: the file is empty"),
        "{}",
        stderr(&o)
    );

    let text = dir.path().join("text.mcap");
    std::fs::write(&text, b"this is not a recording\n").unwrap();
    let o = gaze(&["info", text.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an MCAP file"), "{}", stderr(&o));

    let missing = gaze(&["info", "/no/such/file.mcap"]);
    assert_eq!(missing.status.code(), Some(2));
    assert!(stderr(&missing).contains("/no/such/file.mcap"));

    // Truncated in the middle of an image chunk.
    let full = dir.path().join("full.mcap");
    synthetic::write(&full, 3.0, true, RecorderOptions::default()).unwrap();
    let bytes = std::fs::read(&full).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 6 / 10]).unwrap();
    let o = gaze(&["info", cut.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("truncated"), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let n = info["messages"].as_u64().unwrap();
    let full_n = Recording::open(&full).unwrap().info().unwrap().messages;
    assert!(n > 0 && n < full_n, "{n} of {full_n}");

    // Cut anywhere: an error or a warning, never a panic, and never more than was written.
    // A cut recording keeps its complete chunks: a longer cut never yields fewer messages,
    // and once a cut opens every longer one does (an error is only for a cut so early that
    // the file has no channel yet); an error names the file.
    let mut opened = Vec::new();
    let mut previous = 0u64;
    for k in 1..40 {
        let at = bytes.len() * k / 40;
        std::fs::write(&cut, &bytes[..at]).unwrap();
        match Recording::open(&cut) {
            Ok(mut rec) => {
                let mut seen = 0u64;
                rec.for_each(&[], 0..u64::MAX, &mut |_| {
                    seen += 1;
                    Ok(())
                })
                .unwrap();
                assert!(seen <= full_n, "cut at {at}: {seen} of {full_n} messages");
                assert!(seen >= previous, "cut at {at}: {seen} after {previous}");
                assert!(rec.warning().is_some(), "cut at {at} gave no warning");
                previous = seen;
                opened.push(k);
            }
            Err(e) => {
                assert!(
                    opened.is_empty(),
                    "cut at {at} fails after shorter cuts opened: {e}"
                );
                assert!(e.to_string().contains("cut.mcap"), "{e}");
            }
        }
    }
    eprintln!("cuts that open: {opened:?}; the longest holds {previous} of {full_n} messages");
    assert_eq!(
        opened.len(),
        39,
        "every cut past the header opens: {opened:?}"
    );
    assert!(previous > full_n / 2, "{previous} of {full_n}");
}

/// The independent validator is a check only if it can say no: a chunk whose CRC does
/// not match its records, and a JSON message that breaks its channel's schema, are each
/// refused with the reason.
#[test]
fn the_validator_rejects_a_bad_crc_and_a_schema_violation() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    let options = RecorderOptions {
        compression: gaze::record::ChunkCompression::None,
        ..RecorderOptions::default()
    };
    synthetic::write(&good, 1.0, false, options).unwrap();
    validate(&good, false);
    let mut bytes = std::fs::read(&good).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let chunk = summary.chunk_indexes[0].chunk_start_offset as usize;
    // A chunk record: opcode (1), length (8), start and end time (8 + 8), uncompressed
    // size (8), then the uncompressed CRC-32 (4).
    let crc_at = chunk + 1 + 8 + 8 + 8 + 8;
    bytes[crc_at] ^= 0x01;
    let bad_crc = dir.path().join("bad-crc.mcap");
    std::fs::write(&bad_crc, &bytes).unwrap();
    let refused = validator(&bad_crc);
    assert_eq!(refused.status.code(), Some(1), "{}", stderr(&refused));
    assert!(refused.stdout.is_empty());
    assert!(
        stderr(&refused).to_lowercase().contains("crc"),
        "{}",
        stderr(&refused)
    );

    // gaze's own /events schema, and a message that gives its count as a string.
    use gaze::record::messages::RecordMessage;
    let schema = gaze::record::messages::Event::schema();
    let bad_schema = dir.path().join("bad-schema.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&bad_schema).unwrap(),
        ))
        .unwrap();
        let schema_id = w
            .add_schema(&schema.name, schema.encoding, &schema.data)
            .unwrap();
        let channel = w
            .add_channel(schema_id, "/events", "json", &Default::default())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 5,
            publish_time: 5,
        };
        let event = br#"{"stamp_ns": 5, "kind": "phase", "message": "start", "count": "three"}"#;
        w.write_to_known_channel(&header, event).unwrap();
        w.finish().unwrap();
    }
    let refused = validator(&bad_schema);
    assert_eq!(refused.status.code(), Some(1), "{}", stderr(&refused));
    assert!(
        stderr(&refused).contains("/events") && stderr(&refused).contains("three"),
        "{}",
        stderr(&refused)
    );
}

/// Runs the independent validator on `path` and returns what it did.
fn validator(path: &std::path::Path) -> std::process::Output {
    common::output(
        std::process::Command::new(common::python())
            .arg(root().join("tests/validate_mcap.py"))
            .arg(path),
    )
}

#[test]
fn unknown_schemas_are_listed_and_refused_for_typed_reads() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("foreign.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
        let schema = w
            .add_schema("acme.Thing", "flatbuffer", b"\x01\x02")
            .unwrap();
        let channel = w
            .add_channel(schema, "/gaze/state", "flatbuffer", &Default::default())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: 0,
            log_time: 5,
            publish_time: 5,
        };
        w.write_to_known_channel(&header, b"opaque").unwrap();
        w.finish().unwrap();
    }
    let o = gaze(&["info", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("acme.Thing"));
    let mut rec = Recording::open(&path).unwrap();
    let err = rec
        .read::<GazeState>("/gaze/state", 0..u64::MAX)
        .unwrap_err();
    let message = err.to_string();
    assert!(
        message.contains("/gaze/state") && message.contains("acme.Thing"),
        "{message}"
    );
}

#[test]
fn reading_state_topics_skips_the_image_chunks() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.mcap");
    synthetic::write(&path, 5.0, true, RecorderOptions::default()).unwrap();
    let size = std::fs::metadata(&path).unwrap().len();
    let mut rec = Recording::open(&path).unwrap();
    let chunks = rec.info().unwrap().chunks.unwrap();
    let mut n = 0;
    rec.for_each(&["/gaze/state", "/imu0"], 0..u64::MAX, &mut |_| {
        n += 1;
        Ok(())
    })
    .unwrap();
    let stats = rec.last_read_stats();
    assert_eq!(n, 500 + 1000);
    assert!(stats.chunks < chunks, "{stats:?} of {chunks} chunks");
    // Images are nearly all of the file; the state chunks a small part.
    assert!(
        stats.bytes * 20 < size,
        "read {} of {size} bytes for the state topics",
        stats.bytes
    );
}

#[test]
fn no_chunk_mixes_images_with_state() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.mcap");
    synthetic::write(&path, 3.0, true, RecorderOptions::default()).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    let image_channels: Vec<u16> = summary
        .channels
        .values()
        .filter(|c| c.topic.ends_with("image_raw"))
        .map(|c| c.id)
        .collect();
    assert_eq!(image_channels.len(), 2);
    let (mut image_chunks, mut state_chunks) = (0, 0);
    for chunk in &summary.chunk_indexes {
        let ids: Vec<u16> = chunk.message_index_offsets.keys().copied().collect();
        let images = ids.iter().filter(|id| image_channels.contains(id)).count();
        assert!(images == 0 || images == ids.len(), "mixed chunk: {ids:?}");
        if images > 0 {
            image_chunks += 1;
        } else if !ids.is_empty() {
            state_chunks += 1;
        }
        // Every chunk spans at most the flush interval (0.5 s) of log time.
        assert!(chunk.message_end_time - chunk.message_start_time <= 500_000_000);
    }
    assert!(image_chunks > 0 && state_chunks > 0);
}

#[test]
fn time_ranges_select_the_same_messages_indexed_and_scanned() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rig.mcap");
    synthetic::write(&path, 3.0, false, RecorderOptions::default()).unwrap();
    // The same file without its summary: cut just before the summary section.
    let bytes = std::fs::read(&path).unwrap();
    let footer = mcap::read::footer(&bytes).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..footer.summary_start as usize]).unwrap();

    let range = 1_000_000_000..2_000_000_000;
    let mut indexed = Recording::open(&path).unwrap();
    let mut scanned = Recording::open(&cut).unwrap();
    assert!(indexed.indexed() && !scanned.indexed());
    let a = indexed
        .read::<GazeState>("/gaze/state", range.clone())
        .unwrap();
    let b = scanned
        .read::<GazeState>("/gaze/state", range.clone())
        .unwrap();
    assert_eq!(a.len(), 100, "100 Hz for one second");
    assert_eq!(a, b);
    assert!(a.iter().all(|s| range.contains(&s.log_time_ns)));
    assert_eq!(a[0].log_time_ns, 1_000_000_000);
}

/// A disk that refuses to grow the file mid-run (a file-size limit, with SIGXFSZ ignored
/// so that `write` fails with EFBIG as on a full disk): the run stops with the system's
/// reason and says what is kept (exit 1: the run did not complete); the file holds every
/// message up to the failure, without gaps, and `gaze recover` rebuilds it into a file the
/// independent reader accepts.
#[test]
fn a_disk_that_fails_mid_run_stops_it_and_keeps_what_was_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    let exp = root().join("experiments/rail-hardware-short.toml");
    let limit: libc::rlim_t = 300_000;
    let args = [
        "run",
        exp.to_str().unwrap(),
        "--out",
        path.to_str().unwrap(),
    ];
    let o = common::gaze_limited(dir.path(), libc::RLIMIT_FSIZE, limit, &args);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("full.mcap")
            && e.contains("File too large")
            && e.contains("keeps what was recorded"),
        "{e}"
    );
    assert!(std::fs::metadata(&path).unwrap().len() <= limit);

    let mut rec = Recording::open(&path).unwrap();
    assert!(rec.warning().is_some());
    let imu = stamps(&path, &["/imu0"]);
    assert!(imu.len() > 100, "{} IMU samples kept", imu.len());
    // Every sample from the first to the last kept, 5 ms apart: nothing missing in between.
    for (k, (log, _)) in imu.iter().enumerate() {
        assert_eq!(*log, 5_000_000 * (k as u64 + 1), "IMU sample {k}");
    }
    let states = rec.read::<GazeState>("/gaze/state", 0..u64::MAX).unwrap();
    assert!(states.len() > 50);
    let fixed = dir.path().join("fixed.mcap");
    let o = gaze(&["recover", path.to_str().unwrap(), fixed.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report = validate(&fixed, false);
    assert_eq!(report["per_topic"]["/imu0"], imu.len());
}

#[test]
fn info_names_the_writer_and_says_nothing_of_gaze_closing_a_foreign_file() {
    // A ROS 2 bag as `ros2 bag record` writes it (profile ros2, library rosbag2), indexed:
    // it has no gaze closing record and must not be said to lack one.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bag.mcap");
    {
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library("libmcap 1.4.0");
        let mut w = options
            .create(std::io::BufWriter::new(
                std::fs::File::create(&path).unwrap(),
            ))
            .unwrap();
        let schema = w
            .add_schema("std_msgs/msg/String", "ros2msg", b"string data")
            .unwrap();
        let channel = w
            .add_channel(schema, "/chatter", "cdr", &Default::default())
            .unwrap();
        for i in 0..3u64 {
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: 1_700_000_000_000_000_000 + i * 100_000_000,
                publish_time: 1_700_000_000_000_000_000 + i * 100_000_000,
            };
            w.write_to_known_channel(&header, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00")
                .unwrap();
        }
        w.finish().unwrap();
    }
    let o = gaze(&["info", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("writer:      libmcap 1.4.0 (profile ros2)"),
        "{text}"
    );
    assert!(text.contains("status:      indexed\n"), "{text}");
    assert!(!text.contains("recorder"), "{text}");
    // Nor said to lack gaze's count of dropped images.
    assert!(!text.contains("dropped"), "{text}");
    let o = gaze(&["info", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["writer"]["library"], "libmcap 1.4.0");
    assert_eq!(info["writer"]["profile"], "ros2");
    assert_eq!(info["complete"], serde_json::Value::Null, "{info:#}");
    assert_eq!(info["indexed"], true);

    // gaze's own recording: its writer, and complete.
    let own = common::short_rail_recording(dir.path());
    let o = gaze(&["info", own.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let library = info["writer"]["library"].as_str().unwrap();
    assert!(library.starts_with("gaze "), "{library}");
    assert_eq!(info["complete"], true);
}
