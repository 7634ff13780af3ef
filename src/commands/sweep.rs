//! `gaze sweep SWEEP.toml [--out DIR] [--workers N] [--resume] [--json]`: every (cell, seed,
//! gaze side) of a sweep file on a local pool of worker processes, one recording and one
//! analysis per run under `DIR/runs/`, then the results table, the summary and the plots.
//! `--slurm` writes the manifest and a job-array script instead (and `--submit` submits it
//! with a collect job after it); `gaze sweep run-task DIR --index I` runs one task (what each
//! worker and each array task runs) and `gaze sweep collect DIR` builds the results from what
//! finished and says how to rerun what did not.
//!
//! Each local task is a child process (`gaze sweep run-task`), so a run that crashes or
//! aborts takes only itself down; the children are in their own process group (Ctrl-C
//! reaches only the sweep, which then starts nothing new and lets the running runs finish)
//! and die with the sweep (`PR_SET_PDEATHSIG`), so a killed sweep leaves only whole results
//! and `.partial` files. Exit codes: 0 all finished, 3 some failed (or, for `collect`, some
//! are missing), 2 bad input, 1 stopped or could not run.

use std::io::Read as _;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::atomic::Ordering;
use std::time::Instant;

use anyhow::Context as _;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde_json::json;

use super::{Context, Outcome, UsageError};
use crate::sweep::pool::{Event, run_pool};
use crate::sweep::results::{Collected, collect, write_outputs};
use crate::sweep::slurm::{SlurmOptions, array_list, array_script, collect_script, parse_job_id};
use crate::sweep::task::{Status, TaskResult, run_task, write_result};
use crate::sweep::{SweepError, SweepPlan, plan_sweep, read_plan, write_plan};

/// Test hooks: `gaze sweep run-task` panics (or waits ten minutes, to be killed), before its
/// run, for the task of this index. How the tests make a task panic, or die mid-way under
/// Slurm; nothing else reads them.
const PANIC_HOOK: &str = "GAZE_TEST_PANIC_TASK";
const STALL_HOOK: &str = "GAZE_TEST_STALL_TASK";

#[derive(Debug, clap::Args)]
#[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
pub struct Args {
    #[command(subcommand)]
    pub step: Option<Step>,
    /// The sweep file (TOML; `experiments/sweeps/`).
    #[arg(required = true)]
    pub sweep: Option<PathBuf>,
    /// The sweep directory [default: sweeps/NAME, the sweep's name].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Runs at once [default: the number of cores].
    #[arg(long, value_name = "N")]
    pub workers: Option<usize>,
    /// Finish a sweep in DIR: skip the runs whose result exists for the same configuration.
    #[arg(long)]
    pub resume: bool,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write DIR/manifest.jsonl and DIR/sweep.sbatch (a Slurm job array) instead of running.
    #[arg(long)]
    pub slurm: bool,
    /// With --slurm: the partition.
    #[arg(long, requires = "slurm", value_name = "P")]
    pub partition: Option<String>,
    /// With --slurm: each task's time limit (Slurm's format, e.g. 00:10:00).
    #[arg(long, requires = "slurm", value_name = "T")]
    pub time: Option<String>,
    /// With --slurm: at most K array tasks at once.
    #[arg(long, requires = "slurm", value_name = "K")]
    pub array_limit: Option<usize>,
    /// With --slurm: submit the array with sbatch, and `gaze sweep collect DIR` after it.
    #[arg(long, requires = "slurm")]
    pub submit: bool,
}

#[derive(Debug, clap::Subcommand)]
pub enum Step {
    /// Run one task of a planned sweep (what each worker and each Slurm array task runs).
    RunTask {
        /// The sweep directory.
        dir: PathBuf,
        /// The task's index in DIR/manifest.jsonl.
        #[arg(long)]
        index: usize,
    },
    /// Build DIR's results and summary from the tasks that finished; list the missing ones.
    Collect {
        /// The sweep directory.
        dir: PathBuf,
        /// Print one JSON document on stdout.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    match args.step {
        Some(Step::RunTask { dir, index }) => run_one(&dir, index),
        Some(Step::Collect { dir, json }) => collect_dir(&dir, json),
        None => sweep(ctx, &args),
    }
}

/// Sweep errors that are bad input become usage errors (exit 2).
fn usage(e: SweepError) -> anyhow::Error {
    if e.is_bad_input() {
        UsageError(crate::text::error_text(&e)).into()
    } else {
        e.into()
    }
}

