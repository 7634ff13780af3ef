//! The renderer against its geometry and against the image front end: determinism and
//! noise, `surface_point` against `Pinhole::project` and the depth buffer, the lens, corners
//! on textured and none on plain surfaces, and motion blur losing tracks in a fast pan.
//! Each prints what it measured (`cargo test --lib perception::render -- --nocapture`).

use nalgebra::{Translation3, UnitQuaternion, Vector2, Vector3};

use super::*;
use crate::perception::camera::StereoCamera;
use crate::perception::front_end::{FrontEnd, FrontEndConfig};
use crate::scene::{Feature, SceneSpec, Wall};

const W: u32 = 752;
const H: u32 = 480;
const BASELINE_M: f64 = 0.11;

fn pinhole(fx: f64) -> Pinhole {
    Pinhole {
        width: W,
        height: H,
        fx,
        fy: fx,
        cx: f64::from(W) / 2.0,
        cy: f64::from(H) / 2.0,
        k1: 0.0,
        k2: 0.0,
    }
}

/// A wall facing the camera (camera at the origin looking along +z, world = camera frame
/// at identity): centre at `center`, patches `patch_m` wide and tall, u = x, v = −y so
/// that u × v = −z faces the camera.
fn facing_wall(center: Vector3<f64>, patch_m: [f64; 2], counts: Vec<usize>) -> Wall {
    Wall {
        center_m: center,
        u_axis: Vector3::x_axis(),
        v_axis: -Vector3::y_axis(),
        patch_size_m: patch_m,
        patch_counts: counts,
    }
}

fn quiet() -> RenderOptions {
    RenderOptions {
        noise_sigma_dn: 0.0,
        ..RenderOptions::default()
    }
}

fn render(renderer: &Renderer, camera_from_world: Isometry3<f64>, frame: u64, k: u8) -> Vec<u8> {
    let mut out = Vec::new();
    renderer.render(&Exposure::still(camera_from_world), frame, k, &mut out);
    out
}

fn cam1_from(cam0_from_world: &Isometry3<f64>) -> Isometry3<f64> {
    Isometry3::translation(-BASELINE_M, 0.0, 0.0) * cam0_from_world
}

#[test]
fn rendering_is_deterministic_and_noise_differs_per_frame_and_camera() {
    let scene = SceneSpec {
        walls: vec![facing_wall(
            Vector3::new(0.0, 0.0, 1.5),
            [1.0, 1.0],
            vec![20, 0],
        )],
        ..SceneSpec::default()
    }
    .generate(3);
    let camera = pinhole(460.0);
    let renderer = Renderer::new(&camera, &scene, 9, RenderOptions::default());
    let pose = Isometry3::identity();
    let a = render(&renderer, pose, 5, 0);
    assert_eq!(a.len(), (W * H) as usize);
    assert_eq!(a, render(&renderer, pose, 5, 0), "same inputs, same bytes");
    assert_eq!(
        a,
        render(
            &Renderer::new(&camera, &scene, 9, RenderOptions::default()),
            pose,
            5,
            0
        ),
        "a second renderer of the same scene and seed"
    );
    let other_frame = render(&renderer, pose, 6, 0);
    let other_camera = render(&renderer, pose, 5, 1);
    assert_ne!(a, other_frame);
    assert_ne!(a, other_camera);
    assert_ne!(other_frame, other_camera);
    // The difference is noise only: σ of the difference of two frames = √2 · 2 DN.
    let clean = render(&Renderer::new(&camera, &scene, 9, quiet()), pose, 5, 0);
    let sigma = |img: &[u8]| {
        let var = img
            .iter()
            .zip(&clean)
            .map(|(&x, &c)| (f64::from(x) - f64::from(c)).powi(2))
            .sum::<f64>()
            / img.len() as f64;
        var.sqrt()
    };
    let (s_a, s_other) = (sigma(&a), sigma(&other_frame));
    eprintln!("noise: σ = {s_a:.3} DN (frame 5), {s_other:.3} DN (frame 6)");
    // Rounding adds 1/12 DN²; clamping at 0 and 255 removes a little.
    assert!((s_a - 2.0).abs() < 0.2 && (s_other - 2.0).abs() < 0.2);
    // The plain patch (the right half of the view) renders as one grey level.
    let row = 240 * W as usize;
    let plain: Vec<u8> = clean[row + 400..row + 670].to_vec();
    assert!(
        plain.iter().all(|&p| p == plain[0]),
        "plain patch is uniform"
    );
}

