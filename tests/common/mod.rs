//! Helpers shared by the integration tests: running the `gaze` binary, the shipped files,
//! and the independent MCAP validator (`tests/validate_mcap.py`, run with `GAZE_PYTHON`,
//! the virtualenv interpreter that `scripts/test.sh` makes).

// Each test crate uses its own subset of these.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output};

/// The `gaze` binary the tests run: the one cargo built, or `GAZE_TEST_BINARY` (to run a
/// test against another build, e.g. to show that it fails on the code before a fix).
pub fn binary() -> PathBuf {
    std::env::var_os("GAZE_TEST_BINARY")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_BIN_EXE_gaze")))
}

/// Runs `gaze` in a scratch directory of its own, never in the checkout: a regression
/// that writes a recording or a report where it should not cannot dirty the repository
/// (and the test sees it nowhere, since the directory goes). Paths in `args` are
/// absolute.
pub fn gaze(args: &[&str]) -> Output {
    let scratch = tempfile::tempdir().expect("a scratch directory");
    gaze_in(scratch.path(), args)
}

/// Runs `gaze` in `cwd` (recordings made without `--out` go to `cwd/runs/`).
pub fn gaze_in(cwd: &Path, args: &[&str]) -> Output {
    Command::new(binary())
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("gaze runs")
}

pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A chapter-4 study file, as a string argument.
pub fn seed(name: &str) -> String {
    root()
        .join("experiments/seed")
        .join(name)
        .display()
        .to_string()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The test virtualenv's interpreter (`GAZE_PYTHON`, set by `scripts/test.sh`); its
/// directory also holds the venv's programs (`evo_ape`, `evo_rpe`).
pub fn python() -> PathBuf {
    match std::env::var_os("GAZE_PYTHON") {
        Some(p) => PathBuf::from(p),
        None => panic!(
            "GAZE_PYTHON is not set: run the tests with scripts/test.sh, which makes a \
             virtualenv with mcap, mcap-protobuf-support, jsonschema, evo and dynamixel-sdk"
        ),
    }
}

/// Runs the independent validator; returns its JSON report (panics with its errors).
pub fn validate(path: &Path, allow_truncated: bool) -> serde_json::Value {
    let mut cmd = Command::new(python());
    cmd.arg(root().join("tests/validate_mcap.py")).arg(path);
    if allow_truncated {
        cmd.arg("--allow-truncated");
    }
    let o = cmd.output().expect("python runs");
    assert!(
        o.status.success(),
        "validator rejected {}:\n{}",
        path.display(),
        stderr(&o)
    );
    serde_json::from_slice(&o.stdout).expect("validator prints JSON")
}

/// What [`run_and_kill`] saw: the wall time of the kill, ns since the Unix epoch (the
/// clock a real-time run stamps its messages' `publish_time` with), and the seconds from
/// the `recording to` line to the kill.
pub struct Killed {
    pub at_wall_ns: u64,
    pub after_s: f64,
}

impl Killed {
    /// Seconds of `topic` lost to the kill: from the last message's `publish_time` (the
    /// wall time a real-time run logged it at) to the kill, on that one clock.
    pub fn lost_s(&self, path: &Path, topic: &str) -> f64 {
        let last_ns = stamps(path, &[topic])
            .iter()
            .map(|&(_, publish)| publish)
            .max()
            .unwrap_or(0);
        let lost_s = self.at_wall_ns.saturating_sub(last_ns) as f64 * 1e-9;
        eprintln!(
            "{topic}: killed {:.3} s after the start, the last {lost_s:.3} s lost",
            self.after_s
        );
        lost_s
    }
}

pub fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64
}

