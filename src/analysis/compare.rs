//! Baseline against active: every run metric per side (mean ± sample std, n), the
//! difference of the means (active − baseline) with a 95 % percentile-bootstrap interval,
//! and overlay plots (baseline faint, as in the report's figures 4.51–4.74).
//!
//! Pairing: the same seed gives the same scene and noise on both sides, so when both sides
//! hold the same seeds, once each, the runs are paired by seed and the bootstrap resamples
//! the per-seed differences; otherwise the sides are resampled independently. The bootstrap
//! is seeded, so the same inputs give the same interval. With fewer than two runs (pairs) a
//! side has no spread and no interval is given.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use rand::{RngExt as _, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::AnalysisError;
use super::metrics::{RunAnalysis, RunSummary};
use super::plot::{Figure, Line, Panel};
use super::report::{ACTIVE, BASELINE};
use super::table::{Table, Values};
use crate::plan::Side;

/// The recordings a side names: a file, or every `*.mcap` in a directory (sorted).
pub fn recordings(path: &Path) -> Result<Vec<PathBuf>, AnalysisError> {
    let input = |reason: String| AnalysisError::Input {
        path: path.to_path_buf(),
        reason,
    };
    let meta = std::fs::metadata(path).map_err(|e| input(format!("cannot read: {e}")))?;
    if meta.is_file() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| input(format!("cannot list the directory: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "mcap") && p.is_file())
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(input(
            "the directory holds no .mcap recordings (hint: `gaze run EXPERIMENT --gaze both \
             --repeat N --out DIR` writes a set)"
                .to_string(),
        ));
    }
    Ok(files)
}

/// One metric of a run, by name (of a rail run's summary unless `T` says otherwise).
pub struct Metric<T = RunSummary> {
    pub name: &'static str,
    /// `ln …` for a logarithm (no relative difference is given for one).
    pub unit: &'static str,
    /// Whether smaller is better (for the wording of the table only).
    pub lower_is_better: bool,
    pub value: fn(&T) -> Option<f64>,
}

/// What a compared run must say about itself: its seed (for the pairing) and its name.
pub trait Compared {
    fn seed(&self) -> Option<u64>;
    fn name(&self) -> String;
}

impl Compared for RunSummary {
    fn seed(&self) -> Option<u64> {
        self.run.seed
    }

    fn name(&self) -> String {
        self.run.path.clone()
    }
}

fn rpe_rmse(s: &RunSummary, delta_m: f64) -> Option<f64> {
    s.trajectory
        .rpe
        .iter()
        .find(|r| r.delta_m == delta_m)
        .and_then(|r| r.statistics.map(|s| s.rmse))
}

/// The metrics compared, in table order.
pub const METRICS: &[Metric] = &[
    Metric {
        name: "ape_rmse",
        unit: "m",
        lower_is_better: true,
        value: |s| Some(s.trajectory.ape.rmse),
    },
    Metric {
        name: "ape_max",
        unit: "m",
        lower_is_better: true,
        value: |s| Some(s.trajectory.ape.max),
    },
    Metric {
        name: "final_error",
        unit: "m",
        lower_is_better: true,
        value: |s| Some(s.trajectory.final_drift.end_error_m),
    },
    Metric {
        name: "final_error_of_distance",
        unit: "%",
        lower_is_better: true,
        value: |s| s.trajectory.final_drift_percent_of_distance,
    },
    Metric {
        name: "rpe_rmse_1m",
        unit: "m",
        lower_is_better: true,
        value: |s| rpe_rmse(s, 1.0),
    },
    Metric {
        name: "lost_intervals",
        unit: "",
        lower_is_better: true,
        value: |s| Some(s.tracking.lost_intervals as f64),
    },
    Metric {
        name: "lost_time",
        unit: "s",
        lower_is_better: true,
        value: |s| Some(s.tracking.lost_s),
    },
    Metric {
        name: "tracked_mean",
        unit: "features",
        lower_is_better: false,
        value: |s| s.features.as_ref().map(|f| f.mean),
    },
    Metric {
        name: "tracked_min",
        unit: "features",
        lower_is_better: false,
        value: |s| s.features.as_ref().map(|f| f.min as f64),
    },
    Metric {
        name: "frames_below_threshold",
        unit: "%",
        lower_is_better: true,
        value: |s| s.features.as_ref().map(|f| 100.0 * f.share_below),
    },
    Metric {
        name: "tracks_lost_per_s",
        unit: "1/s",
        lower_is_better: true,
        value: |s| s.front_end.as_ref().map(|f| f.tracks_lost_per_s),
    },
    Metric {
        name: "track_error_p50",
        unit: "px",
        lower_is_better: true,
        value: |s| {
            s.front_end
                .as_ref()
                .and_then(|f| f.track_error_px.map(|e| e.p50))
        },
    },
    Metric {
        name: "occlusion_tracks",
        unit: "%",
        lower_is_better: true,
        value: |s| {
            s.view
                .and_then(|v| v.occlusion_share)
                .map(|share| 100.0 * share)
        },
    },
    Metric {
        name: "coverage_mean",
        unit: "ln rad²",
        lower_is_better: false,
        value: |s| s.view.and_then(|v| v.coverage_mean),
    },
    Metric {
        name: "pose_information_mean",
        unit: "ln σ⁻²",
        lower_is_better: false,
        value: |s| s.view.and_then(|v| v.pose_information_mean),
    },
    Metric {
        name: "position_information_mean",
        unit: "ln σ⁻²",
        lower_is_better: false,
        value: |s| s.view.and_then(|v| v.position_information_mean),
    },
    Metric {
        name: "score_mean",
        unit: "S",
        lower_is_better: false,
        value: |s| s.score.map(|m| m.mean),
    },
    Metric {
        name: "pan_travel",
        unit: "rad",
        lower_is_better: true,
        value: |s| Some(s.pan.travel_rad),
    },
    Metric {
        name: "tilt_travel",
        unit: "rad",
        lower_is_better: true,
        value: |s| Some(s.tilt.travel_rad),
    },
];

/// Mean, sample standard deviation (n − 1; `None` for one value) and count.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct SideStats {
    pub mean: f64,
    pub std: Option<f64>,
    pub n: usize,
}

