//! The `gaze` binary at its process boundary: exit codes, stdout/stderr discipline, and
//! the errors for bad experiment files (file, field and value named; exit code 2).

use std::path::Path;
use std::process::{Command, Output};

mod common;

use common::{gaze_in, root, seed, stderr};

/// Runs `gaze` in a fresh temporary directory, so that recordings made without `--out`
/// (into `runs/`) go nowhere that lasts.
fn gaze(args: &[&str]) -> Output {
    let cwd = tempfile::tempdir().unwrap();
    gaze_in(cwd.path(), args)
}

/// The JSON document of a run without its `recordings` (their paths carry the start time).
fn summary(o: &Output) -> serde_json::Value {
    let mut doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    doc.as_object_mut().unwrap().remove("recordings");
    doc
}

/// A copy of a seed experiment in a temporary directory, edited by `edit`, with its profile
/// path made absolute.
fn edited(dir: &Path, name: &str, edit: impl Fn(String) -> String) -> String {
    let text = std::fs::read_to_string(seed(name)).unwrap();
    let profile = root().join("profiles/report-tilt-first.toml");
    let text = text.replace(
        "\"../../profiles/report-tilt-first.toml\"",
        &format!("{:?}", profile.display().to_string()),
    );
    let path = dir.join(name);
    std::fs::write(&path, edit(text)).unwrap();
    path.display().to_string()
}

