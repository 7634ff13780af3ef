//! The live view (`gaze run --live`, issue 13): a run served over the Foxglove WebSocket
//! protocol, checked with Foxglove's own client library (`scripts/foxglove/live-check.mjs`:
//! `@foxglove/ws-protocol` over `ws`, subprotocol `foxglove.sdk.v1`).
//!
//! - `experiments/rail.toml --pace 1 --live`: a client receives `/cam0/image_raw`,
//!   `/cam0/features` and `/gaze/state` at their recorded rates (within 15 %) for 6 s, and
//!   the payloads are the recording's;
//! - a client that subscribes to everything and never reads changes neither the loop's
//!   timing nor the recording (the payloads of a run without `--live`);
//! - a hardware run (`--port`, against `gaze emulate`) serves `/servo/*`;
//! - an address in use is exit 2 naming it, before anything is recorded; a non-loopback
//!   address is served only when given, with a warning.
//!
//! `scripts/test.sh` installs Node's packages (`scripts/foxglove-packages.sh`); without them
//! these tests fail and say so.
//!
//! Every test here holds the cores lock (`common::cores`): the runs in real time (the live
//! rates, the pace with a stalled client, the hardware run on the shipped limit of 3 missed
//! replies) must not share the 2 cores, and the others run the rail, whose image front end
//! renders even with `--no-images` (a second of it at a paced run's start is enough to fail
//! the pace).

mod common;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use common::{DEADLINE, Lines, Running, binary, root, stderr};
use serde_json::Value;

/// `gaze run ARGS --live 127.0.0.1:0` started in `dir`, with the port it serves on; its
/// stderr lines keep coming (and are drained, so the run never blocks).
struct LiveRun {
    running: Running,
    port: u16,
    lines: Lines,
}

fn start_live(dir: &Path, args: &[&str]) -> LiveRun {
    let mut cmd = Command::new(binary());
    common::urgent(&mut cmd)
        .arg("run")
        .args(args)
        .args(["--live", "127.0.0.1:0"])
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let what = common::command_line(&cmd);
    let mut child = common::spawn(&mut cmd);
    let mut lines = Lines::echoed(child.stderr.take().unwrap(), &what, "gaze: | ");
    let running = Running(Some(child));
    let prefix = "gaze: live view on ws://127.0.0.1:";
    let line = lines.until(prefix, Duration::from_secs(60));
    let rest = line.strip_prefix(prefix).unwrap();
    let port: String = rest.chars().take_while(char::is_ascii_digit).collect();
    LiveRun {
        running,
        port: port.parse().unwrap(),
        lines,
    }
}

impl LiveRun {
    /// Waits for the run to end by itself; its exit code and the rest of its stderr.
    fn wait(mut self) -> (Option<i32>, String) {
        let mut child = self.running.0.take().unwrap();
        let status = common::wait_within(&mut child, "gaze run --live", DEADLINE);
        let rest = self.lines.rest_within(DEADLINE);
        (status.code(), rest.join("\n"))
    }
}

/// `node scripts/foxglove/live-check.mjs --url ws://127.0.0.1:PORT ARGS`: its report.
fn live_check(port: u16, args: &[&str]) -> (Option<i32>, Value, String) {
    let url = format!("ws://127.0.0.1:{port}");
    let mut cmd = common::foxglove_script("live-check.mjs");
    common::urgent(&mut cmd).args(["--url", &url]).args(args);
    common::foxglove_output(&mut cmd)
}

/// Messages per second of log time of `topic` in a recording.
fn recorded_rate_hz(path: &Path, topic: &str) -> f64 {
    let stamps = common::stamps(path, &[topic]);
    assert!(stamps.len() > 10, "{topic}: {} messages", stamps.len());
    let span_s = (stamps.last().unwrap().0 - stamps[0].0) as f64 * 1e-9;
    (stamps.len() - 1) as f64 / span_s
}

