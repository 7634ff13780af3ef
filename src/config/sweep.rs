//! Sweep files (`experiments/sweeps/*.toml`, issue 16): an experiment, a grid of values for
//! some of its keys, seeds and gaze sides, validated into every cell's experiment before
//! anything runs.
//!
//!     [sweep]
//!     name = "rail-speed"
//!     experiment = "../rail.toml"        # relative to this file
//!     seeds = { from = 1, count = 20 }   # or a list: [1, 2, 3]
//!     gaze = ["off", "on"]
//!     images = false                     # default false: sweeps record no images
//!     [sweep.grid]                       # keys are dotted paths into the experiment file
//!     "rail.cruise_speed_m_s" = [0.02, 0.04]
//!     "rig.profile" = ["../../profiles/vi-sensor-rail.toml"]
//!
//! Invariants: the grid is the Cartesian product of its keys in their sorted order (the
//! TOML table is sorted, whatever order the file writes them in), the last key varying
//! fastest (cell 0 takes every key's first value); a key must exist in the experiment file
//! or belong to one of its tables (`controller.policy`, left at its default, in
//! `[controller]`): a typo is an error — no such table, or the cell's validation refuses
//! the unknown field — not a new field; a value keeps the type of the one it replaces; a
//! path value (`rig.profile`) is relative to the sweep file, as the experiment path is.
//! Each cell is the experiment's text with its values set, validated as `gaze run`
//! validates a file — so a speed above the belt's v_max is an error naming the cell, the
//! key and the value, before any run starts. Seeds and sides are each given once.
//!
//! A sweep over recordings (issue 26) names `recordings` in place of the seeds: files, or
//! directories whose `.mcap` files are taken, each reprocessed (`gaze reprocess`) with each
//! cell's perception settings, `tracker.KEY` and `vo.KEY` the only grid keys:
//!
//!     [sweep]
//!     name = "corner-quality"
//!     recordings = ["../../runs/rail-images"]   # relative to this file
//!     experiment = "../rail.toml"   # optional: `gaze reprocess --experiment` (a ROS recording)
//!     [sweep.grid]
//!     "tracker.quality_level" = [0.01, 0.05]
//!
//! Its seeds and sides are the recordings' own; `seeds`, `gaze` and `images` are refused.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use super::{ConfigError, parse_toml, read, relative_to};

/// Keys whose values are file paths, relative to the sweep file.
const PATH_KEYS: [&str; 1] = ["rig.profile"];

/// The most runs one sweep may hold (cells × seeds × sides): beyond it a file is a mistake.
pub const MAX_RUNS: usize = 100_000;

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweepFile {
    sweep: RawSweep,
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSweep {
    name: String,
    experiment: Option<String>,
    seeds: Option<RawSeeds>,
    gaze: Option<Vec<String>>,
    images: Option<bool>,
    recordings: Option<Vec<String>>,
    #[serde(default)]
    grid: toml::Table,
}

fn both_sides() -> Vec<String> {
    vec!["off".into(), "on".into()]
}

#[derive(Debug, serde::Deserialize)]
#[serde(untagged)]
enum RawSeeds {
    List(Vec<i64>),
    Range(RawSeedRange),
}

#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSeedRange {
    from: i64,
    count: i64,
}

/// A validated sweep.
#[derive(Clone, Debug)]
pub struct Sweep {
    /// The sweep file.
    pub path: PathBuf,
    pub name: String,
    /// The experiment file the cells vary; in a sweep over recordings the file to
    /// reprocess them with (`gaze reprocess --experiment`), if given.
    pub experiment: Option<PathBuf>,
    /// The recordings a sweep over recordings reprocesses (each `.mcap` file of a directory
    /// named, in name order); empty for a sweep of runs. Seeds and sides are then theirs.
    pub recordings: Vec<PathBuf>,
    pub seeds: Vec<u64>,
    /// The gaze sides, `false` (baseline) before `true` when both are given.
    pub gaze: Vec<bool>,
    pub images: bool,
    /// The grid's keys, sorted (the order of the grid's product).
    pub keys: Vec<String>,
    pub cells: Vec<Cell>,
}

