//! Planning runs: which runs a command makes (the seed × gaze matrix of a rail set), where
//! each is recorded (file names), that nothing already recorded is overwritten, and pacing
//! a simulation to a multiple of real time.
//!
//! File names: `--out FILE.mcap` names the file (a study's base-speed sweep inserts
//! `-v<speed>` before the extension); `--out DIR` names files after the experiment and the
//! gaze switch (`rail-active.mcap`, a set `rail-active-seed3.mcap`); without `--out` they go
//! under `runs/` and also carry the start time (`stamp`, from [`compact_stamp`]), so the same
//! command run twice never collides. The start time is passed in: nothing here reads a clock.
//! Pacing waits on a clock and a sleep the caller gives. Every file a command writes whole
//! (a report's table, a sweep's plan and results) goes through [`write_atomically`].

use std::path::{Path, PathBuf};
use std::time::Duration;

#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error("--repeat 0: must be at least 1")]
    NoRuns,
    #[error("--out {path}: a set of runs (--gaze both, --repeat) needs a directory")]
    SetNeedsDirectory { path: PathBuf },
    #[error("{path}: already exists; a recording is never overwritten without --force")]
    Exists { path: PathBuf },
    #[error("{path}: exists and is not a directory; --out names a directory or a .mcap file")]
    NotADirectory { path: PathBuf },
    #[error("{path}: cannot create the directory")]
    CreateDirectory {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: cannot replace")]
    Replace {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

impl PlanError {
    /// The command line asked for something that cannot be (exit 2), as against a failure.
    pub fn is_bad_usage(&self) -> bool {
        matches!(
            self,
            PlanError::NoRuns
                | PlanError::SetNeedsDirectory { .. }
                | PlanError::Exists { .. }
                | PlanError::NotADirectory { .. }
        )
    }
}

/// `20261212T091028Z` from `2026-12-12T09:10:28Z`: a start time for file names.
pub fn compact_stamp(rfc3339: &str) -> String {
    rfc3339
        .chars()
        .filter(|c| !matches!(c, '-' | ':'))
        .collect()
}

/// The name a file has while it is written: `NAME.partial` (a recording of a sweep's task,
/// a file written atomically).
pub fn partial(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push(".partial");
    PathBuf::from(name)
}

/// Writes `path` through `NAME.partial` and a rename, synced before the rename: a reader
/// (or a process killed mid-write) finds the old file or the new one, never half of one.
/// `write` fills the partial file.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&mut std::fs::File) -> std::io::Result<()>,
) -> std::io::Result<()> {
    let partial = partial(path);
    let mut file = std::fs::File::create(&partial)?;
    write(&mut file)?;
    file.sync_all()?;
    std::fs::rename(&partial, path)
}

/// Which side of a comparison a run is on: gaze control off (the baseline) or on (active).
/// Files and reports name a side `baseline` or `active`; the experiment's switch and a
/// recording's `gaze` metadata keep `off` and `on`, which serde also reads as a side (the
/// sweep directories planned before there was a `Side` say `off`/`on`).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    #[serde(alias = "off")]
    Baseline,
    #[serde(alias = "on")]
    Active,
}

impl Side {
    pub fn from_gaze_on(gaze_on: bool) -> Side {
        if gaze_on {
            Side::Active
        } else {
            Side::Baseline
        }
    }

    pub fn gaze_on(self) -> bool {
        self == Side::Active
    }

    /// `baseline` or `active`: in file names and reports.
    pub fn name(self) -> &'static str {
        match self {
            Side::Baseline => "baseline",
            Side::Active => "active",
        }
    }

    /// `off` or `on`: the experiment's `gaze` switch, as files and the command line give it.
    pub fn switch(self) -> &'static str {
        match self {
            Side::Baseline => "off",
            Side::Active => "on",
        }
    }
}