/// The short rail experiment (`common::short_rail`) in `dir`, run unpaced without the live
/// view into `dir/plain.mcap`: the experiment's path and the recording's.
fn short_rail_without_live(dir: &Path) -> (PathBuf, PathBuf) {
    let exp = common::short_rail(dir);
    let plain = dir.join("plain.mcap");
    let o = common::gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--out",
        plain.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    (exp, plain)
}

fn rail() -> PathBuf {
    root().join("experiments/rail.toml")
}

/// The acceptance run: the shipped rail experiment in real time with a live client. The
/// client measures 6 s after a second's settling; then the run is killed (the recording
/// keeps what it flushed, and is read by its chunks).
#[test]
fn a_live_client_receives_each_topic_at_its_rate_and_the_recordings_payloads() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("live.mcap");
    let rail = rail();
    let run = start_live(
        dir.path(),
        &[
            rail.to_str().unwrap(),
            "--pace",
            "1",
            "--out",
            path.to_str().unwrap(),
        ],
    );
    let topics = ["/cam0/image_raw", "/cam0/features", "/gaze/state"];
    let (code, report, err) = live_check(
        run.port,
        &[
            "--topics",
            &topics.join(","),
            "--seconds",
            "6",
            "--skip",
            "1",
            "--keep",
            "3",
        ],
    );
    drop(run); // SIGKILL: the run would go on for a minute
    assert_eq!(code, Some(0), "live-check: {report:#}\n{err}");
    assert_eq!(report["server"], "gaze", "{report:#}");

    // The same channels as the file: each advertised topic is recorded, with its schema.
    let mut rec = gaze::record::Recording::open(&path).unwrap();
    let info = rec.info().unwrap();
    for channel in report["channels"].as_array().unwrap() {
        let topic = channel["topic"].as_str().unwrap();
        let recorded = info
            .topics
            .iter()
            .find(|t| t.topic == topic)
            .unwrap_or_else(|| panic!("{topic} is served but not recorded"));
        assert_eq!(channel["encoding"], recorded.message_encoding, "{topic}");
        assert_eq!(
            channel["schema_name"].as_str(),
            recorded.schema.as_deref(),
            "{topic}"
        );
    }
    let served = report["channels"].as_array().unwrap().len();
    assert_eq!(served, info.topics.len(), "{report:#}");

    let recorded = common::payloads(&path);
    for topic in topics {
        let got = &report["topics"][topic];
        let want_hz = recorded_rate_hz(&path, topic);
        let wall_hz = got["wall_rate_hz"].as_f64().unwrap();
        let log_hz = got["log_rate_hz"].as_f64().unwrap();
        eprintln!(
            "{topic}: {} messages in 6 s: {wall_hz:.2} Hz by the wall clock, {log_hz:.2} Hz by log time; recorded {want_hz:.2} Hz",
            got["count"]
        );
        for hz in [wall_hz, log_hz] {
            assert!(
                (hz - want_hz).abs() <= 0.15 * want_hz,
                "{topic}: {hz:.2} Hz live, {want_hz:.2} Hz recorded"
            );
        }
        // What the client got is what the file holds, byte for byte, at the same log time.
        for kept in got["kept"].as_array().unwrap() {
            let log_time = kept["log_time_ns"].as_u64().unwrap();
            let data = hex_decode(kept["data_hex"].as_str().unwrap());
            assert!(
                recorded
                    .iter()
                    .any(|(t, log, bytes)| t == topic && *log == log_time && *bytes == data),
                "{topic} at {log_time} ns: the live payload is not the recorded one"
            );
        }
    }
}

