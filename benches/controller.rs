//! Benchmarks of the gaze controller: one update (a perception sample — spring torque and
//! penalties over all features — plus one RK4 step) at 25, 100 and 1000 features, and a
//! whole 30 s study at 1 kHz (the patched wall with δ, 100 features, every penalty on).
//! Targets on the project machine: ≤ 2 µs per update at 25 features, ≤ 50 µs at 1000,
//! ≤ 50 ms for the 30 s study. The policies (`controller.policy`, issue 25): one update
//! with the information, coverage and hand-over policies at 25 features (target ≤ 20 µs)
//! and at 300. Measured (2026-12-25, idle): information 3.9 and 33.5 µs, coverage 2.0 and
//! 17.3 µs, hand-over 59.5–61.7 and 561–655 µs (two runs) — over the target: it values 7 × 7 views and the way
//! to the best a sample, two atan2 per feature and view; the report's springs 1.6 µs at 25.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use gaze::controller::policy::{Coverage, Handover, Information, Objective, Policy};
use gaze::controller::{Controller, FeatureInCamera};
use nalgebra::Vector3;
use rand::{RngExt, SeedableRng};

fn study(name: &str) -> gaze::study::Study {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/seed")
        .join(name);
    gaze::config::load_experiment(&path).expect("seed experiment loads")
}

/// `n` features spread over the view and a little beyond it, 0.5–30 m away.
fn features(n: usize) -> Vec<FeatureInCamera> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
    (0..n)
        .map(|i| {
            let d = rng.random_range(0.5..30.0);
            let dir = Vector3::new(
                rng.random_range(-1.4..1.4),
                rng.random_range(-0.9..0.9),
                1.0,
            )
            .normalize();
            FeatureInCamera {
                id: i as u64,
                position: dir * d,
            }
        })
        .collect()
}

fn update(c: &mut Criterion) {
    let s = study("motion-wall-delta.toml");
    let mut group = c.benchmark_group("controller_update");
    for n in [25usize, 100, 1000] {
        let features = features(n);
        let mut cfg = s.controller.clone();
        cfg.max_features = n;
        let mut controller = Controller::new(cfg, s.pan_tilt.clone(), s.inertia_kg_m2).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(n), &features, |b, f| {
            b.iter(|| {
                controller.perceive(black_box(f), None);
                black_box(controller.step())
            })
        });
    }
    group.finish();
}

fn policy_update(c: &mut Criterion) {
    let s = study("motion-wall-delta.toml");
    let mut group = c.benchmark_group("policy_update");
    let information = Policy::Information(Information {
        objective: Objective::Pose,
        baseline_m: 0.11,
        prior: 1e-3,
    });
    let coverage = Policy::Coverage(Coverage {
        weight: 0.2,
        epsilon_rad: 0.05,
    });
    // The hand-over searches 7 × 7 views a sample (the default grid).
    let handover = Policy::Handover(Handover {
        information: Information {
            objective: Objective::Pose,
            baseline_m: 0.11,
            prior: 1e-3,
        },
        margin: 1.0,
        min_tracks: 15,
        search_rad: 0.6,
        search_steps: 7,
        max_rate_rad_s: 0.3,
    });
    for (name, policy) in [
        ("information", information),
        ("coverage", coverage),
        ("handover", handover),
    ] {
        for n in [25usize, 300] {
            let features = features(n);
            let mut cfg = s.controller.clone();
            cfg.max_features = n;
            cfg.policy = policy;
            let mut controller = Controller::new(cfg, s.pan_tilt.clone(), s.inertia_kg_m2).unwrap();
            group.bench_with_input(BenchmarkId::new(name, n), &features, |b, f| {
                b.iter(|| {
                    controller.perceive(black_box(f), None);
                    black_box(controller.step())
                })
            });
        }
    }
    group.finish();
}

fn whole_study(c: &mut Criterion) {
    let s = study("motion-wall-delta.toml");
    let scene = s.scene.generate(s.seed);
    let speed = s.motion.speeds()[0];
    assert!((s.motion.duration_s(speed) - 30.0).abs() < 1e-9 && s.controller.step_s == 1e-3);
    c.bench_function("study_30s_at_1khz", |b| {
        b.iter(|| {
            gaze::study::run_one(black_box(&s), &scene, speed, &mut |_: &gaze::study::Row| {})
                .unwrap()
        })
    });
}

criterion_group! {
    name = benches;
    // No plots: criterion's plotters backend needs a system font, which this machine lacks
    // (it panicked after the first policy benchmark).
    config = Criterion::default().without_plots();
    targets = update, policy_update, whole_study
}
criterion_main!(benches);