fn canonical(dir: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(dir).with_context(|| format!("{}: cannot resolve", dir.display()))
}

fn sweep(ctx: &Context, args: &Args) -> anyhow::Result<Outcome> {
    let file = args.sweep.as_deref().expect("clap requires the sweep file");
    let loaded = crate::config::load_sweep(file).context("cannot load the sweep")?;
    let mut plan = plan_sweep(&loaded, env!("CARGO_PKG_VERSION")).map_err(usage)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| Path::new("sweeps").join(&plan.info.name));
    if args.workers == Some(0) {
        return Err(UsageError("--workers 0: at least one worker".to_string()).into());
    }
    if args.resume {
        crate::sweep::keep_planned_names(&dir, &mut plan);
    }
    write_plan(&dir, &plan, args.resume).map_err(usage)?;
    let dir = canonical(&dir)?;
    if args.slurm {
        return slurm(args, &dir, &plan);
    }
    let workers = args
        .workers
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    // Without --resume every task runs; with it, those without a current ok result.
    let done = args.resume.then(|| collect(&dir, &plan));
    let pending: Vec<usize> = (0..plan.tasks.len())
        .filter(|&i| {
            !done.as_ref().is_some_and(|d| {
                d.results[i]
                    .as_ref()
                    .is_some_and(|r| r.status == Status::Ok)
            })
        })
        .collect();
    let skipped = plan.tasks.len() - pending.len();
    eprintln!(
        "gaze: sweep {}: {} runs ({}) in {}; {} to run on {workers} workers{}",
        plan.info.name,
        plan.tasks.len(),
        plan.info.shape(),
        dir.display(),
        pending.len(),
        if skipped > 0 {
            format!(", {skipped} finished before")
        } else {
            String::new()
        }
    );
    let stop = super::stop_on_signals(
        "stop requested: no new runs start; the running ones finish",
        Box::new(|| "the running runs were stopped (only their .partial files remain)".to_string()),
    )?;
    let wall = Instant::now();
    let left = run_local(ctx, &dir, &plan, &pending, workers, &stop)?;
    let timing = Timing {
        wall_s: wall.elapsed().as_secs_f64(),
        ran: pending.len() - left.len(),
        peak_rss_mb: children_peak_rss_mb(),
    };
    let collected = collect(&dir, &plan);
    let outputs = write_outputs(&dir, &plan, &collected).map_err(usage)?;
    report(args.json, &dir, &plan, &collected, &outputs, Some(timing))?;
    if stop.load(Ordering::SeqCst) {
        anyhow::bail!(
            "{}: stopped before the end: {} runs did not start (gaze sweep {} --out {} --resume finishes it)",
            dir.display(),
            left.len(),
            file.display(),
            dir.display()
        );
    }
    Ok(ending(&collected))
}

fn ending(collected: &Collected) -> Outcome {
    if collected.failed().is_empty() && collected.missing().is_empty() {
        Outcome::Success
    } else {
        Outcome::DataLost
    }
}

/// The pool, each task a `gaze sweep run-task` child; a child that ends without a result
/// gets a failed one written for it. Returns the tasks never started.
fn run_local(
    ctx: &Context,
    dir: &Path,
    plan: &SweepPlan,
    pending: &[usize],
    workers: usize,
    stop: &std::sync::atomic::AtomicBool,
) -> anyhow::Result<Vec<usize>> {
    let exe = std::env::current_exe().context("cannot find the gaze executable")?;
    let info = super::run::provenance(crate::record::header::Backend::Sim);
    // A run's outcome: `None` when it finished, else its error (read once, here).
    let run = |_worker: usize, index: usize| -> Option<String> {
        let task = &plan.tasks[index];
        let start = Instant::now();
        let ended = run_child(&exe, dir, index);
        if let Some(result) = crate::sweep::task::read_result(dir, task)
            .filter(|r| r.config_hash == task.config_hash && ended.is_ok())
        {
            return match result.status {
                Status::Ok => None,
                Status::Failed => Some(result.error.unwrap_or_default()),
            };
        }
        let error = match ended {
            Ok(()) => "the task's process ended without a result".to_string(),
            Err(e) => e,
        };
        let failed = TaskResult::failed(task, error.clone(), start.elapsed().as_secs_f64(), &info);
        match write_result(dir, task, &failed) {
            Ok(()) => Some(error),
            Err(e) => Some(format!("{error}; and {e}")),
        }
    };
    let progress = Progress::new(ctx, pending.len(), workers);
    let mut failures = 0;
    let left = run_pool(pending, workers, stop, &run, &mut |event| match event {
        Event::Started { worker, index } => progress.started(worker, &plan.tasks[index]),
        Event::Finished {
            worker,
            index,
            outcome,
        } => {
            if let Some(error) = outcome {
                failures += 1;
                progress.println(&format!(
                    "gaze: task {index} ({}) failed: {error}",
                    plan.tasks[index].describe()
                ));
            }
            progress.finished(worker, failures);
        }
    });
    progress.clear();
    Ok(left)
}

