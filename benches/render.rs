//! The renderer on one 752 × 480 frame of the rail experiment (`experiments/rail.toml`: the
//! wall 1.5 m to the left with seven 1 m × 2 m patches, textured and plain, its features,
//! the far clouds and the close cluster), seen by cam0 from the rail's start pose (the
//! pan-tilt unit at the controller's initial angles, looking at the wall):
//! * `render_still`: no motion during the exposure (one render; target ≤ 2 ms);
//! * `render_fast_pan`: a 3 rad/s pan during a 10 ms exposure (≈ 10 px of image motion
//!   at the centre, more at the edges: the sub-render cap of 16);
//! * `renderer_new`: the precomputation (ray table, textures and mip chains, noise tile).
//!
//! Measured (release, one core of this 2-core machine, shared with other builds): still
//! 2.85 ms, fast pan 49.6 ms (16 sub-renders, 3.1 ms each), set-up 53 ms; the target of
//! ≤ 2 ms still is not met yet (the texture lookup is about a third of the time).

use criterion::{Criterion, criterion_group, criterion_main};
use gaze::experiment::run::world_from_base;
use gaze::perception::render::{Exposure, RenderOptions, Renderer};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use std::hint::black_box;
use std::path::Path;

fn bench_render(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail.toml");
    let exp = gaze::config::load_rail_experiment(&path).expect("the rail experiment loads");
    let scene = exp.scene.generate(exp.seed);
    let camera = exp.rig.stereo.camera.left;
    let world_from_cam0 = world_from_base(0.0, exp.rig.base_height_m)
        * exp
            .pan_tilt
            .chain
            .base_from_camera(&exp.controller.initial_angles_rad);
    let cam0_from_world = world_from_cam0.inverse();
    let options = RenderOptions::default();
    let renderer = Renderer::new(&camera, &scene, 1, options);
    let mut image = Vec::new();
    let mut frame = 0;

    let still = Exposure::still(cam0_from_world);
    c.bench_function("render_still", |b| {
        b.iter(|| {
            frame += 1;
            renderer.render(black_box(&still), frame, 0, &mut image);
            black_box(image[0])
        })
    });

    // The pan about the world's vertical through the camera, 3 rad/s × 10 ms.
    let pan = |angle: f64| {
        (world_from_cam0
            * Isometry3::from_parts(
                Default::default(),
                UnitQuaternion::from_axis_angle(
                    &nalgebra::Unit::new_normalize(
                        world_from_cam0.rotation.inverse() * Vector3::z(),
                    ),
                    angle,
                ),
            ))
        .inverse()
    };
    let fast = Exposure {
        start: pan(-0.015),
        end: pan(0.015),
    };
    eprintln!(
        "render_fast_pan: {} sub-renders",
        renderer.blur_samples(&fast)
    );
    c.bench_function("render_fast_pan", |b| {
        b.iter(|| {
            frame += 1;
            renderer.render(black_box(&fast), frame, 0, &mut image);
            black_box(image[0])
        })
    });

    let mut group = c.benchmark_group("setup");
    group.sample_size(10);
    group.bench_function("renderer_new", |b| {
        b.iter(|| black_box(Renderer::new(&camera, &scene, 1, options)))
    });
    group.finish();
}

// No plots: criterion's plotters backend needs a system font, which this machine lacks
// (it panics with FontUnavailable after the first benchmark).
criterion_group! {
    name = benches;
    config = Criterion::default().without_plots();
    targets = bench_render
}
criterion_main!(benches);