impl SideStats {
    fn of(values: &[f64]) -> Option<SideStats> {
        let n = values.len();
        if n == 0 {
            return None;
        }
        let mean = values.iter().sum::<f64>() / n as f64;
        let std = (n > 1).then(|| {
            (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        });
        Some(SideStats { mean, std, n })
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Pairing {
    /// Paired by seed: the bootstrap resamples per-seed differences.
    Seed,
    /// Independent samples.
    None,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MetricComparison {
    pub metric: &'static str,
    pub unit: &'static str,
    pub lower_is_better: bool,
    pub baseline: Option<SideStats>,
    pub active: Option<SideStats>,
    /// Mean of active − mean of baseline.
    pub difference: Option<f64>,
    /// 95 % percentile-bootstrap interval of `difference`.
    pub ci95: Option<[f64; 2]>,
    /// `difference` relative to the baseline mean, %; none for a logarithm (unit `ln …`),
    /// whose difference is already relative: `e^difference` is the ratio.
    pub relative_percent: Option<f64>,
}

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Comparison {
    pub baseline_runs: Vec<String>,
    pub active_runs: Vec<String>,
    pub pairing: Pairing,
    pub bootstrap_samples: usize,
    pub bootstrap_seed: u64,
    pub metrics: Vec<MetricComparison>,
}

/// How the bootstrap runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BootstrapOptions {
    pub samples: usize,
    pub seed: u64,
}

impl Default for BootstrapOptions {
    fn default() -> Self {
        BootstrapOptions {
            samples: 10_000,
            seed: 0,
        }
    }
}

/// The pairing of the two sides: by seed when both hold the same seeds once each.
fn pairing<T: Compared>(baseline: &[T], active: &[T]) -> Pairing {
    let seeds = |side: &[T]| -> Option<BTreeSet<u64>> {
        let set: BTreeSet<u64> = side.iter().map(|s| s.seed()).collect::<Option<_>>()?;
        (set.len() == side.len()).then_some(set)
    };
    match (seeds(baseline), seeds(active)) {
        (Some(b), Some(a)) if a == b && a.len() > 1 => Pairing::Seed,
        _ => Pairing::None,
    }
}

/// The `q` quantile (0–1) of sorted values, interpolated linearly (numpy's default).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    let h = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// One resample of `n` values: `n` indices into them, drawn with replacement.
fn draw(n: usize, rng: &mut ChaCha8Rng) -> impl Iterator<Item = usize> + '_ {
    (0..n).map(move |_| rng.random_range(0..n))
}

fn resampled_mean(v: &[f64], rng: &mut ChaCha8Rng) -> f64 {
    draw(v.len(), rng).map(|i| v[i]).sum::<f64>() / v.len() as f64
}

/// The resamples the bootstrap draws with `options`: for each of `options.samples`
/// resamples, one list of indices per entry of `lengths` (that side's number of values),
/// drawn in that order. [`mean_ci95`] and the paired comparison draw one side, `[pairs]`
/// (the pairs in the baseline's order); the unpaired comparison draws `[active, baseline]`.
/// The bootstrap draws through the same code, so a test can recompute its interval from
/// the very same resamples with an implementation of its own (`tests/bootstrap.rs`).
pub fn resample_indices(lengths: &[usize], options: BootstrapOptions) -> Vec<Vec<Vec<usize>>> {
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    (0..options.samples)
        .map(|_| {
            lengths
                .iter()
                .map(|&n| draw(n, &mut rng).collect())
                .collect()
        })
        .collect()
}

/// 95 % percentile-bootstrap interval of the mean of `values` (one side's spread, as the
/// sweep's plots draw it), resampled as [`compare`] resamples; `None` for fewer than two.
pub fn mean_ci95(values: &[f64], options: BootstrapOptions) -> Option<[f64; 2]> {
    if values.len() < 2 || options.samples == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut means: Vec<f64> = (0..options.samples)
        .map(|_| resampled_mean(values, &mut rng))
        .collect();
    means.sort_by(f64::total_cmp);
    Some([quantile(&means, 0.025), quantile(&means, 0.975)])
}

/// 95 % percentile-bootstrap interval of mean(active) − mean(baseline).
fn bootstrap(
    baseline: &[f64],
    active: &[f64],
    paired: bool,
    options: BootstrapOptions,
) -> Option<[f64; 2]> {
    if baseline.len() < 2 || active.len() < 2 || options.samples == 0 {
        return None;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(options.seed);
    let mut means: Vec<f64> = if paired {
        let d: Vec<f64> = active.iter().zip(baseline).map(|(a, b)| a - b).collect();
        (0..options.samples)
            .map(|_| resampled_mean(&d, &mut rng))
            .collect()
    } else {
        (0..options.samples)
            .map(|_| resampled_mean(active, &mut rng) - resampled_mean(baseline, &mut rng))
            .collect()
    };
    means.sort_by(f64::total_cmp);
    Some([quantile(&means, 0.025), quantile(&means, 0.975)])
}

/// Compares the run summaries of two sides.
pub fn compare(
    baseline: &[RunSummary],
    active: &[RunSummary],
    options: BootstrapOptions,
) -> Comparison {
    compare_metrics(baseline, active, METRICS, options)
}

/// Compares two sides of any kind of run on `metrics` (as [`compare`] does a rail run's).
pub fn compare_metrics<T: Compared>(
    baseline: &[T],
    active: &[T],
    metrics: &'static [Metric<T>],
    options: BootstrapOptions,
) -> Comparison {
    let pairing = pairing(baseline, active);
    // Paired: put the active side in the baseline's seed order.
    let active_ordered: Vec<&T> = match pairing {
        Pairing::Seed => baseline
            .iter()
            .map(|b| {
                active
                    .iter()
                    .find(|a| a.seed() == b.seed())
                    .expect("paired sides hold the same seeds")
            })
            .collect(),
        Pairing::None => active.iter().collect(),
    };
    let metrics = metrics
        .iter()
        .map(|m| {
            let values = |side: &[&T]| -> Vec<Option<f64>> {
                side.iter()
                    .map(|s| (m.value)(s).filter(|v| v.is_finite()))
                    .collect()
            };
            let b = values(&baseline.iter().collect::<Vec<_>>());
            let a = values(&active_ordered);
            // Pairs need both values; unpaired sides use what each has.
            let (b, a): (Vec<f64>, Vec<f64>) = if pairing == Pairing::Seed {
                b.iter()
                    .zip(&a)
                    .filter_map(|(b, a)| Some(((*b)?, (*a)?)))
                    .unzip()
            } else {
                (
                    b.into_iter().flatten().collect(),
                    a.into_iter().flatten().collect(),
                )
            };
            let (sb, sa) = (SideStats::of(&b), SideStats::of(&a));
            let difference = sb.zip(sa).map(|(sb, sa)| sa.mean - sb.mean);
            MetricComparison {
                metric: m.name,
                unit: m.unit,
                lower_is_better: m.lower_is_better,
                baseline: sb,
                active: sa,
                difference,
                ci95: bootstrap(&b, &a, pairing == Pairing::Seed, options),
                relative_percent: difference
                    .zip(sb)
                    .filter(|(_, sb)| sb.mean != 0.0 && !m.unit.starts_with("ln "))
                    .map(|(d, sb)| 100.0 * d / sb.mean.abs()),
            }
        })
        .collect();
    Comparison {
        baseline_runs: baseline.iter().map(Compared::name).collect(),
        active_runs: active.iter().map(Compared::name).collect(),
        pairing,
        bootstrap_samples: options.samples,
        bootstrap_seed: options.seed,
        metrics,
    }
}

/// One row per run, one column per metric (plus side, path and seed).
pub fn runs_table(baseline: &[RunSummary], active: &[RunSummary]) -> Table {
    let runs: Vec<(Side, &RunSummary)> = baseline
        .iter()
        .map(|s| (Side::Baseline, s))
        .chain(active.iter().map(|s| (Side::Active, s)))
        .collect();
    let mut columns = vec![
        (
            "side".to_string(),
            Values::Text(
                runs.iter()
                    .map(|(side, _)| Some(side.to_string()))
                    .collect(),
            ),
        ),
        (
            "recording".to_string(),
            Values::Text(runs.iter().map(|(_, s)| Some(s.run.path.clone())).collect()),
        ),
        (
            "seed".to_string(),
            Values::U64(runs.iter().map(|(_, s)| s.run.seed).collect()),
        ),
    ];
    for m in METRICS {
        let name = if m.unit.is_empty() || m.unit == "features" || m.unit == "S" {
            m.name.to_string()
        } else {
            format!(
                "{}_{}",
                m.name,
                if m.unit == "%" { "percent" } else { m.unit }
            )
        };
        columns.push((
            name,
            Values::F64(runs.iter().map(|(_, s)| (m.value)(s)).collect()),
        ));
    }
    Table { columns }
}

fn fmt_stats(s: Option<SideStats>) -> String {
    match s {
        None => "–".into(),
        Some(SideStats {
            mean,
            std: Some(std),
            n,
        }) => format!("{mean:.4} ± {std:.4} (n={n})"),
        Some(SideStats { mean, std: None, n }) => format!("{mean:.4} (n={n})"),
    }
}

/// The comparison as a Markdown table.
pub fn markdown(c: &Comparison, plots: &[(&str, String)]) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let _ = writeln!(md, "# Baseline (gaze off) vs active (gaze on)\n");
    md.push_str(&markdown_table(c));
    if !plots.is_empty() {
        let _ = writeln!(md, "\n## Plots\n");
        for (name, title) in plots {
            let _ = writeln!(md, "![{title}](plots/{name}.png)\n");
        }
    }
    md
}

/// The comparison's sentence and table, without a heading (a sweep's summary has one per
/// cell).
pub fn markdown_table(c: &Comparison) -> String {
    use std::fmt::Write as _;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "{} baseline and {} active runs; {}. Difference = active − baseline, with a 95 % \
         percentile-bootstrap interval ({} resamples, seed {}). Spread: sample standard \
         deviation.\n",
        c.baseline_runs.len(),
        c.active_runs.len(),
        match c.pairing {
            Pairing::Seed => "paired by seed",
            Pairing::None => "unpaired",
        },
        c.bootstrap_samples,
        c.bootstrap_seed
    );
    let _ = writeln!(
        md,
        "| metric | unit | baseline | active | difference | 95 % CI | change |\n|---|---|---|---|---|---|---|"
    );
    for m in &c.metrics {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            m.metric,
            m.unit,
            fmt_stats(m.baseline),
            fmt_stats(m.active),
            m.difference.map_or("–".into(), |d| format!("{d:+.4}")),
            m.ci95
                .map_or("–".into(), |[lo, hi]| format!("[{lo:+.4}, {hi:+.4}]")),
            m.relative_percent
                .map_or("–".into(), |p| format!("{p:+.1} %")),
        );
    }
    md
}

