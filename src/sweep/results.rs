//! A sweep's results: every task's result file read back, one table row per task
//! (`results.parquet`, `results.csv`), per cell the baseline-vs-active comparison of `gaze
//! compare` (`summary.md`, `summary.json`), and plots of each main metric against each
//! numeric grid key, one line per side with its 95 % interval band (`plots/`).
//!
//! Invariants: the table has one row per task of the plan, in task order, whether or not it
//! ran (`status` is `ok`, `failed` or `missing`); a result whose config hash is not its
//! task's is stale and counts as missing. The metric columns are [`METRICS`]' names and
//! values, from the same run summaries `gaze compare` computes them from; a cell's comparison
//! takes its runs in the order `gaze compare` would read them from the cell's directory (by
//! file name) with the default bootstrap, so the numbers are those of `gaze compare
//! DIR/runs/cell-NNN DIR/runs/cell-NNN`. A band is the 95 % percentile-bootstrap interval of
//! the side's mean over seeds. A study sweep's rows carry the study's summary metrics
//! (`STUDY_METRICS`: S, settling, overshoot, joint speeds, final angles) and its base speed,
//! and it is compared per cell and speed, with the speed a plot axis of its own.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::task::{Status, TaskResult, read_result};
use super::{Kind, SweepError, SweepPlan, Task, write_file};
use crate::analysis::compare::{
    BootstrapOptions, Compared, Comparison, METRICS, Metric, compare, compare_metrics,
    markdown_table, mean_ci95,
};
use crate::analysis::metrics::RunSummary;
use crate::analysis::plot::{Figure, Line, Panel, render_png};
use crate::analysis::report::{ACTIVE, BASELINE};
use crate::analysis::table::{Table, Values};
use crate::plan::Side;

/// The metrics plotted against each swept parameter: a rail sweep's, a study sweep's.
pub(crate) const PLOTTED: [&str; 4] = ["ape_rmse", "final_error", "lost_time", "tracked_mean"];
pub(crate) const STUDY_PLOTTED: [&str; 4] = [
    "score_mean",
    "score_stroke",
    "settling_pan",
    "overshoot_pan",
];

/// The pseudo-key of a study's base speed (a column, and a plot axis when a study has more
/// than one).
pub(crate) const BASE_SPEED: &str = "base_speed_m_s";

/// A study run as compared: its seed, its recording and its summary (JSON).
pub(crate) struct StudyRun {
    pub seed: u64,
    pub recording: String,
    pub summary: serde_json::Value,
}

impl Compared for StudyRun {
    fn seed(&self) -> Option<u64> {
        Some(self.seed)
    }

    fn name(&self) -> String {
        self.recording.clone()
    }
}

fn at(run: &StudyRun, pointer: &str) -> Option<f64> {
    run.summary
        .pointer(pointer)
        .and_then(serde_json::Value::as_f64)
}

/// A study run's metrics, from its summary (`gaze run STUDY --json`'s names in brackets).
pub(crate) const STUDY_METRICS: &[Metric<StudyRun>] = &[
    Metric {
        name: "score_final",
        unit: "S",
        lower_is_better: false,
        value: |r| at(r, "/score/final"),
    },
    Metric {
        name: "score_mean",
        unit: "S",
        lower_is_better: false,
        value: |r| at(r, "/score/mean"),
    },
    Metric {
        name: "score_stroke",
        unit: "S",
        lower_is_better: false,
        value: |r| at(r, "/score/mean_over_stroke"),
    },
    Metric {
        name: "settling_pan",
        unit: "s",
        lower_is_better: true,
        value: |r| at(r, "/settling_time_s/pan"),
    },
    Metric {
        name: "settling_tilt",
        unit: "s",
        lower_is_better: true,
        value: |r| at(r, "/settling_time_s/tilt"),
    },
    Metric {
        name: "overshoot_pan",
        unit: "",
        lower_is_better: true,
        value: |r| at(r, "/overshoot_frac/pan"),
    },
    Metric {
        name: "overshoot_tilt",
        unit: "",
        lower_is_better: true,
        value: |r| at(r, "/overshoot_frac/tilt"),
    },
    Metric {
        name: "max_speed_pan",
        unit: "rad/s",
        lower_is_better: true,
        value: |r| at(r, "/max_speed_rad_s/pan"),
    },
    Metric {
        name: "max_speed_tilt",
        unit: "rad/s",
        lower_is_better: true,
        value: |r| at(r, "/max_speed_rad_s/tilt"),
    },
    Metric {
        name: "final_pan",
        unit: "rad",
        lower_is_better: false,
        value: |r| at(r, "/final/pan_rad"),
    },
    Metric {
        name: "final_tilt",
        unit: "rad",
        lower_is_better: false,
        value: |r| at(r, "/final/tilt_rad"),
    },
];