/// One point of the grid.
#[derive(Clone, Debug)]
pub struct Cell {
    pub index: usize,
    /// The value of each grid key, in [`Sweep::keys`]' order, as the sweep file gives it.
    pub values: Vec<toml::Value>,
    /// The experiment file's text with the cell's values set (paths made absolute); it
    /// validates (`parse_rail_experiment` or `parse_experiment`, by its kind). In a sweep
    /// over recordings, the cell's settings alone, `"tracker.KEY" = value` a line
    /// ([`cell_settings`] reads them back).
    pub text: String,
}

impl Sweep {
    /// Every run: (cell, seed, gaze on), cells outermost, then seeds, then sides.
    pub fn runs(&self) -> impl Iterator<Item = (&Cell, u64, bool)> {
        self.cells.iter().flat_map(move |cell| {
            self.seeds
                .iter()
                .flat_map(move |&seed| self.gaze.iter().map(move |&gaze| (cell, seed, gaze)))
        })
    }

    pub fn run_count(&self) -> usize {
        self.cells.len() * self.seeds.len() * self.gaze.len()
    }

    /// `key = value` for each of the cell's grid values, for messages and tables.
    pub fn describe(&self, cell: &Cell) -> String {
        describe(&self.keys, &cell.values)
    }
}

/// `key = value, …` of a cell.
fn describe(keys: &[String], values: &[toml::Value]) -> String {
    keys.iter()
        .zip(values)
        .map(|(k, v)| format!("{k} = {v}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Reads and validates a sweep file and every cell of its grid.
pub fn load_sweep(path: &Path) -> Result<Sweep, ConfigError> {
    let text = read(path)?;
    parse_sweep(path, &text)
}

/// As [`load_sweep`], the file given as text (`path` names it and anchors relative paths).
pub fn parse_sweep(path: &Path, text: &str) -> Result<Sweep, ConfigError> {
    let raw: RawSweepFile = parse_toml(path, text)?;
    let raw = raw.sweep;
    let c = super::Checker { file: path };
    if raw.name.trim().is_empty() {
        return Err(c.invalid("sweep.name", "\"\"", "must not be empty"));
    }
    if raw.recordings.is_some() {
        return parse_recordings_sweep(path, raw);
    }
    let Some(raw_experiment) = &raw.experiment else {
        return Err(c.missing(
            "sweep.experiment",
            "the experiment file the grid varies (or recordings = [...] to reprocess)",
        ));
    };
    let Some(raw_seeds) = &raw.seeds else {
        return Err(c.missing("sweep.seeds", "the seeds to run each cell with"));
    };
    let seeds = seeds(&c, raw_seeds)?;
    let gaze = sides(&c, raw.gaze.as_deref().unwrap_or(&both_sides()))?;
    let experiment = relative_to(path, raw_experiment);
    let base_text = read(&experiment).map_err(|e| match e {
        ConfigError::Read { source, .. } => c.invalid(
            "sweep.experiment",
            format!("{raw_experiment:?}"),
            &format!("cannot read {}: {source}", experiment.display()),
        ),
        other => other,
    })?;
    let base: toml::Table = parse_toml(&experiment, &base_text)?;
    let mut keys = Vec::new();
    let mut axes = Vec::new();
    for (key, values) in &raw.grid {
        let (field, values) = grid_values(&c, key, values)?;
        // A key the experiment leaves at its default (`controller.policy`,
        // `tracker.stereo.min_zncc`) may be set when its table is there, or that table's
        // parent (the missing table is made); the cell's validation refuses a name the
        // experiment does not have.
        let current = lookup(&base, key);
        if current.is_none() && !settable(&base, key) {
            let reason = format!("the experiment {} has no such key", experiment.display());
            return Err(c.invalid("sweep.grid", format!("{key:?}"), &reason));
        }
        for v in values {
            if let Some(current) = current
                && !same_kind(current, v)
            {
                let reason = format!(
                    "the experiment's {key} is a {}, this is a {}",
                    current.type_str(),
                    v.type_str()
                );
                return Err(c.invalid(&field, v, &reason));
            }
        }
        keys.push(key.clone());
        axes.push(values.clone());
    }
    let cell_count = axes.iter().map(Vec::len).product::<usize>();
    let runs = cell_count
        .saturating_mul(seeds.len())
        .saturating_mul(gaze.len());
    if runs > MAX_RUNS {
        let reason = format!("at most {MAX_RUNS} runs (cells × seeds × sides) in one sweep");
        return Err(c.invalid("sweep", runs, &reason));
    }
    let rail = super::is_rail_experiment(&base_text);
    let mut cells = Vec::with_capacity(cell_count);
    for index in 0..cell_count {
        let values = cell_values(&axes, index);
        let mut table = base.clone();
        for (key, value) in keys.iter().zip(&values) {
            let value = if PATH_KEYS.contains(&key.as_str()) {
                absolute_path(path, value)
            } else {
                value.clone()
            };
            let (parent, last) = parent_table(&mut table, key).expect("checked above");
            parent.insert(last.to_string(), value);
        }
        let text = toml::to_string(&table).expect("a TOML table serialises");
        let checked = if rail {
            super::parse_rail_experiment(&experiment, &text).map(|_| ())
        } else {
            super::parse_experiment(&experiment, &text).map(|_| ())
        };
        if let Err(source) = checked {
            let described = describe(&keys, &values);
            return Err(ConfigError::Parse {
                file: path.to_path_buf(),
                message: format!("cell {index} ({described}): {source}"),
            });
        }
        cells.push(Cell {
            index,
            values,
            text,
        });
    }
    Ok(Sweep {
        path: path.to_path_buf(),
        name: raw.name,
        experiment: Some(experiment),
        recordings: Vec::new(),
        seeds,
        gaze,
        images: raw.images.unwrap_or(false),
        keys,
        cells,
    })
}

/// A sweep over recordings (`recordings = [...]`): each cell a set of perception settings
/// (`tracker.KEY`, `vo.KEY`) that `gaze reprocess --set` takes, each recording reprocessed
/// with each cell's. Seeds and sides are the recordings' (no `seeds`, `gaze`, `images`).
/// With `experiment`, each cell is validated against it here; without, against each
/// recording's attached experiment when the sweep is planned.
fn parse_recordings_sweep(path: &Path, raw: RawSweep) -> Result<Sweep, ConfigError> {
    let c = super::Checker { file: path };
    let reason = "a sweep over recordings takes each recording's seed and side (and its images)";
    for (field, given) in [
        ("sweep.seeds", raw.seeds.is_some()),
        ("sweep.gaze", raw.gaze.is_some()),
        ("sweep.images", raw.images.is_some()),
    ] {
        if given {
            return Err(c.invalid(field, "(given)", reason));
        }
    }
    let mut recordings = Vec::new();
    for named in raw.recordings.as_deref().unwrap_or_default() {
        let at = relative_to(path, named);
        let bad = |why: String| c.invalid("sweep.recordings", format!("{named:?}"), &why);
        let meta = std::fs::metadata(&at)
            .map_err(|e| bad(format!("cannot read {}: {e}", at.display())))?;
        let found = if meta.is_dir() {
            let entries = std::fs::read_dir(&at)
                .map_err(|e| bad(format!("cannot list {}: {e}", at.display())))?;
            let mut found: Vec<PathBuf> = entries
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && p.extension().is_some_and(|x| x == "mcap"))
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(bad(format!("{} holds no .mcap file", at.display())));
            }
            found
        } else {
            vec![at]
        };
        for file in found {
            let file = std::fs::canonicalize(&file).unwrap_or(file);
            if recordings.contains(&file) {
                return Err(bad(format!("names {} a second time", file.display())));
            }
            recordings.push(file);
        }
    }
    if recordings.is_empty() {
        return Err(c.invalid("sweep.recordings", "[]", "must name at least one recording"));
    }
    let experiment = raw.experiment.as_ref().map(|e| relative_to(path, e));
    let base_text = match (&experiment, &raw.experiment) {
        (Some(file), Some(named)) => Some(read(file).map_err(|e| match e {
            ConfigError::Read { source, .. } => c.invalid(
                "sweep.experiment",
                format!("{named:?}"),
                &format!("cannot read {}: {source}", file.display()),
            ),
            other => other,
        })?),
        _ => None,
    };
    let mut keys = Vec::new();
    let mut axes = Vec::new();
    for (key, values) in &raw.grid {
        let (_, values) = grid_values(&c, key, values)?;
        if !(key.starts_with("tracker.") || key.starts_with("vo.")) || key == "tracker.front_end" {
            let reason = "a sweep over recordings varies perception settings only \
                          (tracker.KEY, vo.KEY; reprocessing is the image front end's): \
                          the camera looked where it looked";
            return Err(c.invalid("sweep.grid", format!("{key:?}"), reason));
        }
        keys.push(key.clone());
        axes.push(values.clone());
    }
    let cell_count = axes.iter().map(Vec::len).product::<usize>();
    let runs = cell_count.saturating_mul(recordings.len());
    if runs > MAX_RUNS {
        let reason = format!("at most {MAX_RUNS} runs (cells × recordings) in one sweep");
        return Err(c.invalid("sweep", runs, &reason));
    }
    let mut cells = Vec::with_capacity(cell_count);
    for index in 0..cell_count {
        let values = cell_values(&axes, index);
        let sets: Vec<(String, toml::Value)> = keys.iter().cloned().zip(values.clone()).collect();
        if let (Some(file), Some(text)) = (&experiment, &base_text) {
            let checked = with_keys(file, text, &sets)
                .and_then(|text| super::parse_rail_experiment(file, &text).map(|_| ()));
            if let Err(source) = checked {
                return Err(ConfigError::Parse {
                    file: path.to_path_buf(),
                    message: format!("cell {index} ({}): {source}", describe(&keys, &values)),
                });
            }
        }
        let table: toml::Table = sets.into_iter().collect();
        cells.push(Cell {
            index,
            values,
            text: toml::to_string(&table).expect("a TOML table serialises"),
        });
    }
    Ok(Sweep {
        path: path.to_path_buf(),
        name: raw.name,
        experiment,
        recordings,
        seeds: Vec::new(),
        gaze: Vec::new(),
        images: true,
        keys,
        cells,
    })
}

/// A grid key's field name (`sweep.grid."KEY"`) and its values: a non-empty list.
fn grid_values<'v>(
    c: &super::Checker<'_>,
    key: &str,
    values: &'v toml::Value,
) -> Result<(String, &'v Vec<toml::Value>), ConfigError> {
    let field = format!("sweep.grid.{key:?}");
    match values.as_array().filter(|v| !v.is_empty()) {
        Some(list) => Ok((field, list)),
        None => Err(c.invalid(&field, values, "must be a non-empty list of values")),
    }
}