#[test]
fn surface_points_project_back_to_their_pixels_and_respect_depth() {
    // Distortion on: surface_point's ray goes through the same lens model.
    let camera = Pinhole {
        k1: -0.25,
        k2: 0.06,
        ..pinhole(330.0)
    };
    let mut scene = SceneSpec {
        walls: vec![facing_wall(
            Vector3::new(0.0, 0.0, 1.5),
            [1.5, 2.5],
            vec![10, 0],
        )],
        ..SceneSpec::default()
    }
    .generate(4);
    let in_front = scene.features.len() as u64;
    let behind = in_front + 1;
    // A free feature in front of the plain patch and one hidden behind it.
    for (id, z) in [(in_front, 1.0), (behind, 2.0)] {
        scene.features.push(Feature {
            id,
            position_in_world: Vector3::new(0.5, 0.1, z),
            normal_in_world: None,
        });
    }
    let renderer = Renderer::new(&camera, &scene, 1, quiet());
    // A pose turned and moved a little so nothing is axis-aligned.
    let pose = Isometry3::from_parts(
        Translation3::new(0.05, -0.02, 0.1),
        UnitQuaternion::from_euler_angles(0.03, -0.05, 0.02),
    );
    let mut worst_px: f64 = 0.0;
    let mut hits = 0;
    for j in 0..12 {
        for i in 0..16 {
            let px = Vector2::new(20.5 + i as f64 * 47.0, 15.5 + j as f64 * 40.0);
            let Some(sp) = renderer.surface_point(&pose, &px) else {
                continue;
            };
            hits += 1;
            let p_in_camera = pose
                .transform_point(&Point3::from(sp.point_in_world))
                .coords;
            let back = camera.project(&p_in_camera).expect("in view");
            worst_px = worst_px.max((back - px).norm());
            assert!((p_in_camera.z - sp.depth_m).abs() < 1e-9);
        }
    }
    eprintln!("surface_point: {hits} hits, worst reprojection {worst_px:.2e} px");
    assert!(hits > 100);
    assert!(worst_px < 0.01);
    // The blob in front of the wall is what its centre pixel shows; the one behind is not.
    let at = |id: u64| {
        let p = pose
            .transform_point(&Point3::from(scene.features[id as usize].position_in_world))
            .coords;
        camera.project(&p).unwrap()
    };
    let front = renderer.surface_point(&pose, &at(in_front)).unwrap();
    assert_eq!(front.what, Hit::Feature(in_front));
    // The centre pixel's ray meets the sphere |C| − r from the camera.
    let centre = pose
        .transform_point(&Point3::from(
            scene.features[in_front as usize].position_in_world,
        ))
        .coords;
    let expected_depth = centre.z * (1.0 - quiet().blob_radius_m / centre.norm());
    assert!(
        (front.depth_m - expected_depth).abs() < 1e-3,
        "{} vs {expected_depth}",
        front.depth_m
    );
    let hidden = renderer.surface_point(&pose, &at(behind)).unwrap();
    assert_eq!(hidden.what, Hit::Surface(1));
    // And the render agrees: without the hidden feature the image is the same, without
    // the front one it is not.
    let image = render(&renderer, pose, 0, 0);
    let mut without_hidden = scene.clone();
    without_hidden.features.retain(|f| f.id != behind);
    let mut without_front = scene.clone();
    without_front.features.retain(|f| f.id != in_front);
    assert_eq!(
        image,
        render(
            &Renderer::new(&camera, &without_hidden, 1, quiet()),
            pose,
            0,
            0
        )
    );
    assert_ne!(
        image,
        render(
            &Renderer::new(&camera, &without_front, 1, quiet()),
            pose,
            0,
            0
        )
    );
}

