//! `gaze sweep` at the process boundary: a sweep's row is the run alone (`gaze run` + `gaze
//! analyze` of the same configuration, message for message), its cell summary is `gaze
//! compare`'s, a task that panics leaves the others whole (exit 3), a killed sweep resumes
//! without rerunning what finished, and bad cells and reused directories are exit 2.
//!
//! And on Slurm for real: a single-node cluster on loopback (`scripts/slurm-cluster.sh`;
//! Debian's slurm-wlm and munge, which the test command installs) runs the same sweep as a
//! job array with its collect job after it, and gives the local table; an array task killed
//! mid-way is listed by `collect`, and rerunning that index alone completes the table. One
//! killed while it records (a slow cell, its `.mcap.partial` seen growing) leaves its cut
//! recording and no result; `collect` lists it with a rerun line, and that line, run as
//! printed, gives the clean run's row and recording.

mod common;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::{DEADLINE, binary, gaze, payloads, short_rail, stderr};

/// A sweep of the short rail run: two speeds, `seeds`, both sides (`4 × seeds` runs).
fn sweep_file(dir: &Path, seeds: &str, speeds: &str) -> PathBuf {
    let experiment = short_rail(dir);
    let text = format!(
        "[sweep]\nname = \"short\"\nexperiment = {:?}\nseeds = {seeds}\ngaze = [\"off\", \"on\"]\n\
         [sweep.grid]\n\"rail.cruise_speed_m_s\" = {speeds}\n",
        experiment.display().to_string()
    );
    let path = dir.join("short-sweep.toml");
    std::fs::write(&path, text).unwrap();
    path
}

/// The fields of a CSV line: commas inside double quotes are text, `""` is a quote.
fn fields(line: &str) -> Vec<String> {
    let (mut out, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut field)),
            (c, _) => field.push(c),
        }
    }
    out.push(field);
    out
}

/// `results.csv` as one map per row (no value holds a line break).
fn rows(dir: &Path) -> Vec<BTreeMap<String, String>> {
    let text = std::fs::read_to_string(dir.join("results.csv")).unwrap();
    let mut lines = text.lines();
    let header = fields(lines.next().unwrap());
    lines
        .map(|line| {
            let values = fields(line);
            assert_eq!(values.len(), header.len(), "{line}");
            header.iter().cloned().zip(values).collect()
        })
        .collect()
}

fn sweep(args: &[&str]) -> std::process::Output {
    let mut all = vec!["sweep"];
    all.extend_from_slice(args);
    gaze(&all)
}