/// Runs `gaze sweep run-task DIR --index I` and waits for it; the error names how it ended
/// and the end of what it said on stderr.
fn run_child(exe: &Path, dir: &Path, index: usize) -> Result<(), String> {
    use std::os::unix::process::CommandExt as _;
    let mut command = std::process::Command::new(exe);
    command
        .args(["sweep", "run-task"])
        .arg(dir)
        .args(["--index", &index.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        // Ctrl-C at the terminal goes to the sweep alone, which lets the runs finish.
        .process_group(0);
    let sweep = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the child between fork and exec and only calls prctl and
    // getppid, which are async-signal-safe; it allocates nothing.
    unsafe {
        command.pre_exec(move || {
            // The child dies with the sweep (a killed sweep leaves no orphan runs behind).
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            // A sweep killed between the fork and the prctl sends no signal: the child
            // would run its task as an orphan, beside the resumed sweep's run of the same
            // task (they removed each other's `.partial`). Seen on a loaded machine.
            if libc::getppid() != sweep {
                return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
            }
            Ok(())
        });
    }
    let mut child = command
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    let mut stderr = String::new();
    if let Some(mut pipe) = child.stderr.take() {
        let _ = pipe.read_to_string(&mut stderr);
    }
    let status = child
        .wait()
        .map_err(|e| format!("cannot wait for the task: {e}"))?;
    if status.success() {
        return Ok(());
    }
    let tail = said(&stderr);
    let how = match (
        status.code(),
        std::os::unix::process::ExitStatusExt::signal(&status),
    ) {
        (Some(code), _) => format!("exit code {code}"),
        (None, Some(signal)) => format!("signal {signal}"),
        _ => "an unknown status".to_string(),
    };
    Err(format!(
        "the task's process ended with {how}{}",
        if tail.is_empty() {
            String::new()
        } else {
            format!(": {}", tail.join(" / "))
        }
    ))
}

/// What a task that died said last: a panic's place and message, else its last lines.
fn said(stderr: &str) -> Vec<&str> {
    let lines: Vec<&str> = stderr.lines().collect();
    if let Some(at) = lines.iter().position(|l| l.contains("panicked at")) {
        return lines[at..].iter().take(2).copied().collect();
    }
    let from = lines.len().saturating_sub(3);
    lines[from..].to_vec()
}

/// The progress bars on a terminal: the sweep's, and one line per worker.
struct Progress {
    bars: Option<(MultiProgress, ProgressBar, Vec<ProgressBar>)>,
}

impl Progress {
    fn new(ctx: &Context, tasks: usize, workers: usize) -> Progress {
        let bars = ctx.stderr_is_terminal.then(|| {
            let multi = MultiProgress::new();
            let overall = multi.add(ProgressBar::new(tasks as u64));
            overall.set_style(
                ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} runs  {elapsed} elapsed, {eta} left  {msg}",
                )
                .expect("a valid template"),
            );
            let lines = (0..workers)
                .map(|_| {
                    let line = multi.add(ProgressBar::new_spinner());
                    line.set_style(
                        ProgressStyle::with_template("  {prefix}: {msg}")
                            .expect("a valid template"),
                    );
                    line
                })
                .collect::<Vec<_>>();
            for (w, line) in lines.iter().enumerate() {
                line.set_prefix(format!("worker {}", w + 1));
                line.set_message("waiting");
            }
            (multi, overall, lines)
        });
        Progress { bars }
    }

    fn started(&self, worker: usize, task: &crate::sweep::Task) {
        if let Some((_, _, lines)) = &self.bars {
            lines[worker].set_message(format!("task {}: {}", task.index, task.describe()));
        }
    }

    fn finished(&self, worker: usize, failures: usize) {
        if let Some((_, overall, lines)) = &self.bars {
            overall.inc(1);
            if failures > 0 {
                overall.set_message(format!("{failures} failed"));
            }
            lines[worker].set_message("waiting");
        }
    }

    fn println(&self, line: &str) {
        match &self.bars {
            Some((multi, _, _)) => {
                let _ = multi.println(line);
            }
            None => eprintln!("{line}"),
        }
    }

    fn clear(&self) {
        if let Some((multi, _, _)) = &self.bars {
            let _ = multi.clear();
        }
    }
}