impl std::fmt::Display for Side {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One run of a rail set.
#[derive(Clone, Debug, PartialEq)]
pub struct RailRun {
    pub gaze_on: bool,
    pub seed: u64,
    pub path: PathBuf,
}

/// The runs of `gazes` × `repeat` seeds from `first_seed` (seed-major: each seed's runs
/// together, in the order of `gazes`), and their recordings (module doc).
pub fn rail_runs(
    name: &str,
    gazes: &[bool],
    first_seed: u64,
    repeat: u32,
    out: Option<&Path>,
    stamp: &str,
) -> Result<Vec<RailRun>, PlanError> {
    if repeat == 0 {
        return Err(PlanError::NoRuns);
    }
    let runs: Vec<(bool, u64)> = (0..repeat)
        .flat_map(|k| gazes.iter().map(move |g| (*g, first_seed + u64::from(k))))
        .collect();
    let paths: Vec<PathBuf> = if let [(gaze_on, _)] = runs[..] {
        study_paths(out, name, gaze_on, &[None], stamp)
    } else {
        let dir = match out {
            Some(out) if is_mcap(out) => {
                return Err(PlanError::SetNeedsDirectory {
                    path: out.to_path_buf(),
                });
            }
            Some(dir) => dir.to_path_buf(),
            None => PathBuf::from("runs").join(format!("{name}-{stamp}")),
        };
        runs.iter()
            .map(|(g, seed)| dir.join(format!("{name}-{}-seed{seed}.mcap", Side::from_gaze_on(*g))))
            .collect()
    };
    Ok(runs
        .into_iter()
        .zip(paths)
        .map(|((gaze_on, seed), path)| RailRun {
            gaze_on,
            seed,
            path,
        })
        .collect())
}

fn is_mcap(path: &Path) -> bool {
    path.extension().is_some_and(|e| e == "mcap")
}

/// One recording per base speed of a study (`None`: the study's one speed).
pub fn study_paths(
    out: Option<&Path>,
    name: &str,
    gaze_on: bool,
    speeds: &[Option<f64>],
    stamp: &str,
) -> Vec<PathBuf> {
    let gaze = Side::from_gaze_on(gaze_on).name();
    let suffix = |speed: &Option<f64>| match (speed, speeds.len()) {
        (Some(v), n) if n > 1 => format!("-v{v}"),
        _ => String::new(),
    };
    match out {
        Some(file) if is_mcap(file) => {
            let stem = file.file_stem().unwrap_or_default().to_string_lossy();
            speeds
                .iter()
                .map(|v| file.with_file_name(format!("{stem}{}.mcap", suffix(v))))
                .collect()
        }
        Some(dir) => speeds
            .iter()
            .map(|v| dir.join(format!("{name}-{gaze}{}.mcap", suffix(v))))
            .collect(),
        None => speeds
            .iter()
            .map(|v| PathBuf::from("runs").join(format!("{name}-{gaze}-{stamp}{}.mcap", suffix(v))))
            .collect(),
    }
}

/// Creates the directories and refuses (or with `force`, removes) existing files, all
/// before anything runs.
pub fn prepare_outputs(paths: &[PathBuf], force: bool) -> Result<(), PlanError> {
    for path in paths {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            if dir.exists() && !dir.is_dir() {
                return Err(PlanError::NotADirectory {
                    path: dir.to_path_buf(),
                });
            }
            std::fs::create_dir_all(dir).map_err(|source| PlanError::CreateDirectory {
                path: dir.to_path_buf(),
                source,
            })?;
        }
        if path.exists() {
            if !force {
                return Err(PlanError::Exists { path: path.clone() });
            }
            std::fs::remove_file(path).map_err(|source| PlanError::Replace {
                path: path.clone(),
                source,
            })?;
        }
    }
    Ok(())
}

/// Holds a run back to `factor` × real time: at run time `t_s` it waits until `t_s /
/// factor` has passed on the caller's clock since the loop first asked. Run time 0 is that
/// first call, not the pacer's making: the loop's set-up (the VO, the renderer, the
/// `run started` event) is not run time, so a slow start-up neither shortens the first
/// second nor lets a message out early — and every message a paced run logs is logged at
/// least `t_s / factor` after the one that opened the run.
pub struct Pacer<'a> {
    factor: f64,
    elapsed: &'a dyn Fn() -> Duration,
    sleep: &'a dyn Fn(Duration),
    /// `elapsed` at the first call: the wall time of run time 0.
    origin: std::cell::Cell<Option<Duration>>,
}

