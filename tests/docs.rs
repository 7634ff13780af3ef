//! The commands in README.md and docs/ run as written (docs/testing.md, "Commands in these
//! docs"). Every `$ gaze …` line of a ```` ```console ```` block is run, page by page, in
//! order, in a scratch directory of the page's own that has the checkout's `experiments/`,
//! `profiles/` and `foxglove/` under those names — so a page's later commands read what its
//! earlier ones wrote, and a page cannot lean on another. A command must exit 0 unless its
//! line ends with `# exit N`; one ending in ` &` runs in the background (the path after its
//! `--port-link`, if any, is waited for) until the page's last command has run. Blocks
//! marked ```` ```console hardware ```` (servos, a ROS master, Slurm, hours) are not run,
//! and are counted. A `gaze` command line anywhere else in a code block — an indented block,
//! another fence — is an error: a reader would take it for an example that works.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

use common::{Running, binary, root};

/// One command of a page: where it stands, its words after `gaze`, and what it must do.
#[derive(Debug, PartialEq)]
struct DocCommand {
    line: usize,
    args: Vec<String>,
    exit: i32,
    background: bool,
}

/// A page's commands: those to run, the number not run (hardware blocks), and the lines
/// that break the conventions.
#[derive(Debug, Default)]
struct Page {
    run: Vec<DocCommand>,
    not_run: usize,
    errors: Vec<String>,
}

fn parse_page(name: &str, text: &str) -> Page {
    let mut page = Page::default();
    // The fence's info string while inside one.
    let mut fence: Option<String> = None;
    let mut pending: Option<(usize, String)> = None;
    for (index, raw) in text.lines().enumerate() {
        let number = index + 1;
        let trimmed = raw.trim_start();
        if let Some(info) = trimmed.strip_prefix("```") {
            fence = match fence {
                Some(_) => None,
                None => Some(info.trim().to_string()),
            };
            continue;
        }
        let info = fence.as_deref();
        let console = matches!(info, Some("console"));
        let hardware = matches!(info, Some("console hardware"));
        if let Some((first, mut joined)) = pending.take() {
            // A continuation line of the command before.
            let part = trimmed.trim_end();
            match part.strip_suffix('\\') {
                Some(more) => {
                    joined.push_str(more);
                    pending = Some((first, joined));
                }
                None => {
                    joined.push_str(part);
                    if console {
                        page.push(name, first, &joined);
                    }
                }
            }
            continue;
        }
        if let Some(command) = trimmed.strip_prefix("$ ") {
            if hardware {
                page.not_run += usize::from(command.starts_with("gaze "));
                continue;
            }
            if !console {
                continue;
            }
            match command.trim_end().strip_suffix('\\') {
                Some(first) => pending = Some((number, first.to_string())),
                None => page.push(name, number, command),
            }
            continue;
        }
        // A `gaze` line outside the run blocks: an indented block (four spaces, not in a
        // list) or another fence.
        let indented = fence.is_none() && raw.starts_with("    ");
        let in_other_fence = fence.is_some() && !console && !hardware;
        if (indented || in_other_fence) && trimmed.starts_with("gaze ") {
            page.errors.push(format!(
                "{name}:{number}: `{trimmed}` is a gaze command line outside a ```console block: \
                 write it as `$ gaze …` in one (or in ```console hardware if it cannot run here)"
            ));
        }
    }
    if fence.is_some() {
        page.errors
            .push(format!("{name}: a code fence is never closed"));
    }
    page
}

impl Page {
    fn push(&mut self, name: &str, line: usize, command: &str) {
        let (command, exit) = match command.split_once(" # ") {
            Some((command, comment)) => {
                let exit = comment.trim().strip_prefix("exit ").map(str::parse::<i32>);
                match exit {
                    Some(Ok(code)) => (command, code),
                    Some(Err(_)) => {
                        self.errors
                            .push(format!("{name}:{line}: `# {comment}` is not `# exit N`"));
                        return;
                    }
                    None => (command, 0),
                }
            }
            None => (command, 0),
        };
        let command = command.trim();
        let (command, background) = match command.strip_suffix('&') {
            Some(rest) => (rest.trim_end(), true),
            None => (command, false),
        };
        if !command.starts_with("gaze ") {
            // A script or cargo line: shown, not run.
            return;
        }
        match shlex::split(command) {
            Some(words) => self.run.push(DocCommand {
                line,
                args: words[1..].to_vec(),
                exit,
                background,
            }),
            None => self.errors.push(format!(
                "{name}:{line}: `{command}` does not split into words"
            )),
        }
    }
}

/// README.md and every page of docs/, by their paths from the checkout.
fn pages() -> Vec<(String, String)> {
    let root = root();
    let mut names = vec!["README.md".to_string()];
    let mut docs: Vec<String> = std::fs::read_dir(root.join("docs"))
        .expect("docs/ exists")
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".md"))
        .map(|n| format!("docs/{n}"))
        .collect();
    docs.sort();
    names.extend(docs);
    names
        .into_iter()
        .map(|n| {
            let text = std::fs::read_to_string(root.join(&n)).unwrap();
            (n, text)
        })
        .collect()
}

