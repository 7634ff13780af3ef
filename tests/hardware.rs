//! Hardware runs against the emulator: `gaze emulate --profile profiles/rail-hardware.toml`
//! serves the three servos on a pseudo-terminal, and `gaze run EXPERIMENT --port LINK`
//! drives them through the shared loop in real time. What the servos saw is asserted from
//! the emulator's side (its JSON report on SIGTERM: every Torque Enable and Goal Velocity
//! write, every dropped reply, ignored instruction and raised hardware error, with times
//! on the emulator's clock). Both processes are started and stopped by PID.
//!
//! Every test here needs real time (a 20 Hz loop, stops within 100 ms), so they take the
//! cores lock (`common::cores`) and run one at a time instead of fighting over the cores.
//! Times that cross the two processes (a signal sent by the test, the stop the emulator
//! received) are compared on CLOCK_MONOTONIC, which is one clock for the whole machine on
//! Linux: the emulator's report gives its time 0 on it (`clock_origin_monotonic_ns`).

mod common;

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::MutexGuard;

use common::{DEADLINE, Emulator, Lines, READY, events, root, stderr};
use gaze::record::Recording;
use gaze::record::messages::{EventKind, ServoStatus};
use gaze::rig::emulator::pty::monotonic_ns;
use serde_json::Value;

/// Held by every test of this file: one real-time run at a time.
fn real_time() -> MutexGuard<'static, ()> {
    common::cores()
}

fn emulate(dir: &Path, faults: &[&str]) -> Emulator {
    common::emulate(dir, faults)
}

fn stop(emulator: Emulator) -> Value {
    common::stop_emulator(emulator)
}

fn servo(report: &Value, id: u64) -> Value {
    common::emulated_servo(report, id)
}

/// (time ns, value) pairs of a report list.
fn writes(servo: &Value, key: &str) -> Vec<(u64, i64)> {
    servo[key]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| (w[0].as_u64().unwrap(), w[1].as_i64().unwrap()))
        .collect()
}

fn fault_times(servo: &Value) -> Vec<u64> {
    servo["fault_events"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e[0].as_u64().unwrap())
        .collect()
}

fn experiment(name: &str) -> String {
    root().join("experiments").join(name).display().to_string()
}