/// Starts `gaze run ARGS` (in a scratch directory), waits for its `recording to` line,
/// lets it run `after`, and kills it with SIGKILL.
pub fn run_and_kill(args: &[&str], after: std::time::Duration) -> Killed {
    use std::io::{BufRead, BufReader};
    use std::process::Stdio;
    let scratch = tempfile::tempdir().expect("a scratch directory");
    let mut child = Command::new(binary())
        .arg("run")
        .args(args)
        .current_dir(scratch.path())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("gaze starts");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let line = lines.next().unwrap().unwrap();
    assert!(line.contains("recording to"), "{line}");
    let started = std::time::Instant::now();
    std::thread::sleep(after);
    let at_wall_ns = wall_ns();
    child.kill().unwrap(); // SIGKILL
    let after_s = started.elapsed().as_secs_f64();
    child.wait().unwrap();
    Killed {
        at_wall_ns,
        after_s,
    }
}

/// Every message's `(log_time, publish_time)` on `topics` (all if empty), ns; a truncated
/// file is read as far as it goes.
pub fn stamps(path: &Path, topics: &[&str]) -> Vec<(u64, u64)> {
    let mut rec = gaze::record::Recording::open(path).expect("the recording opens");
    let mut stamps = Vec::new();
    rec.for_each(topics, 0..u64::MAX, &mut |m| {
        stamps.push((m.header.log_time, m.header.publish_time));
        Ok(())
    })
    .expect("the recording reads");
    stamps
}

/// A child process that is killed (by PID) and reaped when dropped, unless the test took it
/// out to stop it itself: a test that fails halfway leaves no process behind.
pub struct Running(pub Option<Child>);

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// Records a set of rail runs without images: gaze off and on for two seeds from
/// `first_seed`, into the directory `out` (`gaze run … --gaze both --repeat 2 --json`).
pub fn rail_set(out: &Path, first_seed: u64) -> Output {
    let experiment = root().join("experiments/rail.toml");
    let seed = first_seed.to_string();
    gaze(&[
        "run",
        experiment.to_str().unwrap(),
        "--gaze",
        "both",
        "--repeat",
        "2",
        "--seed",
        &seed,
        "--no-images",
        "--json",
        "--out",
        out.to_str().unwrap(),
    ])
}

/// One servo's entry of `gaze emulate --json`'s report, by id.
pub fn emulated_servo(report: &serde_json::Value, id: u64) -> serde_json::Value {
    report["servos"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["id"] == id)
        .unwrap()
        .clone()
}

/// `gaze emulate --json` serving the shipped hardware profile on a link in a test's
/// directory; killed by PID on drop unless stopped with [`stop_emulator`].
pub struct Emulator {
    pub running: Running,
    pub link: PathBuf,
}

/// Starts the emulator with `faults` (`--fault` specs) and waits for its ready line. It
/// serves real-time where the system allows (`--realtime`): the emulated servos stand in
/// for real ones, which answer in their reply time however busy the host PC is, and a build
/// beside the tests must not make them late (it did: "servo 1 (pan): 3 replies in a row
/// missed" in a run of the shipped profile while a release build ran).
pub fn emulate(dir: &Path, faults: &[&str]) -> Emulator {
    use std::io::{BufRead, BufReader};
    let link = dir.join("ttyDXL");
    let mut cmd = Command::new(binary());
    cmd.args(["emulate", "--json", "--realtime", "--profile"])
        .arg(root().join("profiles/rail-hardware.toml"))
        .arg("--port-link")
        .arg(&link);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    let mut child = cmd
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("gaze emulate starts");
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let ready = lines.next().expect("a ready line").unwrap();
    assert!(ready.contains("gaze: emulating"), "{ready}");
    Emulator {
        running: Running(Some(child)),
        link,
    }
}

/// SIGTERM by PID; the emulator's JSON report.
pub fn stop_emulator(mut emulator: Emulator) -> serde_json::Value {
    let mut child = emulator.running.0.take().unwrap();
    // SAFETY: signalling our own child by its PID.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    assert!(child.wait().unwrap().success());
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut out).unwrap();
    serde_json::from_str(&out).expect("a JSON report")
}