/// The overlay figures: S over stroke distance, VO error over time, tracked features over
/// time. Each run is a line; baseline runs faint, active runs bold (faint too when there
/// are many, with the side's mean bold on top).
pub fn overlay_figures(
    baseline: &[RunAnalysis],
    active: &[RunAnalysis],
) -> Vec<(&'static str, Figure)> {
    type Pick = fn(&super::metrics::FrameRow) -> (f64, Option<f64>);
    let panels: [(&str, &str, &str, &str, Pick); 3] = [
        (
            "score_over_stroke",
            "S over stroke distance",
            "distance travelled [m]",
            "S",
            |r| (r.stroke_m, r.score),
        ),
        (
            "error",
            "VO base error over time",
            "time [s]",
            "error [m]",
            |r| (r.t_s, r.vo_error_m),
        ),
        (
            "features",
            "Tracked features per frame",
            "time [s]",
            "features",
            |r| (r.t_s, r.tracked.map(|n| n as f64)),
        ),
    ];
    panels
        .iter()
        .map(|&(stem, title, x, y, pick)| {
            let mut panel = Panel::new(title, x, y);
            for (side, runs, color) in [
                (Side::Baseline, baseline, BASELINE),
                (Side::Active, active, ACTIVE),
            ] {
                let many = runs.len() > 1;
                for (k, run) in runs.iter().enumerate() {
                    let points = run
                        .frames
                        .iter()
                        .map(|r| {
                            let (x, y) = pick(r);
                            (x, y.unwrap_or(f64::NAN))
                        })
                        .collect();
                    let label = if k == 0 && !many {
                        format!("{side} (gaze {})", side.switch())
                    } else {
                        String::new()
                    };
                    let mut line = Line::new(&label, points, color);
                    if many || side == Side::Baseline {
                        line = line.faint();
                    }
                    panel.lines.push(line);
                }
                if many && let Some(mean) = mean_curve(runs, pick) {
                    let mut line =
                        Line::new(format!("{side} mean of {} runs", runs.len()), mean, color);
                    if side == Side::Baseline {
                        line = line.dashed();
                    }
                    panel.lines.push(line);
                }
            }
            let mut figure =
                Figure::new(format!("Baseline (gaze off) vs active (gaze on): {title}"));
            figure.panels.push(panel);
            (stem, figure)
        })
        .collect()
}