fn run(exp: &str, link: &Path, out: &Path) -> Output {
    common::gaze(&[
        "run",
        exp,
        "--port",
        link.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
}

/// The recording is complete and indexed, as `gaze info` reads it.
fn assert_intact(path: &Path) {
    let o = common::gaze(&["info", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(info["indexed"], true, "{info:#}");
    assert_eq!(info["complete"], true, "{info:#}");
}

/// After `after_ns` (emulator clock), each of `ids` got a Torque Enable 0 write and no
/// later 1; the belt's last Goal Velocity is 0. Returns the first torque-off time.
fn assert_stopped(report: &Value, ids: &[u64], after_ns: u64) -> u64 {
    let mut first_off = u64::MAX;
    for &id in ids {
        let s = servo(report, id);
        let torque = writes(&s, "torque_enable_writes");
        let off = torque
            .iter()
            .find(|(t, v)| *t >= after_ns && *v == 0)
            .unwrap_or_else(|| panic!("servo {id}: no torque-off write after the fault: {s:#}"));
        first_off = first_off.min(off.0);
        assert_eq!(torque.last().unwrap().1, 0, "servo {id}: {s:#}");
    }
    let belt = servo(report, 3);
    let velocity = writes(&belt, "goal_velocity_writes");
    assert_eq!(velocity.last().map(|w| w.1), Some(0), "{belt:#}");
    first_off
}

/// The short hardware experiment against the emulator with `faults`, recorded to `path`:
/// gaze's output and the emulator's report.
fn short_run(dir: &Path, faults: &[&str], path: &Path) -> (Output, Value) {
    let emulator = emulate(dir, faults);
    let o = run(
        &experiment("rail-hardware-short.toml"),
        &emulator.link,
        path,
    );
    (o, stop(emulator))
}

/// Whether a fault event is a missed reply the run survived (not the fault that ended it).
fn is_miss(message: &str) -> bool {
    message.contains("reply missed")
}

fn fault_event(path: &Path) -> String {
    let faults: Vec<String> = events(path)
        .into_iter()
        .filter(|e| e.kind == EventKind::Fault && !is_miss(&e.message))
        .map(|e| e.message)
        .collect();
    assert_eq!(faults.len(), 1, "{faults:?}");
    faults[0].clone()
}

#[test]
fn a_short_hardware_run_drives_the_emulated_servos_out_and_back() {
    let _real_time = real_time();
    use gaze::analysis::ground_truth::base_positions;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short.mcap");
    let (o, report) = short_run(dir.path(), &[], &path);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("control loop period over"),
        "{}",
        stderr(&o)
    );

    let mut rec = Recording::open(&path).unwrap();
    assert_eq!(rec.metadata()["gaze"]["backend"], "dynamixel");
    let info = rec.info().unwrap();
    let duration_s = info.duration_s;
    for topic in ["/servo/pan", "/servo/tilt", "/servo/belt"] {
        let t = info.topics.iter().find(|t| t.topic == topic).unwrap();
        let hz = t.rate_hz.unwrap();
        assert!((hz - 20.0).abs() <= 0.4, "{topic}: {hz} Hz");
    }
    // Real time, from the servos' side: status reads per second of emulator clock between
    // torque on and torque off.
    for id in [1, 2, 3] {
        let s = servo(&report, id);
        let torque = writes(&s, "torque_enable_writes");
        let on = torque.iter().find(|w| w.1 == 1).expect("torque on").0;
        let off = torque
            .iter()
            .find(|w| w.0 > on && w.1 == 0)
            .expect("torque off")
            .0;
        assert!(
            torque.iter().filter(|w| w.0 > off).all(|w| w.1 == 0),
            "servo {id}: torque stays off after the stop: {torque:?}"
        );
        assert_eq!(
            torque.last().unwrap().1,
            0,
            "servo {id}: torque off at the end"
        );
        let span_s = (off - on) as f64 / 1e9;
        let reads = s["reads"].as_u64().unwrap() as f64;
        let hz = reads / span_s;
        assert!(
            (hz - 20.0).abs() <= 0.4,
            "servo {id}: {reads} reads in {span_s:.2} s = {hz:.2} Hz"
        );
        assert!(
            (span_s - duration_s).abs() < 0.5,
            "{span_s} vs {duration_s}"
        );
    }
    let belt = servo(&report, 3);
    let velocity = writes(&belt, "goal_velocity_writes");
    assert!(velocity.iter().any(|w| w.1 > 100), "the belt went out");
    assert!(velocity.iter().any(|w| w.1 < -100), "and came back");
    assert_eq!(velocity.last().unwrap().1, 0, "the belt's last goal is 0");

    // Ground truth from the belt's multi-turn position: out by the stroke and back.
    let truth = base_positions(&mut rec).unwrap();
    let furthest = truth.iter().map(|p| p.position_m).fold(f64::MIN, f64::max);
    let end = truth.last().unwrap().position_m;
    eprintln!("furthest {furthest:.4} m, end {end:.4} m");
    assert!((furthest - 0.3).abs() < 0.01, "furthest {furthest}");
    assert!(end.abs() < 0.005, "end {end}");

    // Pan and tilt follow their goals: a tick later the servo is within 0.01 rad of the
    // previous goal (the goals move by more than that).
    for topic in ["/servo/pan", "/servo/tilt"] {
        let st: Vec<ServoStatus> = rec
            .read::<ServoStatus>(topic, 0..u64::MAX)
            .unwrap()
            .into_iter()
            .map(|s| s.message)
            .collect();
        let goals: Vec<f64> = st.iter().map(|s| s.goal_position_rad.unwrap()).collect();
        let span = goals.iter().fold(f64::MIN, |a, b| a.max(*b))
            - goals.iter().fold(f64::MAX, |a, b| a.min(*b));
        let mut lag: Vec<f64> = st
            .windows(2)
            .map(|w| (w[0].goal_position_rad.unwrap() - w[1].present_position_rad).abs())
            .collect();
        lag.sort_by(f64::total_cmp);
        let median = lag[lag.len() / 2];
        eprintln!("{topic}: goals span {span:.3} rad, median lag {median:.4} rad");
        assert!(span > 0.02, "{topic}: the controller moved it ({span})");
        assert!(median < 0.01, "{topic}: {median}");
    }
    // gaze analyze computes the ground truth from it.
    common::analyze_json(&path, &dir.path().join("analysis"));
}

/// Runs the short experiment against an emulator with `faults`; exit code 3, one fault
/// event containing `names`, the file intact. Returns the recording path and the report.
fn faulty_run(dir: &Path, faults: &[&str], names: &str) -> Value {
    let path = dir.join("fault.mcap");
    let (o, report) = short_run(dir, faults, &path);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let fault = fault_event(&path);
    assert!(fault.contains(names), "{fault}");
    assert_intact(&path);
    report
}

/// Every 10th reply of the tilt servo lost (never 3 in a row): the run completes (exit 0),
/// and each lost reply of the run is an `/events` fault entry naming the servo and the
/// misses in a row so far — as many as the emulator dropped while the loop was reading.
/// The recording has no `/ground_truth/base` (the measured pose is `/rig/measured_base`),
/// and `gaze analyze` still finds the ground truth (the belt servo's `/servo/belt`).
#[test]
fn replies_missed_below_the_limit_are_events_and_the_run_goes_on() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("misses.mcap");
    let (o, report) = short_run(dir.path(), &["2:drop-every=10"], &path);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let faults: Vec<_> = events(&path)
        .into_iter()
        .filter(|e| e.kind == EventKind::Fault)
        .collect();
    // Every fault entry is a miss the run survived. Another servo may miss one too on a
    // busy machine (a late reply taken for the next): said, not hidden, but not counted.
    assert!(faults.iter().all(|e| is_miss(&e.message)), "{faults:?}");
    let misses: Vec<_> = faults
        .iter()
        .filter(|e| e.message.starts_with("servo 2 (tilt): "))
        .collect();
    for m in &misses {
        assert!(
            m.message
                .starts_with("servo 2 (tilt): reply missed, 1 in a row (the run stops at 3)"),
            "{m:?}"
        );
    }
    // The emulator's drops between the first and the last status read of the run (the
    // start-up's and the stop's transfers are not the loop's reads).
    let tilt = servo(&report, 2);
    let torque = writes(&tilt, "torque_enable_writes");
    let on = torque.iter().find(|w| w.1 == 1).unwrap().0;
    let off = torque.iter().find(|w| w.0 > on && w.1 == 0).unwrap().0;
    let dropped = fault_times(&tilt)
        .into_iter()
        .filter(|t| (on..off).contains(t))
        .count();
    eprintln!("{} misses recorded, {dropped} dropped", misses.len());
    assert!(dropped >= 5, "the fault was exercised: {tilt:#}");
    assert_eq!(misses.len(), dropped, "{misses:?}");
    // Stamped at their ticks: increasing, inside the run.
    assert!(misses.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));

    let topics = common::topics(&path);
    assert!(
        !topics.iter().any(|t| t == "/ground_truth/base"),
        "{topics:?}"
    );
    assert!(
        topics.iter().any(|t| t == "/rig/measured_base"),
        "{topics:?}"
    );
    let analysis = common::analyze_json(&path, &dir.path().join("analysis"));
    assert!(analysis.is_object(), "{analysis:#}");
}

/// `gaze run` of the short experiment against servos that answer 400 ms late (a profile
/// that waits up to 1 s for them), stderr lines collected; returns once it records.
struct SlowRun {
    emulator: Emulator,
    path: std::path::PathBuf,
    running: common::Running,
    pid: libc::pid_t,
    lines: Lines,
}

impl SlowRun {
    fn start(dir: &Path) -> SlowRun {
        let profile = std::fs::read_to_string(root().join("profiles/rail-hardware.toml"))
            .unwrap()
            .replace(
                "baud_rate = 1000000",
                "baud_rate = 1000000\nreply_timeout_ms = 1000",
            );
        assert!(profile.contains("reply_timeout_ms = 1000"));
        std::fs::write(dir.join("slow.toml"), profile).unwrap();
        let exp = std::fs::read_to_string(experiment("rail-hardware-short.toml"))
            .unwrap()
            .replace("../profiles/rail-hardware.toml", "slow.toml");
        let exp_path = dir.join("slow-exp.toml");
        std::fs::write(&exp_path, exp).unwrap();
        let emulator = emulate(dir, &["all:slow=400"]);
        let path = dir.join("slow.mcap");
        let mut cmd = Command::new(common::binary());
        cmd.arg("run")
            .arg(&exp_path)
            .arg("--port")
            .arg(&emulator.link)
            .arg("--out")
            .arg(&path)
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        let what = common::command_line(&cmd);
        let mut child = common::spawn(&mut cmd);
        let lines = Lines::new(child.stderr.take().unwrap(), &what);
        let pid = child.id() as libc::pid_t;
        let mut run = SlowRun {
            emulator,
            path,
            running: common::Running(Some(child)),
            pid,
            lines,
        };
        run.wait_for("recording to");
        run
    }

    fn wait_for(&mut self, what: &str) {
        self.lines.until(what, READY);
    }

    fn signal(&self, signal: libc::c_int) {
        // SAFETY: signalling our own child by its PID.
        assert_eq!(unsafe { libc::kill(self.pid, signal) }, 0);
    }

    /// Waits for gaze to end: its exit code, every stderr line, the emulator's report.
    fn finish(mut self) -> (Option<i32>, Vec<String>, Value, std::path::PathBuf) {
        let mut child = self.running.0.take().unwrap();
        let status = common::wait_within(&mut child, "gaze run (slow servos)", DEADLINE);
        self.lines.rest_within(DEADLINE);
        let seen = self.lines.seen().to_vec();
        (status.code(), seen, stop(self.emulator), self.path)
    }
}

/// A signal that lands while the loop waits for a (late) reply ends that wait with EINTR:
/// it is the stop requested, not a failed port (it was, and the run then claimed "the port
/// is gone").
#[test]
fn a_signal_during_a_reply_wait_is_a_stop_request_not_a_port_failure() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let mut run = SlowRun::start(dir.path());
    // Reads take 400 ms of each 50 ms tick: the loop is nearly always waiting for one.
    std::thread::sleep(std::time::Duration::from_millis(500));
    run.signal(libc::SIGINT);
    run.wait_for("a second Ctrl-C exits at once");
    let (code, seen, _report, path) = run.finish();
    assert_eq!(code, Some(3), "{seen:?}");
    assert!(
        seen.iter()
            .any(|l| l
                == "gaze: fault: stop requested (SIGINT or SIGTERM); servos stopped, torque off"),
        "{seen:?}"
    );
    assert_ended_by_fault(&path, "stop requested");
}

