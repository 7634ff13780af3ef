//! Recordings open in Foxglove: a rail recording, a study recording and a recording rebuilt
//! by `gaze recover` are opened in Foxglove Studio 1.48.0 itself (headless Chromium,
//! `scripts/foxglove/studio-check.mjs`), which must list no problem, show the start and end
//! time and the duration, and list every recorded topic; and read by Foxglove's own
//! JavaScript libraries (`scripts/foxglove/mcap-check.mjs`: `@mcap/core`'s indexed and
//! stream readers, every message decoded and validated, each JSON schema run through
//! Studio's own `parseJsonSchema`, every chunk with messages and message indexes), which
//! must find no error. `scripts/test.sh` installs Chromium and the npm packages
//! (`scripts/foxglove-packages.sh`); without them these tests fail and say so.

mod common;

use std::path::Path;

use common::{binary, gaze, root, seed, stderr};
use serde_json::Value;

/// Runs one of the Node checks on `path` with `--json`: its exit code and its report.
fn node_check(script: &str, path: &Path, extra: &[&str]) -> (Option<i32>, Value, String) {
    let mut args = vec![path.to_str().unwrap(), "--json"];
    args.extend_from_slice(extra);
    common::run_foxglove_script(script, &args)
}

/// The topics `gaze info` lists for `path`.
fn recorded_topics(path: &Path) -> Vec<String> {
    let o = gaze(&["info", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info: Value = serde_json::from_slice(&o.stdout).unwrap();
    info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["topic"].as_str().unwrap().to_string())
        .collect()
}

/// Both checks on `path`: no error from Foxglove's libraries, and Studio (with `layout`,
/// if given) shows the file with times, every topic and no problem. Returns the topics
/// Studio listed.
fn assert_opens_in_foxglove(path: &Path, screenshot: &Path, layout: Option<&Path>) -> Vec<String> {
    let (code, report, err) = node_check("mcap-check.mjs", path, &[]);
    assert_eq!(
        code,
        Some(0),
        "mcap-check: {:#}\n{err}",
        report.get("errors").unwrap_or(&report)
    );
    assert_eq!(report["totalErrors"], 0, "{report:#}");
    let chunks = &report["chunks"];
    eprintln!("{}: mcap-check chunks {chunks}", path.display());

    let topics = recorded_topics(path);
    let gaze_binary = binary();
    let mut args = vec![
        "--gaze",
        gaze_binary.to_str().unwrap(),
        "--screenshot",
        screenshot.to_str().unwrap(),
    ];
    if let Some(layout) = layout {
        args.extend(["--layout", layout.to_str().unwrap()]);
    }
    let (code, report, err) = node_check("studio-check.mjs", path, &args);
    assert_eq!(code, Some(0), "studio-check: {report:#}\n{err}");
    assert_eq!(report["problems"], Value::Array(vec![]), "{report:#}");
    for key in ["startTime", "endTime", "duration"] {
        let shown = report[key].as_str().unwrap_or("");
        assert!(
            !shown.is_empty() && shown != "—",
            "{key} not shown: {report:#}"
        );
    }
    let listed: Vec<String> = report["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["topic"].as_str().unwrap().to_string())
        .collect();
    for topic in &topics {
        assert!(
            listed.contains(topic),
            "{topic} not listed by Studio: {listed:?}"
        );
    }
    listed
}

#[test]
fn a_rail_recording_and_its_recovered_copy_open_in_foxglove_studio() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("rail.mcap");
    let exp = root().join("experiments/rail.toml");
    let o = gaze(&[
        "run",
        exp.to_str().unwrap(),
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let layout = root().join("foxglove/gaze-rail.json");
    let listed = assert_opens_in_foxglove(&path, &dir.path().join("rail.png"), Some(&layout));
    assert_eq!(listed.len(), 19, "{listed:?}");
    // An overlay per image of each camera, and the paths once a second.
    let o = gaze(&["info", path.to_str().unwrap(), "--json"]);
    let info: Value = serde_json::from_slice(&o.stdout).unwrap();
    let count = |topic: &str| {
        info["topics"]
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["topic"] == topic)
            .map_or(0, |t| t["messages"].as_u64().unwrap())
    };
    assert_eq!(count("/cam0/features"), count("/cam0/image_raw"));
    assert_eq!(count("/cam1/features"), count("/cam1/image_raw"));
    assert!(count("/cam0/image_raw") > 1000, "{info:#}");
    let frames = count("/cam0/image_raw");
    assert_eq!(count("/vo/path"), frames.div_ceil(20), "{info:#}");
    assert_eq!(count("/ground_truth/path"), frames.div_ceil(20), "{info:#}");

    // Cut in the middle (a crash), then rebuilt: that file opens too.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let recovered = dir.path().join("recovered.mcap");
    let o = gaze(&[
        "recover",
        cut.to_str().unwrap(),
        recovered.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_opens_in_foxglove(&recovered, &dir.path().join("recovered.png"), None);
}

#[test]
fn a_study_recording_opens_in_foxglove_studio() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sphere.mcap");
    let o = gaze(&[
        "run",
        &seed("motion-sphere.toml"),
        "--out",
        path.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let listed = assert_opens_in_foxglove(&path, &dir.path().join("sphere.png"), None);
    assert!(listed.contains(&"/study/base".to_string()), "{listed:?}");
}
