//! Build script: records the git revision of the checkout (when built from one) as
//! `GAZE_GIT_REVISION`, so that every recording says exactly which code made it (outside a
//! checkout, or without git, the variable is simply not set); and generates the ROS 1
//! message types from the `.msg` files vendored in `ros/msgs/` (roslibrust's codegen), so
//! that building needs no ROS installation (only with the `ros` feature, on by default). The `_without_ros_package_path` variant keeps
//! whatever ROS_PACKAGE_PATH the environment has out of the build.

use std::process::Command;

fn main() {
    #[cfg(feature = "ros")]
    generate_ros_messages();
    // The HEAD log grows on every commit and checkout: rebuild the revision then. Asked of
    // git rather than assumed at `.git/`: in a worktree `.git` is a file, and a path that
    // never exists would make cargo rerun this script, and rebuild gaze, every time.
    for name in ["logs/HEAD", "HEAD"] {
        if let Some(path) = git(&["rev-parse", "--git-path", name]) {
            println!("cargo:rerun-if-changed={path}");
        }
    }
    if let Some(revision) = git(&["rev-parse", "--short=12", "HEAD"]) {
        println!("cargo:rustc-env=GAZE_GIT_REVISION={revision}");
    }
}

/// What `git ARGS` prints, trimmed; `None` outside a checkout or without git.
fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
}

#[cfg(feature = "ros")]
fn generate_ros_messages() {
    let manifest = std::path::PathBuf::from(
        std::env::var("CARGO_MANIFEST_DIR").expect("cargo sets CARGO_MANIFEST_DIR"),
    );
    let (source, dependencies) =
        roslibrust_codegen::find_and_generate_ros_messages_without_ros_package_path(vec![
            manifest.join("ros/msgs"),
        ])
        .expect("roslibrust codegen of ros/msgs failed");
    let out = std::path::PathBuf::from(std::env::var("OUT_DIR").expect("cargo sets OUT_DIR"))
        .join("ros_msgs.rs");
    std::fs::write(&out, source.to_string()).expect("OUT_DIR is writable");
    for path in &dependencies {
        println!("cargo:rerun-if-changed={}", path.display());
    }
    println!("cargo:rerun-if-changed=ros/msgs");
    println!("cargo:rerun-if-changed=build.rs");
}