/// A second signal exits at once, after sending the stop: against the slow servos, the
/// first SIGINT starts a stop that takes seconds (each acknowledged torque-off write waits
/// 400 ms for its reply, twice over); a SIGTERM then ends gaze at once with exit 1, the
/// stop sent by the emergency sync writes after it (on the emulator's clock), and the
/// recording left without its footer — which the slow stop, had it been waited for, would
/// have written.
#[test]
fn a_second_signal_exits_at_once_after_sending_the_stop() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let mut run = SlowRun::start(dir.path());
    run.signal(libc::SIGINT);
    run.wait_for("a second Ctrl-C exits at once");
    let second_ns = monotonic_ns();
    run.signal(libc::SIGTERM);
    let (code, seen, report, path) = run.finish();
    assert_eq!(code, Some(1), "{seen:?}");
    assert!(
        seen.iter().any(|l| l.starts_with(
            "gaze: second signal: the servos were sent the stop (belt goal velocity 0, torque off)"
        )),
        "{seen:?}"
    );
    let origin_ns = report["clock_origin_monotonic_ns"].as_u64().unwrap();
    assert_stopped(&report, &[1, 2, 3], second_ns - origin_ns);
    // The slow stop was not waited for: the recording has no footer. gaze info reads what
    // it holds and says it is not complete; or, as here on a 2-core machine, where the exit
    // comes a second or two into a run whose servos answer 400 ms late and the writer has
    // not yet put one whole record after the header, it refuses the file as truncated with
    // nothing to recover (exit 2). Either way gaze info runs to its end and says which: a
    // missing file, a crash or output that is not JSON fails the test (the test once took
    // any of them for "not complete").
    assert!(path.exists(), "{} was never written", path.display());
    let o = common::gaze(&["info", path.to_str().unwrap(), "--json"]);
    let err = stderr(&o);
    if o.status.success() {
        let info: Value = serde_json::from_slice(&o.stdout).expect("gaze info --json prints JSON");
        assert_eq!(
            info["complete"], false,
            "the slow stop was not waited for: {info:#}"
        );
    } else {
        assert_eq!(o.status.code(), Some(2), "gaze info: {:?}: {err}", o.status);
        assert!(
            err.contains("no complete record after the header: nothing could be recovered")
                && err.contains("truncated")
                && !err.contains("panicked"),
            "gaze info: {err}"
        );
    }
}