/// A sweep over recordings' cell: its settings, as [`Cell::text`] holds them (in the
/// grid's key order).
pub fn cell_settings(file: &Path, text: &str) -> Result<Vec<(String, toml::Value)>, ConfigError> {
    let table: toml::Table = parse_toml(file, text)?;
    Ok(table.into_iter().collect())
}

fn seeds(c: &super::Checker<'_>, raw: &RawSeeds) -> Result<Vec<u64>, ConfigError> {
    let seeds: Vec<i64> = match raw {
        RawSeeds::List(list) => list.clone(),
        RawSeeds::Range(r) => {
            if !(1..=MAX_RUNS as i64).contains(&r.count) {
                let reason = format!("must be between 1 and {MAX_RUNS}");
                return Err(c.invalid("sweep.seeds.count", r.count, &reason));
            }
            if r.from < 0 || r.from.checked_add(r.count).is_none() {
                return Err(c.invalid("sweep.seeds.from", r.from, "must be 0 or more"));
            }
            (r.from..r.from + r.count).collect()
        }
    };
    if seeds.is_empty() {
        return Err(c.invalid("sweep.seeds", "[]", "must hold at least one seed"));
    }
    let mut seen = BTreeSet::new();
    seeds
        .into_iter()
        .map(|s| {
            let s =
                u64::try_from(s).map_err(|_| c.invalid("sweep.seeds", s, "a seed is 0 or more"))?;
            if !seen.insert(s) {
                return Err(c.invalid("sweep.seeds", s, "is given twice"));
            }
            Ok(s)
        })
        .collect()
}

