//! Sweeps (`gaze sweep`, issue 16): a validated sweep file ([`crate::config::Sweep`]) planned
//! into tasks — one per (cell, seed, gaze side), or in a sweep over recordings one per
//! (cell, recording) that reprocesses it ([`Kind::Reprocess`]) — written to a sweep
//! directory, each task run on its own (by the local pool or by a Slurm array task, the
//! same code), and the results collected into one table and a summary.
//!
//! The sweep directory is the whole state; nothing else is needed to run a task or collect:
//!
//! ```text
//! DIR/sweep.json            the sweep: name, keys, experiment file, cells, task count
//! DIR/manifest.jsonl        one task per line: index, cell, parameters, seed, side,
//!                           output (relative to DIR), config hash
//! DIR/cells/NNN.toml        each cell's experiment, its grid values set
//! DIR/runs/cell-NNN/seed-S-active.mcap   a task's recording (`.mcap.partial` while it runs)
//! DIR/runs/cell-NNN/seed-S-active.json   its result: status, error, wall time, analysis
//! ```
//!
//! A side is `baseline` or `active` ([`Side`]). Directories planned before sides had a type
//! say `gaze` and `off`/`on` in their manifest and name their files `seed-S-off`/`-on`; they
//! read as they are (each task's output is the manifest's), and `--resume` keeps the names
//! of the tasks they already planned ([`keep_planned_names`]).
//!
//! Invariants: a task's result file is written (atomically, by rename) only after its
//! recording is whole and renamed into place, so a result that exists is whole, and a task
//! without one has not finished; a killed task leaves at most a `.partial` file. A task's
//! config hash is the SHA-256 of its resolved configuration (the experiment as validated,
//! profile values included, with the task's seed and side), whether images are recorded,
//! and the tool's version: `--resume` keeps a result only when its hash is the task's. A
//! reprocessing task's hash is its input recording's SHA-256, the experiment as reprocessed
//! and the tool's version.
//! Cells of one directory are named by their index in the grid, so `gaze compare
//! DIR/runs/cell-NNN DIR/runs/cell-NNN` compares one cell's sides as the summary does.

pub mod pool;
pub mod results;
pub mod slurm;
pub mod task;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use sha2::Digest as _;

use crate::config::{ConfigError, Sweep};
use crate::experiment::{FrontEndKind, RailExperiment};
use crate::plan::Side;
use crate::study::Study;

/// The sweep directory's description of the sweep.
pub(crate) const SWEEP_FILE: &str = "sweep.json";
/// One task per line.
pub const MANIFEST_FILE: &str = "manifest.jsonl";

/// What can go wrong planning, running or collecting a sweep.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("{}: {reason}", path.display())]
    Io { path: PathBuf, reason: String },
    #[error("{}: not a sweep directory: {reason}", dir.display())]
    NotASweep { dir: PathBuf, reason: String },
    #[error("{}: line {line}: {reason}", path.display())]
    Manifest {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    #[error("{}: task {index}: no such task (the sweep has {count}: 0 to {})", dir.display(), count.saturating_sub(1))]
    NoSuchTask {
        dir: PathBuf,
        index: usize,
        count: usize,
    },
    #[error(
        "{}: task {index}: its configuration changed since the sweep was planned (config hash {now}, planned {planned}): the experiment or profile file was edited; plan the sweep again",
        dir.display()
    )]
    Changed {
        dir: PathBuf,
        index: usize,
        planned: String,
        now: String,
    },
    #[error("{}: already holds a sweep ({}); give --resume to finish it, or another --out", dir.display(), existing)]
    Exists { dir: PathBuf, existing: String },
    #[error(transparent)]
    Analysis(#[from] crate::analysis::AnalysisError),
    /// A recording a sweep over recordings cannot reprocess (at planning: before any run).
    #[error(transparent)]
    Reprocess(#[from] crate::reprocess::ReprocessError),
}

impl SweepError {
    /// Bad input (a file, field or directory the user named), exit code 2.
    pub fn is_bad_input(&self) -> bool {
        match self {
            SweepError::Config(_)
            | SweepError::NotASweep { .. }
            | SweepError::Manifest { .. }
            | SweepError::NoSuchTask { .. }
            | SweepError::Changed { .. }
            | SweepError::Exists { .. } => true,
            SweepError::Analysis(e) => e.is_bad_input(),
            SweepError::Reprocess(e) => e.is_bad_input(),
            SweepError::Io { .. } => false,
        }
    }
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> SweepError + '_ {
    move |e| SweepError::Io {
        path: path.to_path_buf(),
        reason: e.to_string(),
    }
}

/// What a sweep's experiment is: the rail experiment, or one of the chapter-4 studies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Rail,
    /// A study: each task is one base speed of it (a study of several speeds, of which `gaze
    /// run` makes one recording per speed, is a task per speed), recorded as `gaze run`
    /// records a study; its result is the study's summary.
    Study,
    /// A sweep over recordings: each task reprocesses one recording with its cell's
    /// perception settings (`gaze reprocess`) and analyses the new recording; its result is
    /// a rail run's.
    Reprocess,
}