#[test]
fn dropped_replies_stop_the_run_within_100_ms() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let report = faulty_run(
        dir.path(),
        &["2:drop-after=40"],
        "servo 2 (tilt): 3 replies in a row missed",
    );
    let drops = fault_times(&servo(&report, 2));
    let stopped = assert_stopped(&report, &[1, 2, 3], drops[0]);
    let before: Vec<u64> = drops.iter().copied().filter(|t| *t < stopped).collect();
    assert_eq!(before.len(), 3, "three misses, then the stop: {drops:?}");
    let latency_ms = (stopped - before[2]) as f64 / 1e6;
    eprintln!("stop {latency_ms:.1} ms after the third missed reply");
    assert!(latency_ms < 100.0, "{latency_ms} ms");
}

#[test]
fn a_hardware_error_stops_the_run_within_100_ms() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let report = faulty_run(
        dir.path(),
        &["3:hardware-error-after=60"],
        "servo 3 (belt): hardware error status 0x20",
    );
    let raised = fault_times(&servo(&report, 3));
    assert_eq!(raised.len(), 1, "{report:#}");
    let stopped = assert_stopped(&report, &[1, 2, 3], raised[0]);
    let latency_ms = (stopped - raised[0]) as f64 / 1e6;
    eprintln!("stop {latency_ms:.1} ms after the hardware error");
    assert!(latency_ms < 100.0, "{latency_ms} ms");
}