/// How long the runs of this invocation took, and the most memory one of them held.
#[derive(Clone, Copy, Debug, serde::Serialize)]
struct Timing {
    wall_s: f64,
    /// Runs started (and ended) by this invocation.
    ran: usize,
    /// The largest peak RSS of one run's process, MB (`getrusage(RUSAGE_CHILDREN)`).
    peak_rss_mb: Option<f64>,
}

/// The peak resident set of the largest child waited for, MB.
fn children_peak_rss_mb() -> Option<f64> {
    // SAFETY: getrusage writes only into the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut usage) } == 0;
    // ru_maxrss is in kilobytes on Linux.
    (ok && usage.ru_maxrss > 0).then(|| usage.ru_maxrss as f64 / 1024.0)
}

/// What the sweep (or collect) says at the end: a few lines, or one JSON document.
fn report(
    json_out: bool,
    dir: &Path,
    plan: &SweepPlan,
    collected: &Collected,
    outputs: &crate::sweep::results::Outputs,
    timing: Option<Timing>,
) -> anyhow::Result<()> {
    let missing = collected.missing();
    let rerun = (!missing.is_empty()).then(|| {
        format!(
            "sbatch --array={} {}",
            array_list(&missing),
            dir.join("sweep.sbatch").display()
        )
    });
    if json_out {
        let doc = json!({
            "sweep": plan.info.name,
            "dir": dir.display().to_string(),
            "tasks": plan.tasks.len(),
            "ok": collected.ok(),
            "failed": collected.failed(),
            "missing": missing,
            "rerun": rerun,
            "ran": timing.map(|t| t.ran),
            "wall_time_s": timing.map(|t| t.wall_s),
            "peak_rss_per_run_mb": timing.and_then(|t| t.peak_rss_mb),
            "outputs": outputs,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
        return Ok(());
    }
    println!(
        "sweep {}: {} runs, {} finished, {} failed, {} missing{}",
        plan.info.name,
        plan.tasks.len(),
        collected.ok(),
        collected.failed().len(),
        missing.len(),
        timing.map_or(String::new(), |t| format!(
            "; {} run in {:.1} s{}",
            t.ran,
            t.wall_s,
            t.peak_rss_mb
                .map_or(String::new(), |mb| format!(", at most {mb:.0} MB each"))
        ))
    );
    if !missing.is_empty() {
        println!("missing tasks: {}", array_list(&missing));
        if let Some(line) = &rerun {
            println!(
                "rerun them: {line}   (or gaze sweep SWEEP.toml --out {} --resume)",
                dir.display()
            );
        }
    }
    println!("results: {}", outputs.results[1].display());
    println!("summary: {}", outputs.summary.display());
    Ok(())
}

/// `--slurm`: the scripts, and with `--submit` the array and the collect job after it.
fn slurm(args: &Args, dir: &Path, plan: &SweepPlan) -> anyhow::Result<Outcome> {
    let exe = std::env::current_exe().context("cannot find the gaze executable")?;
    let options = SlurmOptions {
        partition: args.partition.clone(),
        time: args.time.clone(),
        array_limit: args.array_limit,
    };
    if args.array_limit == Some(0) {
        return Err(UsageError("--array-limit 0: at least one task at a time".to_string()).into());
    }
    let logs = dir.join("slurm");
    std::fs::create_dir_all(&logs).with_context(|| format!("{}: cannot create", logs.display()))?;
    let array = dir.join("sweep.sbatch");
    let collect_job = dir.join("collect.sbatch");
    let name = &plan.info.name;
    for (path, text) in [
        (
            &array,
            array_script(
                &exe,
                dir,
                name,
                plan.tasks.len(),
                plan.info.cpus_per_task,
                &options,
            ),
        ),
        (&collect_job, collect_script(&exe, dir, name, &options)),
    ] {
        std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))?;
    }
    let mut jobs = None;
    if args.submit {
        let array_id = sbatch(&[array.as_os_str()])?;
        let dependency = format!("--dependency=afterok:{array_id}");
        // A task that died leaves the dependency unsatisfiable: the collect job is then
        // cancelled rather than left pending for ever (`gaze sweep collect DIR` by hand).
        let collect_id = sbatch(&[
            dependency.as_ref(),
            "--kill-on-invalid-dep=yes".as_ref(),
            collect_job.as_os_str(),
        ])?;
        eprintln!(
            "gaze: submitted the array as job {array_id} ({} tasks) and the collect job as {collect_id} (after it)",
            plan.tasks.len()
        );
        jobs = Some((array_id, collect_id));
    }
    if args.json {
        let doc = json!({
            "sweep": plan.info.name,
            "dir": dir.display().to_string(),
            "tasks": plan.tasks.len(),
            "manifest": dir.join(crate::sweep::MANIFEST_FILE).display().to_string(),
            "array_script": array.display().to_string(),
            "collect_script": collect_job.display().to_string(),
            "array_job": jobs.map(|j| j.0),
            "collect_job": jobs.map(|j| j.1),
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        println!(
            "sweep {}: {} tasks in {}",
            plan.info.name,
            plan.tasks.len(),
            dir.join(crate::sweep::MANIFEST_FILE).display()
        );
        match jobs {
            Some((a, c)) => println!("submitted: array job {a}, collect job {c}"),
            None => println!(
                "submit: sbatch {}; then, after it: sbatch --dependency=afterok:<array job> {}",
                array.display(),
                collect_job.display()
            ),
        }
    }
    Ok(Outcome::Success)
}

/// `sbatch --parsable ARGS…`: the job id.
fn sbatch(args: &[&std::ffi::OsStr]) -> anyhow::Result<u64> {
    let output = std::process::Command::new("sbatch")
        .arg("--parsable")
        .args(args)
        .stdin(Stdio::null())
        .output()
        .context("cannot run sbatch (is Slurm installed and on PATH?)")?;
    let stdout = String::from_utf8_lossy(&output.stdout);
    if !output.status.success() {
        anyhow::bail!(
            "sbatch refused the job ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        );
    }
    parse_job_id(&stdout).with_context(|| format!("sbatch printed no job id: {stdout:?}"))
}

/// `run-task DIR --index I`: exit 0 once a result (ok or failed) is written.
fn run_one(dir: &Path, index: usize) -> anyhow::Result<Outcome> {
    let plan = read_plan(dir).map_err(usage)?;
    let dir = canonical(dir)?;
    if std::env::var(PANIC_HOOK).is_ok_and(|v| v == index.to_string()) {
        panic!("task {index}: made to panic by {PANIC_HOOK}");
    }
    if std::env::var(STALL_HOOK).is_ok_and(|v| v == index.to_string()) {
        eprintln!("gaze: task {index}: made to wait by {STALL_HOOK}");
        std::thread::sleep(std::time::Duration::from_secs(600));
    }
    let info = super::run::provenance(crate::record::header::Backend::Sim);
    let start = Instant::now();
    let elapsed = || start.elapsed().as_secs_f64();
    let result = run_task(&dir, &plan, index, &info, &elapsed).map_err(usage)?;
    match &result.status {
        Status::Ok => eprintln!(
            "gaze: task {index} ({}): ok in {:.2} s",
            plan.tasks[index].describe(),
            result.wall_time_s
        ),
        Status::Failed => eprintln!(
            "gaze: task {index} ({}): failed: {}",
            plan.tasks[index].describe(),
            result.error.as_deref().unwrap_or("")
        ),
    }
    Ok(Outcome::Success)
}

/// `collect DIR`: the results and summary of what finished.
fn collect_dir(dir: &Path, json_out: bool) -> anyhow::Result<Outcome> {
    let plan = read_plan(dir).map_err(usage)?;
    let dir = canonical(dir)?;
    let collected = collect(&dir, &plan);
    let outputs = write_outputs(&dir, &plan, &collected).map_err(usage)?;
    report(json_out, &dir, &plan, &collected, &outputs, None)?;
    Ok(ending(&collected))
}