/// A finished study task as a compared run.
fn study_run(task: &Task, result: &TaskResult) -> Option<StudyRun> {
    Some(StudyRun {
        seed: task.seed,
        recording: task.output.display().to_string(),
        summary: result.study.clone()?,
    })
}

/// The metric columns of a kind of sweep: (name, unit).
fn metric_names(kind: Kind) -> Vec<(&'static str, &'static str)> {
    match kind {
        Kind::Rail | Kind::Reprocess => METRICS.iter().map(|m| (m.name, m.unit)).collect(),
        Kind::Study => STUDY_METRICS.iter().map(|m| (m.name, m.unit)).collect(),
    }
}

/// A finished task's value of the metric `name`.
fn metric_value(kind: Kind, task: &Task, result: &TaskResult, name: &str) -> Option<f64> {
    match kind {
        Kind::Rail | Kind::Reprocess => {
            let m = METRICS.iter().find(|m| m.name == name)?;
            (m.value)(result.summary.as_ref()?)
        }
        Kind::Study => {
            let m = STUDY_METRICS.iter().find(|m| m.name == name)?;
            (m.value)(&study_run(task, result)?)
        }
    }
}

/// Every task's result, if it has a current one.
#[derive(Clone, Debug)]
pub struct Collected {
    /// By task index.
    pub results: Vec<Option<TaskResult>>,
}

impl Collected {
    pub fn missing(&self) -> Vec<usize> {
        self.indices(|r| r.is_none())
    }

    pub fn failed(&self) -> Vec<usize> {
        self.indices(|r| r.is_some_and(|r| r.status == Status::Failed))
    }

    pub fn ok(&self) -> usize {
        self.results
            .iter()
            .filter(|r| r.as_ref().is_some_and(|r| r.status == Status::Ok))
            .count()
    }

    fn indices(&self, pick: impl Fn(Option<&TaskResult>) -> bool) -> Vec<usize> {
        (0..self.results.len())
            .filter(|&i| pick(self.results[i].as_ref()))
            .collect()
    }
}

/// Reads every task's result in `dir`; a stale one (another config hash) is missing.
pub fn collect(dir: &Path, plan: &SweepPlan) -> Collected {
    let results = plan
        .tasks
        .iter()
        .map(|task| read_result(dir, task).filter(|r| r.config_hash == task.config_hash))
        .collect();
    Collected { results }
}

/// One row per task (module doc).
pub fn table(plan: &SweepPlan, collected: &Collected) -> Table {
    let tasks = &plan.tasks;
    let result = |i: usize| collected.results[i].as_ref();
    let mut columns = vec![(
        "cell".to_string(),
        Values::U64(tasks.iter().map(|t| Some(t.cell as u64)).collect()),
    )];
    for key in &plan.info.keys {
        let values: Vec<Option<&serde_json::Value>> =
            tasks.iter().map(|t| t.parameters.get(key)).collect();
        columns.push((key.clone(), parameter_column(&values)));
    }
    if plan.info.kind == Kind::Study {
        columns.push((
            BASE_SPEED.to_string(),
            Values::F64(tasks.iter().map(|t| t.base_speed_m_s).collect()),
        ));
    }
    columns.extend([
        (
            "seed".to_string(),
            Values::U64(tasks.iter().map(|t| Some(t.seed)).collect()),
        ),
        (
            "gaze".to_string(),
            Values::Text(
                tasks
                    .iter()
                    .map(|t| Some(t.side.switch().to_string()))
                    .collect(),
            ),
        ),
        (
            "config_hash".to_string(),
            Values::Text(tasks.iter().map(|t| Some(t.config_hash.clone())).collect()),
        ),
        (
            "status".to_string(),
            Values::Text(
                (0..tasks.len())
                    .map(|i| Some(result(i).map_or("missing", |r| r.status.name()).to_string()))
                    .collect(),
            ),
        ),
        (
            "error".to_string(),
            Values::Text(
                (0..tasks.len())
                    .map(|i| result(i).and_then(|r| r.error.clone()))
                    .collect(),
            ),
        ),
    ]);
    for (name, _) in metric_names(plan.info.kind) {
        let values = tasks
            .iter()
            .map(|t| metric_value(plan.info.kind, t, result(t.index)?, name))
            .collect();
        columns.push((name.to_string(), Values::F64(values)));
    }
    columns.extend([
        (
            "wall_time_s".to_string(),
            Values::F64(
                (0..tasks.len())
                    .map(|i| result(i).map(|r| r.wall_time_s))
                    .collect(),
            ),
        ),
        (
            "recording".to_string(),
            Values::Text(
                tasks
                    .iter()
                    .map(|t| Some(t.output.display().to_string()))
                    .collect(),
            ),
        ),
    ]);
    Table { columns }
}