/// The sweep as the directory keeps it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SweepInfo {
    pub name: String,
    pub kind: Kind,
    /// The sweep file it was planned from, as it was named.
    pub sweep_file: PathBuf,
    /// The experiment file the cells vary (absolute): relative paths in a cell are its. In
    /// a sweep over recordings, the file they are reprocessed with, if the sweep file gives
    /// one (else each recording's attached experiment).
    pub experiment: Option<PathBuf>,
    /// A sweep over recordings: the recordings (absolute), in the sweep file's order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub recordings: Vec<PathBuf>,
    pub images: bool,
    /// The grid's keys, sorted (the table's columns; `config::sweep`).
    pub keys: Vec<String>,
    pub seeds: Vec<u64>,
    /// The sides, baseline first.
    #[serde(alias = "gaze")]
    pub sides: Vec<Side>,
    pub cells: Vec<CellInfo>,
    pub tasks: usize,
    /// The CPUs one task keeps busy (Slurm's `--cpus-per-task`): 2 when a cell's runs render
    /// images — the image front end, or images recorded — since the two cameras render on
    /// two threads (`perception::pixels`); else 1, the simulation's thread (the recorder's
    /// writer mostly waits). 1 in plans written before the field.
    #[serde(default = "one_cpu")]
    pub cpus_per_task: usize,
    /// The tool version that planned it (part of every config hash).
    pub tool_version: String,
}

impl SweepInfo {
    /// `3 cells × 20 seeds × 2 sides`, or a sweep over recordings' `3 cells × 40 recordings`.
    pub fn shape(&self) -> String {
        match self.kind {
            Kind::Reprocess => format!(
                "{} cells × {} recordings",
                self.cells.len(),
                self.recordings.len()
            ),
            Kind::Rail | Kind::Study => format!(
                "{} cells × {} seeds × {} sides",
                self.cells.len(),
                self.seeds.len(),
                self.sides.len()
            ),
        }
    }
}

fn one_cpu() -> usize {
    1
}

#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellInfo {
    pub index: usize,
    /// Each grid key's value, as the sweep file gives it.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// The cell's experiment file, relative to the sweep directory.
    pub experiment: PathBuf,
}

/// One run of the sweep.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Task {
    pub index: usize,
    pub cell: usize,
    pub parameters: BTreeMap<String, serde_json::Value>,
    pub seed: u64,
    #[serde(alias = "gaze")]
    pub side: Side,
    /// A study's base speed (`None` for the rail, and for a study with a static base).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub base_speed_m_s: Option<f64>,
    /// The recording, relative to the sweep directory; the result is beside it (`.json`).
    pub output: PathBuf,
    /// In a sweep over recordings, the recording this task reprocesses (absolute); its seed
    /// and side are the recording's.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<PathBuf>,
    pub config_hash: String,
}

impl Task {
    pub fn gaze_on(&self) -> bool {
        self.side.gaze_on()
    }

    /// The result file, relative to the sweep directory.
    pub(crate) fn result_path(&self) -> PathBuf {
        self.output.with_extension("json")
    }

    /// `cell 3 (key = value, …) seed 7 active`, for progress lines and messages.
    pub fn describe(&self) -> String {
        let values: Vec<String> = self
            .parameters
            .iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        format!(
            "cell {}{}{} seed {} {}",
            self.cell,
            if values.is_empty() {
                String::new()
            } else {
                format!(" ({})", values.join(", "))
            },
            self.base_speed_m_s
                .map_or(String::new(), |v| format!(" at {v} m/s")),
            self.seed,
            self.side
        )
    }
}

/// A planned sweep: what the directory holds, before or after any run.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPlan {
    pub info: SweepInfo,
    /// Each cell's experiment text, by cell index.
    pub cell_texts: Vec<String>,
    pub tasks: Vec<Task>,
}

fn json_value(value: &toml::Value) -> serde_json::Value {
    serde_json::to_value(value).unwrap_or(serde_json::Value::Null)
}