fn sides(c: &super::Checker<'_>, raw: &[String]) -> Result<Vec<bool>, ConfigError> {
    let mut sides = Vec::new();
    for side in raw {
        let on = match side.as_str() {
            "off" => false,
            "on" => true,
            other => {
                return Err(c.invalid("sweep.gaze", format!("{other:?}"), "is \"off\" or \"on\""));
            }
        };
        if sides.contains(&on) {
            return Err(c.invalid("sweep.gaze", format!("{side:?}"), "is given twice"));
        }
        sides.push(on);
    }
    if sides.is_empty() {
        return Err(c.invalid("sweep.gaze", "[]", "must hold \"off\", \"on\" or both"));
    }
    sides.sort();
    Ok(sides)
}

/// The values of cell `index` of the product of `axes` (the last axis fastest).
fn cell_values(axes: &[Vec<toml::Value>], mut index: usize) -> Vec<toml::Value> {
    let mut values = vec![toml::Value::Boolean(false); axes.len()];
    for (slot, axis) in values.iter_mut().zip(axes).rev() {
        *slot = axis[index % axis.len()].clone();
        index /= axis.len();
    }
    values
}

/// `text` (the experiment file `path`) with each `key = value` of `sets` set, as a sweep's
/// grid sets its keys: a key must be the file's, or settable under one of its tables
/// ([`settable`]), and a value of the key's TOML type. What comes out is validated by its
/// parser, not here.
pub(crate) fn with_keys(
    path: &Path,
    text: &str,
    sets: &[(String, toml::Value)],
) -> Result<String, ConfigError> {
    let mut table: toml::Table = parse_toml(path, text)?;
    let invalid = |field: &str, value: &dyn std::fmt::Display, reason: &str| ConfigError::Invalid {
        file: path.to_path_buf(),
        field: field.to_string(),
        value: value.to_string(),
        reason: reason.to_string(),
    };
    for (key, value) in sets {
        match lookup(&table, key) {
            None if !settable(&table, key) => {
                return Err(invalid(key, value, "the experiment has no such key"));
            }
            Some(current) if !same_kind(current, value) => {
                let reason = format!(
                    "the experiment's {key} is a {}, this is a {}",
                    current.type_str(),
                    value.type_str()
                );
                return Err(invalid(key, value, &reason));
            }
            _ => {}
        }
        let (parent, last) = parent_table(&mut table, key).expect("checked above");
        parent.insert(last.to_string(), value.clone());
    }
    Ok(toml::to_string(&table).expect("a TOML table serialises"))
}

