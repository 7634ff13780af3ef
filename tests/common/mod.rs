//! Helpers shared by the integration tests: running the `gaze` binary, the shipped files,
//! and the independent MCAP validator (`tests/validate_mcap.py`, run with `GAZE_PYTHON`,
//! the virtualenv interpreter that `scripts/test.sh` makes).
//!
//! Every child process a test starts goes through [`spawn`] or [`output_within`]: it runs in
//! a scratch directory (never the checkout), in a process group of its own, and it has a
//! deadline ([`DEADLINE`] unless the call gives another). A child that hangs is killed with
//! its group when the deadline passes and fails its one test, naming the command line, the
//! deadline and what it printed, instead of taking CI's whole job and saying nothing. Waits
//! on a long-lived child (a ready line, its exit after a signal) go through [`Lines`] and
//! [`wait_within`], which have deadlines too.
//!
//! The tests of one binary run on parallel threads. Those that need real time, and those
//! that load the cores (image runs, several runs at once, sweeps with workers), hold
//! [`cores`] from start to end, so that a heavy test never runs beside a timed one.

// Each test crate uses its own subset of these.
#![allow(dead_code)]

use std::ffi::OsStr;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::{Arc, Mutex, MutexGuard, mpsc};
use std::time::{Duration, Instant};

/// How long a child a test starts may run unless the call says otherwise. The longest
/// legitimate runs of the suite (the shipped 58 s rail experiment with images, unpaced; a
/// 20-run sweep on two workers; Foxglove Studio opening a rail recording) take a minute or
/// two of a debug build on a loaded 2-core machine: five minutes is well over that, and far
/// under CI's 90.
pub const DEADLINE: Duration = Duration::from_secs(300);

/// How long a long-lived child (an emulator, a run the test will signal) may take to say
/// it is ready: seconds normally, so two minutes is a hang.
pub const READY: Duration = Duration::from_secs(120);

static CORES: Mutex<()> = Mutex::new(());

/// "Needs the cores": held from start to end by every test of a binary that needs real
/// time (a paced run's lag, a hardware run's 20 Hz loop and 100 ms stops, live rates) and
/// by every heavy one (image runs, several runs at once, sweeps with workers). Cargo runs
/// the test binaries one after another, but the tests of one binary on parallel threads:
/// without it a timed test shares the 2 cores with an image run and misses its bounds.
pub fn cores() -> MutexGuard<'static, ()> {
    // A test that failed while holding it poisons it; the next may still run.
    CORES.lock().unwrap_or_else(|p| p.into_inner())
}

/// `cmd` as a shell-like line, with the directory it runs in: what a deadline's message
/// names.
pub fn command_line(cmd: &Command) -> String {
    let word = |w: &OsStr| {
        let w = w.to_string_lossy();
        if !w.is_empty()
            && w.chars()
                .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c))
        {
            w.into_owned()
        } else {
            format!("'{}'", w.replace('\'', r"'\''"))
        }
    };
    let mut line = word(cmd.get_program());
    for arg in cmd.get_args() {
        line.push(' ');
        line.push_str(&word(arg));
    }
    if let Some(dir) = cmd.get_current_dir() {
        line.push_str(&format!(" (in {})", dir.display()));
    }
    line
}

/// Starts `cmd`, which must have a scratch `current_dir` (a test's child never runs in the
/// checkout, where a regression's stray file would land), in a process group of its own (so
/// that killing it at a deadline takes whatever it started too) and with
/// `PR_SET_PDEATHSIG` (it dies with the test's thread: an interrupted test run leaves no
/// emulator serving for ever, though the group keeps the terminal's Ctrl-C from it).
#[track_caller]
pub fn spawn(cmd: &mut Command) -> Child {
    match try_spawn(cmd) {
        Ok(child) => child,
        Err(e) => panic!("{}: cannot start: {e}", command_line(cmd)),
    }
}