/// A cell's grid values by key, as the sweep file gives them.
fn cell_parameters(
    sweep: &Sweep,
    cell: &crate::config::Cell,
) -> BTreeMap<String, serde_json::Value> {
    sweep
        .keys
        .iter()
        .cloned()
        .zip(cell.values.iter().map(json_value))
        .collect()
}

/// Every cell as the directory keeps it, its file `cells/NNN.toml`.
fn cell_infos(sweep: &Sweep) -> Vec<CellInfo> {
    sweep
        .cells
        .iter()
        .map(|c| CellInfo {
            index: c.index,
            parameters: cell_parameters(sweep, c),
            experiment: PathBuf::from(format!("cells/{:03}.toml", c.index)),
        })
        .collect()
}

/// The SHA-256 of a run's resolved configuration (module doc), `sha256:` and hex.
pub fn config_hash(exp: &RailExperiment, images: bool, tool_version: &str) -> String {
    hash(&serde_json::json!({
        "experiment": exp,
        "images": images,
        "tool_version": tool_version,
    }))
}

/// A study run's config hash: the study as validated (seed and side set) and its speed.
pub(crate) fn study_config_hash(
    study: &Study,
    speed_m_s: Option<f64>,
    tool_version: &str,
) -> String {
    hash(&serde_json::json!({
        "study": study,
        "base_speed_m_s": speed_m_s,
        "tool_version": tool_version,
    }))
}

fn hash(resolved: &serde_json::Value) -> String {
    let digest = sha2::Sha256::digest(resolved.to_string().as_bytes());
    format!("sha256:{}", hex(&digest))
}

/// A reprocessing task's config hash: the recording's bytes (their SHA-256), the
/// experiment as it is reprocessed (settings set) and the tool's version.
pub(crate) fn reprocess_config_hash(
    recording_sha256: &str,
    exp: &RailExperiment,
    tool_version: &str,
) -> String {
    hash(&serde_json::json!({
        "recording": recording_sha256,
        "experiment": exp,
        "tool_version": tool_version,
    }))
}

/// The SHA-256 of a file's bytes, hex (read in pieces: a recording with images is large).
pub(crate) fn file_sha256(path: &Path) -> Result<String, SweepError> {
    use std::io::Read as _;
    let mut file = std::fs::File::open(path).map_err(io(path))?;
    let mut digest = sha2::Sha256::new();
    let mut buffer = vec![0u8; 1 << 20];
    loop {
        let n = file.read(&mut buffer).map_err(io(path))?;
        if n == 0 {
            break;
        }
        digest.update(&buffer[..n]);
    }
    Ok(hex(&digest.finalize()))
}

/// Bytes as lowercase hex.
fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// The reprocessing a sweep over recordings' cell asks for: its settings (the cell's text)
/// and the sweep's experiment file, if it names one.
pub(crate) fn reprocess_options(
    info: &SweepInfo,
    cell_file: &Path,
    cell_text: &str,
) -> Result<crate::reprocess::ReprocessOptions, SweepError> {
    Ok(crate::reprocess::ReprocessOptions {
        sets: crate::config::cell_settings(cell_file, cell_text)?,
        experiment: info.experiment.clone(),
    })
}

/// The experiment file of a sweep of runs (rail or study): every such plan names one.
pub(crate) fn experiment_file<'a>(dir: &Path, info: &'a SweepInfo) -> Result<&'a Path, SweepError> {
    info.experiment
        .as_deref()
        .ok_or_else(|| SweepError::NotASweep {
            dir: dir.to_path_buf(),
            reason: format!("{SWEEP_FILE}: a sweep of runs without its experiment file"),
        })
}

/// A cell's study with the task's seed and side.
pub(crate) fn task_study(
    experiment: &Path,
    cell_text: &str,
    seed: u64,
    gaze_on: bool,
) -> Result<Study, ConfigError> {
    let study = crate::config::parse_experiment(experiment, cell_text)?;
    Ok(study_run(study, seed, gaze_on))
}

/// A study with a task's seed and side set.
fn study_run(mut study: Study, seed: u64, gaze_on: bool) -> Study {
    study.seed = seed;
    study.controller.gaze_on = gaze_on;
    study
}

/// A rail experiment with a task's seed and side set.
fn rail_run(mut exp: RailExperiment, seed: u64, gaze_on: bool) -> RailExperiment {
    exp.seed = seed;
    exp.controller.gaze_on = gaze_on;
    exp
}

/// A cell's experiment with the task's seed and side: what the task runs.
pub(crate) fn task_experiment(
    experiment: &Path,
    cell_text: &str,
    seed: u64,
    gaze_on: bool,
) -> Result<RailExperiment, ConfigError> {
    let exp = crate::config::parse_rail_experiment(experiment, cell_text)?;
    Ok(rail_run(exp, seed, gaze_on))
}