#[test]
fn a_disconnected_servo_stops_the_run_within_100_ms() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let report = faulty_run(
        dir.path(),
        &["1:disconnect-after=40"],
        "servo 1 (pan): 3 replies in a row missed",
    );
    let ignored = fault_times(&servo(&report, 1));
    // The disconnected servo hears nothing; the others are stopped.
    let stopped = assert_stopped(&report, &[2, 3], ignored[0]);
    let before: Vec<u64> = ignored.iter().copied().filter(|t| *t < stopped).collect();
    assert!(before.len() >= 3, "{ignored:?}");
    let latency_ms = (stopped - before[before.len() - 1]) as f64 / 1e6;
    eprintln!("stop {latency_ms:.1} ms after the last unanswered instruction");
    assert!(latency_ms < 100.0, "{latency_ms} ms");
}

/// `gaze run` on the short experiment against `emulator`, stderr piped; returns once it
/// says it records (the run's clock starts with the recording), with the rest of stderr.
fn start_run(emulator: &Emulator, path: &Path) -> (common::Running, Lines) {
    let mut cmd = Command::new(common::binary());
    cmd.args(["run", &experiment("rail-hardware-short.toml"), "--port"])
        .arg(&emulator.link)
        .arg("--out")
        .arg(path)
        .current_dir(path.parent().unwrap())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let what = common::command_line(&cmd);
    let mut child = common::spawn(&mut cmd);
    let mut lines = Lines::new(child.stderr.take().unwrap(), &what);
    let running = common::Running(Some(child));
    lines.until("recording to", READY);
    (running, lines)
}