/// Gives a real-time test's process a larger share of the CPU (nice −10) where the system
/// allows it, and leaves it at the normal one where it does not. A paced or live run is
/// asserted to keep its pace, which it does with a small share of one core; but beside a
/// release build or the heavy tests, at equal priority, it gets less than that share at
/// times, and the test would measure the machine's load instead of gaze's pacing.
pub fn urgent(cmd: &mut Command) -> &mut Command {
    use std::os::unix::process::CommandExt;
    // SAFETY: setpriority is async-signal-safe; its failure (no permission) is ignored.
    unsafe {
        cmd.pre_exec(|| {
            libc::setpriority(libc::PRIO_PROCESS, 0, -10);
            Ok(())
        });
    }
    cmd
}

/// [`spawn`], with the error of a program that cannot be started returned (for a hint).
#[track_caller]
pub fn try_spawn(cmd: &mut Command) -> std::io::Result<Child> {
    use std::os::unix::process::CommandExt;
    assert!(
        cmd.get_current_dir().is_some(),
        "{}: a test's child runs in a scratch directory (set current_dir)",
        command_line(cmd)
    );
    cmd.process_group(0);
    let test = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the child between fork and exec and only calls prctl and
    // getppid, which are async-signal-safe; it allocates nothing.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // As `gaze sweep` does for its workers: a test killed between the fork and the
            // prctl sends no signal, so the child must not start as an orphan.
            if libc::getppid() != test {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    cmd.spawn()
}

/// Runs `cmd` to its end (stdin empty, stdout and stderr captured, as `Command::output`)
/// within [`DEADLINE`].
#[track_caller]
pub fn output(cmd: &mut Command) -> Output {
    output_within(cmd, DEADLINE)
}

/// Runs `cmd` to its end within `deadline`: stdin empty, stdout and stderr captured (read on
/// threads of their own, so a full pipe cannot block the child), in a scratch directory of
/// its own unless it has one. Past the deadline the child is killed with its process group
/// and the test panics, naming the command, the deadline and what it printed so far.
#[track_caller]
pub fn output_within(cmd: &mut Command, deadline: Duration) -> Output {
    match try_output_within(cmd, deadline) {
        Ok(output) => output,
        Err(e) => panic!("{}: cannot start: {e}", command_line(cmd)),
    }
}

/// [`output_within`], with the error of a program that cannot be started returned (for a
/// hint such as how to install it); a deadline still panics.
#[track_caller]
pub fn try_output_within(cmd: &mut Command, deadline: Duration) -> std::io::Result<Output> {
    let scratch = match cmd.get_current_dir() {
        Some(_) => None,
        None => {
            let dir = tempfile::tempdir().expect("a scratch directory");
            cmd.current_dir(dir.path());
            Some(dir)
        }
    };
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let what = command_line(cmd);
    let child = try_spawn(cmd)?;
    let output = finish_within(child, &what, deadline);
    // Removed only once the child is gone.
    drop(scratch);
    Ok(output)
}

/// What a reader thread or the exit watcher says.
enum Done {
    Exited,
    Closed,
}

/// A pipe read to its end on a thread of its own, its bytes visible so far at any time.
struct Capture {
    bytes: Arc<Mutex<Vec<u8>>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Capture {
    fn start(pipe: Option<impl Read + Send + 'static>, done: &mpsc::Sender<Done>) -> Capture {
        let bytes = Arc::new(Mutex::new(Vec::new()));
        let thread = pipe.map(|mut pipe| {
            let (bytes, done) = (bytes.clone(), done.clone());
            std::thread::spawn(move || {
                let mut buf = [0u8; 8192];
                loop {
                    match pipe.read(&mut buf) {
                        Ok(0) => break,
                        Ok(n) => bytes.lock().unwrap().extend_from_slice(&buf[..n]),
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                        Err(_) => break,
                    }
                }
                let _ = done.send(Done::Closed);
            })
        });
        Capture { bytes, thread }
    }

    fn so_far(&self) -> String {
        let bytes = self.bytes.lock().unwrap();
        // The end is what says why a child hangs; a whole run's log would bury it.
        let from = bytes.len().saturating_sub(16 * 1024);
        let cut = if from > 0 { "[…] " } else { "" };
        format!("{cut}{}", String::from_utf8_lossy(&bytes[from..]))
    }

    fn finish(mut self) -> Vec<u8> {
        if let Some(thread) = self.thread.take() {
            thread.join().expect("a pipe reader");
        }
        std::mem::take(&mut *self.bytes.lock().unwrap())
    }
}

/// Sends `Done::Exited` once `child` has exited, leaving it unreaped (`WNOWAIT`): until the
/// test reaps it, its PID and its process group's ID cannot be given to another process,
/// so a kill by them reaches only what the test started.
fn watch_exit(child: &Child, done: mpsc::Sender<Done>) {
    let pid = child.id() as libc::id_t;
    std::thread::spawn(move || {
        loop {
            // SAFETY: waitid writes only into the siginfo_t we own.
            let rc = unsafe {
                let mut info: libc::siginfo_t = std::mem::zeroed();
                libc::waitid(libc::P_PID, pid, &mut info, libc::WEXITED | libc::WNOWAIT)
            };
            if rc == 0 || std::io::Error::last_os_error().raw_os_error() != Some(libc::EINTR) {
                break;
            }
        }
        let _ = done.send(Done::Exited);
    });
}

/// SIGKILL to `child`'s process group (when it leads one) and to it, then reaps it. Only
/// for a child not yet reaped, whose IDs are still its own.
fn kill_unreaped(child: &mut Child) {
    let pid = child.id() as libc::pid_t;
    // SAFETY: getpgid and killpg on our own unreaped child's IDs (see watch_exit).
    unsafe {
        if libc::getpgid(pid) == pid {
            libc::killpg(pid, libc::SIGKILL);
        }
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// Waits for `child`, whose stdout and stderr (those that are piped) are read here, to
/// exit and close them within `deadline` of now; `what` names it (see [`command_line`]).
/// Past the deadline the child is killed with its process group, and the test panics with
/// what it printed so far.
#[track_caller]
pub fn finish_within(child: Child, what: &str, deadline: Duration) -> Output {
    match finish(child, what, deadline) {
        Ok(output) => output,
        Err(overdue) => panic!("{overdue}"),
    }
}

/// Runs `cmd` (in a scratch directory unless it has one) to its end within `deadline`,
/// never panicking: for a clean-up in a `Drop`, where a panic during a failing test's
/// unwinding would abort the whole test binary. Past the deadline the child is killed with
/// its group and the reason is written to stderr. Whether it ran and exited 0.
pub fn clean_up(cmd: &mut Command, deadline: Duration) -> bool {
    let scratch = tempfile::tempdir().ok();
    if let (None, Some(dir)) = (cmd.get_current_dir(), &scratch) {
        cmd.current_dir(dir.path());
    }
    cmd.stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let what = command_line(cmd);
    let Ok(child) = try_spawn(cmd) else {
        eprintln!("{what}: cannot start");
        return false;
    };
    match finish(child, &what, deadline) {
        Ok(o) => o.status.success(),
        Err(overdue) => {
            eprintln!("{overdue}");
            false
        }
    }
}

/// [`finish_within`]'s work: the output, or past the deadline (the child killed) what to
/// say.
fn finish(mut child: Child, what: &str, deadline: Duration) -> Result<Output, String> {
    let started = Instant::now();
    let (done, events) = mpsc::channel();
    let stdout = Capture::start(child.stdout.take(), &done);
    let stderr = Capture::start(child.stderr.take(), &done);
    let mut pending =
        1 + usize::from(stdout.thread.is_some()) + usize::from(stderr.thread.is_some());
    watch_exit(&child, done);
    let mut exited = false;
    while pending > 0 {
        match events.recv_timeout(deadline.saturating_sub(started.elapsed())) {
            Ok(Done::Exited) => {
                exited = true;
                pending -= 1;
            }
            Ok(Done::Closed) => pending -= 1,
            Err(_) => {
                kill_unreaped(&mut child);
                let state = if exited {
                    "exited, but what it started still holds its output open"
                } else {
                    "still running"
                };
                return Err(format!(
                    "{what}: {state} after its deadline of {deadline:?}: killed with its \
                     process group\n--- stdout so far:\n{}\n--- stderr so far:\n{}",
                    stdout.so_far(),
                    stderr.so_far()
                ));
            }
        }
    }
    let status = child.wait().expect("reaping the child");
    let took = started.elapsed();
    if took > deadline / 2 {
        // Shown with the test's output if it fails: a run this slow is near its deadline.
        eprintln!("{what}: took {took:.0?} of its deadline of {deadline:?}");
    }
    Ok(Output {
        status,
        stdout: stdout.finish(),
        stderr: stderr.finish(),
    })
}

/// Waits for `child` to exit within `deadline` of now, its pipes left to the test (which
/// reads them itself, e.g. with [`Lines`]); past it, the child is killed with its process
/// group and the test panics naming `what`.
#[track_caller]
pub fn wait_within(child: &mut Child, what: &str, deadline: Duration) -> ExitStatus {
    let (done, events) = mpsc::channel();
    watch_exit(child, done);
    if events.recv_timeout(deadline).is_err() {
        kill_unreaped(child);
        panic!(
            "{what}: still running after its deadline of {deadline:?}: killed with its \
             process group (its output is the test's: see above)"
        );
    }
    child.wait().expect("reaping the child")
}

/// A child's pipe read line by line on a thread of its own: a wait for a line has a
/// deadline (a child that hangs before its ready line fails the test, saying what it said
/// so far), and the pipe is drained to its end even once the test stops reading, so the
/// child never blocks on a full pipe nor fails on a closed one.
pub struct Lines {
    lines: mpsc::Receiver<String>,
    what: String,
    seen: Vec<String>,
}

impl Lines {
    pub fn new(pipe: impl Read + Send + 'static, what: &str) -> Lines {
        Lines::start(pipe, what, None)
    }

    /// As [`Lines::new`], each line also written to the test's stderr after `prefix` as it
    /// comes (shown when the test fails, or with `--nocapture`).
    pub fn echoed(pipe: impl Read + Send + 'static, what: &str, prefix: &'static str) -> Lines {
        Lines::start(pipe, what, Some(prefix))
    }

    fn start(pipe: impl Read + Send + 'static, what: &str, echo: Option<&'static str>) -> Lines {
        use std::io::BufRead;
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            let mut pipe = std::io::BufReader::new(pipe);
            let mut line = Vec::new();
            let mut listening = true;
            loop {
                line.clear();
                match pipe.read_until(b'\n', &mut line) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                let text = String::from_utf8_lossy(&line)
                    .trim_end_matches(['\n', '\r'])
                    .to_string();
                if let Some(prefix) = echo {
                    eprintln!("{prefix}{text}");
                }
                // Once the test has dropped its end, go on reading (and dropping) to the end.
                listening = listening && tx.send(text).is_ok();
            }
        });
        Lines {
            lines,
            what: what.to_string(),
            seen: Vec::new(),
        }
    }

    /// Every line read so far.
    pub fn seen(&self) -> &[String] {
        &self.seen
    }

    /// The next line, or `None` once the pipe is closed; panics if none comes within
    /// `deadline`.
    #[track_caller]
    pub fn next_within(&mut self, deadline: Duration) -> Option<String> {
        match self.lines.recv_timeout(deadline) {
            Ok(line) => {
                self.seen.push(line.clone());
                Some(line)
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => None,
            Err(mpsc::RecvTimeoutError::Timeout) => panic!(
                "{}: no line within {deadline:?}; it said:\n{}",
                self.what,
                self.seen.join("\n")
            ),
        }
    }

    /// Reads up to the first line containing `text` and returns it; panics if the pipe
    /// closes first or no such line comes within `deadline`.
    #[track_caller]
    pub fn until(&mut self, text: &str, deadline: Duration) -> String {
        let started = Instant::now();
        loop {
            let left = deadline.saturating_sub(started.elapsed());
            match self.next_within(left) {
                Some(line) if line.contains(text) => return line,
                Some(_) => {}
                None => panic!(
                    "{}: no {text:?} line before its output ended:\n{}",
                    self.what,
                    self.seen.join("\n")
                ),
            }
        }
    }

    /// The lines left, to the end of the pipe (the child has exited or is about to); panics
    /// if the pipe is still open after `deadline`.
    #[track_caller]
    pub fn rest_within(&mut self, deadline: Duration) -> Vec<String> {
        let started = Instant::now();
        let mut rest = Vec::new();
        while let Some(line) = self.next_within(deadline.saturating_sub(started.elapsed())) {
            rest.push(line);
        }
        rest
    }
}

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
#[track_caller]
pub fn gaze(args: &[&str]) -> Output {
    let scratch = tempfile::tempdir().expect("a scratch directory");
    gaze_in(scratch.path(), args)
}

/// Runs `gaze` in `cwd` (recordings made without `--out` go to `cwd/runs/`), within
/// [`DEADLINE`].
#[track_caller]
pub fn gaze_in(cwd: &Path, args: &[&str]) -> Output {
    output(Command::new(binary()).args(args).current_dir(cwd))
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
    let o = output(&mut cmd);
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
    let scratch = tempfile::tempdir().expect("a scratch directory");
    let mut cmd = Command::new(binary());
    cmd.arg("run")
        .args(args)
        .current_dir(scratch.path())
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    let what = command_line(&cmd);
    let mut running = Running(Some(spawn(&mut cmd)));
    let child = running.0.as_mut().unwrap();
    let mut lines = Lines::new(child.stderr.take().unwrap(), &what);
    let line = lines
        .next_within(READY)
        .unwrap_or_else(|| panic!("{what}: its output ended before it said where it records"));
    assert!(line.contains("recording to"), "{line}");
    let started = std::time::Instant::now();
    std::thread::sleep(after);
    let at_wall_ns = wall_ns();
    let mut child = running.0.take().unwrap();
    child.kill().unwrap(); // SIGKILL, by PID: the run alone, as a crash would end it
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

/// A child process that is killed (by PID, with the process group [`spawn`] gave it) and
/// reaped when dropped, unless the test took it out to stop it itself: a test that fails
/// halfway leaves no process behind.
pub struct Running(pub Option<Child>);

impl Drop for Running {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            // A child already reaped (try_wait saw it exit) is not killed: its IDs may be
            // another process's by now.
            if let Ok(None) = child.try_wait() {
                kill_unreaped(&mut child);
            }
        }
    }
}

/// Records a set of rail runs without images: gaze off and on for two seeds from
/// `first_seed`, into the directory `out` (`gaze run … --gaze both --repeat 2 --json`).
pub fn rail_set(out: &Path, first_seed: u64) -> Output {
    let experiment = root().join("experiments/rail.toml");
    let seed = first_seed.to_string();
    // Four 58 s runs, each rendering and tracking its images, in one process (two minutes
    // on a loaded 2-core machine): twice the usual deadline.
    output_within(
        Command::new(binary()).args([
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
        ]),
        2 * DEADLINE,
    )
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
    /// Its stderr after the ready line, drained so that it never blocks on it.
    pub stderr: Lines,
}

/// Starts the emulator with `faults` (`--fault` specs) and waits for its ready line. It
/// serves real-time where the system allows (`--realtime`): the emulated servos stand in
/// for real ones, which answer in their reply time however busy the host PC is, and a build
/// beside the tests must not make them late (it did: "servo 1 (pan): 3 replies in a row
/// missed" in a run of the shipped profile while a release build ran).
pub fn emulate(dir: &Path, faults: &[&str]) -> Emulator {
    let link = dir.join("ttyDXL");
    let mut cmd = Command::new(binary());
    cmd.args(["emulate", "--json", "--realtime", "--profile"])
        .arg(root().join("profiles/rail-hardware.toml"))
        .arg("--port-link")
        .arg(&link);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    cmd.current_dir(dir)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let what = command_line(&cmd);
    let mut running = Running(Some(spawn(&mut cmd)));
    let pipe = running.0.as_mut().unwrap().stderr.take().unwrap();
    let mut stderr = Lines::new(pipe, &what);
    let ready = stderr
        .next_within(READY)
        .unwrap_or_else(|| panic!("{what}: its output ended before a ready line"));
    assert!(ready.contains("gaze: emulating"), "{ready}");
    Emulator {
        running,
        link,
        stderr,
    }
}

/// How long an emulator may take to stop after SIGTERM (it answers within milliseconds).
pub const EMULATOR_STOP: Duration = Duration::from_secs(60);

/// SIGTERM by PID; the emulator's JSON report.
pub fn stop_emulator(mut emulator: Emulator) -> serde_json::Value {
    let child = emulator.running.0.take().unwrap();
    // SAFETY: signalling our own child by its PID.
    assert_eq!(
        unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) },
        0
    );
    let o = finish_within(child, "gaze emulate (after SIGTERM)", EMULATOR_STOP);
    assert!(
        o.status.success(),
        "gaze emulate: {}: {}",
        o.status,
        emulator.stderr.rest_within(EMULATOR_STOP).join("\n")
    );
    serde_json::from_slice(&o.stdout).expect("a JSON report")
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
    output(&mut cmd)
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

/// How late a paced run logged `topic`'s messages, from their `(log_time, publish_time)`
/// stamps ([`stamps`]) at `factor` × real time, sorted, s (negative: early).
pub struct PaceLag {
    pub sorted_s: Vec<f64>,
    pub sim_s: f64,
}

impl PaceLag {
    /// The pacer counts run time from the loop's first message, which comes after the
    /// `run started` event (log time 0): so a message logged at run time `t` is due no
    /// sooner than `t / factor` after that event's wall stamp, and its lag is what it came
    /// later than that. The reference is a bound the pacer guarantees, not a message that
    /// happened to be punctual — a loaded start cannot make the rest look early.
    pub fn of(path: &Path, topic: &str, factor: f64) -> PaceLag {
        let events = stamps(path, &["/events"]);
        let &(started_log, started_ns) = events.first().expect("a run started event");
        assert_eq!(started_log, 0, "the run started event is at log time 0");
        let messages = stamps(path, &[topic]);
        assert!(!messages.is_empty(), "{topic}: no messages");
        let mut sorted_s: Vec<f64> = messages
            .iter()
            .map(|&(log, publish)| {
                let due_ns = started_ns as i128 + (log as f64 / factor).round() as i128;
                (publish as i128 - due_ns) as f64 * 1e-9
            })
            .collect();
        sorted_s.sort_by(f64::total_cmp);
        PaceLag {
            sorted_s,
            sim_s: (messages.last().unwrap().0 - messages[0].0) as f64 * 1e-9,
        }
    }

    pub fn quantile(&self, q: f64) -> f64 {
        self.sorted_s[((self.sorted_s.len() - 1) as f64 * q) as usize]
    }

    /// Never early: a pacer that does nothing writes the later messages seconds ahead.
    /// Keeping up: half the messages within 50 ms of their time, 95 % within a quarter
    /// second (a loaded machine delays some; a pacer that sleeps too long delays all).
    pub fn assert_kept(&self) {
        // The pacer's due time goes through f64 seconds: a microsecond is its rounding.
        let early_s = -self.sorted_s[0];
        assert!(early_s < 1e-6, "a message {early_s} s early");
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
    foxglove_output(foxglove_script(script).args(args))
}

/// Runs a Node check made by [`foxglove_script`] to its end: as [`run_foxglove_script`].
pub fn foxglove_output(cmd: &mut Command) -> (Option<i32>, serde_json::Value, String) {
    let o = try_output_within(cmd, DEADLINE).unwrap_or_else(|e| {
        panic!(
            "{}: {e}: install Node.js and run scripts/foxglove-packages.sh",
            command_line(cmd)
        )
    });
    let report = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), report, stderr(&o))
}

/// Copies the recording `from` to `to` record by record (schemas, channels, messages,
/// metadata; the rest is rebuilt by the writer) with `edit` applied to the metadata record
/// `name`, which must exist.
pub fn with_metadata_edited(
    from: &Path,
    to: &Path,
    name: &str,
    edit: impl Fn(&mut std::collections::BTreeMap<String, String>),
) {
    use mcap::records::Record;
    let bytes = std::fs::read(from).unwrap();
    let mut w =
        mcap::Writer::new(std::io::BufWriter::new(std::fs::File::create(to).unwrap())).unwrap();
    let mut edited = false;
    for record in mcap::read::ChunkFlattener::new(&bytes).unwrap() {
        match record.unwrap() {
            Record::Schema { header, data } => {
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .unwrap();
            }
            Record::Channel(c) => {
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )
                .unwrap();
            }
            Record::Message { header, data } => w.write_to_known_channel(&header, &data).unwrap(),
            Record::Metadata(mut m) => {
                if m.name == name {
                    edit(&mut m.metadata);
                    edited = true;
                }
                w.write_metadata(&m).unwrap();
            }
            _ => {}
        }
    }
    w.finish().unwrap();
    assert!(edited, "{}: no metadata record {name}", from.display());
}