/// The mean over runs, frame by frame (runs of one experiment share the frame clock); only
/// as many frames as the shortest run, and `None` unless every run has a value at a frame
/// (the frame's x is the first run's).
fn mean_curve(
    runs: &[RunAnalysis],
    pick: fn(&super::metrics::FrameRow) -> (f64, Option<f64>),
) -> Option<Vec<(f64, f64)>> {
    let n = runs.iter().map(|r| r.frames.len()).min()?;
    let points = (0..n)
        .map(|i| {
            let x = pick(&runs[0].frames[i]).0;
            let ys: Option<Vec<f64>> = runs.iter().map(|r| pick(&r.frames[i]).1).collect();
            (x, ys.map_or(f64::NAN, |ys| mean(&ys)))
        })
        .collect();
    Some(points)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_like_numpy() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile(&v, 0.0), 1.0);
        assert_eq!(quantile(&v, 1.0), 4.0);
        assert!((quantile(&v, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&v, 0.025) - 1.075).abs() < 1e-12);
    }

    #[test]
    fn the_bootstrap_covers_a_clear_difference_and_is_repeatable() {
        let baseline = [1.0, 1.2, 0.9, 1.1, 1.05, 0.95, 1.0, 1.15];
        let active: Vec<f64> = baseline.iter().map(|b| b - 0.5 + 0.01 * b).collect();
        let o = BootstrapOptions::default();
        let [lo, hi] = bootstrap(&baseline, &active, true, o).unwrap();
        let d = mean(&active) - mean(&baseline);
        assert!(lo <= d && d <= hi, "{lo} {d} {hi}");
        assert!(hi < 0.0, "a clear improvement excludes zero: [{lo}, {hi}]");
        // Pairing removes the between-seed spread: the paired interval is narrower.
        let [ulo, uhi] = bootstrap(&baseline, &active, false, o).unwrap();
        assert!(
            hi - lo < (uhi - ulo) / 5.0,
            "[{lo}, {hi}] vs [{ulo}, {uhi}]"
        );
        assert_eq!(bootstrap(&baseline, &active, true, o), Some([lo, hi]));
        assert_eq!(bootstrap(&baseline[..1], &active[..1], true, o), None);
    }

    #[test]
    fn the_bootstrap_of_no_difference_straddles_zero() {
        let baseline = [0.3, 0.5, 0.2, 0.6, 0.4, 0.45, 0.35, 0.55, 0.25, 0.5];
        let active = [0.5, 0.3, 0.4, 0.2, 0.6, 0.35, 0.45, 0.25, 0.55, 0.4];
        let [lo, hi] = bootstrap(&baseline, &active, false, BootstrapOptions::default()).unwrap();
        assert!(lo < 0.0 && hi > 0.0, "[{lo}, {hi}]");
    }

    /// A difference of logarithms is already relative: no percentage is given for one.
    #[test]
    fn a_logarithm_has_no_relative_difference() {
        struct Run(u64, f64);
        impl Compared for Run {
            fn seed(&self) -> Option<u64> {
                Some(self.0)
            }
            fn name(&self) -> String {
                format!("run {}", self.0)
            }
        }
        static LINEAR_AND_LOG: [Metric<Run>; 2] = [
            Metric {
                name: "linear",
                unit: "m",
                lower_is_better: true,
                value: |r| Some(r.1),
            },
            Metric {
                name: "log",
                unit: "ln rad²",
                lower_is_better: false,
                value: |r| Some(r.1),
            },
        ];
        let baseline = [Run(1, -2.0), Run(2, -2.2)];
        let active = [Run(1, -1.0), Run(2, -1.1)];
        let c = compare_metrics(
            &baseline,
            &active,
            &LINEAR_AND_LOG,
            BootstrapOptions::default(),
        );
        let relative = |i: usize| c.metrics[i].relative_percent;
        assert!((relative(0).unwrap() - 100.0 * 1.05 / 2.1).abs() < 1e-9);
        assert_eq!(relative(1), None);
        assert!((c.metrics[1].difference.unwrap() - 1.05).abs() < 1e-12);
    }

    #[test]
    fn sample_std_uses_n_minus_one() {
        let s = SideStats::of(&[1.0, 3.0]).unwrap();
        assert_eq!(s.mean, 2.0);
        assert!((s.std.unwrap() - 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(SideStats::of(&[5.0]).unwrap().std, None);
        assert_eq!(SideStats::of(&[]), None);
    }

    #[test]
    fn an_empty_directory_is_refused_with_a_hint() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("notes.txt"), "x").unwrap();
        let e = recordings(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("no .mcap recordings") && e.contains("--repeat"),
            "{e}"
        );
        std::fs::write(dir.path().join("b.mcap"), "").unwrap();
        std::fs::write(dir.path().join("a.mcap"), "").unwrap();
        let files = recordings(dir.path()).unwrap();
        assert_eq!(
            files,
            vec![dir.path().join("a.mcap"), dir.path().join("b.mcap")]
        );
    }
}