impl<'a> Pacer<'a> {
    /// `factor` must be positive and finite (the command line checks it); `elapsed` is a
    /// monotonic clock from any origin.
    pub fn new(
        factor: f64,
        elapsed: &'a dyn Fn() -> Duration,
        sleep: &'a dyn Fn(Duration),
    ) -> Pacer<'a> {
        Pacer {
            factor,
            elapsed,
            sleep,
            origin: std::cell::Cell::new(None),
        }
    }

    pub fn wait_for(&self, t_s: f64) {
        let now = (self.elapsed)();
        let origin = self.origin.get().unwrap_or(now);
        self.origin.set(Some(origin));
        let due = Duration::try_from_secs_f64(t_s / self.factor)
            .ok()
            .and_then(|after| origin.checked_add(after))
            .unwrap_or(Duration::MAX);
        if let Some(wait) = due.checked_sub(now) {
            (self.sleep)(wait);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;

    #[test]
    fn a_set_is_seed_major_and_named_by_side_and_seed() {
        let runs = rail_runs("rail", &[false, true], 3, 2, Some(Path::new("out")), "S").unwrap();
        let names: Vec<(bool, u64, &str)> = runs
            .iter()
            .map(|r| (r.gaze_on, r.seed, r.path.to_str().unwrap()))
            .collect();
        assert_eq!(
            names,
            [
                (false, 3, "out/rail-baseline-seed3.mcap"),
                (true, 3, "out/rail-active-seed3.mcap"),
                (false, 4, "out/rail-baseline-seed4.mcap"),
                (true, 4, "out/rail-active-seed4.mcap"),
            ]
        );
        let one = rail_runs("rail", &[true], 1, 1, None, "20261212T091028Z").unwrap();
        assert_eq!(
            one[0].path,
            Path::new("runs/rail-active-20261212T091028Z.mcap")
        );
        let file = rail_runs("rail", &[false, true], 1, 1, Some(Path::new("x.mcap")), "S");
        assert!(matches!(file, Err(PlanError::SetNeedsDirectory { .. })));
        assert!(matches!(
            rail_runs("rail", &[true], 1, 0, None, "S"),
            Err(PlanError::NoRuns)
        ));
        assert_eq!(compact_stamp("2026-12-12T09:10:28Z"), "20261212T091028Z");
    }

    #[test]
    fn a_study_sweep_names_each_speed() {
        let speeds = [Some(0.5), Some(1.0)];
        let paths = study_paths(Some(Path::new("a/run.mcap")), "s", true, &speeds, "S");
        assert_eq!(
            paths,
            [Path::new("a/run-v0.5.mcap"), Path::new("a/run-v1.mcap")]
        );
        let one = study_paths(Some(Path::new("d")), "s", false, &[Some(0.5)], "S");
        assert_eq!(one, [Path::new("d/s-baseline.mcap")]);
    }

    #[test]
    fn existing_recordings_are_refused_unless_forced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/run.mcap");
        prepare_outputs(std::slice::from_ref(&path), false).unwrap();
        std::fs::write(&path, b"recorded").unwrap();
        let refused = prepare_outputs(std::slice::from_ref(&path), false).unwrap_err();
        assert!(refused.is_bad_usage() && refused.to_string().contains("--force"));
        assert_eq!(std::fs::read(&path).unwrap(), b"recorded");
        prepare_outputs(std::slice::from_ref(&path), true).unwrap();
        assert!(!path.exists());
    }

    #[test]
    fn the_pacer_sleeps_until_the_run_time_is_due_counted_from_its_first_call() {
        let now = Cell::new(Duration::from_millis(100));
        let slept = Cell::new(Duration::ZERO);
        let elapsed = || now.get();
        let sleep = |d: Duration| slept.set(slept.get() + d);
        let pacer = Pacer::new(2.0, &elapsed, &sleep);
        // Set-up took 0.1 s before the first call: run time 0 is now, not the making.
        pacer.wait_for(0.0);
        assert_eq!(slept.get(), Duration::ZERO);
        pacer.wait_for(1.0);
        assert_eq!(slept.get(), Duration::from_millis(500));
        now.set(Duration::from_millis(700));
        pacer.wait_for(1.0);
        assert_eq!(
            slept.get(),
            Duration::from_millis(500),
            "already due: no sleep"
        );
        // A late loop is not made to wait for what is already past, nor does it shift the
        // origin: 2 s of run time is due at 0.1 + 1.0 s.
        now.set(Duration::from_millis(1000));
        pacer.wait_for(2.0);
        assert_eq!(slept.get(), Duration::from_millis(600));
        // A time too far to represent waits as long as it can rather than panicking.
        let tiny = Pacer::new(1e-308, &elapsed, &sleep);
        tiny.wait_for(0.0);
        now.set(Duration::MAX);
        tiny.wait_for(1.0);
    }
}
