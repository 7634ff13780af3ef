//! The progress bar on a real terminal: `gaze run` with its output on a pseudo-terminal
//! (openpty, a 100-column window, the line discipline as a login terminal has it), read
//! back through a small screen model (printable text with wrapping, CR, LF, and the
//! cursor-up, line-clear and colour sequences indicatif draws with; any other sequence
//! fails the test, since the model could not say what the screen shows). The bar must be
//! drawn while the run goes, and gone from the screen when it ends; with `--json` and
//! stdout a pipe, stdout is one JSON document with nothing of the bar in it. The run is
//! the short rail experiment on the simulated rig, paced to a few seconds so that the bar
//! is redrawn many times.

mod common;

use std::fs::File;
use std::io::Read;
use std::os::fd::{FromRawFd, OwnedFd};
use std::path::Path;
use std::process::{Command, Stdio};

use common::root;
use serde_json::Value;

const COLUMNS: u16 = 100;
/// What the bar's template (`src/commands/run.rs`) prints after the position.
const BAR_TEXT: &str = "ms simulated";

/// A pseudo-terminal: the master (what a terminal emulator reads) and the slave (what the
/// program writes to), with a window of `COLUMNS` × 40 and default (cooked) settings.
fn open_pty() -> (File, OwnedFd) {
    let (mut master, mut slave) = (-1, -1);
    let window = libc::winsize {
        ws_row: 40,
        ws_col: COLUMNS,
        ws_xpixel: 0,
        ws_ypixel: 0,
    };
    // SAFETY: openpty writes two descriptors, which we own from here on; no name buffer,
    // default termios, and a window size we own.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            &window,
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors are open and ours alone.
    unsafe { (File::from_raw_fd(master), OwnedFd::from_raw_fd(slave)) }
}

/// What a run on the terminal left: its exit code, every byte the terminal received, and
/// stdout when it went to a pipe.
struct TerminalRun {
    code: Option<i32>,
    terminal: Vec<u8>,
    stdout: Vec<u8>,
}