/// A client that subscribes to every channel and then never reads (its socket paused, the
/// server's outbox for it full within a second): the loop keeps its pace as without it,
/// and the recording holds what a run without `--live` holds, byte for byte.
#[test]
fn a_client_that_never_reads_changes_neither_the_timing_nor_the_recording() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    // Without --live first: the payloads to compare, and every topic a run records.
    let (exp, plain) = short_rail_without_live(dir.path());
    let all_topics = common::topics(&plain);
    let live = dir.path().join("live.mcap");
    let run = start_live(
        dir.path(),
        &[
            exp.to_str().unwrap(),
            "--pace",
            "1",
            "--out",
            live.to_str().unwrap(),
        ],
    );
    let mut cmd = common::foxglove_script("live-check.mjs");
    common::urgent(&mut cmd)
        .args(["--url", &format!("ws://127.0.0.1:{}", run.port)])
        .args([
            "--topics",
            &all_topics.join(","),
            "--stall",
            "--seconds",
            "120",
        ])
        .current_dir(dir.path())
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let what = common::command_line(&cmd);
    let client = common::try_spawn(&mut cmd)
        .expect("node runs scripts/foxglove/live-check.mjs (scripts/foxglove-packages.sh)");
    let mut client = Running(Some(client));
    // The run ends by itself, and in its time: the server does not wait for the client.
    let started = std::time::Instant::now();
    let (status, rest) = run.wait();
    let ended_s = started.elapsed().as_secs_f64();
    assert_eq!(status, Some(0), "{rest}");
    assert!(rest.contains("live view: 1 clients"), "{rest}");
    let client = client.0.take().unwrap();
    // SAFETY: signalling our own child by its PID.
    unsafe { libc::kill(client.id() as libc::pid_t, libc::SIGTERM) };
    let o = common::finish_within(client, &what, DEADLINE);
    let report: Value = serde_json::from_slice(&o.stdout).unwrap_or(Value::Null);
    // The stalled client saw every channel advertised and subscribed to each.
    assert_eq!(
        report["missing"],
        Value::Array(vec![]),
        "{report:#}\n{}",
        stderr(&o)
    );
    for topic in &all_topics {
        assert_eq!(
            report["topics"][topic]["subscribed"], true,
            "{topic}: {report:#}"
        );
    }
    eprintln!("the run ended {ended_s:.1} s after the stalled client started");
    // About 7 s of simulated time at 1×, plus the start-up and at most 2 s for the server's
    // shutdown (a server waiting for the stalled client would take the client's 120 s).
    assert!(ended_s < 40.0, "the run took {ended_s:.1} s to end");

    let lag = common::PaceLag::of(&live, "/gaze/state", 1.0);
    lag.print("states with a stalled live client");
    lag.assert_kept();

    let (with_live, without) = (common::payloads(&live), common::payloads(&plain));
    assert!(
        with_live.iter().any(|(t, _, _)| t == "/cam0/image_raw"),
        "the run recorded images"
    );
    assert_eq!(with_live.len(), without.len());
    assert!(with_live == without, "the payloads differ with --live");
}

/// Foxglove Studio 1.48.0 itself connects to a live run ("Open connection" → Foxglove
/// WebSocket, through the relay that lets its `foxglove.websocket.v1` in) and shows it as
/// it shows a file: no problem, start time, every channel the run records. With the layout,
/// a screenshot for a person to look at (`GAZE_KEEP_SCREENSHOTS=DIR` keeps it).
#[test]
fn foxglove_studio_watches_a_run_live() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let (_, plain) = short_rail_without_live(dir.path());
    let info = common::gaze(&["info", plain.to_str().unwrap(), "--json"]);
    let topics = dir.path().join("topics.json");
    std::fs::write(&topics, &info.stdout).unwrap();
    let rail = rail();
    let path = dir.path().join("live.mcap");
    let run = start_live(
        dir.path(),
        &[
            rail.to_str().unwrap(),
            "--pace",
            "1",
            "--out",
            path.to_str().unwrap(),
        ],
    );
    let screenshot = match std::env::var_os("GAZE_KEEP_SCREENSHOTS") {
        Some(keep) => PathBuf::from(keep).join("studio-live.png"),
        None => dir.path().join("studio-live.png"),
    };
    let url = format!("ws://127.0.0.1:{}", run.port);
    let layout = root().join("foxglove/gaze-rail.json");
    let args = [
        url.as_str(),
        "--json",
        "--settle",
        "4",
        "--timeout",
        "120",
        "--expect-topics",
        topics.to_str().unwrap(),
        "--layout",
        layout.to_str().unwrap(),
        "--screenshot",
        screenshot.to_str().unwrap(),
    ];
    let (code, report, err) = common::run_foxglove_script("studio-check.mjs", &args);
    drop(run);
    assert_eq!(code, Some(0), "studio-check: {report:#}\n{err}");
    assert_eq!(report["problems"], Value::Array(vec![]), "{report:#}");
    eprintln!(
        "Studio live: start {}, {} topics, screenshot {}",
        report["startTime"],
        report["topics"].as_array().map_or(0, Vec::len),
        screenshot.display()
    );
}

