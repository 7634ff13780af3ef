//! gaze's percentile bootstrap (`gaze compare`'s interval, `src/analysis/compare.rs`) against
//! an independent numpy implementation (`tests/bootstrap_check.py`, run with `GAZE_PYTHON`)
//! on realistic, skewed data: a paired comparison of 14 seeds, an unpaired one of 11 against
//! 9 runs, and one side's interval of 17 values.
//!
//! numpy cannot draw gaze's random numbers, so it is given the resamples gaze drew
//! (`resample_indices`, the code the bootstrap itself draws through) and the raw values, and
//! computes everything else itself: the pairing by seed, the resample means, the percentiles.
//! The intervals must agree to 1e-12. So that agreement means something, the script also
//! computes the answers of plausible mistakes (another percentile definition, an index off by
//! one), which must each differ from gaze's; an interval from random numbers of its own, which
//! must land close (this leans on nothing of gaze's); and how often each index was drawn,
//! which must be about equally often (a resampler that never draws the last value would
//! otherwise pass, since both sides would use its indices).

mod common;

use std::path::Path;
use std::process::Command;

use gaze::analysis::compare::{
    BootstrapOptions, Compared, Comparison, Metric, Pairing, compare_metrics, mean_ci95,
    resample_indices,
};
use serde_json::{Value, json};

/// One run: its seed and its one metric.
struct Run {
    seed: u64,
    value: f64,
}

impl Compared for Run {
    fn seed(&self) -> Option<u64> {
        Some(self.seed)
    }

    fn name(&self) -> String {
        format!("seed-{}", self.seed)
    }
}

static METRICS: &[Metric<Run>] = &[Metric {
    name: "ape_rmse",
    unit: "m",
    lower_is_better: true,
    value: |r| Some(r.value),
}];

fn runs(seeds: impl IntoIterator<Item = u64>, values: &[f64]) -> Vec<Run> {
    seeds
        .into_iter()
        .zip(values)
        .map(|(seed, &value)| Run { seed, value })
        .collect()
}

fn pairs(runs: &[Run]) -> Value {
    json!(runs.iter().map(|r| (r.seed, r.value)).collect::<Vec<_>>())
}

/// The one metric's interval and difference.
fn interval(c: &Comparison) -> ([f64; 2], f64) {
    let m = &c.metrics[0];
    (
        m.ci95.expect("an interval"),
        m.difference.expect("a difference"),
    )
}

/// Runs the numpy check on `cases`; its results, by case, in order.
fn numpy(dir: &Path, cases: Vec<Value>) -> Vec<Value> {
    let file = dir.join("cases.json");
    std::fs::write(&file, json!({ "cases": cases }).to_string()).unwrap();
    let o = common::output(
        Command::new(common::python())
            .arg(common::root().join("tests/bootstrap_check.py"))
            .arg(&file)
            .current_dir(dir),
    );
    assert!(o.status.success(), "{}", common::stderr(&o));
    let doc: Value = serde_json::from_slice(&o.stdout).expect("the check prints JSON");
    doc["results"].as_array().unwrap().clone()
}

fn pair(v: &Value) -> [f64; 2] {
    [v[0].as_f64().unwrap(), v[1].as_f64().unwrap()]
}

/// What each case must show (module doc), `gaze` being gaze's interval and point estimate.
fn check(result: &Value, gaze: [f64; 2], point: f64, samples: usize) {
    let name = result["name"].as_str().unwrap();
    let [lo, hi] = gaze;
    let numpy = pair(&result["ci95"]);
    eprintln!(
        "{name}: gaze [{lo:.6}, {hi:.6}], numpy [{:.6}, {:.6}]",
        numpy[0], numpy[1]
    );
    assert!(
        (numpy[0] - lo).abs() <= 1e-12 && (numpy[1] - hi).abs() <= 1e-12,
        "{name}: gaze [{lo}, {hi}], numpy {numpy:?}"
    );
    assert!(
        (result["point"].as_f64().unwrap() - point).abs() <= 1e-12,
        "{name}: {result}"
    );
    // Each plausible mistake gives another answer, so the agreement above rules it out.
    for (mistake, wrong) in result["wrong"].as_object().unwrap() {
        let [wlo, whi] = pair(wrong);
        assert!(
            (wlo - lo).abs().max((whi - hi).abs()) > 1e-12,
            "{name}: {mistake} gives gaze's interval too: the check cannot tell them apart"
        );
    }
    // Skewed data: the percentile interval leans the way the resample means are skewed,
    // where a mean ± 1.96 standard errors, or an interval collapsed onto the mean, would not.
    assert!(lo < point && point < hi, "{name}: [{lo}, {hi}] and {point}");
    let (below, above) = (point - lo, hi - point);
    let skewness = result["skewness"].as_f64().unwrap();
    eprintln!(
        "{name}: {below:.6} below the point, {above:.6} above; resample means' skewness \
         {skewness:.3}"
    );
    assert!(
        skewness.abs() > 0.05
            && (above - below) * skewness > 0.0
            && (above - below).abs() > 0.01 * (hi - lo),
        "{name}: [{lo}, {hi}] does not lean from {point} as the skewness {skewness} says"
    );
    // numpy's own random numbers give nearly the same interval (Monte Carlo error only).
    let own = pair(&result["own_draws_ci95"]);
    assert!(
        (own[0] - lo).abs() < 0.1 * (hi - lo) && (own[1] - hi).abs() < 0.1 * (hi - lo),
        "{name}: numpy's own draws give {own:?}, gaze [{lo}, {hi}]"
    );
    // Each value drawn about `samples` times (one draw per value per resample), within five
    // standard deviations of the binomial count.
    for counts in result["drawn"].as_array().unwrap() {
        for (i, c) in counts.as_array().unwrap().iter().enumerate() {
            let c = c.as_f64().unwrap();
            assert!(
                (c - samples as f64).abs() < 5.0 * (samples as f64).sqrt(),
                "{name}: value {i} drawn {c} times in {samples} resamples"
            );
        }
    }
}