/// Plans every task of a sweep (cells outermost, then seeds, then sides, as
/// [`Sweep::runs`]; a study's speeds innermost).
pub fn plan_sweep(sweep: &Sweep, tool_version: &str) -> Result<SweepPlan, SweepError> {
    if !sweep.recordings.is_empty() {
        return plan_reprocessing(sweep, tool_version);
    }
    let Some(experiment) = &sweep.experiment else {
        return Err(SweepError::Config(ConfigError::Missing {
            file: sweep.path.clone(),
            field: "sweep.experiment".to_string(),
            reason: "the experiment file the grid varies".to_string(),
        }));
    };
    let kind = if sweep
        .cells
        .first()
        .is_some_and(|c| crate::config::is_rail_experiment(&c.text))
    {
        Kind::Rail
    } else {
        Kind::Study
    };
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let parameters = |cell: &crate::config::Cell| cell_parameters(sweep, cell);
    let cells = cell_infos(sweep);
    // Each cell's experiment is parsed once (its profile file read once); a task sets its
    // seed and side on a copy.
    enum Parsed {
        Rail(Box<RailExperiment>),
        Study(Box<Study>),
    }
    let parsed = sweep
        .cells
        .iter()
        .map(|c| {
            Ok(match kind {
                Kind::Rail | Kind::Reprocess => Parsed::Rail(Box::new(
                    crate::config::parse_rail_experiment(experiment, &c.text)?,
                )),
                Kind::Study => Parsed::Study(Box::new(crate::config::parse_experiment(
                    experiment, &c.text,
                )?)),
            })
        })
        .collect::<Result<Vec<Parsed>, ConfigError>>()?;
    let mut tasks = Vec::with_capacity(sweep.run_count());
    for (cell, seed, gaze_on) in sweep.runs() {
        let stem = format!(
            "runs/cell-{:03}/seed-{seed}-{}",
            cell.index,
            Side::from_gaze_on(gaze_on)
        );
        let runs: Vec<(Option<f64>, PathBuf, String)> = match &parsed[cell.index] {
            Parsed::Rail(exp) => {
                let exp = rail_run((**exp).clone(), seed, gaze_on);
                let hash = config_hash(&exp, sweep.images, tool_version);
                vec![(None, PathBuf::from(format!("{stem}.mcap")), hash)]
            }
            Parsed::Study(study) => {
                let study = study_run((**study).clone(), seed, gaze_on);
                let speeds = study.motion.speeds();
                let many = speeds.len() > 1;
                speeds
                    .into_iter()
                    .map(|speed| {
                        let name = match speed {
                            Some(v) if many => format!("{stem}-v{v}.mcap"),
                            _ => format!("{stem}.mcap"),
                        };
                        let hash = study_config_hash(&study, speed, tool_version);
                        (speed, PathBuf::from(name), hash)
                    })
                    .collect()
            }
        };
        for (speed, output, config_hash) in runs {
            tasks.push(Task {
                index: tasks.len(),
                cell: cell.index,
                parameters: parameters(cell),
                seed,
                side: Side::from_gaze_on(gaze_on),
                base_speed_m_s: speed,
                output,
                input: None,
                config_hash,
            });
        }
    }
    if tasks.len() > crate::config::MAX_RUNS {
        return Err(SweepError::Config(ConfigError::Invalid {
            file: sweep.path.clone(),
            field: "sweep".to_string(),
            value: tasks.len().to_string(),
            reason: format!(
                "at most {} runs (cells × seeds × sides × the study's speeds) in one sweep",
                crate::config::MAX_RUNS
            ),
        }));
    }
    let info = SweepInfo {
        name: sweep.name.clone(),
        kind,
        sweep_file: sweep.path.clone(),
        experiment: Some(absolute(experiment)),
        recordings: Vec::new(),
        images: sweep.images,
        keys: sweep.keys.clone(),
        seeds: sweep.seeds.clone(),
        sides: sweep.gaze.iter().map(|&g| Side::from_gaze_on(g)).collect(),
        cells,
        tasks: tasks.len(),
        cpus_per_task: if parsed.iter().any(|p| match p {
            Parsed::Rail(exp) => sweep.images || exp.front_end == FrontEndKind::Image,
            Parsed::Study(_) => false,
        }) {
            2
        } else {
            1
        },
        tool_version: tool_version.to_string(),
    };
    Ok(SweepPlan {
        info,
        cell_texts: sweep.cells.iter().map(|c| c.text.clone()).collect(),
        tasks,
    })
}