/// The events of a run that a fault ended: one fault containing `cause`, and the last
/// entry says the run stopped for it. Returns the fault's stamp, ns.
fn assert_ended_by_fault(path: &Path, cause: &str) -> u64 {
    let events = events(path);
    let faults: Vec<_> = events
        .iter()
        .filter(|e| e.kind == EventKind::Fault && !is_miss(&e.message))
        .collect();
    assert_eq!(faults.len(), 1, "{events:?}");
    assert!(faults[0].message.contains(cause), "{events:?}");
    let last = events.last().unwrap();
    assert_eq!(last.kind, EventKind::RunFinished, "{events:?}");
    assert_eq!(last.message, format!("stopped: {}", faults[0].message));
    faults[0].stamp_ns
}

/// SIGINT or SIGTERM two seconds into a hardware run: the servos are stopped within 100 ms
/// of the signal (the test's CLOCK_MONOTONIC reading when it signals against the
/// emulator's time of the stop writes, on the same clock), the run says why and exits 3,
/// and the recording is complete up to the stop.
fn a_signal_stops_the_run_safely(signal: libc::c_int, name: &str) {
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulate(dir.path(), &[]);
    let path = dir.path().join(format!("{name}.mcap"));
    let (mut running, mut lines) = start_run(&emulator, &path);
    std::thread::sleep(std::time::Duration::from_secs(2));
    let mut child = running.0.take().unwrap();
    let signalled_ns = monotonic_ns();
    // SAFETY: signalling our own child by its PID.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, signal) }, 0);
    let status = common::wait_within(&mut child, &format!("gaze run ({name})"), DEADLINE);
    let rest = lines.rest_within(DEADLINE);
    let report = stop(emulator);
    assert_eq!(status.code(), Some(3), "{name}: {rest:?}");
    assert!(
        rest.iter()
            .any(|l| l
                == "gaze: fault: stop requested (SIGINT or SIGTERM); servos stopped, torque off"),
        "{name}: {rest:?}"
    );
    assert_ended_by_fault(&path, "stop requested");
    assert_intact(&path);
    let mut rec = Recording::open(&path).unwrap();
    let duration_s = rec.info().unwrap().duration_s;
    assert!(
        (1.5..4.0).contains(&duration_s),
        "{name}: ended early or late: {duration_s}"
    );

    // The signal on the emulator's time line.
    let origin_ns = report["clock_origin_monotonic_ns"].as_u64().unwrap();
    let signal_ns = signalled_ns - origin_ns;
    for id in [1, 2, 3] {
        let torque = writes(&servo(&report, id), "torque_enable_writes");
        let before = torque.iter().rev().find(|w| w.0 < signal_ns);
        assert_eq!(
            before.map(|w| w.1),
            Some(1),
            "{name}: servo {id}: torque on until the signal: {torque:?}"
        );
    }
    let stopped = assert_stopped(&report, &[1, 2, 3], signal_ns);
    let velocity = writes(&servo(&report, 3), "goal_velocity_writes");
    let belt_stop = velocity
        .iter()
        .find(|w| w.0 >= signal_ns && w.1 == 0)
        .expect("the belt's goal velocity 0 after the signal")
        .0;
    let torque_ms = (stopped - signal_ns) as f64 / 1e6;
    let belt_ms = (belt_stop - signal_ns) as f64 / 1e6;
    eprintln!("{name}: belt goal 0 {belt_ms:.1} ms, torque off {torque_ms:.1} ms after the signal");
    assert!(
        belt_ms < 100.0,
        "{name}: belt stopped {belt_ms} ms after the signal"
    );
    assert!(
        torque_ms < 100.0,
        "{name}: torque off {torque_ms} ms after the signal"
    );
}

#[test]
fn sigint_stops_the_run_safely() {
    let _real_time = real_time();
    a_signal_stops_the_run_safely(libc::SIGINT, "sigint");
}

#[test]
fn sigterm_stops_the_run_safely() {
    let _real_time = real_time();
    a_signal_stops_the_run_safely(libc::SIGTERM, "sigterm");
}