/// A recording's `/events`, in order.
pub fn events(path: &Path) -> Vec<gaze::record::messages::Event> {
    let mut rec = gaze::record::Recording::open(path).unwrap();
    rec.read::<gaze::record::messages::Event>("/events", 0..u64::MAX)
        .unwrap()
        .into_iter()
        .map(|e| e.message)
        .collect()
}

/// `experiments/rail-hardware-short.toml` on a copy of the shipped hardware profile that
/// `edit` changed (the edit must change it), both in `dir`; the experiment's path.
pub fn short_experiment_with_profile(dir: &Path, edit: impl Fn(&str) -> String) -> PathBuf {
    let profile = std::fs::read_to_string(root().join("profiles/rail-hardware.toml")).unwrap();
    let edited = edit(&profile);
    assert_ne!(edited, profile, "the edit changed nothing");
    std::fs::write(dir.join("edited-profile.toml"), edited).unwrap();
    let exp = std::fs::read_to_string(root().join("experiments/rail-hardware-short.toml"))
        .unwrap()
        .replace("../profiles/rail-hardware.toml", "edited-profile.toml");
    let path = dir.join("experiment.toml");
    std::fs::write(&path, exp).unwrap();
    path
}

/// `gaze analyze RECORDING --out OUT --no-plots --json`, which must succeed; its summary.
pub fn analyze_json(recording: &Path, out: &Path) -> serde_json::Value {
    let o = gaze(&[
        "analyze",
        recording.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--no-plots",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("one JSON document")
}

/// Runs `gaze ARGS` in `cwd` with the resource limit `resource` (`libc::RLIMIT_*`) set to
/// `limit`; with `RLIMIT_FSIZE`, SIGXFSZ is ignored, so that a write past the limit fails
/// with EFBIG (as on a full disk) instead of killing the process.
pub fn gaze_limited(
    cwd: &Path,
    resource: libc::__rlimit_resource_t,
    limit: libc::rlim_t,
    args: &[&str],
) -> Output {
    use std::os::unix::process::CommandExt;
    let mut cmd = Command::new(binary());
    cmd.args(args).current_dir(cwd);
    let file_size = resource == libc::RLIMIT_FSIZE;
    // SAFETY: signal and setrlimit are async-signal-safe; nothing else runs before exec.
    unsafe {
        cmd.pre_exec(move || {
            if file_size {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            }
            let rlimit = libc::rlimit {
                rlim_cur: limit,
                rlim_max: limit,
            };
            if libc::setrlimit(resource, &rlimit) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    cmd.output().expect("gaze runs")
}

/// `experiments/rail-hardware-short.toml` on the simulated rig, without images, recorded to
/// `dir/short.mcap` (a tenth of a second of work): its path.
pub fn short_rail_recording(dir: &Path) -> PathBuf {
    let path = dir.join("short.mcap");
    let exp = root().join("experiments/rail-hardware-short.toml");
    let o = gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--no-images",
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    path
}

/// Every message's topic, log time and bytes, in log-time order.
pub fn payloads(path: &Path) -> Vec<(String, u64, Vec<u8>)> {
    let mut rec = gaze::record::Recording::open(path).unwrap();
    let mut all = Vec::new();
    rec.for_each(&[], 0..u64::MAX, &mut |m| {
        all.push((m.channel.topic.clone(), m.header.log_time, m.data.to_vec()));
        Ok(())
    })
    .unwrap();
    all.sort();
    all
}

/// How late a paced run logged its messages, from their `(log_time, publish_time)` stamps
/// ([`stamps`]) at `factor` × real time, sorted, s (negative: early).
pub struct PaceLag {
    pub sorted_s: Vec<f64>,
    pub sim_s: f64,
}

impl PaceLag {
    /// The wall time each message implies for run time 0 is its stamp minus its run time at
    /// `factor`; a pacer holds every message to at least its due time, so each implies the
    /// start or later. The start is taken from the most punctual message of the first
    /// second: one of its hundred states is logged on time even on a loaded machine,
    /// whereas a reference message that happened to be late would make every later one
    /// look early.
    pub fn of(stamps: &[(u64, u64)], factor: f64) -> PaceLag {
        let log0 = stamps[0].0;
        let implied_s =
            |&(log, publish): &(u64, u64)| publish as f64 * 1e-9 - log as f64 * 1e-9 / factor;
        let start_s = stamps
            .iter()
            .take_while(|&&(log, _)| log - log0 <= 1_000_000_000)
            .map(implied_s)
            .fold(f64::INFINITY, f64::min);
        let mut sorted_s: Vec<f64> = stamps.iter().map(|m| implied_s(m) - start_s).collect();
        sorted_s.sort_by(f64::total_cmp);
        PaceLag {
            sorted_s,
            sim_s: (stamps.last().unwrap().0 - log0) as f64 * 1e-9,
        }
    }

    pub fn quantile(&self, q: f64) -> f64 {
        self.sorted_s[((self.sorted_s.len() - 1) as f64 * q) as usize]
    }

    /// Never early: a pacer that does nothing writes the later messages seconds ahead.
    /// Keeping up: half the messages within 50 ms of their time, 95 % within a quarter
    /// second (a loaded machine delays some; a pacer that sleeps too long delays all).
    pub fn assert_kept(&self) {
        let early_s = -self.sorted_s[0];
        assert!(early_s < 0.002, "a message {early_s} s early");
        assert!(
            self.quantile(0.5) < 0.05,
            "median lag {} s",
            self.quantile(0.5)
        );
        assert!(
            self.quantile(0.95) < 0.25,
            "p95 lag {} s",
            self.quantile(0.95)
        );
    }

    pub fn print(&self, what: &str) {
        eprintln!(
            "{} {what} over {:.2} s simulated: lag min {:.4} s, p50 {:.4} s, p95 {:.4} s, max {:.4} s",
            self.sorted_s.len(),
            self.sim_s,
            self.sorted_s[0],
            self.quantile(0.5),
            self.quantile(0.95),
            self.sorted_s[self.sorted_s.len() - 1]
        );
    }
}

/// The shipped rail experiment cut to a short stroke (about 7 s of simulated time), with
/// the profile named by its absolute path so the file can live in `dir`.
pub fn short_rail(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("experiments/rail.toml")).unwrap();
    let profile = root().join("profiles/vi-sensor-rail.toml");
    let text = text
        .replace(
            "profile = \"../profiles/vi-sensor-rail.toml\"",
            &format!("profile = {:?}", profile.display().to_string()),
        )
        .replace("stroke_m = 2.0", "stroke_m = 0.2")
        .replace("dwell_s = 2.0", "dwell_s = 0.5")
        .replace("start_s = 1.0", "start_s = 0.5")
        .replace("end_s = 1.0", "end_s = 0.5");
    assert!(text.contains("stroke_m = 0.2") && text.contains(&*profile.to_string_lossy()));
    let path = dir.join("short-rail.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The topics of a recording, in the order its summary lists them.
pub fn topics(path: &Path) -> Vec<String> {
    let mut rec = gaze::record::Recording::open(path).unwrap();
    let info = rec.info().unwrap();
    info.topics.into_iter().map(|t| t.topic).collect()
}

/// `node scripts/foxglove/SCRIPT` (the Node checks; `scripts/foxglove-packages.sh` installs
/// what they load), to be given its arguments.
pub fn foxglove_script(script: &str) -> Command {
    let mut cmd = Command::new("node");
    cmd.arg(root().join("scripts/foxglove").join(script));
    cmd
}

/// Runs a Node check with `args`: its exit code, its stdout as JSON (`Null` if it is not),
/// and its stderr.
pub fn run_foxglove_script<S: AsRef<std::ffi::OsStr>>(
    script: &str,
    args: &[S],
) -> (Option<i32>, serde_json::Value, String) {
    let o = foxglove_script(script).args(args).output().unwrap_or_else(|e| {
        panic!("node scripts/foxglove/{script}: {e}: install Node.js and run scripts/foxglove-packages.sh")
    });
    let report = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), report, stderr(&o))
}
