//! A sweep as a Slurm job array: the batch script whose every array task runs one task of the
//! manifest (`gaze sweep run-task DIR --index $SLURM_ARRAY_TASK_ID`), the collect job that
//! depends on the array, and the `--array` lists that rerun what is missing. Text in, text
//! out; the command calls `sbatch`.
//!
//! Invariants: the array is `0-(N-1)` with at most `array_limit` tasks at once (`%K`); every
//! path in the script is absolute (a job runs wherever Slurm starts it); each job runs in the
//! sweep's directory (`--chdir=DIR`), not in the directory `sbatch` was called from; each
//! array task asks for the CPUs its run keeps busy (one thread of simulation, and a second
//! when it renders images: the plan's `cpus_per_task`); the logs go to `DIR/slurm/`. Slurm's own limit (`MaxArraySize`, 1001 by default)
//! is the cluster's: a larger sweep is refused by `sbatch`, which says so.

use std::path::Path;

/// What the user chose for the job array.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    /// Slurm's time format (`MM`, `HH:MM:SS`, `D-HH`, …), passed as given.
    pub time: Option<String>,
    /// At most this many array tasks at once (`%K`).
    pub array_limit: Option<usize>,
}

/// A value that goes into the script as one word: shell-quoted.
fn quoted(text: &str) -> String {
    if !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "/._-+=:,@%".contains(c))
    {
        text.to_string()
    } else {
        format!("'{}'", text.replace('\'', r"'\''"))
    }
}

/// A batch script: the shebang, `comment`, the job's own `#SBATCH` lines, its working
/// directory `DIR`, the options' (partition, time), its log under `DIR/slurm/`, and `gaze
/// ARGS` as its one command.
///
/// Without `--chdir` Slurm runs a job in the directory `sbatch` was called from (often a
/// checkout, or a home directory); nothing the job means to write depends on it (every
/// path here is absolute), but anything written relative to it would land there. `DIR` is
/// the sweep's own directory: it exists before submission (the manifest is in it), every
/// task already reads and writes under it, so the job can use it, and a stray file there
/// stays with the sweep it came from.
fn script(
    gaze: &Path,
    dir: &Path,
    comment: &[String],
    job: &[String],
    log: &str,
    options: &SlurmOptions,
    args: &str,
) -> String {
    let mut lines = vec!["#!/bin/bash".to_string()];
    lines.extend(comment.iter().map(|c| format!("# {c}")));
    lines.extend(job.iter().map(|j| format!("#SBATCH {j}")));
    lines.push(format!(
        "#SBATCH --chdir={}",
        quoted(&dir.display().to_string())
    ));
    lines.push(format!(
        "#SBATCH --output={}",
        quoted(&format!("{}/slurm/{log}", dir.display()))
    ));
    if let Some(p) = &options.partition {
        lines.push(format!("#SBATCH --partition={}", quoted(p)));
    }
    if let Some(t) = &options.time {
        lines.push(format!("#SBATCH --time={}", quoted(t)));
    }
    lines.push(format!(
        "exec {} sweep {args}",
        quoted(&gaze.display().to_string())
    ));
    lines.join("\n") + "\n"
}

/// The job array's batch script (`DIR/sweep.sbatch`) for `tasks` tasks of `cpus_per_task`
/// CPUs each (`SweepInfo::cpus_per_task`).
pub fn array_script(
    gaze: &Path,
    dir: &Path,
    name: &str,
    tasks: usize,
    cpus_per_task: usize,
    options: &SlurmOptions,
) -> String {
    let limit = options
        .array_limit
        .map_or(String::new(), |k| format!("%{k}"));
    script(
        gaze,
        dir,
        &[
            format!(
                "gaze sweep {name}: one array task per run of {}/manifest.jsonl.",
                dir.display()
            ),
            "Rerun some of them with: sbatch --array=3,17 THIS_FILE".to_string(),
        ],
        &[
            format!("--job-name={}", quoted(&format!("gaze-{name}"))),
            format!("--array=0-{}{limit}", tasks.saturating_sub(1)),
            "--ntasks=1".to_string(),
            format!("--cpus-per-task={cpus_per_task}"),
        ],
        "task-%A_%a.out",
        options,
        &format!(
            "run-task {} --index \"$SLURM_ARRAY_TASK_ID\"",
            quoted(&dir.display().to_string())
        ),
    )
}