/// The port vanishing under a running loop (the emulator killed, so the pseudo-terminal's
/// other side closes, as an unplugged USB adapter's device does): an i/o error, not a
/// servo's lost reply. The run stops at once, says the port failed and that the safe stop
/// could not be sent, keeps the recording up to the failure, and exits 3.
#[test]
fn the_serial_port_vanishing_mid_run_stops_it_and_keeps_the_recording() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let mut emulator = emulate(dir.path(), &[]);
    let path = dir.path().join("vanished.mcap");
    let (mut running, mut lines) = start_run(&emulator, &path);
    std::thread::sleep(std::time::Duration::from_secs(2));
    // SIGKILL: the emulator cannot tidy up, its master side of the pty just closes.
    let mut killed = emulator.running.0.take().unwrap();
    killed.kill().unwrap();
    killed.wait().unwrap();
    let mut child = running.0.take().unwrap();
    let status = common::wait_within(&mut child, "gaze run (port vanished)", DEADLINE);
    let rest = lines.rest_within(DEADLINE);
    assert_eq!(status.code(), Some(3), "{rest:?}");
    let link = emulator.link.display().to_string();
    let said = rest
        .iter()
        .find(|l| l.starts_with("gaze: fault: "))
        .unwrap_or_else(|| panic!("no fault line: {rest:?}"));
    assert!(
        said.starts_with(&format!("gaze: fault: serial port {link}: ")),
        "{said}"
    );
    assert!(said.contains("Input/output error"), "{said}");
    assert!(
        said.ends_with(
            "; the safe stop could not be sent: the servos keep their last goals (a moving \
             belt keeps moving), switch the rig's power off"
        ),
        "{said}"
    );
    assert!(
        rest.iter().any(|l| l.starts_with("gaze: recorded ")),
        "{rest:?}"
    );
    let fault_ns = assert_ended_by_fault(&path, &format!("serial port {link}: "));
    assert_intact(&path);
    // Everything up to the failure is there: the servos' status every tick until the last
    // one before it.
    let mut rec = Recording::open(&path).unwrap();
    let fault_s = fault_ns as f64 / 1e9;
    assert!((1.5..4.0).contains(&fault_s), "the fault at {fault_s} s");
    for topic in ["/servo/pan", "/servo/tilt", "/servo/belt"] {
        let stamps: Vec<u64> = rec
            .read::<ServoStatus>(topic, 0..u64::MAX)
            .unwrap()
            .into_iter()
            .map(|s| s.message.stamp_ns)
            .collect();
        let last = *stamps.last().unwrap();
        assert!(
            last <= fault_ns,
            "{topic}: {last} after the fault {fault_ns}"
        );
        assert!(
            fault_ns - last <= 50_000_000,
            "{topic}: the last status {last} ns, the fault {fault_ns} ns"
        );
        // 20 Hz from the start: no tick is missing.
        assert_eq!(
            stamps.len() as u64,
            last / 50_000_000 + 1,
            "{topic}: {stamps:?}"
        );
    }
}

#[test]
fn a_model_mismatch_moves_nothing_and_exits_2() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    // The emulator serves the shipped profile (pan id 1 is an XM430-W350); the run's
    // profile says it is an XL430-W250.
    let exp_path = common::short_experiment_with_profile(dir.path(), |p| {
        p.replacen(
            "id = 1\nmodel = \"xm430-w350\"",
            "id = 1\nmodel = \"xl430-w250\"",
            1,
        )
    });
    let emulator = emulate(dir.path(), &[]);
    let path = dir.path().join("never.mcap");
    let o = run(exp_path.to_str().unwrap(), &emulator.link, &path);
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("servo 1 (pan): model number 1020, the profile says xl430-w250 (1060)"),
        "{}",
        stderr(&o)
    );
    for id in [1, 2, 3] {
        let s = servo(&report, id);
        assert_eq!(s["writes"], 0, "nothing written: {s:#}");
        assert!(writes(&s, "torque_enable_writes").is_empty());
    }
    assert!(!path.exists(), "no recording without servos");
}