/// Plans a sweep over recordings: a task per (cell, recording), cells outermost, each
/// recording resolved with each cell's settings as `gaze reprocess` would (a recording
/// without images, or a setting its experiment refuses, is an error here, before any run),
/// its seed and side the recording's. A task's recording is `runs/cell-NNN/STEM.mcap`, the
/// input's file stem (`STEM-K`, K its place in the list, when two inputs share a stem).
fn plan_reprocessing(sweep: &Sweep, tool_version: &str) -> Result<SweepPlan, SweepError> {
    let parameters = |cell: &crate::config::Cell| cell_parameters(sweep, cell);
    let stem = |p: &Path| {
        p.file_stem()
            .map_or(String::new(), |s| s.to_string_lossy().into_owned())
    };
    let stems: Vec<String> = sweep
        .recordings
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let shared = sweep
                .recordings
                .iter()
                .filter(|q| stem(q) == stem(p))
                .count()
                > 1;
            if shared {
                format!("{}-{k}", stem(p))
            } else {
                stem(p)
            }
        })
        .collect();
    let digests = sweep
        .recordings
        .iter()
        .map(|p| file_sha256(p))
        .collect::<Result<Vec<_>, _>>()?;
    let mut tasks = Vec::new();
    for cell in &sweep.cells {
        let sets = crate::config::cell_settings(&sweep.path, &cell.text)?;
        let options = crate::reprocess::ReprocessOptions {
            sets,
            experiment: sweep.experiment.clone(),
        };
        for ((input, name), digest) in sweep.recordings.iter().zip(&stems).zip(&digests) {
            let exp = crate::reprocess::resolve(input, &options)?;
            tasks.push(Task {
                index: tasks.len(),
                cell: cell.index,
                parameters: parameters(cell),
                seed: exp.seed,
                side: Side::from_gaze_on(exp.controller.gaze_on),
                base_speed_m_s: None,
                output: PathBuf::from(format!("runs/cell-{:03}/{name}.mcap", cell.index)),
                input: Some(input.clone()),
                config_hash: reprocess_config_hash(digest, &exp, tool_version),
            });
        }
    }
    let mut seeds: Vec<u64> = tasks.iter().map(|t| t.seed).collect();
    seeds.sort_unstable();
    seeds.dedup();
    let mut sides: Vec<Side> = tasks.iter().map(|t| t.side).collect();
    sides.sort();
    sides.dedup();
    let absolute = |p: &Path| std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    let info = SweepInfo {
        name: sweep.name.clone(),
        kind: Kind::Reprocess,
        sweep_file: sweep.path.clone(),
        experiment: sweep.experiment.as_deref().map(absolute),
        recordings: sweep.recordings.clone(),
        images: true,
        keys: sweep.keys.clone(),
        seeds,
        sides,
        cells: cell_infos(sweep),
        tasks: tasks.len(),
        // The front end tracks on the task's one thread; nothing renders.
        cpus_per_task: 1,
        tool_version: tool_version.to_string(),
    };
    Ok(SweepPlan {
        info,
        cell_texts: sweep.cells.iter().map(|c| c.text.clone()).collect(),
        tasks,
    })
}

/// Writes `contents` to `path` atomically (`plan::write_atomically`).
pub(crate) fn write_file(path: &Path, contents: &[u8]) -> Result<(), SweepError> {
    use std::io::Write as _;
    crate::plan::write_atomically(path, |file| file.write_all(contents)).map_err(io(path))
}

fn create_dir(path: &Path) -> Result<(), SweepError> {
    std::fs::create_dir_all(path).map_err(io(path))
}

/// Writes the plan into `dir` (sweep.json, manifest.jsonl, cells/). A directory that holds
/// another plan is refused unless `resume` (then the new plan replaces it; results whose
/// hash is a task's are kept by the runner).
pub fn write_plan(dir: &Path, plan: &SweepPlan, resume: bool) -> Result<(), SweepError> {
    let manifest = dir.join(MANIFEST_FILE);
    if !resume && manifest.exists() {
        return Err(SweepError::Exists {
            dir: dir.to_path_buf(),
            existing: MANIFEST_FILE.to_string(),
        });
    }
    create_dir(&dir.join("cells"))?;
    for (cell, text) in plan.info.cells.iter().zip(&plan.cell_texts) {
        write_file(&dir.join(&cell.experiment), text.as_bytes())?;
    }
    let mut lines = String::new();
    for task in &plan.tasks {
        lines.push_str(&serde_json::to_string(task).expect("a task serialises"));
        lines.push('\n');
    }
    write_file(&manifest, lines.as_bytes())?;
    let info = serde_json::to_string_pretty(&plan.info).expect("the sweep serialises") + "\n";
    write_file(&dir.join(SWEEP_FILE), info.as_bytes())
}