#[test]
fn a_blob_is_drawn_where_the_distorting_lens_projects_it() {
    let camera = Pinhole {
        k1: -0.28,
        k2: 0.07,
        ..pinhole(330.0)
    };
    let p = Vector3::new(0.7, 0.45, 1.0);
    let scene = Scene {
        features: vec![Feature {
            id: 0,
            position_in_world: p,
            normal_in_world: None,
        }],
        surfaces: vec![],
    };
    let pose = Isometry3::identity();
    let image = render(&Renderer::new(&camera, &scene, 1, quiet()), pose, 0, 0);
    let empty = render(
        &Renderer::new(&camera, &Scene::default(), 1, quiet()),
        pose,
        0,
        0,
    );
    // The centroid of the pixels the blob changed (its disc: the checker is symmetric
    // enough, and the disc's edge is anti-aliased).
    let (mut sum, mut count) = (Vector2::zeros(), 0.0);
    for (i, (&a, &b)) in image.iter().zip(&empty).enumerate() {
        if a != b {
            let (u, v) = ((i % W as usize) as f64 + 0.5, (i / W as usize) as f64 + 0.5);
            sum += Vector2::new(u, v);
            count += 1.0;
        }
    }
    let centroid = sum / count;
    let projected = camera.project(&p).unwrap();
    let pinhole_px = pinhole(330.0).project(&p).unwrap();
    eprintln!(
        "lens: blob centroid {centroid:?} ({count} px), project {projected:?}, undistorted {pinhole_px:?}"
    );
    assert!((centroid - projected).norm() < 0.5);
    assert!(
        (pinhole_px - projected).norm() > 20.0,
        "the lens matters here"
    );
}

/// A surface built by hand: a 4 m × 3 m rectangle facing the camera at `depth_m`.
fn big_surface(texture: SurfaceTexture, depth_m: f64) -> Surface {
    Surface {
        center_in_world: Vector3::new(0.0, 0.0, depth_m),
        u_axis: Vector3::x_axis(),
        v_axis: -Vector3::y_axis(),
        half_size_m: [2.0, 1.5],
        normal_in_world: -Vector3::z_axis(),
        texture,
        texture_seed: 77,
    }
}

#[test]
fn textured_surfaces_give_corners_and_plain_ones_none() {
    let camera = pinhole(460.0);
    let stereo = StereoCamera::new(camera, camera, BASELINE_M);
    let pose = Isometry3::identity();
    let mut detected = Vec::new();
    for texture in [SurfaceTexture::Textured, SurfaceTexture::Plain] {
        let scene = Scene {
            features: vec![],
            surfaces: vec![big_surface(texture, 1.5)],
        };
        let renderer = Renderer::new(&camera, &scene, 2, RenderOptions::default());
        let mut front_end = FrontEnd::new(&stereo, FrontEndConfig::default()).unwrap();
        let frame = front_end
            .process(
                &render(&renderer, pose, 0, 0),
                &render(&renderer, cam1_from(&pose), 0, 1),
            )
            .unwrap();
        let matched = frame.tracks.iter().filter(|t| t.stereo.is_some()).count();
        let depths: Vec<f64> = frame
            .tracks
            .iter()
            .filter_map(|t| t.stereo.map(|s| s.depth_m))
            .collect();
        eprintln!(
            "{texture:?}: {} detected, {matched} matched in cam1, depths {:.3?}",
            frame.detected,
            &depths[..depths.len().min(5)]
        );
        detected.push(frame.detected);
        if texture == SurfaceTexture::Textured {
            // The stereo matches see the wall at 1.5 m.
            assert!(matched >= 20);
            assert!(depths.iter().all(|d| (d - 1.5).abs() < 0.1));
        }
    }
    assert_eq!(detected[0], FrontEndConfig::default().max_features as u32);
    assert_eq!(detected[1], 0, "a plain surface gives no corners");
}

/// Frame-to-frame track survival over a pan about the camera's vertical axis in front of a
/// wide textured wall at 1.5 m, the pan angle `angle_at(t)` rad at t s, `frames` frames at
/// 20 Hz (mid-exposure at t = 0.05 k), exposures of `exposure_s`: per frame after the
/// first, how many of the last frame's tracks kept their id, and how many there were.
fn pan_survival(
    renderer: &Renderer,
    angle_at: impl Fn(f64) -> f64,
    exposure_s: f64,
    frames: u64,
) -> Vec<(u32, u32)> {
    let camera = pinhole(460.0);
    let stereo = StereoCamera::new(camera, camera, BASELINE_M);
    let mut front_end = FrontEnd::new(&stereo, FrontEndConfig::default()).unwrap();
    let pose_at = |t_s: f64| {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), angle_at(t_s)),
        )
        .inverse()
    };
    let mut survival = Vec::new();
    let mut last_count = 0;
    for k in 0..frames {
        let t = k as f64 * 0.05;
        let exposure = Exposure {
            start: pose_at(t - exposure_s / 2.0),
            end: pose_at(t + exposure_s / 2.0),
        };
        let cam1 = Exposure {
            start: cam1_from(&exposure.start),
            end: cam1_from(&exposure.end),
        };
        let (mut left, mut right) = (Vec::new(), Vec::new());
        renderer.render(&exposure, k, 0, &mut left);
        renderer.render(&cam1, k, 1, &mut right);
        let frame = front_end.process(&left, &right).unwrap();
        if k > 0 {
            let kept = frame.tracks.iter().filter(|t| t.age_frames > 1).count() as u32;
            survival.push((kept, last_count));
        }
        last_count = frame.tracks.len() as u32;
    }
    survival
}