#[test]
fn json_summary_is_the_only_thing_on_stdout() {
    let o = gaze(&["run", &seed("single-feature-continuous.toml"), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value =
        serde_json::from_slice(&o.stdout).expect("stdout is one JSON document");
    for key in [
        "/final/pan_rad",
        "/final/tilt_rad",
        "/max_speed_rad_s/pan",
        "/max_speed_rad_s/tilt",
        "/settling_time_s/pan",
        "/overshoot_frac/tilt",
        "/score/final",
        "/score/mean",
    ] {
        assert!(
            doc.pointer(key).is_some_and(|v| v.is_number()),
            "missing {key} in {doc}"
        );
    }
    assert_eq!(doc["gaze"], "on");
}

#[test]
fn sweeps_give_one_entry_per_speed_and_flags_override_the_file() {
    let o = gaze(&[
        "run",
        &seed("motion-wall-delta-sweep.toml"),
        "--json",
        "--gaze",
        "off",
        "--seed",
        "7",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let sweep = doc["sweep"].as_array().expect("sweep array");
    let speeds: Vec<f64> = sweep
        .iter()
        .map(|e| e["base_speed_m_s"].as_f64().unwrap())
        .collect();
    assert_eq!(speeds, [0.2, 0.4, 0.8, 2.0, 4.0, 8.0]);
    assert_eq!(doc["gaze"], "off");
    assert_eq!(doc["seed"], 7);
    // Gaze off: the camera never moves.
    assert!(
        sweep
            .iter()
            .all(|e| e["max_speed_rad_s"]["pan"] == 0.0 && e["final"]["pan_rad"] == 0.0)
    );
}

#[test]
fn same_seed_same_summary() {
    let a = gaze(&[
        "run",
        &seed("torus-fov-offset.toml"),
        "--json",
        "--seed",
        "3",
    ]);
    let b = gaze(&[
        "run",
        &seed("torus-fov-offset.toml"),
        "--json",
        "--seed",
        "3",
    ]);
    let c = gaze(&[
        "run",
        &seed("torus-fov-offset.toml"),
        "--json",
        "--seed",
        "4",
    ]);
    assert_eq!(summary(&a), summary(&b));
    assert_ne!(summary(&a), summary(&c));
}

#[test]
fn recordings_are_never_overwritten_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("discrete.mcap");
    let experiment = seed("single-feature-discrete.toml");
    let run = |extra: &[&str]| {
        let mut args = vec!["run", &experiment, "--out", path.to_str().unwrap()];
        args.extend_from_slice(extra);
        gaze(&args)
    };
    let o = run(&["--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let doc: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(doc["recordings"][0]["path"], path.to_str().unwrap());
    assert_eq!(doc["recordings"][0]["messages"]["/gaze/state"], 5000);
    let first = std::fs::read(&path).unwrap();
    // A second run refuses and leaves the first recording as it was.
    let again = run(&[]);
    assert_eq!(again.status.code(), Some(2));
    assert!(
        stderr(&again).contains("already exists"),
        "{}",
        stderr(&again)
    );
    assert_eq!(std::fs::read(&path).unwrap(), first);
    // --force replaces it.
    let forced = run(&["--force"]);
    assert!(forced.status.success(), "{}", stderr(&forced));
    // Without --out, runs go to runs/ with the start time in the name.
    let cwd = tempfile::tempdir().unwrap();
    let o = gaze_in(
        cwd.path(),
        &[
            "run",
            &seed("single-feature-discrete.toml"),
            "--gaze",
            "off",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let names: Vec<String> = std::fs::read_dir(cwd.path().join("runs"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 1);
    assert!(
        names[0].starts_with("single-feature-discrete-baseline-") && names[0].ends_with("Z.mcap"),
        "{names:?}"
    );
}

#[test]
fn sweeps_record_one_file_per_speed() {
    let dir = tempfile::tempdir().unwrap();
    let o = gaze(&[
        "run",
        &seed("motion-wall-delta-sweep.toml"),
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert!(names.len() > 1, "{names:?}");
    assert!(
        names
            .iter()
            .all(|n| n.starts_with("motion-wall-delta-sweep-active-v") && n.ends_with(".mcap")),
        "{names:?}"
    );
}

#[test]
fn unknown_field_is_named_with_its_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let path = edited(dir.path(), "single-feature-continuous.toml", |t| {
        t.replace("max_features = 1", "max_featurez = 1")
    });
    let o = gaze(&["run", &path]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(&path) && e.contains("unknown field `max_featurez`") && e.contains("line 21"),
        "{e}"
    );
    assert!(o.stdout.is_empty());
}

#[test]
fn negative_stiffness_is_named_with_its_value() {
    let dir = tempfile::tempdir().unwrap();
    let path = edited(dir.path(), "single-feature-continuous.toml", |t| {
        t.replace(
            "[controller.alpha]",
            "[controller.tuning]\nstiffness_n_m_rad = [-0.4, 0.1]\n\n[controller.alpha]",
        )
    });
    let o = gaze(&["run", &path]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(&format!(
            "{path}: controller.tuning.stiffness_n_m_rad[0] = -0.4: must be a positive number"
        )),
        "{e}"
    );
}

#[test]
fn missing_file_is_named() {
    let o = gaze(&["run", "/no/such/experiment.toml"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("/no/such/experiment.toml: cannot read") && e.contains("No such file"),
        "{e}"
    );
}

#[test]
fn missing_profile_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("e.toml");
    let text = std::fs::read_to_string(seed("beta-on.toml")).unwrap();
    std::fs::write(&path, text).unwrap();
    let o = gaze(&["run", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    // The experiment file and its field, then the path it resolved to and why.
    let e = stderr(&o);
    assert!(
        e.contains("e.toml: rig.profile = \"../../profiles/report-tilt-first.toml\": cannot read")
            && e.contains("profiles/report-tilt-first.toml: No such file"),
        "{e}"
    );
}

#[test]
fn bad_toml_is_located() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(&path, "[study\nname = 1\n").unwrap();
    let o = gaze(&["run", path.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains(path.to_str().unwrap()) && e.contains("line 1, column 7"),
        "{e}"
    );
}

#[test]
fn bad_values_name_field_and_value() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "motion-wall-delta.toml",
            "speeds_m_s = [0.4]",
            "speeds_m_s = [0.4, -1.0]",
            "motion.speeds_m_s[1] = -1: must be a positive number",
        ),
        (
            "motion-wall-delta.toml",
            "gaze = \"on\"",
            "gaze = \"sideways\"",
            "controller.gaze = \"sideways\": must be \"on\" or \"off\"",
        ),
        (
            "motion-wall-delta.toml",
            "perception_rate_hz = 20.0",
            "perception_rate_hz = 30.0",
            "controller.perception_rate_hz = 30: the perception period must be a whole number",
        ),
        (
            "motion-sphere.toml",
            "radius_m = 5.0",
            "radius_m = 5.0\nr1_m = 1.0",
            "unknown field `r1_m`",
        ),
        (
            "torus-fov.toml",
            "r2_max_m = 0.4",
            "r2_max_m = 7.0",
            "scene.tori[0].r2_max_m = 7: must be smaller than r1_m",
        ),
    ];
    for (file, from, to, expected) in cases {
        let path = edited(dir.path(), file, |t| {
            assert!(t.contains(from), "{file}: {from}");
            t.replacen(from, to, 1)
        });
        let o = gaze(&["run", &path]);
        assert_eq!(o.status.code(), Some(2), "{to}");
        assert!(stderr(&o).contains(expected), "{to}: {}", stderr(&o));
    }
}

#[test]
fn usage_errors_exit_2() {
    assert_eq!(gaze(&["run"]).status.code(), Some(2));
    assert_eq!(
        gaze(&["run", &seed("beta-on.toml"), "--gaze", "maybe"])
            .status
            .code(),
        Some(2)
    );
    assert_eq!(gaze(&["frobnicate"]).status.code(), Some(2));
    // A pace that no clock can keep (it panicked in the time conversion, exit 101) or that
    // is no pace at all.
    for pace in ["1e-308", "0", "-1", "inf", "1e9"] {
        let out = gaze(&["run", &seed("beta-on.toml"), &format!("--pace={pace}")]);
        assert_eq!(
            out.status.code(),
            Some(2),
            "--pace {pace}: {}",
            stderr(&out)
        );
        assert!(stderr(&out).contains("--pace"), "{}", stderr(&out));
    }
}

/// `gaze info RUN.mcap | head`: a reader that stops reading ends gaze as it ends `cat`
/// (SIGPIPE, nothing on stderr); it was a panic, "failed printing to stdout: Broken pipe".
#[test]
fn a_closed_stdout_ends_a_reading_command_quietly() {
    use std::os::unix::process::ExitStatusExt;
    use std::process::Stdio;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.mcap");
    let o = gaze(&[
        "run",
        &seed("single-feature-discrete.toml"),
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    // A pipe whose read end is closed before gaze starts, so that its first write fails.
    let mut fds = [0; 2];
    // SAFETY: pipe writes two descriptors into the array we own.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0);
    // SAFETY: both descriptors are fresh and ours; each is owned once.
    let (read_end, write_end) = unsafe {
        use std::os::fd::{FromRawFd, OwnedFd};
        (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1]))
    };
    drop(read_end);
    let mut cmd = Command::new(common::binary());
    cmd.args(["info", path.to_str().unwrap()])
        .current_dir(dir.path())
        .stdin(Stdio::null())
        .stdout(Stdio::from(write_end))
        .stderr(Stdio::piped());
    let what = common::command_line(&cmd);
    let o = common::finish_within(common::spawn(&mut cmd), &what, common::DEADLINE);
    assert_eq!(
        o.status.signal(),
        Some(libc::SIGPIPE),
        "{:?}: {}",
        o.status,
        stderr(&o)
    );
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
}

/// docs/ros.md's promise for a build without the `ros` feature (`cargo test
/// --no-default-features`, which the test command runs): it refuses `--ros` with exit 2 and
/// says why, before anything connects or moves. `/dev/null` is a character device, so the
/// port check lets the run get as far as live perception.
#[cfg(not(feature = "ros"))]
#[test]
fn a_build_without_the_ros_bridge_refuses_ros_with_exit_2() {
    let exp = root().join("experiments/rail-hardware-short.toml");
    let profile = root().join("profiles/rail-hardware.toml");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("never.mcap");
    for args in [
        vec![
            "run",
            exp.to_str().unwrap(),
            "--port",
            "/dev/null",
            "--ros",
            "--out",
            out.to_str().unwrap(),
        ],
        vec![
            "check-rig",
            profile.to_str().unwrap(),
            "--port",
            "/dev/null",
            "--ros",
        ],
    ] {
        let o = gaze(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("--ros: this gaze was built without the ROS bridge"),
            "{}",
            stderr(&o)
        );
        assert!(!out.exists());
    }
}
