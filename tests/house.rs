//! The shape of the house (README "Layout"): `scripts/check-house.py` finds no room that
//! imports one the house table does not allow (and so no two rooms that import each other),
//! and no function outside the tests longer than 150 lines. The script is the check; this
//! test makes it part of the test command.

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

#[test]
fn the_check_fails_on_a_room_that_imports_one_it_may_not() {
    // A copy of the house where the ground floor imports the rail loop: the check must
    // catch it, or passing it would mean nothing.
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
    let geometry = copy.join("src/geometry.rs");
    let text = std::fs::read_to_string(&geometry).unwrap();
    std::fs::write(
        &geometry,
        format!(
            "{text}\npub fn schedule() -> crate::experiment::schedule::Schedule {{ todo!() }}\n"
        ),
    )
    .unwrap();
    let out = Command::new("python3")
        .arg(copy.join("scripts/check-house.py"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success(), "{stdout}");
    assert!(
        stdout.contains("geometry imports experiment")
            && stdout.contains("rooms import each other: experiment"),
        "{stdout}"
    );
}
