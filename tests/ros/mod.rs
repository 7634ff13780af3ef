//! Test helpers for the ROS bridge's integration tests: a `rosmaster --core` on a free port
//! with its own ROS_HOME (so tests can run in parallel), rospy fixture nodes and the C++
//! topic_tools relay. Every process is started by the helper and killed by PID when its
//! handle drops; nothing is found or killed by name.
//!
//! Needs Debian's ROS 1 (`ros-core python3-rospy python3-sensor-msgs python3-nav-msgs
//! topic-tools`). A ROS test starts with [`require`]: without ROS it fails, saying how to
//! install it, unless `GAZE_SKIP_ROS=1` asks for the ROS tests to be skipped — then it
//! returns false, and the test passes having said, on the terminal, that it was skipped.

#![allow(dead_code)]

use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub const PYTHON: &str = "/usr/bin/python3";
pub const ROSMASTER: &str = "/usr/bin/rosmaster";
pub const RELAY: &str = "/usr/lib/topic_tools/relay";

/// What a ROS test needs: the interpreter with rospy, the master and the C++ relay.
fn missing() -> Vec<&'static str> {
    [PYTHON, ROSMASTER, RELAY]
        .into_iter()
        .filter(|p| !Path::new(p).exists())
        .collect()
}

/// Call first in every test that needs ROS 1: true when the test should run.
///
/// - `GAZE_SKIP_ROS=1`: false, after a `SKIPPED (GAZE_SKIP_ROS=1): <test>` line written
///   straight to the process's stderr — libtest captures `eprintln!` of a passing test, not
///   writes to the stderr handle, so the line shows in a plain `cargo test` — and, when
///   `GAZE_SKIP_LOG` names a file, the test's name appended to it (scripts/test.sh prints
///   that list after the summary).
/// - ROS 1 installed: true.
/// - otherwise: panics, naming what is missing and the two ways out.
pub fn require(test: &str) -> bool {
    let missing = missing();
    if std::env::var("GAZE_SKIP_ROS").as_deref() == Ok("1") {
        let why = if missing.is_empty() {
            "ROS 1 is installed, but skipping was asked for".to_string()
        } else {
            format!("ROS 1 is not installed ({})", missing.join(", "))
        };
        let line = format!("SKIPPED (GAZE_SKIP_ROS=1): {test}: {why}\n");
        // Not eprintln!: that goes to the test's captured output and is shown only on failure.
        std::io::Write::write_all(&mut std::io::stderr(), line.as_bytes())
            .expect("the skip line reaches stderr");
        if let Some(log) = std::env::var_os("GAZE_SKIP_LOG") {
            let appended = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&log)
                .and_then(|mut f| {
                    std::io::Write::write_all(&mut f, format!("{test}\n").as_bytes())
                });
            appended.unwrap_or_else(|e| panic!("GAZE_SKIP_LOG {log:?}: {e}"));
        }
        return false;
    }
    assert!(
        missing.is_empty(),
        "{test} needs ROS 1, which is not installed ({} missing): install it with \
         scripts/ros-packages.sh, or set GAZE_SKIP_ROS=1 to skip the ROS tests (each says so)",
        missing.join(", ")
    );
    true
}

/// A loopback port that was free a moment ago.
pub fn free_port() -> u16 {
    let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind a free port");
    listener.local_addr().expect("local addr").port()
}

/// Wall-clock ns since the epoch: the clock rospy stamps with, so that `received_ns −
/// ros_stamp_ns` is the latency.
pub fn wall_clock() -> gaze::ros::Clock {
    Arc::new(|| {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0)
    })
}

pub fn wall_ns() -> u64 {
    (wall_clock())()
}

/// A child process killed (SIGKILL, by PID) and reaped on drop.
pub struct Process {
    pub name: String,
    child: Option<Child>,
    pub log: PathBuf,
}

impl Process {
    pub fn spawn(name: &str, mut command: Command, log_dir: &Path) -> Process {
        let log = log_dir.join(format!("{name}.log"));
        let file = std::fs::File::create(&log).expect("log file");
        let err = file.try_clone().expect("log file");
        // A ROS process writes beside itself at times (roslaunch's logs, a core dump): in
        // the test's log directory, never the checkout.
        if command.get_current_dir().is_none() {
            command.current_dir(log_dir);
        }
        let child = command
            .stdin(Stdio::null())
            .stdout(file)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("cannot start {name}: {e}"));
        Process {
            name: name.to_string(),
            child: Some(child),
            log,
        }
    }

    pub fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    pub fn kill(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }

    /// Whether the process has exited (checked once, without waiting).
    pub fn exited(&mut self) -> bool {
        match self.child.as_mut().map(Child::try_wait) {
            Some(Ok(Some(_))) | None => {
                self.child = None;
                true
            }
            _ => false,
        }
    }

    /// Waits for the process to exit by itself, up to `timeout`.
    pub fn wait_exit(&mut self, timeout: Duration) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            match self.child.as_mut().map(Child::try_wait) {
                Some(Ok(Some(_))) | None => {
                    self.child = None;
                    return true;
                }
                _ => std::thread::sleep(Duration::from_millis(20)),
            }
        }
        false
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// What a finished rovio_stream.py published, per topic: the `published {json}` line it
    /// prints at exit (counted at each `publish` call).
    pub fn published(&self) -> std::collections::BTreeMap<String, u64> {
        let log = self.log_text();
        let json = log
            .lines()
            .find_map(|l| l.strip_prefix("published "))
            .unwrap_or_else(|| panic!("{} printed no \"published\" line:\n{log}", self.name));
        serde_json::from_str(json).unwrap_or_else(|e| panic!("{}: {e}: {json}", self.name))
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        self.kill();
    }
}

