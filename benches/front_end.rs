//! The image front end on one 752 × 480 stereo frame of procedural texture (the profiles'
//! size, f = 460 px, b = 0.11 m, a plane at 2 m: 25.3 px disparity), σ = 1 DN noise:
//! * `track_stereo_frame`: steady state — 25 tracks followed into the next frame (LK with
//!   the forward–backward pass) and matched in cam1; the frames alternate between two
//!   views 1.3 px apart so the tracks live on and no detection runs;
//! * `detect_and_match_first_frame`: a new front end's first frame — pyramid, Shi–Tomasi
//!   grid detection of 25 corners, stereo matching;
//! * `track_detect_stereo_frame`: tracking with a top-up every frame (half the view
//!   replaced by another surface, so about half the tracks are lost and re-detected).

use criterion::{Criterion, criterion_group, criterion_main};
use gaze::perception::camera::{Pinhole, StereoCamera};
use gaze::perception::front_end::{FrontEnd, FrontEndConfig};
use gaze::perception::texture::{ValueNoise, add_sensor_noise};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::hint::black_box;

const W: usize = 752;
const H: usize = 480;
const DISPARITY_PX: f64 = 460.0 * 0.11 / 2.0;

fn camera() -> StereoCamera {
    let pinhole = Pinhole {
        width: W as u32,
        height: H as u32,
        fx: 460.0,
        fy: 460.0,
        cx: W as f64 / 2.0,
        cy: H as f64 / 2.0,
        k1: 0.0,
        k2: 0.0,
    };
    StereoCamera::new(pinhole, pinhole, 0.11)
}

/// cam0 and cam1 of the texture shifted by `dx`; `seed` for the noise.
fn stereo(texture: &ValueNoise, dx: f64, seed: u64) -> (Vec<u8>, Vec<u8>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut left = texture.render(W, H, |u, v| (u + 0.5 - dx, v + 0.5));
    let mut right = texture.render(W, H, |u, v| (u + 0.5 - dx + DISPARITY_PX, v + 0.5));
    add_sensor_noise(&mut left, 1.0, &mut rng);
    add_sensor_noise(&mut right, 1.0, &mut rng);
    (left, right)
}

fn bench_front_end(c: &mut Criterion) {
    let texture = ValueNoise::textured(1);
    let frames = [stereo(&texture, 0.0, 1), stereo(&texture, 1.3, 2)];
    let camera = camera();

    let mut front_end = FrontEnd::new(&camera, FrontEndConfig::default()).unwrap();
    front_end.process(&frames[0].0, &frames[0].1).unwrap();
    let mut k = 1;
    c.bench_function("track_stereo_frame", |b| {
        b.iter(|| {
            let (l, r) = &frames[k % 2];
            k += 1;
            black_box(front_end.process(l, r).unwrap())
        })
    });

    c.bench_function("detect_and_match_first_frame", |b| {
        b.iter(|| {
            let mut front_end = FrontEnd::new(&camera, FrontEndConfig::default()).unwrap();
            black_box(front_end.process(&frames[0].0, &frames[0].1).unwrap())
        })
    });

    // The right half of the second view shows another surface.
    let other = stereo(&ValueNoise::textured(2), 0.0, 3);
    let half = |a: &[u8], b: &[u8]| -> Vec<u8> {
        a.iter()
            .zip(b)
            .enumerate()
            .map(|(i, (&a, &b))| if i % W < W / 2 { a } else { b })
            .collect()
    };
    let mixed = (half(&frames[1].0, &other.0), half(&frames[1].1, &other.1));
    let alternating = [&frames[0], &mixed];
    let mut front_end = FrontEnd::new(&camera, FrontEndConfig::default()).unwrap();
    front_end.process(&frames[0].0, &frames[0].1).unwrap();
    let mut k = 1;
    let mut detected = 0u64;
    c.bench_function("track_detect_stereo_frame", |b| {
        b.iter(|| {
            let (l, r) = alternating[k % 2];
            k += 1;
            let frame = front_end.process(l, r).unwrap();
            detected += u64::from(frame.detected);
            black_box(frame)
        })
    });
    eprintln!(
        "track_detect_stereo_frame: {:.1} detections per frame",
        detected as f64 / (k - 1) as f64
    );
}

// No plots: criterion's plotters backend needs a system font, which this machine lacks
// (it panics with FontUnavailable after the first benchmark).
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench_front_end
}
criterion_main!(benches);