fn lookup<'a>(table: &'a toml::Table, key: &str) -> Option<&'a toml::Value> {
    let (t, last) = parent_table(table, key)?;
    t.get(last)
}

/// The table that holds (or would hold) `key`, and the key's last part.
fn parent_table<'a, 'k, T: ParentTable<'a>>(table: T, key: &'k str) -> Option<(T, &'k str)> {
    let (path, last) = key.rsplit_once('.').unwrap_or(("", key));
    let mut t = table;
    for part in path.split('.').filter(|p| !p.is_empty()) {
        t = t.child(part)?;
    }
    Some((t, last))
}

/// Whether `key` may be set in `table` where it is missing: its first part names a table
/// there and each deeper part a table or nothing (a table [`parent_table`] makes).
fn settable(table: &toml::Table, key: &str) -> bool {
    let Some((path, _)) = key.rsplit_once('.') else {
        return true;
    };
    let mut parts = path.split('.').filter(|p| !p.is_empty());
    let Some(mut t) = parts
        .next()
        .and_then(|first| table.get(first))
        .and_then(toml::Value::as_table)
    else {
        return false;
    };
    for part in parts {
        match t.get(part) {
            None => return true,
            Some(value) => match value.as_table() {
                Some(child) => t = child,
                None => return false,
            },
        }
    }
    true
}

/// A shared or a mutable TOML table, for [`parent_table`]; the mutable one makes a missing
/// table (checked by [`settable`] first).
trait ParentTable<'a>: Sized {
    fn child(self, name: &str) -> Option<Self>;
}

impl<'a> ParentTable<'a> for &'a toml::Table {
    fn child(self, name: &str) -> Option<Self> {
        self.get(name)?.as_table()
    }
}

