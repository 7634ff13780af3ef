//! Rail experiment benchmarks (a plain bench binary; one long run per measurement):
//! `experiments/rail.toml` on the simulated rig with each front end, with images recorded
//! and without, as a multiple of real time, and the peak RSS. `scripts/bench-rail.sh` runs
//! it on one core and on two. Targets (issues 15 and 16): the model front end without
//! images ≥ 300× on one core; the image front end with images recorded ≥ 10× on this
//! two-core machine; peak RSS < 300 MB.
//!
//! `GAZE_BENCH_RUNS` picks the runs: a comma-separated list of `model`, `model+images`,
//! `image`, `image+images` (default: all four).
//!
//! Without `--bench` (`cargo test --benches`, `--all-targets`) it runs the same body once, in
//! the test profile: the checks hold, and the numbers it prints are a debug build's — it says
//! so — not a measurement.

use std::path::Path;
use std::time::Instant;

use gaze::experiment::session::{self, Quiet, Recorded, RecordingSpec};
use gaze::experiment::{FrontEndKind, RailExperiment};
use gaze::record::header::Provenance;
use gaze::record::{Overflow, RecorderOptions};

fn main() {
    // `cargo bench` passes --bench; a harness-less bench run by `cargo test` gets no
    // arguments but libtest's (none, or a filter).
    let full = std::env::args().any(|a| a == "--bench");
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail.toml");
    let shipped = gaze::config::load_rail_experiment(&path).expect("the rail experiment loads");
    let duration_s = shipped.motion.run_s();
    let runs = std::env::var("GAZE_BENCH_RUNS")
        .unwrap_or_else(|_| "model,model+images,image,image+images".into());
    if !full {
        println!(
            "rail: test mode — the benchmark's body once, in the test profile (not a measurement; \
             run `cargo bench --bench rail` or scripts/bench-rail.sh to measure)"
        );
    }
    let dir = tempfile::tempdir().expect("a temporary directory");
    for run in runs.split(',') {
        let (front_end, images) = match run.trim() {
            "model" => (FrontEndKind::Model, false),
            "model+images" => (FrontEndKind::Model, true),
            "image" => (FrontEndKind::Image, false),
            "image+images" => (FrontEndKind::Image, true),
            other => panic!("GAZE_BENCH_RUNS: unknown run {other:?}"),
        };
        let exp = RailExperiment {
            front_end,
            ..shipped.clone()
        };
        let out = dir.path().join(format!("rail-{run}.mcap"));
        let spec = RecordingSpec {
            path: &out,
            options: RecorderOptions {
                overflow: Overflow::Wait,
                ..RecorderOptions::default()
            },
            images,
            info: &Provenance::default(),
            realtime: false,
        };
        let start = Instant::now();
        let Recorded {
            summary, report, ..
        } = session::record(
            &exp,
            || Ok(None),
            || session::simulated_rig(&exp),
            spec,
            &mut Quiet,
        )
        .expect("the run completes");
        let wall_s = start.elapsed().as_secs_f64();
        // What a run must hold, measured or not: every camera frame, and images only when asked.
        let expected_frames = (duration_s * exp.rig.stereo.rate_hz) as u64;
        assert!(
            summary.frames + 1 >= expected_frames,
            "{} frames of {expected_frames}",
            summary.frames
        );
        let recorded_images = report.messages.get("/cam0/image_raw").copied().unwrap_or(0);
        assert_eq!(recorded_images > 0, images, "{:?}", report.messages);
        assert_eq!(report.images_dropped, 0);
        println!(
            "rail, {} front end, images {images}: {duration_s} s in {wall_s:.3} s = {:.1}x real time ({} frames, {} messages, {:.0} MB){}",
            summary.front_end,
            duration_s / wall_s,
            summary.frames,
            report.messages.values().sum::<u64>(),
            std::fs::metadata(&out).unwrap().len() as f64 / 1e6,
            if full {
                ""
            } else {
                " [test profile: not a measurement]"
            }
        );
    }
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    if let Some(hwm) = status.lines().find(|l| l.starts_with("VmHWM:")) {
        println!("peak RSS: {}", hwm.trim_start_matches("VmHWM:").trim());
    }
}