/// The collect job's batch script (`DIR/collect.sbatch`), submitted to run after the array.
pub fn collect_script(gaze: &Path, dir: &Path, name: &str, options: &SlurmOptions) -> String {
    script(
        gaze,
        dir,
        &[format!(
            "gaze sweep {name}: the results and summary of what the array finished."
        )],
        &[
            format!("--job-name={}", quoted(&format!("gaze-{name}-collect"))),
            "--ntasks=1".to_string(),
        ],
        "collect-%j.out",
        options,
        &format!("collect {}", quoted(&dir.display().to_string())),
    )
}

/// The job id in what `sbatch --parsable` prints (`ID` or `ID;CLUSTER`).
pub fn parse_job_id(stdout: &str) -> Option<u64> {
    stdout.trim().split(';').next()?.trim().parse().ok()
}

/// Indices as an `--array` list with ranges (`0-3,7,9-10`).
pub fn array_list(indices: &[usize]) -> String {
    let mut sorted = indices.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let mut j = i;
        while j + 1 < sorted.len() && sorted[j + 1] == sorted[j] + 1 {
            j += 1;
        }
        parts.push(if i == j {
            sorted[i].to_string()
        } else {
            format!("{}-{}", sorted[i], sorted[j])
        });
        i = j + 1;
    }
    parts.join(",")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_array_script_runs_one_task_per_index() {
        let options = SlurmOptions {
            partition: Some("debug".into()),
            time: Some("00:10:00".into()),
            array_limit: Some(4),
        };
        let s = array_script(
            Path::new("/opt/gaze/bin/gaze"),
            Path::new("/data/my sweep"),
            "rail-speed",
            400,
            1,
            &options,
        );
        assert!(s.starts_with("#!/bin/bash\n"), "{s}");
        for line in [
            "#SBATCH --array=0-399%4",
            "#SBATCH --partition=debug",
            "#SBATCH --time=00:10:00",
            "#SBATCH --cpus-per-task=1",
            "#SBATCH --chdir='/data/my sweep'",
            "#SBATCH --output='/data/my sweep/slurm/task-%A_%a.out'",
            "exec /opt/gaze/bin/gaze sweep run-task '/data/my sweep' --index \"$SLURM_ARRAY_TASK_ID\"",
        ] {
            assert!(s.lines().any(|l| l == line), "{line} in\n{s}");
        }
        let plain = array_script(
            Path::new("/g"),
            Path::new("/d"),
            "x",
            1,
            2,
            &SlurmOptions::default(),
        );
        assert!(plain.lines().any(|l| l == "#SBATCH --array=0-0"), "{plain}");
        assert!(
            plain.lines().any(|l| l == "#SBATCH --cpus-per-task=2"),
            "{plain}"
        );
        assert!(!plain.contains("--partition"), "{plain}");
        let c = collect_script(Path::new("/g"), Path::new("/d"), "x", &options);
        assert!(c.lines().any(|l| l == "exec /g sweep collect /d"), "{c}");
        assert!(c.lines().any(|l| l == "#SBATCH --chdir=/d"), "{c}");
        assert!(c.lines().any(|l| l == "#SBATCH --partition=debug"), "{c}");
    }

    #[test]
    fn quoting_keeps_a_value_one_word() {
        assert_eq!(quoted("it's"), r"'it'\''s'");
        assert_eq!(quoted(""), "''");
        assert_eq!(quoted("a;rm -rf /"), "'a;rm -rf /'");
    }

    #[test]
    fn job_ids_and_array_lists() {
        assert_eq!(parse_job_id("1234\n"), Some(1234));
        assert_eq!(parse_job_id("77;cluster\n"), Some(77));
        assert_eq!(parse_job_id("Submitted batch job 5"), None);
        assert_eq!(array_list(&[9, 0, 1, 2, 3, 7, 10, 3]), "0-3,7,9-10");
        assert_eq!(array_list(&[5]), "5");
        assert_eq!(array_list(&[]), "");
    }
}