fn wide_wall_renderer() -> Renderer {
    // A wall 10 m wide (five textured 2 m × 3 m patches) at 1.5 m: the view stays on it
    // over the whole pan.
    let scene = SceneSpec {
        walls: vec![facing_wall(
            Vector3::new(0.0, 0.0, 1.5),
            [2.0, 3.0],
            vec![1; 5],
        )],
        ..SceneSpec::default()
    }
    .generate(5);
    Renderer::new(&pinhole(460.0), &scene, 3, RenderOptions::default())
}

fn total(survival: &[(u32, u32)]) -> (u32, u32) {
    survival
        .iter()
        .fold((0, 0), |(k, t), &(kept, there)| (k + kept, t + there))
}

#[test]
fn a_fast_pan_blurs_and_loses_tracks_that_a_slow_one_keeps() {
    let renderer = wide_wall_renderer();
    let exposure_s = 0.01;
    // Centred on the wall: the pan angle is 0 mid-sequence (t = 0.225 s).
    let pan = |rate: f64| move |t: f64| rate * (t - 0.225);
    // Slow: 0.15 rad/s moves the image 3.5 px per frame and blurs it 0.7 px. Fast:
    // 3 rad/s moves it 69 px per frame and blurs it 14 px along the rows.
    let slow = pan_survival(&renderer, pan(0.15), exposure_s, 10);
    let fast = pan_survival(&renderer, pan(3.0), exposure_s, 10);
    // The control: the same fast pan with no blur.
    let sharp = pan_survival(&renderer, pan(3.0), 0.0, 10);
    for (name, s) in [("slow", &slow), ("fast", &fast), ("fast, no blur", &sharp)] {
        let (kept, there) = total(s);
        eprintln!(
            "pan {name}: {kept} of {there} tracks kept their id frame to frame ({:.0} %): {s:?}",
            100.0 * f64::from(kept) / f64::from(there.max(1))
        );
    }
    let ratio = |s: &[(u32, u32)]| {
        let (kept, there) = total(s);
        f64::from(kept) / f64::from(there.max(1))
    };
    assert!(ratio(&slow) > 0.8, "the slow pan keeps most tracks");
    assert!(ratio(&fast) < 0.5, "the fast pan loses most");
    // Why the fast one fails: at 69 px per frame the motion between frames alone loses
    // nearly every track (the unblurred control keeps even fewer: LK's forward–backward
    // and photometric checks reject the sharp texture's windows under that much motion
    // and the perspective change of a 0.15 rad turn). A steady pan blurs consecutive
    // frames alike, so the blur itself costs little here (it even smooths the windows);
    // what blur does lose is shown by the next test, where it changes between frames.
}

#[test]
fn blur_loses_the_tracks_of_a_pan_starting_from_rest() {
    // Tracks detected on a still frame, followed into the first frame of a 1 rad/s pan
    // (23 px of motion): the same motion, with a 20 ms exposure (9 px of blur) and
    // without. The sharp windows no longer match the smeared image: the photometric
    // residual and the forward–backward check reject them.
    let renderer = wide_wall_renderer();
    let from_rest = |t: f64| 1.0 * (t - 0.015).max(0.0);
    let blurred = pan_survival(&renderer, from_rest, 0.02, 2)[0];
    let sharp = pan_survival(&renderer, from_rest, 0.0, 2)[0];
    eprintln!(
        "pan from rest: {} of {} tracks kept with blur, {} of {} without",
        blurred.0, blurred.1, sharp.0, sharp.1
    );
    assert!(sharp.0 >= 18, "without blur the motion alone keeps most");
    assert!(2 * blurred.0 < sharp.0, "the blur loses most of them");
}