/// `gaze run` on the short rail experiment (simulated rig, 4 × real time) into `out`,
/// stderr on a pseudo-terminal and stdout too, or a pipe when `stdout_piped`.
fn run_on_terminal(out: &Path, extra: &[&str], stdout_piped: bool) -> TerminalRun {
    let (mut master, slave) = open_pty();
    let experiment = root().join("experiments/rail-hardware-short.toml");
    let mut cmd = Command::new(common::binary());
    cmd.arg("run")
        .arg(&experiment)
        .args(["--pace", "4", "--out"])
        .arg(out)
        .args(extra)
        .current_dir(out.parent().unwrap())
        .stdin(Stdio::null())
        .stderr(Stdio::from(slave.try_clone().unwrap()));
    if stdout_piped {
        cmd.stdout(Stdio::piped());
    } else {
        cmd.stdout(Stdio::from(slave.try_clone().unwrap()));
    }
    let what = common::command_line(&cmd);
    let mut child = common::Running(Some(common::spawn(&mut cmd)));
    // Only the child holds the slave now (the command kept its copies): the master's reads
    // end (EIO) when it exits.
    drop(cmd);
    drop(slave);
    let reader = std::thread::spawn(move || {
        let mut bytes = Vec::new();
        let mut buf = [0u8; 4096];
        loop {
            match master.read(&mut buf) {
                Ok(0) => break,
                Ok(n) => bytes.extend_from_slice(&buf[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                // Linux: EIO once the last slave descriptor is closed.
                Err(e) if e.raw_os_error() == Some(libc::EIO) => break,
                Err(e) => panic!("reading the terminal: {e}"),
            }
        }
        bytes
    });
    // stdout (when piped) read, and the exit waited for, within the deadline; past it the
    // run is killed, which also ends the terminal's reader.
    let o = common::finish_within(child.0.take().unwrap(), &what, common::DEADLINE);
    TerminalRun {
        code: o.status.code(),
        terminal: reader.join().unwrap(),
        stdout: o.stdout,
    }
}

/// The final screen a terminal shows after `bytes` (lines, trailing blanks trimmed), and
/// how many times a line holding `BAR_TEXT` was drawn.
fn screen(bytes: &[u8]) -> (Vec<String>, usize) {
    let text = String::from_utf8(bytes.to_vec()).expect("the terminal got UTF-8");
    let width = usize::from(COLUMNS);
    let mut rows: Vec<Vec<char>> = vec![Vec::new()];
    let (mut row, mut col) = (0usize, 0usize);
    let mut draws = 0;
    let mut chars = text.chars().peekable();
    let blank_to = |rows: &mut Vec<Vec<char>>, row: usize| {
        while rows.len() <= row {
            rows.push(Vec::new());
        }
    };
    while let Some(c) = chars.next() {
        match c {
            '\r' => col = 0,
            '\n' => {
                row += 1;
                blank_to(&mut rows, row);
            }
            '\x1b' => {
                assert_eq!(chars.next(), Some('['), "only CSI sequences: {text:?}");
                let mut params = String::new();
                let fin = loop {
                    let c = chars.next().expect("a complete sequence");
                    if c.is_ascii_digit() || c == ';' || c == '?' {
                        params.push(c);
                    } else {
                        break c;
                    }
                };
                let n = params.parse::<usize>().unwrap_or(1).max(1);
                match (fin, params.as_str()) {
                    ('K', "2") => rows[row].clear(),
                    ('K', "" | "0") => rows[row].truncate(col),
                    ('A', _) => row = row.saturating_sub(n),
                    ('B', _) => {
                        row += n;
                        blank_to(&mut rows, row);
                    }
                    ('J', "" | "0") => {
                        rows[row].truncate(col);
                        rows.truncate(row + 1);
                    }
                    // Colours and cursor visibility change nothing on the screen's text.
                    ('m', _) | ('l' | 'h', "?25") => {}
                    _ => panic!("the screen model does not know ESC[{params}{fin}: {text:?}"),
                }
            }
            c if c.is_control() => panic!("unexpected control character {c:?}: {text:?}"),
            c => {
                if col >= width {
                    // A character after the last column wraps (deferred wrap, as xterm).
                    row += 1;
                    col = 0;
                    blank_to(&mut rows, row);
                }
                let line = &mut rows[row];
                while line.len() < col {
                    line.push(' ');
                }
                if col < line.len() {
                    line[col] = c;
                } else {
                    line.push(c);
                }
                col += 1;
                // Counted when a drawn line gets its template's text.
                if line.len() == col && String::from_iter(line.iter()).ends_with(BAR_TEXT) {
                    draws += 1;
                }
            }
        }
    }
    let lines = rows
        .into_iter()
        .map(|r| String::from_iter(r).trim_end().to_string())
        .collect();
    (lines, draws)
}

/// The bar was drawn again and again while the run went, and the screen it leaves holds
/// the run's messages and no bar: the line that held it is the one `recorded` went to.
fn assert_drawn_and_cleared(run: &TerminalRun, out: &Path) -> Vec<String> {
    let (lines, draws) = screen(&run.terminal);
    eprintln!("{draws} bar draws; final screen:\n{}", lines.join("\n"));
    assert!(draws >= 2, "the bar was drawn {draws} times: {lines:#?}");
    assert!(
        lines
            .iter()
            .all(|l| !l.contains(BAR_TEXT) && !l.contains('█')),
        "a bar is left on the screen: {lines:#?}"
    );
    let recording = lines
        .iter()
        .position(|l| *l == format!("gaze: recording to {}", out.display()))
        .unwrap_or_else(|| panic!("no recording line: {lines:#?}"));
    let recorded = &lines[recording + 1];
    assert!(
        recorded.starts_with(&format!("gaze: recorded {} (", out.display())),
        "the line after `recording to` is {recorded:?}: {lines:#?}"
    );
    lines
}

#[test]
fn the_progress_bar_renders_on_a_terminal_and_ends_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bar.mcap");
    let run = run_on_terminal(&out, &[], false);
    assert_eq!(
        run.code,
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.terminal)
    );
    let lines = assert_drawn_and_cleared(&run, &out);
    // The summary table follows on the same terminal (stdout), each row a line of its own.
    assert!(
        lines.iter().any(|l| l.starts_with("duration        ")),
        "{lines:#?}"
    );
    assert!(out.exists());
}

#[test]
fn with_json_stdout_is_one_json_document_and_the_bar_stays_on_the_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("json.mcap");
    let run = run_on_terminal(&out, &["--json"], true);
    assert_eq!(
        run.code,
        Some(0),
        "{}",
        String::from_utf8_lossy(&run.terminal)
    );
    assert_drawn_and_cleared(&run, &out);
    let text = String::from_utf8(run.stdout.clone()).expect("stdout is UTF-8");
    assert!(
        !text.contains('\x1b') && !text.contains('\r') && !text.contains(BAR_TEXT),
        "terminal output on stdout: {text:?}"
    );
    // serde_json refuses anything after the document, NaN and the like: strict JSON.
    let doc: Value = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("stdout is not one JSON document ({e}): {text:?}"));
    assert_eq!(doc["name"], "rail-hardware-short", "{doc:#}");
    assert!(doc["summary"]["frames"].as_u64().unwrap() > 0, "{doc:#}");
    // And the human table went nowhere: not to stdout, not to the terminal.
    let (lines, _) = screen(&run.terminal);
    assert!(
        lines.iter().all(|l| !l.starts_with("duration ")),
        "{lines:#?}"
    );
}

#[test]
fn without_a_terminal_no_bar_is_drawn() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("pipe.mcap");
    let experiment = root().join("experiments/rail-hardware-short.toml");
    let o = common::gaze(&[
        "run",
        experiment.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", common::stderr(&o));
    let err = common::stderr(&o);
    assert!(
        !err.contains(BAR_TEXT) && !err.contains('\x1b'),
        "a bar on a pipe: {err:?}"
    );
    serde_json::from_slice::<Value>(&o.stdout).expect("one JSON document");
}
