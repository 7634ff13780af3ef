//! Recordings made by older builds still read, with the same numbers: each directory of
//! `tests/data/` (made by `scripts/compat-data.sh` with a build of an older main; its
//! `made-by.txt` says which) holds a baseline and an active rail run and what that build
//! said of them. This build analyses, replays and compares the same files, in a scratch
//! directory holding copies under the same names, and must print the same documents.
//!
//! What may differ is only what a later build added: the metrics named in [`ADDED`], which
//! the older documents lack and this build's must have. Every number the older build gave
//! is given again, the same.

use std::path::{Path, PathBuf};

mod common;

/// The directories of recordings made by older builds.
fn older_builds() -> Vec<PathBuf> {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(common::root().join("tests/data"))
        .expect("tests/data")
        .map(|e| e.unwrap().path())
        .filter(|p| p.join("made-by.txt").exists())
        .collect();
    dirs.sort();
    assert!(
        !dirs.is_empty(),
        "no recordings of an older build in tests/data"
    );
    dirs
}

/// The one file in `dir` whose name contains `side`.
fn recording(dir: &Path, side: &str) -> String {
    let names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".mcap") && n.contains(&format!("-{side}-")))
        .collect();
    assert_eq!(names.len(), 1, "{}: {names:?}", dir.display());
    names[0].clone()
}

/// What this build adds to the older builds' documents: a summary key of `gaze analyze`
/// and metrics of `gaze compare` (the view measures of issue 25).
const ADDED: Added = Added {
    summary_keys: &["view"],
    metrics: &[
        "occlusion_tracks",
        "coverage_mean",
        "pose_information_mean",
        "position_information_mean",
    ],
};

struct Added {
    summary_keys: &'static [&'static str],
    metrics: &'static [&'static str],
}

impl Added {
    /// `gaze analyze`'s document `now` without the keys this build added, after checking
    /// that `now` has them all and `then` none.
    fn removed_from_summary(
        &self,
        mut now: serde_json::Value,
        then: &serde_json::Value,
    ) -> serde_json::Value {
        let object = now.as_object_mut().expect("a JSON object");
        for key in self.summary_keys {
            assert!(then.get(key).is_none(), "the older document has {key}");
            assert!(object.remove(*key).is_some(), "this build lacks {key}");
        }
        now
    }

    /// `gaze compare`'s document `now` without the metrics this build added, likewise.
    fn removed_from_comparison(
        &self,
        mut now: serde_json::Value,
        then: &serde_json::Value,
    ) -> serde_json::Value {
        let name = |m: &serde_json::Value| m["metric"].as_str().unwrap_or("").to_string();
        let older: Vec<String> = then["metrics"]
            .as_array()
            .expect("metrics")
            .iter()
            .map(name)
            .collect();
        let metrics = now["metrics"].as_array_mut().expect("metrics");
        for added in self.metrics {
            assert!(
                !older.iter().any(|n| n == added),
                "the older document has {added}"
            );
            assert!(
                metrics.iter().any(|m| name(m) == *added),
                "this build lacks {added}"
            );
        }
        metrics.retain(|m| !self.metrics.contains(&name(m).as_str()));
        now
    }
}

fn document(dir: &Path, name: &str) -> serde_json::Value {
    let path = dir.join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// `gaze ARGS --json` in `cwd`, which must exit 0; its document.
fn gaze_json(cwd: &Path, args: &[&str]) -> serde_json::Value {
    let o = common::gaze_in(cwd, args);
    assert!(
        o.status.success(),
        "gaze {}: {}",
        args.join(" "),
        common::stderr(&o)
    );
    serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("gaze {}: {e}", args.join(" ")))
}

#[test]
fn recordings_of_an_older_build_are_analysed_replayed_and_compared_with_its_numbers() {
    for data in older_builds() {
        let made_by = std::fs::read_to_string(data.join("made-by.txt")).unwrap();
        let scratch = tempfile::tempdir().unwrap();
        let cwd = scratch.path();
        let baseline = recording(&data, "baseline");
        let active = recording(&data, "active");
        for name in [&baseline, &active] {
            std::fs::copy(data.join(name), cwd.join(name)).unwrap();
        }
        let context = format!("{} (made by {})", data.display(), made_by.trim());
        for (side, name) in [("baseline", &baseline), ("active", &active)] {
            let out = format!("{side}-analysis");
            let now = gaze_json(
                cwd,
                &[
                    "analyze",
                    name,
                    "--json",
                    "--no-plots",
                    "--no-tables",
                    "--out",
                    &out,
                ],
            );
            let then = document(&data, &format!("analyze-{side}.json"));
            let now = ADDED.removed_from_summary(now, &then);
            assert!(
                now == then,
                "{context}: gaze analyze {name} differs:\nnow  {now}\nthen {then}"
            );
        }
        let now = gaze_json(cwd, &["run", "--replay", &active, "--json"]);
        assert_eq!(now["reproduced"], true, "{context}: {now}");
        assert_eq!(
            now,
            document(&data, "replay-active.json"),
            "{context}: the replay"
        );
        let now = gaze_json(
            cwd,
            &[
                "compare",
                &baseline,
                &active,
                "--json",
                "--no-plots",
                "--out",
                "comparison",
            ],
        );
        let then = document(&data, "compare.json");
        let now = ADDED.removed_from_comparison(now, &then);
        assert!(
            now == then,
            "{context}: gaze compare differs:\nnow  {now}\nthen {then}"
        );
    }
}

/// The layout's version is written into every recording, and a version this build does
/// not know is refused by name (exit 2), never half read.
#[test]
fn a_recording_says_its_configuration_layout_and_an_unknown_one_is_refused() {
    let data = older_builds().remove(0);
    let active = recording(&data, "active");
    let scratch = tempfile::tempdir().unwrap();
    // Written by this build: the same run again, with the version.
    let out = scratch.path().join("now.mcap");
    let o = common::gaze(&[
        "run",
        common::root()
            .join("experiments/rail-hardware-short.toml")
            .to_str()
            .unwrap(),
        "--no-images",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", common::stderr(&o));
    let rec = gaze::record::Recording::open(&out).unwrap();
    assert_eq!(
        rec.metadata()["gaze.config"]["version"],
        gaze::record::header::CONFIG_VERSION.to_string()
    );
    // The older build wrote none: version 1.
    let old = gaze::record::Recording::open(&data.join(&active)).unwrap();
    assert!(!old.metadata()["gaze.config"].contains_key("version"));
    assert_eq!(gaze::recorded::version(&old).unwrap(), 1);
    // A version from the future.
    let future = scratch.path().join("future.mcap");
    common::with_metadata_edited(&data.join(&active), &future, "gaze.config", |m| {
        m.insert("version".to_string(), "99".to_string());
    });
    for args in [
        vec!["analyze", future.to_str().unwrap(), "--json"],
        vec!["run", "--replay", future.to_str().unwrap()],
    ] {
        let o = common::gaze(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", common::stderr(&o));
        let e = common::stderr(&o);
        assert!(
            e.contains("future.mcap") && e.contains("gaze.config/version") && e.contains("\"99\""),
            "{args:?}: {e}"
        );
    }
}