/// A rosmaster on a free port with its own ROS_HOME.
pub struct Master {
    pub port: u16,
    pub uri: String,
    pub home: tempfile::TempDir,
    process: Option<Process>,
}

impl Master {
    pub fn start() -> Master {
        let home = tempfile::tempdir().expect("ROS_HOME");
        let port = free_port();
        let mut master = Master {
            port,
            uri: format!("http://127.0.0.1:{port}"),
            home,
            process: None,
        };
        master.restart();
        master
    }

    /// (Re)starts the master on the same port; returns once it accepts connections.
    pub fn restart(&mut self) {
        self.kill();
        let mut command = Command::new(PYTHON);
        command
            .arg(ROSMASTER)
            .args(["--core", "-p", &self.port.to_string()]);
        self.env(&mut command);
        self.process = Some(Process::spawn("rosmaster", command, self.home.path()));
        let t0 = Instant::now();
        while TcpStream::connect(("127.0.0.1", self.port)).is_err() {
            assert!(
                t0.elapsed() < Duration::from_secs(15),
                "rosmaster did not start"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    pub fn kill(&mut self) {
        if let Some(mut process) = self.process.take() {
            process.kill();
        }
    }

    pub fn env(&self, command: &mut Command) {
        command
            .env("ROS_MASTER_URI", &self.uri)
            .env("ROS_IP", "127.0.0.1")
            .env("ROS_HOME", self.home.path())
            .env("PYTHONUNBUFFERED", "1")
            .env_remove("ROS_HOSTNAME");
    }

    pub fn fixture(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/ros")
            .join(name)
    }

    /// Starts tests/ros/rovio_stream.py with `args`; waits for its ready file when
    /// `wait_ready` (give it `--wait-subscribers` to start streaming only once connected).
    pub fn rovio_stream(&self, tag: &str, args: &[&str], wait_ready: bool) -> Process {
        self.stream("rovio_stream.py", tag, args, wait_ready)
    }

    /// Starts the publisher `script` of tests/ros/ (rovio_stream.py, camera_stream.py)
    /// as [`Master::rovio_stream`] does.
    pub fn stream(&self, script: &str, tag: &str, args: &[&str], wait_ready: bool) -> Process {
        let ready = self.home.path().join(format!("{tag}.ready"));
        let _ = std::fs::remove_file(&ready);
        let mut command = Command::new(PYTHON);
        command.arg(Master::fixture(script)).args(args).args([
            "--ready-file",
            &ready.to_string_lossy(),
            "--name",
            tag,
        ]);
        self.env(&mut command);
        // The scripts import tests/ros/streaming.py: no bytecode cache is written beside it.
        command.env("PYTHONDONTWRITEBYTECODE", "1");
        let mut process = Process::spawn(tag, command, self.home.path());
        if wait_ready {
            self.wait_ready(tag, &mut process, Duration::from_secs(30));
        }
        process
    }

    /// Waits until the stream `tag` (started with `wait_ready = false`) has written its ready
    /// file: with `--wait-subscribers N` that is when every one of its topics has N
    /// subscribers, i.e. the code under test has connected. Panics if it exits first.
    pub fn wait_ready(&self, tag: &str, process: &mut Process, timeout: Duration) {
        let ready = self.home.path().join(format!("{tag}.ready"));
        let t0 = Instant::now();
        while !ready.exists() {
            if process.wait_exit(Duration::from_millis(20)) {
                panic!("{tag} exited before it was ready:\n{}", process.log_text());
            }
            assert!(
                t0.elapsed() < timeout,
                "{tag} not ready after {timeout:?}:\n{}",
                process.log_text()
            );
        }
    }

    /// The C++ relay, `/usr/lib/topic_tools/relay INPUT OUTPUT`, as node `name`.
    pub fn relay(&self, name: &str, input: &str, output: &str) -> Process {
        let mut command = Command::new(RELAY);
        command.args([input, output, &format!("__name:={name}")]);
        self.env(&mut command);
        Process::spawn(name, command, self.home.path())
    }
}

impl Drop for Master {
    fn drop(&mut self) {
        self.kill();
    }
}

/// CPU time (user + system, s) of this process's threads whose name starts with `prefix`,
/// from /proc/self/task/*/stat.
pub fn thread_cpu_s(prefix: &str) -> f64 {
    let ticks = 100.0; // USER_HZ is 100 on Linux for /proc stat fields
    let mut total = 0u64;
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    for task in tasks.flatten() {
        let comm = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default();
        if !comm.trim_end().starts_with(prefix) {
            continue;
        }
        let stat = std::fs::read_to_string(task.path().join("stat")).unwrap_or_default();
        // Fields after the ")" of the comm: state is field 3, utime 14, stime 15.
        if let Some((_, rest)) = stat.rsplit_once(')') {
            let fields: Vec<&str> = rest.split_whitespace().collect();
            let utime: u64 = fields.get(11).and_then(|f| f.parse().ok()).unwrap_or(0);
            let stime: u64 = fields.get(12).and_then(|f| f.parse().ok()).unwrap_or(0);
            total += utime + stime;
        }
    }
    total as f64 / ticks
}

/// The p-quantile (0…1) of `values` (sorted in place).
pub fn quantile(values: &mut [f64], p: f64) -> f64 {
    if values.is_empty() {
        return f64::NAN;
    }
    values.sort_by(f64::total_cmp);
    let i = ((values.len() - 1) as f64 * p).round() as usize;
    values[i]
}