#[test]
fn a_row_is_the_run_alone_and_a_cell_is_gaze_compare() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), "[1, 2]", "[0.04, 0.08]");
    let out = dir.path().join("out");
    let o = sweep(&[
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (doc["tasks"].as_u64(), doc["ok"].as_u64()),
        (Some(8), Some(8)),
        "{doc}"
    );
    let table = rows(&out);
    assert_eq!(table.len(), 8);
    // Task 7: cell 1 (0.08 m/s), seed 2, gaze on.
    let row = &table[7];
    assert_eq!(
        (
            row["cell"].as_str(),
            row["rail.cruise_speed_m_s"].as_str(),
            row["seed"].as_str(),
            row["gaze"].as_str()
        ),
        ("1", "0.08", "2", "on"),
        "{row:?}"
    );
    assert_eq!(row["status"], "ok");
    assert!(row["config_hash"].starts_with("sha256:"), "{row:?}");

    // The same configuration alone: the experiment file at 0.08 m/s, seed 2, gaze on, no images.
    let alone = dir.path().join("alone.mcap");
    let text = std::fs::read_to_string(dir.path().join("short-rail.toml")).unwrap();
    assert!(text.contains("cruise_speed_m_s = 0.08"));
    let o = gaze(&[
        "run",
        dir.path().join("short-rail.toml").to_str().unwrap(),
        "--seed",
        "2",
        "--gaze",
        "on",
        "--no-images",
        "--out",
        alone.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let swept = out.join(&row["recording"]);
    assert_eq!(
        payloads(&swept),
        payloads(&alone),
        "the sweep's recording is the run's"
    );
    let s = &common::analyze_json(&alone, &dir.path().join("analysis"));
    let expect = [
        ("ape_rmse", &s["trajectory"]["ape"]["rmse"]),
        ("ape_max", &s["trajectory"]["ape"]["max"]),
        (
            "final_error",
            &s["trajectory"]["final_drift"]["end_error_m"],
        ),
        ("lost_time", &s["tracking"]["lost_s"]),
        ("lost_intervals", &s["tracking"]["lost_intervals"]),
        ("tracked_mean", &s["features"]["mean"]),
        ("tracked_min", &s["features"]["min"]),
        ("score_mean", &s["score"]["mean"]),
        ("pan_travel", &s["pan"]["travel_rad"]),
    ];
    for (column, value) in expect {
        let want = value
            .as_f64()
            .unwrap_or_else(|| panic!("{column}: {value} in {s}"));
        let got: f64 = row[column].parse().unwrap();
        assert_eq!(got, want, "{column}");
    }

    // A cell's comparison is gaze compare's on the cell's directory.
    let cell = out.join("runs/cell-001");
    let o = gaze(&[
        "compare",
        cell.to_str().unwrap(),
        cell.to_str().unwrap(),
        "--out",
        dir.path().join("compare").to_str().unwrap(),
        "--no-plots",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let compared: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let cell_comparison = &summary["cells"][1]["comparison"];
    assert_eq!(cell_comparison["pairing"], "seed");
    assert_eq!(cell_comparison["metrics"], compared["metrics"]);
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("## Cell 1: rail.cruise_speed_m_s = 0.08"),
        "{md}"
    );
    for plot in ["ape_rmse", "final_error", "lost_time", "tracked_mean"] {
        let png = out.join(format!("plots/{plot}-vs-rail_cruise_speed_m_s.png"));
        assert!(
            std::fs::metadata(&png).unwrap().len() > 10_000,
            "{}",
            png.display()
        );
    }
    assert!(out.join("results.parquet").is_file());

    // The directory holds a sweep: a second one needs --resume, which then runs nothing.
    let again = [file.to_str().unwrap(), "--out", out.to_str().unwrap()];
    let o = sweep(&again);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--resume"), "{}", stderr(&o));
    let o = sweep(&[again.as_slice(), &["--resume"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("0 to run"), "{}", stderr(&o));
}

/// The result files of a sweep directory and their contents.
fn results(out: &Path) -> BTreeMap<PathBuf, String> {
    let mut found = BTreeMap::new();
    let Ok(cells) = std::fs::read_dir(out.join("runs")) else {
        return found;
    };
    for cell in cells {
        for entry in std::fs::read_dir(cell.unwrap().path()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "json") {
                found.insert(path.clone(), std::fs::read_to_string(&path).unwrap());
            }
        }
    }
    found
}

/// Starts `gaze ARGS` (a sweep into `out`) and returns once `n` results exist.
fn sweep_until(args: &[&str], cwd: &Path, out: &Path, n: usize) -> std::process::Child {
    let mut child = common::spawn(
        Command::new(binary())
            .args(args)
            .current_dir(cwd)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    );
    let start = Instant::now();
    while results(out).len() < n {
        assert!(start.elapsed() < Duration::from_secs(120), "no results");
        assert!(child.try_wait().unwrap().is_none(), "the sweep ended first");
        std::thread::sleep(Duration::from_millis(10));
    }
    child
}

#[test]
fn a_panicking_task_fails_alone_and_a_killed_sweep_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), "{ from = 1, count = 5 }", "[0.04, 0.08]");
    let out = dir.path().join("out");
    let args = [
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
    ];
    // Task 3 panics: it fails, the 19 others finish, and the sweep says so with exit 3.
    let o = common::output(
        Command::new(binary())
            .args(args)
            .env("GAZE_TEST_PANIC_TASK", "3")
            .current_dir(dir.path()),
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(stderr(&o).contains("task 3 ("), "{}", stderr(&o));
    let table = rows(&out);
    let failed: Vec<usize> = (0..table.len())
        .filter(|&i| table[i]["status"] != "ok")
        .collect();
    assert_eq!(failed, [3], "{table:?}");
    let result: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("runs/cell-000/seed-2-active.json")).unwrap(),
    )
    .unwrap();
    let error = result["error"].as_str().unwrap();
    assert!(
        error.contains("exit code 101") && error.contains("made to panic"),
        "{error}"
    );
    assert!(
        table
            .iter()
            .enumerate()
            .all(|(i, r)| i == 3 || !r["ape_rmse"].is_empty())
    );

    // Again from scratch, killed (SIGKILL) once a few runs have finished.
    std::fs::remove_dir_all(&out).unwrap();
    let mut child = sweep_until(&args, dir.path(), &out, 4);
    child.kill().unwrap();
    child.wait().unwrap();
    // Its runs die with it: nothing is added afterwards.
    std::thread::sleep(Duration::from_millis(1500));
    let before = results(&out);
    std::thread::sleep(Duration::from_millis(1500));
    assert_eq!(
        results(&out),
        before,
        "a run went on after the sweep was killed"
    );
    assert!(before.len() < 20, "killed before the end: {}", before.len());
    for text in before.values() {
        let r: serde_json::Value = serde_json::from_str(text).expect("a whole result");
        assert_eq!(r["status"], "ok");
    }

    // --resume runs only what did not finish, and leaves the finished results as they were.
    let o = gaze(&[args.as_slice(), &["--resume", "--json"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let said = format!(
        "{} to run on 2 workers, {} finished before",
        20 - before.len(),
        before.len()
    );
    assert!(stderr(&o).contains(&said), "{said}: {}", stderr(&o));
    let after = results(&out);
    assert_eq!(after.len(), 20);
    for (path, text) in &before {
        assert_eq!(&after[path], text, "{} was run again", path.display());
    }
    assert!(rows(&out).iter().all(|r| r["status"] == "ok"));
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
}

/// The `.mcap.partial` files under a sweep directory (a run cut short leaves one).
fn partials(out: &Path) -> Vec<PathBuf> {
    let mut found = Vec::new();
    for cell in std::fs::read_dir(out.join("runs")).unwrap() {
        for entry in std::fs::read_dir(cell.unwrap().path()).unwrap() {
            let path = entry.unwrap().path();
            if path.to_string_lossy().ends_with(".partial") {
                found.push(path);
            }
        }
    }
    found
}

#[test]
fn ctrl_c_starts_nothing_new_lets_the_running_finish_and_resume_completes() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), "{ from = 1, count = 5 }", "[0.04, 0.08]");
    let out = dir.path().join("out");
    let args = [
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--workers",
        "2",
    ];
    let child = sweep_until(&args, dir.path(), &out, 2);
    // What the terminal's Ctrl-C sends to the sweep (its runs are a process group apart).
    let pid = libc::pid_t::try_from(child.id()).unwrap();
    assert_eq!(unsafe { libc::kill(pid, libc::SIGINT) }, 0);
    let o = common::finish_within(child, "gaze sweep (after SIGINT)", DEADLINE);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("stop requested") && e.contains("stopped before the end"),
        "{e}"
    );
    assert!(e.contains("--resume finishes it"), "{e}");
    // Only whole results: the runs that were going finished, and nothing was cut short.
    assert!(partials(&out).is_empty(), "{:?}", partials(&out));
    let table = rows(&out);
    let finished = table.iter().filter(|r| r["status"] == "ok").count();
    assert_eq!(finished, results(&out).len());
    assert!(finished < 20, "stopped before the end: {finished}");
    assert!(
        table
            .iter()
            .all(|r| r["status"] == "ok" || r["status"] == "missing"),
        "{table:?}"
    );
    let o = gaze(&[args.as_slice(), &["--resume"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(rows(&out).iter().all(|r| r["status"] == "ok"));
}

#[test]
fn a_study_sweeps_its_speeds_and_a_row_is_gaze_run_alone() {
    let dir = tempfile::tempdir().unwrap();
    let study = common::seed("motion-sphere-sweep.toml");
    let file = dir.path().join("study-sweep.toml");
    std::fs::write(
        &file,
        format!(
            "[sweep]\nname = \"sphere\"\nexperiment = {study:?}\nseeds = [1, 2]\n\
             [sweep.grid]\n\"controller.max_features\" = [50, 100]\n"
        ),
    )
    .unwrap();
    let text = std::fs::read_to_string(&study).unwrap();
    assert!(
        text.contains("speeds_m_s = [0.5, 5.0, 15.0, 25.0, 35.0]"),
        "{text}"
    );
    let out = dir.path().join("out");
    let o = sweep(&[file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    // 2 cells × 2 seeds × 2 sides × 5 speeds, a row each.
    let table = rows(&out);
    assert_eq!(table.len(), 40);
    let row = table
        .iter()
        .find(|r| {
            r["cell"] == "0"
                && r["seed"] == "2"
                && r["gaze"] == "on"
                && r["base_speed_m_s"] == "5.0"
        })
        .unwrap();
    assert_eq!(row["controller.max_features"], "50");
    // The same study alone: its file with 50 features, seed 2, gaze on.
    let edited = dir.path().join("fifty.toml");
    let profile = common::root().join("profiles/report-tilt-first.toml");
    let fifty = text
        .replace("max_features = 100", "max_features = 50")
        .replace(
            "\"../../profiles/report-tilt-first.toml\"",
            &format!("{:?}", profile.display().to_string()),
        );
    assert!(fifty.contains(&*profile.to_string_lossy()), "{fifty}");
    assert_ne!(fifty, text);
    std::fs::write(&edited, fifty).unwrap();
    let o = gaze(&[
        "run",
        edited.to_str().unwrap(),
        "--seed",
        "2",
        "--gaze",
        "on",
        "--json",
        "--out",
        dir.path().join("alone").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let alone = doc["sweep"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["base_speed_m_s"] == 5.0)
        .unwrap();
    for (column, value) in [
        ("score_mean", &alone["score"]["mean"]),
        ("score_stroke", &alone["score"]["mean_over_stroke"]),
        ("settling_pan", &alone["settling_time_s"]["pan"]),
        ("max_speed_tilt", &alone["max_speed_rad_s"]["tilt"]),
        ("final_pan", &alone["final"]["pan_rad"]),
    ] {
        let got: f64 = row[column].parse().unwrap();
        assert_eq!(Some(got), value.as_f64(), "{column}");
    }
    let md = std::fs::read_to_string(out.join("summary.md")).unwrap();
    assert!(
        md.contains("## Cell 0: controller.max_features = 50 at 5 m/s"),
        "{md}"
    );
    assert!(
        out.join("plots/score_stroke-vs-base_speed_m_s.png")
            .is_file()
    );
    assert!(
        out.join("plots/score_stroke-vs-controller_max_features.png")
            .is_file()
    );
}

#[test]
fn a_cell_the_profile_refuses_is_exit_2_and_nothing_runs() {
    let dir = tempfile::tempdir().unwrap();
    // 0.2 m/s is above the belt's v_max of 0.092 m/s.
    let file = sweep_file(dir.path(), "[1]", "[0.04, 0.2]");
    let out = dir.path().join("out");
    let o = sweep(&[file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("short-sweep.toml") && e.contains("cell 1 (rail.cruise_speed_m_s = 0.2"),
        "{e}"
    );
    assert!(!out.exists(), "nothing is written");
    // A directory that is not a sweep, and a task that is not one, are exit 2 as well.
    let o = sweep(&["collect", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("not a sweep directory"),
        "{}",
        stderr(&o)
    );
    let file = sweep_file(dir.path(), "[1]", "[0.04]");
    let o = sweep(&[
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--slurm",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = sweep(&["run-task", out.to_str().unwrap(), "--index", "2"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("task 2: no such task (the sweep has 2: 0 to 1)"),
        "{}",
        stderr(&o)
    );
}

/// A throwaway Slurm cluster, stopped (every daemon by its PID) when dropped.
struct Cluster {
    state: tempfile::TempDir,
    conf: PathBuf,
    /// Where the clients and `gaze` run: a scratch directory, never the checkout.
    cwd: PathBuf,
}

impl Cluster {
    fn start() -> Cluster {
        // Short: the munge socket's path must fit a Unix socket address.
        let state = tempfile::Builder::new()
            .prefix("gz-slurm")
            .tempdir_in("/tmp")
            .unwrap();
        let started = Instant::now();
        // The daemons keep the directory they start in: one that lasts as long as they do.
        let cwd = state.path().join("cwd");
        std::fs::create_dir(&cwd).unwrap();
        let o = common::output(
            Command::new(common::root().join("scripts/slurm-cluster.sh"))
                .arg("start")
                .arg(state.path())
                .current_dir(&cwd),
        );
        let cluster = Cluster {
            conf: state.path().join("slurm.conf"),
            state,
            cwd,
        };
        assert!(
            o.status.success(),
            "the cluster did not start: {}",
            stderr(&o)
        );
        eprintln!(
            "slurm: the cluster came up in {:.1} s",
            started.elapsed().as_secs_f64()
        );
        cluster
    }

    /// A Slurm client or `gaze`, talking to this cluster.
    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf)
            .env_remove("GAZE_TEST_STALL_TASK")
            .current_dir(&self.cwd);
        c
    }

    fn output(&self, program: &str, args: &[&str]) -> String {
        let o = common::output(self.command(program).args(args));
        assert!(o.status.success(), "{program} {args:?}: {}", stderr(&o));
        String::from_utf8(o.stdout).unwrap()
    }

    /// Waits until job `id` (an array, an element `ID_I`, or a job) has left the queue.
    fn wait_gone(&self, id: &str) {
        let start = Instant::now();
        while !self
            .output("squeue", &["-h", "-j", id, "-o", "%i %T"])
            .trim()
            .is_empty()
        {
            assert!(
                start.elapsed() < Duration::from_secs(300),
                "job {id} never ended"
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }

    fn state_of(&self, id: &str) -> String {
        let shown = self.output("scontrol", &["show", "job", id]);
        shown
            .split_whitespace()
            .find_map(|w| w.strip_prefix("JobState="))
            .unwrap_or("?")
            .to_string()
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        // Never a panic here: a failing test is unwinding through this drop.
        common::clean_up(
            Command::new(common::root().join("scripts/slurm-cluster.sh"))
                .arg("stop")
                .arg(self.state.path()),
            DEADLINE,
        );
    }
}

/// The table without the wall times, which no two runs share.
fn without_wall_time(dir: &Path) -> Vec<BTreeMap<String, String>> {
    let mut table = rows(dir);
    for row in &mut table {
        assert!(row.remove("wall_time_s").is_some());
    }
    table
}

/// `gaze sweep FILE --out DIR --slurm --submit --json` on the cluster: (array, collect) ids.
fn submit(cluster: &Cluster, file: &Path, out: &Path, stall: Option<usize>) -> (String, String) {
    let mut c = cluster.command(binary());
    c.args([
        "sweep",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .args(["--slurm", "--submit", "--array-limit", "2", "--json"]);
    if let Some(index) = stall {
        c.env("GAZE_TEST_STALL_TASK", index.to_string());
    }
    let o = common::output(&mut c);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let script = std::fs::read_to_string(out.join("sweep.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-7%2"), "{script}");
    // The short rail run tracks rendered images, the two cameras on two threads: a task
    // asks for both CPUs of this node, so the tasks run one at a time.
    assert!(script.contains("#SBATCH --cpus-per-task=2\n"), "{script}");
    // The jobs run in the sweep's directory, not in the submitter's.
    let chdir = format!(
        "#SBATCH --chdir={}\n",
        out.canonicalize().unwrap().display()
    );
    assert!(script.contains(&chdir), "{script}");
    (doc["array_job"].to_string(), doc["collect_job"].to_string())
}

#[test]
fn a_sweep_on_slurm_gives_the_local_table_and_a_killed_task_reruns_alone() {
    let dir = tempfile::tempdir().unwrap();
    let file = sweep_file(dir.path(), "[1, 2]", "[0.04, 0.08]");
    let local = dir.path().join("local");
    let o = sweep(&[
        file.to_str().unwrap(),
        "--out",
        local.to_str().unwrap(),
        "--workers",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cluster = Cluster::start();

    // The array and the collect job after it.
    let on_slurm = dir.path().join("slurm");
    let started = Instant::now();
    let (array, collect) = submit(&cluster, &file, &on_slurm, None);
    cluster.wait_gone(&array);
    cluster.wait_gone(&collect);
    eprintln!(
        "slurm: 8 tasks and the collect job in {:.1} s",
        started.elapsed().as_secs_f64()
    );
    assert_eq!(cluster.state_of(&collect), "COMPLETED");
    assert_eq!(without_wall_time(&on_slurm), without_wall_time(&local));
    let row = &rows(&on_slurm)[6];
    assert_eq!(
        payloads(&on_slurm.join(&row["recording"])),
        payloads(&local.join(&row["recording"]))
    );

    // Task 5 is killed while it runs: the collect job is cancelled with it, collect by hand
    // lists it, and its index alone, rerun, completes the table. (Tasks 6 and 7 may wait
    // for task 5's CPUs: it is cancelled once the tasks before it are done.)
    let killed = dir.path().join("killed");
    let (array, collect) = submit(&cluster, &file, &killed, Some(5));
    let element = format!("{array}_5");
    let start = Instant::now();
    // The result files of tasks 0 to 4, from the manifest.
    let manifest = std::fs::read_to_string(killed.join("manifest.jsonl")).unwrap();
    let before_5: Vec<PathBuf> = manifest
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|t| t["index"].as_u64().unwrap() < 5)
        .map(|t| {
            killed
                .join(t["output"].as_str().unwrap())
                .with_extension("json")
        })
        .collect();
    assert_eq!(before_5.len(), 5);
    while !before_5.iter().all(|p| p.exists()) || cluster.state_of(&element) != "RUNNING" {
        assert!(
            start.elapsed() < Duration::from_secs(300),
            "the tasks before task 5 never finished"
        );
        std::thread::sleep(Duration::from_millis(250));
    }
    cluster.output("scancel", &[&element]);
    cluster.wait_gone(&array);
    cluster.wait_gone(&collect);
    assert_eq!(cluster.state_of(&element), "CANCELLED");
    assert_eq!(cluster.state_of(&collect), "CANCELLED");
    let o = common::output(cluster.command(binary()).args([
        "sweep",
        "collect",
        killed.to_str().unwrap(),
    ]));
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    let script = killed.join("sweep.sbatch");
    let rerun = format!("sbatch --array=5 {}", script.display());
    assert!(
        said.contains("missing tasks: 5\n") && said.contains(&rerun),
        "{said}"
    );
    assert_eq!(rows(&killed)[5]["status"], "missing");
    let job = cluster.output(
        "sbatch",
        &["--parsable", "--array=5", script.to_str().unwrap()],
    );
    cluster.wait_gone(job.trim());
    let o = common::output(cluster.command(binary()).args([
        "sweep",
        "collect",
        killed.to_str().unwrap(),
    ]));
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(without_wall_time(&killed), without_wall_time(&local));
}

/// Waits until `path` exists and has grown between two looks a quarter second apart (a run
/// writing its recording); its size at the second look.
fn growing(path: &Path) -> u64 {
    let start = Instant::now();
    let mut last = None;
    loop {
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "{} never grew (last size {last:?})",
            path.display()
        );
        let size = std::fs::metadata(path).ok().map(|m| m.len());
        if let (Some(before), Some(now)) = (last, size)
            && now > before
            && before > 0
        {
            return now;
        }
        last = size;
        std::thread::sleep(Duration::from_millis(250));
    }
}

#[test]
fn a_slurm_task_killed_while_it_records_is_listed_and_its_rerun_line_completes_it() {
    // A sweep on two workers, then the array's tasks (two CPUs each): the cores are this test's.
    let _cores = common::cores();
    let dir = tempfile::tempdir().unwrap();
    // Task 0 at 0.08 m/s (7 s simulated), task 1 at 0.02 m/s (22 s simulated, some 10 to
    // 25 s of a debug build, its recording growing all along): time enough to kill task 1
    // while it records, without a test hook (a sweep task keeps no pace of its own).
    let experiment = short_rail(dir.path());
    let file = dir.path().join("slow-sweep.toml");
    std::fs::write(
        &file,
        format!(
            "[sweep]\nname = \"slow\"\nexperiment = {:?}\nseeds = [1]\ngaze = [\"on\"]\n\
             [sweep.grid]\n\"rail.cruise_speed_m_s\" = [0.08, 0.02]\n",
            experiment.display().to_string()
        ),
    )
    .unwrap();
    // The clean run, to compare with.
    let local = dir.path().join("local");
    let o = sweep(&[
        file.to_str().unwrap(),
        "--out",
        local.to_str().unwrap(),
        "--workers",
        "2",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cluster = Cluster::start();

    let killed = dir.path().join("killed");
    let o = common::output(
        cluster
            .command(binary())
            .args(["sweep", file.to_str().unwrap(), "--out"])
            .arg(&killed)
            .args(["--slurm", "--submit", "--array-limit", "2", "--json"]),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let (array, collect) = (doc["array_job"].to_string(), doc["collect_job"].to_string());
    let element = format!("{array}_1");
    let cell = killed.join("runs/cell-001");
    let partial = cell.join("seed-1-active.mcap.partial");
    // Killed (scancel: SIGTERM, which gaze does not catch, then SIGKILL) once its recording
    // is seen growing.
    let size = growing(&partial);
    assert_eq!(cluster.state_of(&element), "RUNNING");
    cluster.output("scancel", &[&element]);
    cluster.wait_gone(&array);
    cluster.wait_gone(&collect);
    assert_eq!(cluster.state_of(&element), "CANCELLED");
    assert_eq!(cluster.state_of(&collect), "CANCELLED");
    eprintln!("slurm: task 1 killed with {size} bytes of its recording written");

    // What the kill left: the recording cut short (messages in it, no summary), no whole
    // recording and no result; and nothing writes to it any more.
    let left = std::fs::metadata(&partial).unwrap().len();
    assert!(left >= size, "{left} < {size}");
    std::thread::sleep(Duration::from_secs(1));
    assert_eq!(std::fs::metadata(&partial).unwrap().len(), left);
    assert!(!cell.join("seed-1-active.mcap").exists() && !cell.join("seed-1-active.json").exists());
    let messages = common::stamps(&partial, &[]).len();
    assert!(messages > 100, "{messages} messages in the cut recording");

    // collect lists it, with the line that reruns it.
    let o = common::output(
        cluster
            .command(binary())
            .args(["sweep", "collect"])
            .arg(&killed),
    );
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(said.contains("missing tasks: 1\n"), "{said}");
    let rerun = said
        .lines()
        .find_map(|l| l.strip_prefix("rerun them: "))
        .unwrap_or_else(|| panic!("no rerun line in {said}"));
    let rerun = rerun.split("   (or").next().unwrap().trim();
    let script = killed.join("sweep.sbatch");
    assert_eq!(rerun, format!("sbatch --array=1 {}", script.display()));
    let table = rows(&killed);
    assert_eq!(
        (&*table[0]["status"], &*table[1]["status"]),
        ("ok", "missing")
    );

    // The rerun line as printed (with --parsable, for the job's id) completes the table,
    // whose every row is then the clean run's, and the killed task's recording its.
    let words: Vec<&str> = rerun.split_whitespace().collect();
    let job = cluster.output(words[0], &[&["--parsable"], &words[1..]].concat());
    cluster.wait_gone(job.trim());
    assert_eq!(cluster.state_of(job.trim()), "COMPLETED");
    let o = common::output(
        cluster
            .command(binary())
            .args(["sweep", "collect"])
            .arg(&killed),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(without_wall_time(&killed), without_wall_time(&local));
    let row = &rows(&killed)[1];
    assert_eq!(
        payloads(&killed.join(&row["recording"])),
        payloads(&local.join(&row["recording"]))
    );
    assert!(!partial.exists(), "the rerun left the cut recording");
}