/// A grid key's column: numbers as floats (integers too, when any value is fractional or
/// negative), booleans, and anything else as its text.
fn parameter_column(values: &[Option<&serde_json::Value>]) -> Values {
    let all = |f: fn(&serde_json::Value) -> bool| values.iter().all(|v| v.is_some_and(f));
    if all(serde_json::Value::is_u64) {
        Values::U64(values.iter().map(|v| v.and_then(|v| v.as_u64())).collect())
    } else if all(serde_json::Value::is_number) {
        Values::F64(values.iter().map(|v| v.and_then(|v| v.as_f64())).collect())
    } else if all(serde_json::Value::is_boolean) {
        Values::Bool(values.iter().map(|v| v.and_then(|v| v.as_bool())).collect())
    } else {
        Values::Text(
            values
                .iter()
                .map(|v| {
                    v.map(|v| match v {
                        serde_json::Value::String(s) => s.clone(),
                        other => other.to_string(),
                    })
                })
                .collect(),
        )
    }
}

/// One cell's comparison (per base speed, for a study), `None` when a side has no
/// finished run.
#[derive(Clone, Debug, serde::Serialize)]
pub struct CellComparison {
    pub cell: usize,
    pub parameters: BTreeMap<String, serde_json::Value>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub base_speed_m_s: Option<f64>,
    /// Finished runs by side.
    pub runs: BTreeMap<Side, usize>,
    pub comparison: Option<Comparison>,
}

/// What is compared and plotted as one: a cell, and for a study one of its base speeds.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Unit {
    cell: usize,
    speed: Option<f64>,
}

impl Unit {
    fn of(task: &Task) -> Unit {
        Unit {
            cell: task.cell,
            speed: task.base_speed_m_s,
        }
    }
}

/// Every unit of the plan, in task order.
fn units(plan: &SweepPlan) -> Vec<Unit> {
    let mut units: Vec<Unit> = Vec::new();
    for task in &plan.tasks {
        let unit = Unit::of(task);
        if !units.contains(&unit) {
            units.push(unit);
        }
    }
    units
}

/// The finished tasks of `unit` on one side, in the order `gaze compare` reads their
/// recordings (by name).
fn side_runs<'a>(
    plan: &'a SweepPlan,
    collected: &'a Collected,
    unit: Unit,
    side: Side,
) -> Vec<(&'a Task, &'a TaskResult)> {
    let mut runs: Vec<(&Task, &TaskResult)> = plan
        .tasks
        .iter()
        .filter(|t| Unit::of(t) == unit && t.side == side)
        .filter_map(|t| {
            let r = collected.results[t.index].as_ref()?;
            (r.status == Status::Ok).then_some((t, r))
        })
        .collect();
    runs.sort_by(|a, b| a.0.output.cmp(&b.0.output));
    runs
}

/// Every cell's (and speed's) baseline-vs-active comparison.
pub fn comparisons(
    plan: &SweepPlan,
    collected: &Collected,
    options: BootstrapOptions,
) -> Vec<CellComparison> {
    units(plan)
        .into_iter()
        .map(|unit| {
            let (baseline, active) = (
                side_runs(plan, collected, unit, Side::Baseline),
                side_runs(plan, collected, unit, Side::Active),
            );
            let runs = BTreeMap::from([
                (Side::Baseline, baseline.len()),
                (Side::Active, active.len()),
            ]);
            let comparison =
                (!baseline.is_empty() && !active.is_empty()).then(|| match plan.info.kind {
                    Kind::Rail | Kind::Reprocess => {
                        let side = |runs: &[(&Task, &TaskResult)]| -> Vec<RunSummary> {
                            runs.iter().filter_map(|(_, r)| r.summary.clone()).collect()
                        };
                        compare(&side(&baseline), &side(&active), options)
                    }
                    Kind::Study => {
                        let side = |runs: &[(&Task, &TaskResult)]| -> Vec<StudyRun> {
                            runs.iter().filter_map(|(t, r)| study_run(t, r)).collect()
                        };
                        compare_metrics(&side(&baseline), &side(&active), STUDY_METRICS, options)
                    }
                });
            CellComparison {
                cell: unit.cell,
                parameters: plan.info.cells[unit.cell].parameters.clone(),
                base_speed_m_s: unit.speed,
                runs,
                comparison,
            }
        })
        .collect()
}

