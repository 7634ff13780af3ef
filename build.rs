//! Build script: records the git revision of the checkout (when built from one) as
//! `GAZE_GIT_REVISION`, so that every recording says exactly which code made it. Outside a
//! checkout, or without git, the variable is simply not set.

use std::process::Command;

fn main() {
    // `.git/logs/HEAD` grows on every commit and checkout: rebuild the revision then.
    println!("cargo:rerun-if-changed=.git/logs/HEAD");
    println!("cargo:rerun-if-changed=.git/HEAD");
    let revision = Command::new("git")
        .args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty());
    if let Some(revision) = revision {
        println!("cargo:rustc-env=GAZE_GIT_REVISION={revision}");
    }
}