/// `--resume`: each task the directory's plan already holds with the same configuration
/// (index, config hash, seed and side) keeps the file name it was planned with, so that its
/// finished result is kept, not run again — a directory planned before sides had a type
/// names its files `seed-S-off`/`-on`. A directory without a readable plan changes nothing.
pub fn keep_planned_names(dir: &Path, plan: &mut SweepPlan) {
    let Ok(planned) = read_plan(dir) else {
        return;
    };
    for task in &mut plan.tasks {
        if let Some(old) = planned.tasks.get(task.index)
            && (old.config_hash.as_str(), old.seed, old.side)
                == (task.config_hash.as_str(), task.seed, task.side)
        {
            task.output = old.output.clone();
        }
    }
}

/// Reads the plan a sweep directory holds.
pub fn read_plan(dir: &Path) -> Result<SweepPlan, SweepError> {
    let not_a_sweep = |reason: String| SweepError::NotASweep {
        dir: dir.to_path_buf(),
        reason,
    };
    let info_path = dir.join(SWEEP_FILE);
    let text = std::fs::read_to_string(&info_path)
        .map_err(|e| not_a_sweep(format!("cannot read {SWEEP_FILE}: {e}")))?;
    let info: SweepInfo =
        serde_json::from_str(&text).map_err(|e| not_a_sweep(format!("{SWEEP_FILE}: {e}")))?;
    for (i, cell) in info.cells.iter().enumerate() {
        let keys: Vec<&String> = cell.parameters.keys().collect();
        let mut want: Vec<&String> = info.keys.iter().collect();
        want.sort();
        if cell.index != i || keys != want {
            return Err(not_a_sweep(format!(
                "{SWEEP_FILE}: cell {i} is not the grid's (index {}, keys {keys:?})",
                cell.index
            )));
        }
    }
    let manifest = dir.join(MANIFEST_FILE);
    let text = std::fs::read_to_string(&manifest)
        .map_err(|e| not_a_sweep(format!("cannot read {MANIFEST_FILE}: {e}")))?;
    let mut tasks = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let bad = |reason: String| SweepError::Manifest {
            path: manifest.clone(),
            line: i + 1,
            reason,
        };
        let task: Task = serde_json::from_str(line).map_err(|e| bad(e.to_string()))?;
        if task.index != i {
            return Err(bad(format!("task {} where task {i} belongs", task.index)));
        }
        let Some(cell) = info.cells.get(task.cell) else {
            return Err(bad(format!("cell {} of {}", task.cell, info.cells.len())));
        };
        if task.parameters != cell.parameters {
            return Err(bad(format!("parameters that are not cell {}'s", task.cell)));
        }
        if task.output.is_absolute()
            || task
                .output
                .components()
                .any(|c| !matches!(c, std::path::Component::Normal(_)))
        {
            return Err(bad(format!(
                "output {} outside the directory",
                task.output.display()
            )));
        }
        tasks.push(task);
    }
    if tasks.len() != info.tasks {
        return Err(not_a_sweep(format!(
            "{MANIFEST_FILE} holds {} tasks, {SWEEP_FILE} says {}",
            tasks.len(),
            info.tasks
        )));
    }
    let mut cell_texts = Vec::with_capacity(info.cells.len());
    for cell in &info.cells {
        let path = dir.join(&cell.experiment);
        cell_texts.push(
            std::fs::read_to_string(&path)
                .map_err(|e| not_a_sweep(format!("cannot read {}: {e}", path.display())))?,
        );
    }
    Ok(SweepPlan {
        info,
        cell_texts,
        tasks,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small_sweep() -> Sweep {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let body = r#"
            [sweep]
            name = "small"
            experiment = "../rail.toml"
            seeds = [3, 1]
            gaze = ["on", "off"]
            [sweep.grid]
            "rail.cruise_speed_m_s" = [0.04, 0.08]
        "#;
        crate::config::parse_sweep(&root.join("experiments/sweeps/small.toml"), body).unwrap()
    }

    #[test]
    fn a_plan_names_every_task_once_and_reads_back() {
        let dir = tempfile::tempdir().unwrap();
        let plan = plan_sweep(&small_sweep(), "0.1.0").unwrap();
        assert_eq!(plan.tasks.len(), 8);
        let outputs: std::collections::BTreeSet<_> = plan.tasks.iter().map(|t| &t.output).collect();
        assert_eq!(outputs.len(), 8);
        assert_eq!(
            plan.tasks[1].output,
            PathBuf::from("runs/cell-000/seed-3-active.mcap")
        );
        assert_eq!(
            plan.tasks[2].describe(),
            "cell 0 (rail.cruise_speed_m_s = 0.04) seed 1 baseline"
        );
        write_plan(dir.path(), &plan, false).unwrap();
        assert_eq!(read_plan(dir.path()).unwrap(), plan);
        // A second plan into the same directory needs --resume.
        let e = write_plan(dir.path(), &plan, false).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("--resume"),
            "{e}"
        );
        write_plan(dir.path(), &plan, true).unwrap();
    }

    /// A task asks for two CPUs when its run renders (the image front end, or images
    /// recorded), one otherwise.
    #[test]
    fn a_task_asks_for_the_cpus_its_run_keeps_busy() {
        let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
        let sweep = |front_ends: &str, images: bool| {
            let body = format!(
                "[sweep]\nname = \"cpus\"\nexperiment = \"../rail.toml\"\nseeds = [1]\n\
                 images = {images}\n[sweep.grid]\n\"tracker.front_end\" = {front_ends}\n"
            );
            let sweep =
                crate::config::parse_sweep(&root.join("experiments/sweeps/cpus.toml"), &body)
                    .unwrap();
            plan_sweep(&sweep, "0.1.0").unwrap().info.cpus_per_task
        };
        assert_eq!(sweep(r#"["model"]"#, false), 1);
        assert_eq!(sweep(r#"["model"]"#, true), 2);
        assert_eq!(sweep(r#"["image"]"#, false), 2);
        assert_eq!(sweep(r#"["model", "image"]"#, false), 2);
        assert_eq!(
            plan_sweep(&small_sweep(), "0.1.0")
                .unwrap()
                .info
                .cpus_per_task,
            2
        );
    }

    /// A directory planned before sides had a type: `gaze` and `off`/`on` in sweep.json and
    /// the manifest, files named `seed-S-off`/`-on`.
    fn make_legacy(dir: &Path) {
        let info = dir.join(SWEEP_FILE);
        let text = std::fs::read_to_string(&info).unwrap();
        let text = text
            .replace("\"sides\"", "\"gaze\"")
            .replace("\"baseline\"", "\"off\"")
            .replace("\"active\"", "\"on\"");
        std::fs::write(&info, text).unwrap();
        let manifest = dir.join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&manifest).unwrap();
        let text = text
            .replace("\"side\":\"baseline\"", "\"gaze\":\"off\"")
            .replace("\"side\":\"active\"", "\"gaze\":\"on\"")
            .replace("-baseline.mcap", "-off.mcap")
            .replace("-active.mcap", "-on.mcap");
        std::fs::write(&manifest, text).unwrap();
    }

    #[test]
    fn a_directory_planned_with_the_old_side_names_reads_and_resumes_under_them() {
        let dir = tempfile::tempdir().unwrap();
        let fresh = plan_sweep(&small_sweep(), "0.1.0").unwrap();
        write_plan(dir.path(), &fresh, false).unwrap();
        make_legacy(dir.path());
        assert!(
            std::fs::read_to_string(dir.path().join(MANIFEST_FILE))
                .unwrap()
                .contains("\"gaze\":\"on\"")
        );
        let legacy = read_plan(dir.path()).unwrap();
        assert_eq!(legacy.info.sides, [Side::Baseline, Side::Active]);
        assert_eq!(legacy.tasks[1].side, Side::Active);
        assert_eq!(
            legacy.tasks[1].output,
            PathBuf::from("runs/cell-000/seed-3-on.mcap")
        );
        // --resume: the same tasks keep the names they were planned with...
        let mut resumed = fresh.clone();
        keep_planned_names(dir.path(), &mut resumed);
        assert_eq!(resumed.tasks, legacy.tasks);
        // ...and a task whose configuration changed gets the new name.
        let mut changed = fresh.clone();
        changed.tasks[1].config_hash = "sha256:other".into();
        keep_planned_names(dir.path(), &mut changed);
        assert_eq!(
            changed.tasks[1].output,
            PathBuf::from("runs/cell-000/seed-3-active.mcap")
        );
        assert_eq!(changed.tasks[0].output, legacy.tasks[0].output);
        // An old result file (its `gaze` field) reads too.
        let result = r#"{"index":1,"cell":0,"seed":3,"gaze":"on","config_hash":"h","status":"ok","error":null,"wall_time_s":1.0,"recording":"runs/cell-000/seed-3-on.mcap","tool_version":"0.1.0","git_revision":null,"summary":null}"#;
        let result: task::TaskResult = serde_json::from_str(result).unwrap();
        assert_eq!(result.side, Side::Active);
    }

    #[test]
    fn the_hash_changes_with_anything_that_changes_the_run() {
        let plan = plan_sweep(&small_sweep(), "0.1.0").unwrap();
        let hashes: std::collections::BTreeSet<_> =
            plan.tasks.iter().map(|t| &t.config_hash).collect();
        assert_eq!(hashes.len(), 8, "seed, side and cell each change the hash");
        let experiment = plan.info.experiment.as_ref().unwrap();
        let exp = task_experiment(experiment, &plan.cell_texts[0], 3, true).unwrap();
        assert_eq!(config_hash(&exp, false, "0.1.0"), plan.tasks[1].config_hash);
        assert_ne!(config_hash(&exp, true, "0.1.0"), plan.tasks[1].config_hash);
        assert_ne!(config_hash(&exp, false, "0.2.0"), plan.tasks[1].config_hash);
        let mut stiffer = exp.clone();
        stiffer.rig.belt.pulley_diameter_m *= 1.01;
        assert_ne!(
            config_hash(&stiffer, false, "0.1.0"),
            plan.tasks[1].config_hash
        );
    }

    /// Damaged sweep directories (bytes of sweep.json, the manifest or a result changed,
    /// cut or repeated) are errors or missing results, never a panic, in everything that
    /// reads them.
    #[test]
    fn damaged_sweep_directories_never_panic() {
        use rand::{RngExt as _, SeedableRng};
        let dir = tempfile::tempdir().unwrap();
        let plan = plan_sweep(&small_sweep(), "0.1.0").unwrap();
        write_plan(dir.path(), &plan, false).unwrap();
        let info = crate::record::header::Provenance::default();
        let result = task::TaskResult::failed(&plan.tasks[1], "made up".into(), 0.5, &info);
        task::write_result(dir.path(), &plan.tasks[1], &result).unwrap();
        let files = [
            dir.path().join(SWEEP_FILE),
            dir.path().join(MANIFEST_FILE),
            dir.path().join(plan.tasks[1].result_path()),
        ];
        let originals: Vec<Vec<u8>> = files.iter().map(|f| std::fs::read(f).unwrap()).collect();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
        let mut read = 0;
        for _ in 0..600 {
            let which = rng.random_range(0..files.len());
            let mut bytes = originals[which].clone();
            for _ in 0..rng.random_range(1..4) {
                let at = rng.random_range(0..bytes.len());
                match rng.random_range(0..4) {
                    0 => bytes[at] = rng.random(),
                    1 => bytes.truncate(at),
                    2 => {
                        let piece = bytes[at..(at + 40).min(bytes.len())].to_vec();
                        bytes.splice(at..at, piece);
                    }
                    _ => {
                        let json = b"0123456789\"{}[],:-";
                        bytes[at] = json[rng.random_range(0..json.len())];
                    }
                }
                if bytes.is_empty() {
                    break;
                }
            }
            std::fs::write(&files[which], &bytes).unwrap();
            if let Ok(p) = read_plan(dir.path()) {
                read += 1;
                let collected = results::collect(dir.path(), &p);
                let options = crate::analysis::compare::BootstrapOptions {
                    samples: 10,
                    seed: 0,
                };
                let cells = results::comparisons(&p, &collected, options);
                let _ = results::table(&p, &collected);
                let _ = results::figures(&p, &collected, options);
                let _ = results::markdown(&p, &collected, &cells, &[]);
                for t in &p.tasks {
                    let _ = t.describe();
                }
            }
            std::fs::write(&files[which], &originals[which]).unwrap();
        }
        assert!(read > 0, "some damage still reads (a changed digit)");
    }

    #[test]
    fn a_damaged_manifest_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let plan = plan_sweep(&small_sweep(), "0.1.0").unwrap();
        write_plan(dir.path(), &plan, false).unwrap();
        let manifest = dir.path().join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&manifest).unwrap();
        let mut lines: Vec<&str> = text.lines().collect();
        lines.swap(2, 3);
        std::fs::write(&manifest, lines.join("\n")).unwrap();
        let e = read_plan(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 3: task 3 where task 2 belongs"), "{e}");
        std::fs::write(&manifest, "{\"index\": 0}\n").unwrap();
        let e = read_plan(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 1: missing field"), "{e}");
        let e = read_plan(&dir.path().join("nothing")).unwrap_err();
        assert!(
            e.is_bad_input() && e.to_string().contains("not a sweep directory"),
            "{e}"
        );
    }
}