#[test]
fn the_bootstrap_agrees_with_numpy_on_the_same_resamples() {
    let dir = tempfile::tempdir().unwrap();

    // Real values at full precision (rounded ones make many resample means equal, and ties
    // would hide the differences between percentile definitions): the per-seed APE RMSE of
    // analysis/rail/compare/runs.csv, seeds 1 to 14. Their differences are right-skewed (a few
    // seeds where active gaze does much worse). The active side is listed in another order
    // than the baseline: gaze pairs by seed, and so must numpy.
    let baseline = runs(
        1..=14,
        &[
            0.01532904071493589,
            0.007646372912366696,
            0.005173187448375923,
            0.008144279194118162,
            0.005135148469577158,
            0.005326115216642007,
            0.006623433884973313,
            0.02042549824354844,
            0.01284438724067128,
            0.0070278351646273825,
            0.003853643032957203,
            0.010568063327766539,
            0.00421550614765169,
            0.014829837097551415,
        ],
    );
    let mut active = runs(
        1..=14,
        &[
            0.022099738936269934,
            0.0060464846649615584,
            0.03707449040628375,
            0.037687056441043205,
            0.016725043852098623,
            0.00722868976901011,
            0.017772303611951756,
            0.014333686689689422,
            0.014602435220046221,
            0.009296181294152302,
            0.013139964964454486,
            0.022401700626040372,
            0.014456937917426999,
            0.037815008538671466,
        ],
    );
    active.reverse();
    let options = BootstrapOptions::default();
    let paired = compare_metrics(&baseline, &active, METRICS, options);
    assert_eq!(paired.pairing, Pairing::Seed);
    let paired_indices = resample_indices(&[14], options);
    assert_eq!(paired_indices.len(), options.samples);

    // Unpaired: other seeds on each side, of different counts: rail-euroc's baseline APE of
    // seeds 1 to 11 (skewed: runs that lose track end far off) against its active APE of
    // seeds 12 to 20 (analysis/rail-euroc/compare/runs.csv).
    let baseline_u = runs(
        1..=11,
        &[
            0.7885869583433662,
            0.5563042539913267,
            1.5671668934355554,
            0.4795540532694109,
            1.1466490927645296,
            0.5693949982710486,
            0.49544809435815207,
            1.6774197485766635,
            0.1732341644519064,
            0.8217198771788619,
            0.30859573680852276,
        ],
    );
    let active_u = runs(
        12..=20,
        &[
            0.05189129577547123,
            0.038072192981090734,
            0.06288238419231888,
            0.0434542158144994,
            0.02229851362779342,
            0.04386757693569678,
            0.06145950438624928,
            0.05749105328069578,
            0.058779696906474756,
        ],
    );
    let unpaired_options = BootstrapOptions {
        samples: 8000,
        seed: 11,
    };
    let unpaired = compare_metrics(&baseline_u, &active_u, METRICS, unpaired_options);
    assert_eq!(unpaired.pairing, Pairing::None);
    let unpaired_indices = resample_indices(&[9, 11], unpaired_options);

    // One side's interval (as the sweep's plots draw it): the baseline's final error of
    // analysis/rail-model, seeds 1 to 17, one far outlier among them.
    let final_error = [
        0.1404403772426803,
        0.021401944658568584,
        0.011730365873571881,
        0.03321281145974499,
        0.05353172335292632,
        0.01963682826072965,
        0.033341201388776096,
        0.012014925391360677,
        0.04957093757693813,
        0.055446872858019774,
        0.021043575906807818,
        0.022342185383540932,
        0.022321843870349082,
        0.024299719784739823,
        0.025869274036685683,
        0.018929444843468677,
        0.05586283355212234,
    ];
    let mean_options = BootstrapOptions {
        samples: 5000,
        seed: 42,
    };
    let side = mean_ci95(&final_error, mean_options).expect("an interval");
    let mean_indices = resample_indices(&[17], mean_options);

    let results = numpy(
        dir.path(),
        vec![
            json!({"name": "paired", "kind": "paired", "baseline": pairs(&baseline),
                   "active": pairs(&active), "indices": paired_indices}),
            json!({"name": "unpaired", "kind": "unpaired", "baseline": pairs(&baseline_u),
                   "active": pairs(&active_u), "indices": unpaired_indices}),
            json!({"name": "one side", "kind": "mean", "values": final_error,
                   "indices": mean_indices}),
        ],
    );
    let (ci, point) = interval(&paired);
    check(&results[0], ci, point, options.samples);
    let (ci, point) = interval(&unpaired);
    check(&results[1], ci, point, unpaired_options.samples);
    let mean = final_error.iter().sum::<f64>() / final_error.len() as f64;
    check(&results[2], side, mean, mean_options.samples);
}