/// A scratch directory with the checkout's shipped files under their names.
fn scratch() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for shipped in ["experiments", "profiles", "foxglove"] {
        std::os::unix::fs::symlink(root().join(shipped), dir.path().join(shipped)).unwrap();
    }
    dir
}

/// Waits for a background command's `--port-link` to appear (an emulator is serving).
fn wait_for_link(dir: &Path, args: &[String], what: &str) {
    let Some(i) = args.iter().position(|a| a == "--port-link") else {
        return;
    };
    let link: PathBuf = dir.join(&args[i + 1]);
    let started = Instant::now();
    while !link.exists() {
        assert!(
            started.elapsed() < common::READY,
            "{what}: {} did not appear",
            link.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Runs a page's commands; the failures, each naming the page, the line and the command.
fn run_page(name: &str, commands: &[DocCommand]) -> Vec<String> {
    let dir = scratch();
    let mut background: Vec<Running> = Vec::new();
    let mut failures = Vec::new();
    for c in commands {
        let what = format!(
            "{name}:{}: gaze {}",
            c.line,
            shlex::try_join(c.args.iter().map(String::as_str)).unwrap()
        );
        let mut cmd = Command::new(binary());
        cmd.args(&c.args).current_dir(dir.path());
        if c.background {
            cmd.stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(Stdio::null());
            background.push(Running(Some(common::spawn(&mut cmd))));
            wait_for_link(dir.path(), &c.args, &what);
            continue;
        }
        let started = Instant::now();
        let o = common::output(&mut cmd);
        eprintln!(
            "{what}: exit {:?} in {:.1} s",
            o.status.code(),
            started.elapsed().as_secs_f64()
        );
        if o.status.code() != Some(c.exit) {
            failures.push(format!(
                "{what}: exit {:?}, the docs say {}\n{}",
                o.status.code(),
                c.exit,
                common::stderr(&o)
            ));
        }
    }
    // Background commands are killed with their group as they drop.
    drop(background);
    failures
}

#[test]
fn every_command_in_the_readme_and_docs_runs_as_written() {
    let _cores = common::cores();
    let mut failures = Vec::new();
    let (mut ran, mut not_run) = (0, 0);
    for (name, text) in pages() {
        let page = parse_page(&name, &text);
        failures.extend(page.errors);
        if name == "README.md" {
            // The walk: run, analyze, compare. A parser that found nothing would pass.
            for sub in ["run", "analyze", "compare"] {
                assert!(
                    page.run.iter().any(|c| c.args[0] == sub),
                    "README.md: no `$ gaze {sub}` in a ```console block"
                );
            }
        }
        ran += page.run.len();
        not_run += page.not_run;
        failures.extend(run_page(&name, &page.run));
    }
    eprintln!("{ran} commands run, {not_run} in hardware blocks not run");
    assert!(failures.is_empty(), "{}", failures.join("\n\n"));
}

#[test]
fn the_parser_finds_commands_exit_codes_backgrounds_and_misplaced_lines() {
    let text = "\
intro

```console
$ gaze run experiments/rail.toml --out 'runs/a b.mcap'
$ gaze analyze runs/x.mcap \\
    --json
$ gaze run missing.toml   # exit 2
$ gaze emulate --port-link ttyDXL &
$ scripts/test.sh
```

```console hardware
$ gaze run experiments/rail-hardware.toml --port /dev/ttyUSB0
```

    gaze info run.mcap

```sh
gaze sweep x.toml
```
";
    let page = parse_page("page.md", text);
    let args: Vec<Vec<&str>> = page
        .run
        .iter()
        .map(|c| c.args.iter().map(String::as_str).collect())
        .collect();
    assert_eq!(
        args,
        vec![
            vec!["run", "experiments/rail.toml", "--out", "runs/a b.mcap"],
            vec!["analyze", "runs/x.mcap", "--json"],
            vec!["run", "missing.toml"],
            vec!["emulate", "--port-link", "ttyDXL"],
        ]
    );
    assert_eq!(page.run[1].line, 5);
    assert_eq!(
        page.run.iter().map(|c| c.exit).collect::<Vec<_>>(),
        [0, 0, 2, 0]
    );
    assert!(page.run[3].background && !page.run[2].background);
    assert_eq!(page.not_run, 1);
    assert_eq!(page.errors.len(), 2, "{:#?}", page.errors);
    assert!(
        page.errors[0].starts_with("page.md:16:"),
        "{:#?}",
        page.errors
    );
    assert!(
        page.errors[1].starts_with("page.md:19:"),
        "{:#?}",
        page.errors
    );
}