#[test]
fn check_rig_moves_each_joint_and_back_then_stops_the_servos() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    let emulator = emulate(dir.path(), &[]);
    let profile = root().join("profiles/rail-hardware.toml");
    let o = common::gaze(&[
        "check-rig",
        profile.to_str().unwrap(),
        "--port",
        emulator.link.to_str().unwrap(),
        "--settle-s",
        "0.6",
        "--json",
    ]);
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let doc: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["passed"], true, "{doc:#}");
    let moves = doc["moves"].as_array().unwrap();
    let roles: Vec<(&str, &str)> = moves
        .iter()
        .map(|m| (m["role"].as_str().unwrap(), m["leg"].as_str().unwrap()))
        .collect();
    assert_eq!(
        roles,
        [
            ("pan", "out"),
            ("pan", "back"),
            ("tilt", "out"),
            ("tilt", "back"),
            ("belt", "out"),
            ("belt", "back")
        ]
    );
    for m in moves {
        eprintln!(
            "{} {}: commanded {:.5}, seen {:.5}, ticks {}",
            m["role"], m["leg"], m["commanded"], m["seen"], m["servo_ticks"]
        );
    }
    // The emulated encoders moved: 5° is 57 ticks; the tilt servo counts the other way.
    assert!((moves[0]["servo_ticks"].as_i64().unwrap() - 57).abs() <= 6);
    assert!((moves[2]["servo_ticks"].as_i64().unwrap() + 57).abs() <= 6);
    // Every servo was left with torque off, the belt at velocity 0.
    assert_stopped(&report, &[1, 2, 3], 0);
}

#[test]
fn check_rig_reports_a_servo_that_does_not_answer() {
    let _real_time = real_time();
    let dir = tempfile::tempdir().unwrap();
    // The tilt servo stops answering after its start-up: the check stops with the fault,
    // and the others are left with torque off.
    let emulator = emulate(dir.path(), &["2:disconnect-after=12"]);
    let profile = root().join("profiles/rail-hardware.toml");
    let o = common::gaze(&[
        "check-rig",
        profile.to_str().unwrap(),
        "--port",
        emulator.link.to_str().unwrap(),
    ]);
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("the check stopped"), "{}", stderr(&o));
    assert!(stderr(&o).contains("tilt"), "{}", stderr(&o));
    assert_stopped(&report, &[1, 3], 0);
}

#[test]
fn a_belt_servo_mounted_the_other_way_still_gives_the_ground_truth_along_x() {
    let _real_time = real_time();
    use gaze::analysis::ground_truth::base_positions;
    let dir = tempfile::tempdir().unwrap();
    let exp_path = common::short_experiment_with_profile(dir.path(), |p| {
        p.replacen(
            "id = 3\nmodel = \"xm430-w350\"\nrole = \"belt\"\ndirection = 1",
            "id = 3\nmodel = \"xm430-w350\"\nrole = \"belt\"\ndirection = -1",
            1,
        )
    });
    let emulator = emulate(dir.path(), &[]);
    let path = dir.path().join("flipped.mcap");
    let o = run(exp_path.to_str().unwrap(), &emulator.link, &path);
    let report = stop(emulator);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // The servo turned the other way: out is negative Goal Velocity.
    let velocity = writes(&servo(&report, 3), "goal_velocity_writes");
    let first = velocity
        .iter()
        .find(|w| w.1 != 0)
        .expect("the belt moved")
        .1;
    assert!(first < 0, "{velocity:?}");
    // And was stopped at the end: torque off everywhere, the belt's last goal 0.
    assert_stopped(&report, &[1, 2, 3], 0);
    let mut rec = Recording::open(&path).unwrap();
    assert_eq!(rec.metadata()["gaze"]["belt_direction"], "-1");
    let truth = base_positions(&mut rec).unwrap();
    let furthest = truth.iter().map(|p| p.position_m).fold(f64::MIN, f64::max);
    eprintln!("furthest {furthest:.4} m");
    assert!((furthest - 0.3).abs() < 0.01, "furthest {furthest}");
}