/// The hardware path: a run on the emulated servos serves their status live.
#[test]
fn a_hardware_run_serves_the_servos_live() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let emulator = common::emulate(dir.path(), &[]);
    let exp = root().join("experiments/rail-hardware-short.toml");
    let path = dir.path().join("hardware.mcap");
    let run = start_live(
        dir.path(),
        &[
            exp.to_str().unwrap(),
            "--port",
            emulator.link.to_str().unwrap(),
            "--out",
            path.to_str().unwrap(),
        ],
    );
    let topics = ["/servo/pan", "/servo/tilt", "/servo/belt"];
    let (code, report, err) = live_check(
        run.port,
        &[
            "--topics",
            &topics.join(","),
            "--seconds",
            "2",
            "--skip",
            "0.5",
            "--keep",
            "1",
        ],
    );
    let (status, rest) = run.wait();
    common::stop_emulator(emulator);
    assert_eq!(code, Some(0), "live-check: {report:#}\n{err}");
    assert_eq!(status, Some(0), "{rest}");
    for topic in topics {
        let got = &report["topics"][topic];
        let hz = got["wall_rate_hz"].as_f64().unwrap();
        let want_hz = recorded_rate_hz(&path, topic);
        eprintln!("{topic}: {hz:.1} Hz live, {want_hz:.1} Hz recorded");
        assert!((hz - want_hz).abs() <= 0.15 * want_hz, "{topic}: {hz} Hz");
        let kept = &got["kept"][0];
        let status: Value =
            serde_json::from_slice(&hex_decode(kept["data_hex"].as_str().unwrap())).unwrap();
        assert!(status["present_position_rad"].is_number(), "{status:#}");
    }
}

/// `--live` on an address another program holds: exit 2 naming it, and no recording.
#[test]
fn an_address_in_use_is_exit_2_before_anything_is_recorded() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let path = dir.path().join("never.mcap");
    let exp = root().join("experiments/rail-hardware-short.toml");
    let o = common::gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--live",
        &addr,
        "--out",
        path.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains(&addr), "{}", stderr(&o));
    assert!(!path.exists());

    // Not an address at all (e.g. the experiment given after a bare --live): exit 2 too.
    let o = common::gaze(&["run", "--live", exp.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("ADDR:PORT"), "{}", stderr(&o));
}

/// Any address but loopback is served only when given, and the run says what it exposes.
#[test]
fn a_non_loopback_address_is_served_with_a_warning() {
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    let exp = root().join("experiments/rail-hardware-short.toml");
    let path = dir.path().join("open.mcap");
    let o = common::gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--no-images",
        "--live",
        "0.0.0.0:0",
        "--out",
        path.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("gaze: live view on ws://0.0.0.0:"), "{err}");
    assert!(
        err.contains("open to every machine that can reach this one"),
        "{err}"
    );
    // Loopback, the default, has no such warning.
    let path = dir.path().join("loopback.mcap");
    let o = common::gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--no-images",
        "--live",
        "127.0.0.1:0",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        !stderr(&o).contains("open to every machine"),
        "{}",
        stderr(&o)
    );
}

fn hex_decode(text: &str) -> Vec<u8> {
    assert!(text.len().is_multiple_of(2), "odd hex length");
    (0..text.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex"))
        .collect()
}
