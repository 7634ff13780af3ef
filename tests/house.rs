//! The shape of the house (docs/architecture.md §1): `scripts/check-house.py` finds no room that
//! imports one the house table does not allow (and so no two rooms that import each other),
//! and no function outside the tests longer than 150 lines. The script is the check; this
//! test makes it part of the test command.

use std::path::Path;
use std::process::Command;

mod common;

#[test]
fn the_rooms_import_only_what_the_house_allows_and_no_function_is_too_long() {
    let script = common::root().join("scripts/check-house.py");
    let out = Command::new("python3")
        .arg(&script)
        .output()
        .expect("python3 runs");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}\n{}",
        stdout,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(": ok"), "{stdout}");
}

/// A copy of the house (the check and `src/`) in a scratch directory, to break on purpose.
fn copy_of_the_house() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let root = common::root();
    let copy = dir.path();
    std::fs::create_dir_all(copy.join("scripts")).unwrap();
    std::fs::copy(
        root.join("scripts/check-house.py"),
        copy.join("scripts/check-house.py"),
    )
    .unwrap();
    let status = Command::new("cp")
        .args(["-r"])
        .arg(root.join("src"))
        .arg(copy.join("src"))
        .status()
        .unwrap();
    assert!(status.success());
    dir
}

/// Runs the copy's check: whether it passed, and what it printed.
fn check(copy: &Path) -> (bool, String) {
    let out = Command::new("python3")
        .arg(copy.join("scripts/check-house.py"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    (out.status.success(), stdout)
}

#[test]
fn the_check_fails_on_a_room_that_imports_one_it_may_not() {
    // A copy of the house where the ground floor imports the rail loop: the check must
    // catch it, or passing it would mean nothing.
    let dir = copy_of_the_house();
    let copy = dir.path();
    let geometry = copy.join("src/geometry.rs");
    let text = std::fs::read_to_string(&geometry).unwrap();
    std::fs::write(
        &geometry,
        format!(
            "{text}\npub fn schedule() -> crate::experiment::schedule::Schedule {{ todo!() }}\n"
        ),
    )
    .unwrap();
    let (passed, stdout) = check(copy);
    assert!(!passed, "{stdout}");
    assert!(
        stdout.contains("geometry imports experiment")
            && stdout.contains("rooms import each other: experiment"),
        "{stdout}"
    );
}

/// A function of `signature` (which names it) and `statements` lines of body.
fn function(signature: &str, statements: usize) -> String {
    let mut text = format!("{signature} {{\n");
    for k in 0..statements {
        text += &format!("    let _x{k} = {k};\n");
    }
    text + "}\n"
}

/// A source file for the length check, built item by item: it remembers where each long
/// function starts and how long it is.
#[derive(Default)]
struct Fixture {
    text: String,
    /// Name, first line (1-based), lines.
    long: Vec<(&'static str, usize, usize)>,
}

impl Fixture {
    fn next_line(&self) -> usize {
        self.text.lines().count() + 1
    }

    fn push(&mut self, text: &str) {
        self.text += text;
    }

    /// A function the check must report as `name`, of this length.
    fn push_long(&mut self, name: &'static str, item: &str) {
        self.long
            .push((name, self.next_line(), item.lines().count()));
        self.text += item;
    }
}

#[test]
fn the_check_measures_every_function_whatever_its_signature_holds() {
    // A `;` in a signature (`[f64; 2]`) once read as the end of a declaration without a
    // body, so these functions, each over 150 lines, were never measured.
    let body = 160;
    let mut f = Fixture::default();
    f.push("//! Long functions for the house check's test.\n\n");
    f.push_long(
        "array_argument",
        &function("pub fn array_argument(q_rad: [f64; 2]) -> f64", body),
    );
    f.push_long(
        "array_in_result",
        &function(
            "pub fn array_in_result(q: f64) -> Result<[f64; 3], String>",
            body,
        ),
    );
    f.push_long(
        "where_clause",
        &function(
            "fn where_clause<T>(t: T) -> [T; 2]\nwhere\n    T: Copy + Into<[u8; 4]>,",
            body,
        ),
    );
    f.push_long(
        "closure_argument",
        &function(
            "fn closure_argument(f: impl Fn(&str) -> [u8; 4], g: &dyn Fn([u8; 2]) -> u8) -> u8",
            body,
        ),
    );
    f.push_long(
        "generics",
        &function(
            "pub fn generics<'a, T: Default, const N: usize>(\n    x: &'a [T; N],\n    \
             y: impl std::ops::Add<Output = [f64; 2]>,\n) -> Grid<T, { N * 2 }>",
            body,
        ),
    );
    f.push_long(
        "multi_line",
        &function(
            "pub(crate) fn multi_line(\n    bus: &mut Bus,\n    q_rad: [f64; 2],\n    \
             limits: [[i64; 2]; 3],\n) -> Result<[f64; 2], Error>\nwhere\n    Bus: Sized,",
            body,
        ),
    );
    f.push_long(
        "braces_in_strings",
        // Its body opens with a string, a char and a comment that hold braces and `fn`.
        &function("fn braces_in_strings(q: [f64; 2]) -> char", body).replacen(
            " {\n",
            " {\n    let _s = \"} fn in_a_string(q: [u8; 2]);\";\n    let _c = '}';\n    \
             // } fn in_a_comment() {\n",
            1,
        ),
    );
    f.push("impl<const N: usize> Grid<[f64; N]> {\n");
    f.push_long(
        "method",
        &function("    pub fn method(&self, q: [f64; N]) -> [f64; N]", body),
    );
    f.push("}\n");
    // A declaration without a body (its `;` after `[f64; 2]`) and the long method after it.
    f.push("pub trait Corners {\n    fn corners(&self, q_rad: [f64; 2]) -> [f64; 2];\n");
    f.push_long(
        "provided",
        &function("    fn provided(&self) -> [u8; 2]", body),
    );
    f.push("}\n");
    // Not functions, or not production code: none of these is reported.
    f.push("pub fn short(q: [f64; 2]) -> f64 {\n    q[0]\n}\n");
    f.push(&format!(
        "const IN_A_STRING: &str = r#\"\n{}\"#;\n",
        function("fn in_a_raw_string(q: [f64; 2])", body)
    ));
    f.push(&format!(
        "/*\n{}*/\n",
        function("fn in_a_block_comment(q: [f64; 2])", body)
    ));
    f.push(&format!(
        "#[cfg(test)]\n{}",
        function("fn test_helper() -> [u8; 2]", body)
    ));

    let dir = copy_of_the_house();
    let copy = dir.path();
    std::fs::write(copy.join("src/rig/long_signatures.rs"), &f.text).unwrap();
    let (passed, stdout) = check(copy);
    let missed: Vec<String> = f
        .long
        .iter()
        .map(|(name, line, lines)| {
            format!("src/rig/long_signatures.rs:{line}: fn {name} is {lines} lines")
        })
        .filter(|report| !stdout.contains(report.as_str()))
        .collect();
    assert!(
        missed.is_empty(),
        "the check does not report:\n{}\nit printed:\n{stdout}",
        missed.join("\n")
    );
    for name in [
        "corners",
        "short",
        "in_a_string",
        "in_a_comment",
        "in_a_raw_string",
        "in_a_block_comment",
        "test_helper",
    ] {
        assert!(
            !stdout.contains(&format!(": fn {name} is")),
            "{name} is reported:\n{stdout}"
        );
    }
    assert!(!passed, "{stdout}");
}
