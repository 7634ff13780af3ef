//! Recorder benchmarks (a plain bench binary: each measurement is one long run, which
//! criterion's sampling does not suit). `scripts/bench-recording.sh` runs it pinned to one
//! core with `taskset`; `cargo bench --bench recording` runs it unpinned.
//!
//! 1. Throughput: 752 × 480 mono8 stereo at 20 Hz plus the state topics
//!    ([`gaze::record::synthetic`]), zstd on, for `SECONDS` of data; reported as a multiple
//!    of real time (target ≥ 10×).
//! 2. Reading the state topics of a recording with images, against the same recording
//!    without images (target ≤ 1.5×).
//! 3. Peak RSS of the process after writing the recording with images (target < 300 MB).
//!
//! Without `--bench` (as under `cargo test --all-targets`) it runs a 2-second smoke version
//! and checks nothing but that everything works.

use std::path::Path;
use std::time::Instant;

use gaze::record::{Overflow, RecorderOptions, Recording, synthetic};

const STATE_TOPICS: &[&str] = &[
    "/imu0",
    "/servo/pan",
    "/servo/tilt",
    "/servo/belt",
    "/gaze/state",
    "/gaze/features",
    "/vo/pose",
    "/vo/status",
    "/rail/command",
    "/tf",
    "/ground_truth/base",
    "/events",
];

fn main() {
    let full = std::env::args().any(|a| a == "--bench");
    let seconds = if full { 600.0 } else { 2.0 };
    // The 10-minute recordings take a few GB: GAZE_BENCH_DIR chooses the disk.
    let dir = match std::env::var_os("GAZE_BENCH_DIR") {
        Some(d) => tempfile::tempdir_in(d),
        None => tempfile::tempdir(),
    }
    .expect("a temporary directory for the recordings");
    let with_images = dir.path().join("with-images.mcap");
    let without_images = dir.path().join("without-images.mcap");

    // Rendered before the clock starts: the benchmark measures the recorder. The producer
    // waits for the writer instead of dropping images, so the time is the writer's.
    let frames = synthetic::frames(8, 7);
    let options = RecorderOptions {
        overflow: Overflow::Wait,
        ..RecorderOptions::default()
    };
    let start = Instant::now();
    let report = synthetic::write_with_frames(&with_images, seconds, &frames, options.clone())
        .expect("the recording is written");
    assert_eq!(report.images_dropped, 0);
    let write_s = start.elapsed().as_secs_f64();
    let peak_rss_mb = peak_rss_kb().map(|kb| kb as f64 / 1024.0);
    let size = std::fs::metadata(&with_images).unwrap().len();
    let images = report.messages["/cam0/image_raw"] + report.messages["/cam1/image_raw"];
    let raw_mb_s =
        (images as f64 * f64::from(synthetic::WIDTH * synthetic::HEIGHT)) / seconds / 1e6;
    println!(
        "write: {seconds} s of stereo 752x480 at 20 Hz + state in {write_s:.2} s = {:.1}x real time \
         ({raw_mb_s:.1} MB/s of images in real time; file {:.0} MB, {} images dropped)",
        seconds / write_s,
        size as f64 / 1e6,
        report.images_dropped
    );
    match peak_rss_mb {
        Some(mb) => println!("peak RSS after writing: {mb:.0} MB"),
        None => println!("peak RSS after writing: unknown (no /proc/self/status)"),
    }

    synthetic::write_with_frames(&without_images, seconds, &[], options)
        .expect("the recording is written");
    let t_with = read_state(&with_images);
    let t_without = read_state(&without_images);
    println!(
        "read state topics: {t_with:.3} s with images, {t_without:.3} s without = {:.2}x",
        t_with / t_without
    );
}

/// Best of three reads of every state topic, seconds.
fn read_state(path: &Path) -> f64 {
    (0..3)
        .map(|_| {
            let start = Instant::now();
            let mut rec = Recording::open(path).expect("the recording opens");
            let mut n = 0u64;
            rec.for_each(STATE_TOPICS, 0..u64::MAX, &mut |_| {
                n += 1;
                Ok(())
            })
            .expect("the state topics read");
            assert!(n > 0);
            start.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn peak_rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}