#[test]
fn a_still_camera_renders_once_and_a_moving_one_up_to_the_cap() {
    let scene = Scene {
        features: vec![],
        surfaces: vec![big_surface(SurfaceTexture::Plain, 2.0)],
    };
    let renderer = Renderer::new(&pinhole(460.0), &scene, 1, RenderOptions::default());
    let still = Exposure::still(Isometry3::identity());
    assert_eq!(renderer.blur_samples(&still), 1);
    let turn = |angle: f64| Exposure {
        start: Isometry3::identity(),
        end: Isometry3::rotation(Vector3::new(0.0, angle, 0.0)),
    };
    // 460 px/rad × 2 mrad ≈ 0.9 px at the centre, 1.5 px at the sides (× 1 + x²):
    // two or three sub-renders.
    let small = renderer.blur_samples(&turn(0.002));
    eprintln!(
        "blur: {:.2} px, {small} sub-renders",
        renderer.image_motion_px(&turn(0.002))
    );
    assert!((2..=3).contains(&small), "{small}");
    assert_eq!(renderer.blur_samples(&turn(0.2)), 16);
}

#[test]
fn the_rail_start_view_has_corners_on_textured_patches_and_features_only() {
    // experiments/rail.toml from the rail's start pose: the wall 1.5 m ahead, the plain
    // patches ahead and to the right, textured ones to the left, the close cluster.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("experiments/rail.toml");
    let exp = crate::config::load_rail_experiment(&path).unwrap();
    let scene = exp.scene.generate(exp.seed);
    let stereo = exp.rig.stereo.camera;
    let world_from_cam0 = crate::experiment::run::world_from_base(0.0, exp.rig.base_height_m)
        * exp
            .pan_tilt
            .chain
            .base_from_camera(&exp.controller.initial_angles_rad);
    let cam0_from_world = world_from_cam0.inverse();
    let renderer = Renderer::new(&stereo.left, &scene, 1, RenderOptions::default());
    let mut front_end = FrontEnd::new(&stereo, FrontEndConfig::default()).unwrap();
    let frame = front_end
        .process(
            &render(&renderer, cam0_from_world, 0, 0),
            &render(&renderer, cam1_from(&cam0_from_world), 0, 1),
        )
        .unwrap();
    let mut on = std::collections::BTreeMap::new();
    for t in &frame.tracks {
        let what = match renderer.surface_point(&cam0_from_world, &t.cam0_px) {
            Some(SurfacePoint {
                what: Hit::Surface(i),
                ..
            }) => format!("{:?} patch {i}", scene.surfaces[i].texture),
            Some(SurfacePoint {
                what: Hit::Feature(_),
                ..
            }) => "feature".to_string(),
            None => "background".to_string(),
        };
        *on.entry(what).or_insert(0) += 1;
    }
    eprintln!("rail start: {} detected: {on:?}", frame.detected);
    // One corner per grid cell at most (6 × 5 cells for 25 tracks): the cells over the
    // textured patches and the features, none over the plain ones.
    assert!(frame.detected >= 10);
    // A corner may sit on a plain patch's border with a textured one or next to a blob
    // (its window reaches over), but not inside: none further than a window from both.
    for t in &frame.tracks {
        if let Some(SurfacePoint {
            what: Hit::Surface(i),
            ..
        }) = renderer.surface_point(&cam0_from_world, &t.cam0_px)
            && scene.surfaces[i].texture == SurfaceTexture::Plain
        {
            let near_other = (-10..=10).any(|d| {
                let px = t.cam0_px + Vector2::new(f64::from(d), 0.0);
                let hit = renderer.surface_point(&cam0_from_world, &px);
                !matches!(hit, Some(SurfacePoint { what: Hit::Surface(j), .. }) if j == i)
            }) || (-10..=10).any(|d| {
                let px = t.cam0_px + Vector2::new(0.0, f64::from(d));
                let hit = renderer.surface_point(&cam0_from_world, &px);
                !matches!(hit, Some(SurfacePoint { what: Hit::Surface(j), .. }) if j == i)
            });
            assert!(
                near_other,
                "a corner inside plain patch {i} at {:?}",
                t.cam0_px
            );
        }
    }
}
