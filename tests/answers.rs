//! The answers of the shipped rail experiments, in the direction analysis/README.md gives
//! them where it says they are clear: each test records a set (`gaze run EXPERIMENT --gaze
//! off|on --repeat N --seed 1 --no-images`, the two sides at once), compares it (`gaze
//! compare`, paired by seed), and asserts the sign of active − baseline with its 95 %
//! bootstrap interval excluding 0.
//!
//! - `experiments/rail-euroc.toml` (EuRoC lens, image front end): active gaze cuts the APE
//!   and the final error, and never loses track where the baseline does (side means: with
//!   three seeds that interval would hang on one seed's 0.45 s).
//! - `experiments/rail.toml` (the wide ideal lens, image front end): active gaze RAISES the
//!   APE (its tracks cluster on one far patch). Its lower final error needs more seeds than
//!   fit here to be clear (with 10 or 12 of the README's seeds the interval ends within
//!   0.1 mm of 0), so it is not asserted.
//! - With the model front end (`--front-end model`, the README's other two rows):
//!   rail-euroc's APE and final error fall; rail's final error falls (its APE's interval
//!   spans 0 in the README, so nothing is asserted of it).
//!
//! The README's numbers are of 20 seeds per side; each test uses the fewest from seed 1 that
//! still give an interval well clear of 0 (picked from the README's per-seed rows,
//! `analysis/*/compare/runs.csv`, and checked by running), to keep a debug build's test under
//! three minutes (3, 5, 5 and 10 seeds). Each test holds `common::cores()` throughout: it
//! keeps both cores busy (two runs at once; a run renders its images whether or not they are
//! recorded), and two such tests at once would only make each slower. A controller that does
//! nothing (its gains zero) makes the sides equal, gives intervals of [0, 0] and fails them
//! all.

mod common;

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use common::{gaze, root, stderr};
use serde_json::Value;

/// `gaze compare`'s JSON of `experiment` (under `experiments/`) run with seeds 1 to `seeds`,
/// gaze off and on, with `front_end` if given (the experiment's own otherwise). The two
/// sides are recorded by two `gaze run` processes at once (`--gaze off` and `--gaze on`,
/// the same files as one `--gaze both` would write), one per core: a run is one thread of
/// simulation, so one process alone would leave a core idle and take twice as long.
fn compared(experiment: &str, front_end: Option<&str>, seeds: u32) -> Value {
    let dir = tempfile::tempdir().unwrap();
    let set = dir.path().join("set");
    let file = root().join("experiments").join(experiment);
    let started = Instant::now();
    std::thread::scope(|s| {
        let sides = ["off", "on"].map(|side| {
            let mut cmd = Command::new(common::binary());
            cmd.arg("run")
                .arg(&file)
                .args([
                    "--gaze",
                    side,
                    "--repeat",
                    &seeds.to_string(),
                    "--seed",
                    "1",
                ])
                .arg("--no-images")
                .arg("--out")
                .arg(&set)
                .current_dir(dir.path());
            if let Some(f) = front_end {
                cmd.args(["--front-end", f]);
            }
            // Five image runs take some 80 s on two idle cores, over 200 s beside a build:
            // more than common::DEADLINE allows when the machine is busier still.
            s.spawn(move || common::output_within(&mut cmd, Duration::from_secs(600)))
        });
        for side in sides {
            let o = side.join().expect("a side's run");
            assert!(o.status.success(), "{}", stderr(&o));
        }
    });
    let ran_s = started.elapsed().as_secs_f64();
    let c = compare(&set, &dir.path().join("compare"));
    eprintln!(
        "{experiment} ({}): {} runs in {ran_s:.0} s",
        front_end.unwrap_or("its own front end"),
        2 * seeds
    );
    assert_eq!(c["pairing"], "seed", "{c}");
    assert_eq!(c["baseline_runs"].as_array().unwrap().len(), seeds as usize);
    c
}

fn compare(set: &Path, out: &Path) -> Value {
    let o = gaze(&[
        "compare",
        set.to_str().unwrap(),
        set.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--no-plots",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).expect("one JSON document")
}

/// A metric's side means, difference and interval, printed as `gaze compare` words them.
struct Answer {
    baseline: f64,
    active: f64,
    difference: f64,
    lo: f64,
    hi: f64,
}

fn answer(c: &Value, metric: &str) -> Answer {
    let m = c["metrics"]
        .as_array()
        .unwrap()
        .iter()
        .find(|m| m["metric"] == metric)
        .unwrap_or_else(|| panic!("no {metric} in {c}"));
    let f = |v: &Value| {
        v.as_f64()
            .unwrap_or_else(|| panic!("{metric}: {v} is not a number in {m}"))
    };
    let a = Answer {
        baseline: f(&m["baseline"]["mean"]),
        active: f(&m["active"]["mean"]),
        difference: f(&m["difference"]),
        lo: f(&m["ci95"][0]),
        hi: f(&m["ci95"][1]),
    };
    eprintln!(
        "{metric}: {:.4} -> {:.4}: {:+.4} [{:+.4}, {:+.4}]",
        a.baseline, a.active, a.difference, a.lo, a.hi
    );
    a
}

impl Answer {
    /// Active gaze lowers the metric: the whole interval is below 0.
    fn lowered(&self, what: &str) {
        assert!(
            self.hi < 0.0,
            "{what}: active − baseline {:+.4} [{:+.4}, {:+.4}]: the README says active gaze \
             lowers it, with the interval below 0",
            self.difference,
            self.lo,
            self.hi
        );
    }

    /// Active gaze raises the metric: the whole interval is above 0.
    fn raised(&self, what: &str) {
        assert!(
            self.lo > 0.0,
            "{what}: active − baseline {:+.4} [{:+.4}, {:+.4}]: the README says active gaze \
             raises it, with the interval above 0",
            self.difference,
            self.lo,
            self.hi
        );
    }
}

#[test]
fn with_the_euroc_lens_active_gaze_cuts_the_ape_and_never_loses_track() {
    let _cores = common::cores();
    let c = compared("rail-euroc.toml", None, 3);
    answer(&c, "ape_rmse").lowered("rail-euroc APE RMSE");
    answer(&c, "final_error").lowered("rail-euroc final error");
    // The baseline loses track (10.6 s of 58 in the README); active gaze never does. Seed 3's
    // baseline loses only 0.45 s, so with three seeds the interval's end would hang on it:
    // the means say it instead.
    let lost = answer(&c, "lost_time");
    assert!(
        lost.baseline > 1.0,
        "the baseline lost track for {} s",
        lost.baseline
    );
    assert_eq!(lost.active, 0.0, "active gaze lost track");
}

#[test]
fn with_the_wide_lens_active_gaze_raises_the_ape() {
    let _cores = common::cores();
    let c = compared("rail.toml", None, 5);
    answer(&c, "ape_rmse").raised("rail APE RMSE");
}

#[test]
fn with_the_euroc_lens_and_the_model_front_end_active_gaze_cuts_the_ape() {
    let _cores = common::cores();
    let c = compared("rail-euroc.toml", Some("model"), 5);
    answer(&c, "ape_rmse").lowered("rail-euroc (model) APE RMSE");
    answer(&c, "final_error").lowered("rail-euroc (model) final error");
}

#[test]
fn with_the_wide_lens_and_the_model_front_end_active_gaze_cuts_the_final_error() {
    let _cores = common::cores();
    let c = compared("rail.toml", Some("model"), 10);
    answer(&c, "final_error").lowered("rail (model) final error");
}
