//! Recorder benchmarks (a plain bench binary: each measurement is one long run, which
//! criterion's sampling does not suit). `scripts/bench-recording.sh` runs it pinned to one
//! core with `taskset`; `cargo bench --bench recording` runs it unpinned.
//!
//! 1. Throughput: 752 × 480 mono8 stereo at 20 Hz plus the state topics
//!    ([`gaze::record::synthetic`]), zstd on, for `SECONDS` of data; reported as a multiple
//!    of real time (target ≥ 10×), twice: until the writer has finished (the data is in the
//!    page cache — what a run waits for, but not the disk's speed), and until an fsync of
//!    the file has returned (the data is on the disk).
//! 2. Reading the state topics of a recording with images, against the same recording
//!    without images (target ≤ 1.5×), best of three, twice: on a warm page cache right after
//!    writing (the files are cached whole: this measures the reader's work, not the disk),
//!    and cold — before each read the file's cached pages are dropped with
//!    `posix_fadvise(POSIX_FADV_DONTNEED)` after an fsync, which needs no root; a disk or
//!    hypervisor cache below the kernel may still hold them.
//! 3. Peak RSS of the process after writing the recording with images (target < 300 MB).
//!
//! Without `--bench` (as under `cargo test --all-targets`) it runs the same body on 2 s of
//! data in the test profile, checks that everything works, and says its numbers are not a
//! measurement.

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
    if !full {
        println!(
            "recording: test mode — the benchmark's body on {seconds} s of data in the test \
             profile (not a measurement; scripts/bench-recording.sh measures)"
        );
    }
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
    // The writer's last write returned once the data was in the page cache; the disk has it
    // when an fsync returns.
    sync(&with_images);
    let synced_s = start.elapsed().as_secs_f64();
    let peak_rss_mb = peak_rss_kb().map(|kb| kb as f64 / 1024.0);
    let size = std::fs::metadata(&with_images).unwrap().len();
    let images = report.messages["/cam0/image_raw"] + report.messages["/cam1/image_raw"];
    let raw_mb_s =
        (images as f64 * f64::from(synthetic::WIDTH * synthetic::HEIGHT)) / seconds / 1e6;
    println!(
        "write to the page cache (no fsync): {seconds} s of stereo 752x480 at 20 Hz + state in \
         {write_s:.2} s = {:.1}x real time ({raw_mb_s:.1} MB/s of images in real time; file {:.0} MB, \
         {} images dropped)",
        seconds / write_s,
        size as f64 / 1e6,
        report.images_dropped
    );
    println!(
        "write + fsync (on disk): {synced_s:.2} s = {:.1}x real time ({:.0} MB/s of file to disk)",
        seconds / synced_s,
        size as f64 / 1e6 / synced_s
    );
    match peak_rss_mb {
        Some(mb) => println!("peak RSS after writing: {mb:.0} MB"),
        None => println!("peak RSS after writing: unknown (no /proc/self/status)"),
    }

    synthetic::write_with_frames(&without_images, seconds, &[], options)
        .expect("the recording is written");
    sync(&without_images);
    for cold in [false, true] {
        let t_with = read_state(&with_images, cold);
        let t_without = read_state(&without_images, cold);
        let cache = if cold {
            "cold (file dropped from the page cache before each read)"
        } else {
            "warm page cache, right after writing"
        };
        println!(
            "read state topics, best of 3, {cache}: {t_with:.4} s with images, {t_without:.4} s \
             without = {:.2}x",
            t_with / t_without
        );
    }
}

/// Writes the file's data to the disk (fsync).
fn sync(path: &Path) {
    std::fs::File::open(path)
        .and_then(|f| f.sync_all())
        .unwrap_or_else(|e| panic!("{}: fsync: {e}", path.display()));
}

/// Drops the (synced, so clean) file's pages from the page cache: no root needed, unlike
/// /proc/sys/vm/drop_caches, and only this file.
fn drop_from_page_cache(path: &Path) {
    use std::os::fd::AsRawFd;
    let file = std::fs::File::open(path).expect("the recording opens");
    file.sync_all().expect("fsync");
    // SAFETY: a valid open descriptor; advice only, no memory is touched.
    let rc = unsafe { libc::posix_fadvise(file.as_raw_fd(), 0, 0, libc::POSIX_FADV_DONTNEED) };
    assert_eq!(
        rc,
        0,
        "posix_fadvise: {}",
        std::io::Error::from_raw_os_error(rc)
    );
}

/// Best of three reads of every state topic, seconds; `cold`: each after dropping the file
/// from the page cache.
fn read_state(path: &Path, cold: bool) -> f64 {
    (0..3)
        .map(|_| {
            if cold {
                drop_from_page_cache(path);
            }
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