impl<'a> ParentTable<'a> for &'a mut toml::Table {
    fn child(self, name: &str) -> Option<Self> {
        self.entry(name)
            .or_insert_with(|| toml::Value::Table(toml::Table::new()))
            .as_table_mut()
    }
}

/// Integers stand for floats (`0` for `0.0`); otherwise the same TOML type.
fn same_kind(current: &toml::Value, new: &toml::Value) -> bool {
    use toml::Value::{Float, Integer};
    matches!((current, new), (Float(_), Integer(_)))
        || std::mem::discriminant(current) == std::mem::discriminant(new)
}

fn absolute_path(sweep: &Path, value: &toml::Value) -> toml::Value {
    match value.as_str() {
        Some(p) => {
            let path = relative_to(sweep, p);
            // A file that is not there is left for the cell's validation to name.
            let path = std::fs::canonicalize(&path)
                .or_else(|_| std::path::absolute(&path))
                .unwrap_or(path);
            toml::Value::String(path.display().to_string())
        }
        None => value.clone(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
    }

    /// A sweep file in `experiments/sweeps/` (where the shipped ones live), given as text.
    fn sweep(body: &str) -> Result<Sweep, ConfigError> {
        let path = root().join("experiments/sweeps/test.toml");
        parse_sweep(&path, body)
    }

    const SPEED_LENS: &str = r#"
        [sweep]
        name = "rail-speed"
        experiment = "../rail.toml"
        seeds = { from = 1, count = 20 }
        gaze = ["off", "on"]
        [sweep.grid]
        "rail.cruise_speed_m_s" = [0.02, 0.04, 0.06, 0.08, 0.09]
        "rig.profile" = ["../../profiles/vi-sensor-rail.toml", "../../profiles/euroc-rail.toml"]
    "#;

    #[test]
    fn the_shipped_sweep_is_the_one_of_the_issue_with_the_model_front_end() {
        let s = load_sweep(&root().join("experiments/sweeps/rail-speed.toml")).unwrap();
        let again = sweep(&format!(
            "{SPEED_LENS}\n\"tracker.front_end\" = [\"model\"]\n"
        ))
        .unwrap();
        assert_eq!((s.name.as_str(), s.run_count()), ("rail-speed", 400));
        assert_eq!(
            s.keys,
            ["rail.cruise_speed_m_s", "rig.profile", "tracker.front_end"]
        );
        let texts = |s: &Sweep| s.cells.iter().map(|c| c.text.clone()).collect::<Vec<_>>();
        assert_eq!(texts(&s), texts(&again));
        assert!(
            s.cells
                .iter()
                .all(|c| c.text.contains("front_end = \"model\""))
        );
    }

    #[test]
    fn the_grid_is_the_product_and_every_cell_validates() {
        let s = sweep(SPEED_LENS).unwrap();
        assert_eq!(s.cells.len(), 10);
        assert_eq!(s.run_count(), 400);
        assert_eq!(s.runs().count(), 400);
        assert_eq!(s.seeds, (1..=20).collect::<Vec<_>>());
        assert_eq!(s.gaze, vec![false, true]);
        assert!(!s.images);
        // The last key fastest: cell 1 is the first speed with the second lens.
        assert_eq!(
            s.describe(&s.cells[1]),
            format!(
                "rail.cruise_speed_m_s = 0.02, rig.profile = {:?}",
                "../../profiles/euroc-rail.toml"
            )
        );
        // Each cell's text is an experiment with its values, the path made absolute.
        let exp =
            crate::config::parse_rail_experiment(s.experiment.as_ref().unwrap(), &s.cells[9].text)
                .unwrap();
        assert_eq!(exp.motion.trapezoid().cruise_speed_m_s, 0.09);
        let profile = root().join("profiles/euroc-rail.toml");
        assert!(
            s.cells[9].text.contains(&*profile.to_string_lossy()),
            "{}",
            s.cells[9].text
        );
    }

    #[test]
    fn a_cell_the_profile_refuses_is_an_error_naming_the_cell_key_and_value() {
        // 0.2 m/s is above the belt's v_max of 0.092 m/s.
        let body = SPEED_LENS.replace("0.09]", "0.2]");
        let e = sweep(&body).unwrap_err().to_string();
        assert!(e.contains("cell 8 (rail.cruise_speed_m_s = 0.2"), "{e}");
        assert!(e.contains("test.toml"), "{e}");
    }

    #[test]
    fn a_front_end_setting_the_experiment_leaves_unsaid_is_swept_in_a_table_made_for_it() {
        let body = "[sweep]\nname = \"x\"\nexperiment = \"../rail.toml\"\nseeds = [1]\n\
             [sweep.grid]\n\"tracker.stereo.min_zncc\" = [0.7, 0.9]\n";
        let s = sweep(body).unwrap();
        assert_eq!(s.cells.len(), 2);
        for (cell, zncc) in s.cells.iter().zip([0.7, 0.9]) {
            let table: toml::Table = cell.text.parse().unwrap();
            assert_eq!(
                table["tracker"]["stereo"]["min_zncc"].as_float(),
                Some(zncc)
            );
            // The rest of [tracker] is the experiment's.
            assert_eq!(table["tracker"]["front_end"].as_str(), Some("image"));
        }
    }

    /// A sweep over recordings: files and directories (their `.mcap` files, in name
    /// order), each once; perception keys only; its cells' settings read back.
    #[test]
    fn a_sweep_over_recordings_names_its_files_and_perception_settings_only() {
        let dir = tempfile::tempdir().unwrap();
        let runs = dir.path().join("runs");
        std::fs::create_dir(&runs).unwrap();
        for name in ["b.mcap", "a.mcap", "notes.txt"] {
            std::fs::write(runs.join(name), b"").unwrap();
        }
        let file = dir.path().join("s.toml");
        let parse = |recordings: &str, grid: &str| {
            let body =
                format!("[sweep]\nname = \"s\"\nrecordings = {recordings}\n[sweep.grid]\n{grid}\n");
            parse_sweep(&file, &body)
        };
        let grid = "\"tracker.min_distance_px\" = [10, 40]\n\"vo.min_inliers\" = [8]";
        let s = parse(r#"["runs"]"#, grid).unwrap();
        let names: Vec<_> = s
            .recordings
            .iter()
            .map(|p| p.file_name().unwrap())
            .collect();
        assert_eq!(names, ["a.mcap", "b.mcap"]);
        assert!((s.seeds.is_empty(), s.gaze.is_empty(), s.images) == (true, true, true));
        assert_eq!(s.cells.len(), 2);
        assert_eq!(
            cell_settings(&file, &s.cells[1].text).unwrap(),
            [
                (
                    "tracker.min_distance_px".to_string(),
                    toml::Value::Integer(40)
                ),
                ("vo.min_inliers".to_string(), toml::Value::Integer(8)),
            ]
        );
        for (recordings, grid, field, says) in [
            (
                r#"["runs", "runs/a.mcap"]"#,
                grid,
                "sweep.recordings",
                "a second time",
            ),
            (r#"["nope"]"#, grid, "sweep.recordings", "cannot read"),
            ("[]", grid, "sweep.recordings", "at least one"),
            (
                r#"["runs"]"#,
                "\"rail.stroke_m\" = [0.5]",
                "sweep.grid",
                "perception settings only",
            ),
            (
                r#"["runs"]"#,
                "\"tracker.front_end\" = [\"model\"]",
                "sweep.grid",
                "perception",
            ),
            (
                "[\"runs\"]\nseeds = [1]",
                grid,
                "sweep.seeds",
                "each recording's seed",
            ),
            (
                "[\"runs\"]\nimages = true",
                grid,
                "sweep.images",
                "each recording's seed",
            ),
        ] {
            let e = parse(recordings, grid).unwrap_err().to_string();
            assert!(
                e.contains(field) && e.contains(says),
                "{recordings} {grid}: {e}"
            );
        }
        // Without recordings, an experiment and seeds are required.
        let e = parse_sweep(&file, "[sweep]\nname = \"s\"\nseeds = [1]\n").unwrap_err();
        assert!(e.to_string().contains("sweep.experiment"), "{e}");
    }

    #[test]
    fn bad_sweeps_are_errors_naming_the_field() {
        let cases = [
            (
                r#""rail.cruise_speeed_m_s" = [0.02]"#,
                "unknown field `cruise_speeed_m_s`",
            ),
            (r#""rail_motion.cruise_speed_m_s" = [0.02]"#, "no such key"),
            (r#""rail.cruise_speed_m_s.x" = [0.02]"#, "no such key"),
            (
                r#""tracker.stereo.min_ncc" = [0.5]"#,
                "unknown field `min_ncc`",
            ),
            (
                r#""tracker.stereo.min_zncc" = [2.0]"#,
                "tracker.stereo.min_zncc = 2",
            ),
            (r#""rail.cruise_speed_m_s" = []"#, "non-empty list"),
            (
                r#""rail.cruise_speed_m_s" = ["fast"]"#,
                "is a float, this is a string",
            ),
            (r#""rig" = [1]"#, "is a table, this is a integer"),
        ];
        for (grid, want) in cases {
            let body = format!(
                "[sweep]\nname = \"x\"\nexperiment = \"../rail.toml\"\nseeds = [1]\n[sweep.grid]\n{grid}\n"
            );
            let e = sweep(&body).unwrap_err().to_string();
            assert!(e.contains(want), "{grid}: {e}");
        }
        let head = "[sweep]\nname = \"x\"\nexperiment = \"../rail.toml\"\n";
        for (rest, want) in [
            ("seeds = [1, 1]", "sweep.seeds = 1: is given twice"),
            ("seeds = [-3]", "sweep.seeds = -3"),
            ("seeds = { from = 1, count = 0 }", "sweep.seeds.count = 0"),
            ("seeds = [1]\ngaze = [\"maybe\"]", "sweep.gaze = \"maybe\""),
            ("seeds = [1]\ngaze = []", "sweep.gaze"),
            ("seeds = [1]\nspeed = 3", "unknown field `speed`"),
            (
                "seeds = { from = 1, count = 100000 }\n[sweep.grid]\n\"rail.stroke_m\" = [1.0, 2.0]",
                "at most 100000 runs",
            ),
        ] {
            let e = sweep(&format!("{head}{rest}\n")).unwrap_err().to_string();
            assert!(e.contains(want), "{rest}: {e}");
        }
        let e = sweep("[sweep]\nname = \"x\"\nexperiment = \"../nope.toml\"\nseeds = [1]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sweep.experiment = \"../nope.toml\": cannot read"),
            "{e}"
        );
    }

    /// `controller.policy` is not in the rail experiment (the report's springs are its
    /// default): the sweep sets it in `[controller]`, and each cell runs its policy.
    #[test]
    fn the_policies_sweep_sets_a_key_the_experiment_leaves_at_its_default() {
        for scene in ["policies-receding.toml", "policies-sparse.toml"] {
            let other = load_sweep(&root().join("experiments/sweeps").join(scene)).unwrap();
            assert_eq!((other.cells.len(), other.run_count()), (24, 960), "{scene}");
            // Sorted, not in the file's order (module doc).
            assert_eq!(
                other.keys,
                ["controller.policy", "rail.cruise_speed_m_s", "rig.profile"]
            );
        }
        let s = load_sweep(&root().join("experiments/sweeps/policies.toml")).unwrap();
        assert_eq!((s.cells.len(), s.run_count()), (24, 960));
        let policies: Vec<_> = s
            .cells
            .iter()
            .map(|cell| {
                let e = crate::config::parse_rail_experiment(
                    s.experiment.as_ref().unwrap(),
                    &cell.text,
                )
                .unwrap();
                e.controller.policy.name()
            })
            .collect();
        assert_eq!(&policies[..6], ["report"; 6]);
        assert_eq!(&policies[6..12], ["information"; 6]);
        assert_eq!(&policies[12..18], ["coverage"; 6]);
        assert_eq!(&policies[18..], ["handover"; 6]);
    }

    #[test]
    fn a_study_file_sweeps_too_and_no_grid_is_one_cell() {
        let body = "[sweep]\nname = \"s\"\nexperiment = \"../seed/motion-sphere.toml\"\nseeds = [1, 2]\ngaze = [\"on\"]\n";
        let s = sweep(body).unwrap();
        assert_eq!((s.cells.len(), s.run_count()), (1, 2));
        assert!(s.keys.is_empty());
    }
}