fn describe(parameters: &BTreeMap<String, serde_json::Value>, keys: &[String]) -> String {
    keys.iter()
        .filter_map(|k| parameters.get(k).map(|v| format!("{k} = {v}")))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A unit's parameters: its cell's grid values, and a study's base speed when the study
/// has more than one.
fn unit_parameters(
    plan: &SweepPlan,
    unit: Unit,
    speeds: bool,
) -> BTreeMap<String, serde_json::Value> {
    let mut parameters = plan.info.cells[unit.cell].parameters.clone();
    if speeds && let Some(v) = unit.speed {
        parameters.insert(BASE_SPEED.to_string(), serde_json::json!(v));
    }
    parameters
}

/// Each plotted metric against each numeric parameter (the grid's, and a study's base
/// speed): a panel per combination of the other parameters' values, a line per side (mean
/// over seeds) with its 95 % band.
pub fn figures(
    plan: &SweepPlan,
    collected: &Collected,
    options: BootstrapOptions,
) -> Vec<(String, Figure)> {
    let units = units(plan);
    let speeds = {
        let mut seen: Vec<u64> = units
            .iter()
            .filter_map(|u| u.speed.map(f64::to_bits))
            .collect();
        seen.sort_unstable();
        seen.dedup();
        seen.len() > 1
    };
    let mut keys = plan.info.keys.clone();
    if speeds {
        keys.push(BASE_SPEED.to_string());
    }
    let parameters: Vec<BTreeMap<String, serde_json::Value>> = units
        .iter()
        .map(|&u| unit_parameters(plan, u, speeds))
        .collect();
    let numeric: Vec<&String> = keys
        .iter()
        .filter(|k| {
            parameters
                .iter()
                .all(|p| p.get(*k).is_some_and(serde_json::Value::is_number))
        })
        .collect();
    let plotted: &[&str] = match plan.info.kind {
        Kind::Rail | Kind::Reprocess => &PLOTTED,
        Kind::Study => &STUDY_PLOTTED,
    };
    let units_of = metric_names(plan.info.kind);
    let mut figures = Vec::new();
    for key in numeric {
        let others: Vec<String> = keys.iter().filter(|k| *k != key).cloned().collect();
        // Units grouped by the values of the other parameters, each group in x order.
        let mut groups: BTreeMap<String, Vec<(f64, Unit)>> = BTreeMap::new();
        for (unit, p) in units.iter().zip(&parameters) {
            let x = p[key].as_f64().unwrap_or(f64::NAN);
            groups
                .entry(describe(p, &others))
                .or_default()
                .push((x, *unit));
        }
        for group in groups.values_mut() {
            group.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        for &name in plotted {
            let unit = units_of.iter().find(|m| m.0 == name).map_or("", |m| m.1);
            let y_label = if unit.is_empty() {
                name.to_string()
            } else {
                format!("{name} [{unit}]")
            };
            let mut figure = Figure::new(format!("{}: {name} against {key}", plan.info.name));
            for (title, members) in &groups {
                let mut panel = Panel::new(title.clone(), key.clone(), y_label.clone());
                for (side, label, color) in [
                    (Side::Baseline, "baseline (gaze off)", BASELINE),
                    (Side::Active, "active (gaze on)", ACTIVE),
                ] {
                    if !plan.info.sides.contains(&side) {
                        continue;
                    }
                    let mut points = Vec::new();
                    let mut interval = Vec::new();
                    for &(x, unit) in members {
                        let values: Vec<f64> = side_runs(plan, collected, unit, side)
                            .into_iter()
                            .filter_map(|(t, r)| metric_value(plan.info.kind, t, r, name))
                            .filter(|v| v.is_finite())
                            .collect();
                        let mean = if values.is_empty() {
                            f64::NAN
                        } else {
                            values.iter().sum::<f64>() / values.len() as f64
                        };
                        points.push((x, mean));
                        let [lo, hi] = mean_ci95(&values, options).unwrap_or([f64::NAN; 2]);
                        interval.push((x, lo, hi));
                    }
                    panel
                        .lines
                        .push(Line::new(label, points, color).interval(interval));
                }
                figure.panels.push(panel);
            }
            figures.push((format!("{name}-vs-{}", key.replace('.', "_")), figure));
        }
    }
    figures
}

/// The summary: the counts, what failed and what is missing, per cell the comparison table,
/// and the plots.
pub fn markdown(
    plan: &SweepPlan,
    collected: &Collected,
    cells: &[CellComparison],
    plots: &[(String, String)],
) -> String {
    let mut md = String::new();
    let info = &plan.info;
    let _ = writeln!(md, "# Sweep {}\n", info.name);
    let name = |p: &std::path::Path| {
        p.file_name().map_or(p.display().to_string(), |n| {
            n.to_string_lossy().into_owned()
        })
    };
    let sides = info
        .sides
        .iter()
        .map(|s| s.name())
        .collect::<Vec<_>>()
        .join(" and ");
    let counts = format!(
        "{} runs; {} finished, {} failed, {} missing",
        plan.tasks.len(),
        collected.ok(),
        collected.failed().len(),
        collected.missing().len()
    );
    if info.kind == Kind::Reprocess {
        let _ = writeln!(
            md,
            "{} cells × {} recordings reprocessed ({} seeds, {sides}): {counts}. \
             Sweep file `{}`{}.\n",
            info.cells.len(),
            info.recordings.len(),
            info.seeds.len(),
            info.sweep_file.display(),
            info.experiment
                .as_deref()
                .map_or(String::new(), |e| format!(" (experiment `{}`)", name(e))),
        );
    } else {
        let _ = writeln!(
            md,
            "{} cells × {} seeds × {sides}: {counts}. Sweep file `{}` (experiment `{}`), images {}.\n",
            info.cells.len(),
            info.seeds.len(),
            info.sweep_file.display(),
            info.experiment.as_deref().map_or(String::new(), name),
            if info.images {
                "recorded"
            } else {
                "not recorded"
            },
        );
    }
    let failed = collected.failed();
    if !failed.is_empty() {
        let _ = writeln!(md, "## Failed runs\n");
        for i in failed {
            let error = collected.results[i]
                .as_ref()
                .and_then(|r| r.error.clone())
                .unwrap_or_default();
            let _ = writeln!(md, "- task {i}, {}: {error}", plan.tasks[i].describe());
        }
        md.push('\n');
    }
    if !plots.is_empty() {
        let _ = writeln!(md, "## Plots\n");
        for (name, title) in plots {
            let _ = writeln!(md, "![{title}](plots/{name}.png)\n");
        }
    }
    for cell in cells {
        let described = describe(&cell.parameters, &info.keys);
        let _ = writeln!(
            md,
            "## Cell {}{}{}\n",
            cell.cell,
            if described.is_empty() {
                String::new()
            } else {
                format!(": {described}")
            },
            cell.base_speed_m_s
                .map_or(String::new(), |v| format!(" at {v} m/s"))
        );
        let _ = writeln!(md, "Recordings: `runs/cell-{:03}/`.\n", cell.cell);
        match &cell.comparison {
            Some(c) => md.push_str(&markdown_table(c)),
            None => {
                let _ = writeln!(
                    md,
                    "No comparison: {} baseline and {} active runs finished.",
                    cell.runs[&Side::Baseline],
                    cell.runs[&Side::Active]
                );
            }
        }
        md.push('\n');
    }
    md
}

/// What [`write_outputs`] wrote.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Outputs {
    pub results: Vec<PathBuf>,
    pub summary: PathBuf,
    pub plots: Vec<PathBuf>,
}

/// Writes the table, the summary (Markdown and JSON) and the plots into `dir`.
pub fn write_outputs(
    dir: &Path,
    plan: &SweepPlan,
    collected: &Collected,
) -> Result<Outputs, SweepError> {
    let options = BootstrapOptions::default();
    table(plan, collected).write(dir, "results")?;
    let cells = comparisons(plan, collected, options);
    let mut plots = Vec::new();
    let mut written = Vec::new();
    let figures = figures(plan, collected, options);
    if !figures.is_empty() {
        let plot_dir = dir.join("plots");
        std::fs::create_dir_all(&plot_dir).map_err(super::io(&plot_dir))?;
        for (name, figure) in figures {
            let path = plot_dir.join(format!("{name}.png"));
            render_png(&figure, &path).map_err(crate::analysis::AnalysisError::Plot)?;
            plots.push((name, figure.title.clone()));
            written.push(path);
        }
    }
    let summary = dir.join("summary.md");
    write_file(
        &summary,
        markdown(plan, collected, &cells, &plots).as_bytes(),
    )?;
    let json = serde_json::json!({
        "name": plan.info.name,
        "tasks": plan.tasks.len(),
        "ok": collected.ok(),
        "failed": collected.failed(),
        "missing": collected.missing(),
        "cells": cells,
    });
    let text = serde_json::to_string_pretty(&json).expect("the summary serialises") + "\n";
    write_file(&dir.join("summary.json"), text.as_bytes())?;
    Ok(Outputs {
        results: vec![dir.join("results.parquet"), dir.join("results.csv")],
        summary,
        plots: written,
    })
}
