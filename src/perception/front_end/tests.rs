//! The front end against images rendered from a continuous procedural texture
//! ([`crate::perception::texture`]), so the true motion of every point is known: known
//! warps tracked, a fronto-parallel plane's depth, a plain surface, an unrelated image,
//! top-up away from tracks, determinism. Each prints what it measured
//! (`cargo test --lib front_end -- --nocapture`).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::perception::camera::Pinhole;
use crate::perception::texture::{ValueNoise, add_sensor_noise};

const W: usize = 752;
const H: usize = 480;
const FX_PX: f64 = 460.0;
const BASELINE_M: f64 = 0.11;

fn camera() -> StereoCamera {
    let pinhole = Pinhole {
        width: W as u32,
        height: H as u32,
        fx: FX_PX,
        fy: FX_PX,
        cx: W as f64 / 2.0,
        cy: H as f64 / 2.0,
        k1: 0.0,
        k2: 0.0,
    };
    StereoCamera::new(pinhole, pinhole, BASELINE_M)
}

/// The image whose pixel (u, v) shows `texture` at `position_of(centre of (u, v))`, in the
/// camera model's pixel convention, with σ = `noise_dn` sensor noise from `noise_seed`.
fn render(
    texture: &ValueNoise,
    noise_dn: f64,
    noise_seed: u64,
    position_of: impl Fn(Vector2<f64>) -> Vector2<f64>,
) -> Vec<u8> {
    let mut image = texture.render(W, H, |u, v| {
        let p = position_of(Vector2::new(u + 0.5, v + 0.5));
        (p.x, p.y)
    });
    add_sensor_noise(
        &mut image,
        noise_dn,
        &mut ChaCha8Rng::seed_from_u64(noise_seed),
    );
    image
}

fn median_and_p90(mut errors: Vec<f64>) -> (f64, f64) {
    errors.sort_by(f64::total_cmp);
    let at = |q: f64| errors[((errors.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

fn homography_apply(h: &Matrix3<f64>, p: Vector2<f64>) -> Vector2<f64> {
    let q = h * Vector3::new(p.x, p.y, 1.0);
    Vector2::new(q.x / q.z, q.y / q.z)
}

/// Tracks of a textured image into its warp by the homography `warp` (cam0 only; cam1 is a
/// copy): each surviving track's distance from the true warp of where it started, px.
fn warp_errors(warp: Matrix3<f64>) -> Vec<f64> {
    let texture = ValueNoise::textured(21);
    let inverse = warp.try_inverse().expect("an invertible warp");
    let first = render(&texture, 1.0, 1, |p| p);
    let second = render(&texture, 1.0, 2, |p| homography_apply(&inverse, p));
    let config = FrontEndConfig {
        max_features: 100,
        grid_cols: 10,
        grid_rows: 8,
        ..FrontEndConfig::default()
    };
    let mut front_end = FrontEnd::new(&camera(), config).unwrap();
    let started: BTreeMap<u64, Vector2<f64>> = front_end
        .process(&first, &first)
        .unwrap()
        .tracks
        .iter()
        .map(|t| (t.id, t.cam0_px))
        .collect();
    let frame = front_end.process(&second, &second).unwrap();
    let errors: Vec<f64> = frame
        .tracks
        .iter()
        .filter(|t| t.age_frames == 2)
        .map(|t| (t.cam0_px - homography_apply(&warp, started[&t.id])).norm())
        .collect();
    assert!(
        errors.len() >= 80,
        "{} of {} tracks survived the warp ({:?})",
        errors.len(),
        started.len(),
        frame.lost
    );
    errors
}

/// Asserts the median error (the p90 is printed: 0.03–0.10 px, see each test).
fn assert_tracked_within(name: &str, warp: Matrix3<f64>, limit_px: f64) {
    let errors = warp_errors(warp);
    let n = errors.len();
    let max = errors.iter().copied().fold(0.0, f64::max);
    let (median, p90) = median_and_p90(errors);
    eprintln!("{name}: {n} tracks, error median {median:.4} px, p90 {p90:.4} px, max {max:.4} px");
    assert!(
        median <= limit_px,
        "{name}: median error {median} px > {limit_px} px"
    );
    // And no wrong track: optical-flow-lk's seeded backward pass let one 21 px off
    // through in the rotation (module doc of the front end).
    assert!(max <= 0.5, "{name}: a track is {max} px off");
}

#[test]
fn sub_pixel_translation_is_tracked_within_a_tenth_of_a_pixel() {
    let warp = Matrix3::new(1.0, 0.0, 1.3, 0.0, 1.0, -0.7, 0.0, 0.0, 1.0);
    assert_tracked_within("translation (1.3, -0.7) px", warp, 0.1);
}

#[test]
fn rotation_about_the_centre_is_tracked_within_a_tenth_of_a_pixel() {
    let (c, s) = (2f64.to_radians().cos(), 2f64.to_radians().sin());
    let (cx, cy) = (W as f64 / 2.0, H as f64 / 2.0);
    // p' = R (p − c) + c
    let warp = Matrix3::new(
        c,
        -s,
        cx - c * cx + s * cy,
        s,
        c,
        cy - s * cx - c * cy,
        0.0,
        0.0,
        1.0,
    );
    assert_tracked_within("rotation 2° about the centre", warp, 0.1);
}

#[test]
fn homography_is_tracked_within_a_tenth_of_a_pixel() {
    // A plane seen from a slightly turned and moved camera: shear, scale and perspective,
    // up to about 6 px of motion at the corners.
    let warp = Matrix3::new(1.01, 0.008, 2.1, -0.006, 0.992, -1.4, 1.5e-5, -1.0e-5, 1.0);
    assert_tracked_within("homography", warp, 0.1);
}

#[test]
fn fronto_parallel_plane_at_two_metres_has_its_depth_within_one_percent() {
    let depth_m = 2.0;
    let disparity_px = FX_PX * BASELINE_M / depth_m;
    let texture = ValueNoise::textured(31);
    let left = render(&texture, 1.0, 3, |p| p);
    // A point at x in cam0 is at x − d in cam1: cam1's pixel x shows cam0's x + d.
    let right = render(&texture, 1.0, 4, |p| p + Vector2::new(disparity_px, 0.0));
    let mut front_end = FrontEnd::new(&camera(), FrontEndConfig::default()).unwrap();
    let frame = front_end.process(&left, &right).unwrap();
    let matched: Vec<&StereoMatch> = frame
        .tracks
        .iter()
        .filter_map(|t| t.stereo.as_ref())
        .collect();
    let errors: Vec<f64> = matched
        .iter()
        .map(|s| (s.depth_m - depth_m).abs() / depth_m)
        .collect();
    let max = errors.iter().copied().fold(0.0, f64::max);
    let (median, _) = median_and_p90(errors.clone());
    eprintln!(
        "plane at 2 m (d = {disparity_px:.3} px): {} of {} tracks matched, depth error median {:.3} %, max {:.3} % ({:?})",
        matched.len(),
        frame.tracks.len(),
        100.0 * median,
        100.0 * max,
        frame.stereo_misses
    );
    assert!(
        matched.len() >= 20,
        "only {} of 25 tracks matched",
        matched.len()
    );
    assert!(max < 0.01, "depth error {} % > 1 %", 100.0 * max);
    for track in &frame.tracks {
        if let Some(s) = track.stereo {
            assert_eq!(s.cam1_px.y, track.cam0_px.y);
            assert!((track.cam0_px.x - s.cam1_px.x - s.disparity_px).abs() < 1e-12);
            assert_eq!(track.last_depth_m, Some(s.depth_m));
        }
    }
    let features = frame.tracked_features(&camera(), 5.0);
    let z: Vec<f64> = features
        .iter()
        .filter(|f| f.right_px.is_some())
        .map(|f| f.position_in_cam0_m.z)
        .collect();
    assert!(
        z.iter().all(|z| (z - depth_m).abs() < 0.02),
        "feature depths {z:?}"
    );
}

#[test]
fn textureless_patch_yields_no_corners() {
    let mut plain = vec![128u8; W * H];
    add_sensor_noise(&mut plain, 1.5, &mut ChaCha8Rng::seed_from_u64(5));
    let strongest = optical_flow_lk::good_features_to_track(
        &GrayImage::from_raw(W as u32, H as u32, plain.clone()).unwrap(),
        0.01,
        20,
    )
    .first()
    .map_or(0.0, |c| c.score);
    let mut front_end = FrontEnd::new(&camera(), FrontEndConfig::default()).unwrap();
    let frame = front_end.process(&plain, &plain).unwrap();
    eprintln!(
        "plain grey, sigma 1.5 DN: {} corners; strongest noise score {strongest:.2} (DN/px)^2 against a minimum of {}",
        frame.tracks.len(),
        FrontEndConfig::default().min_corner_score
    );
    assert_eq!(frame.tracks.len(), 0);
    assert_eq!(frame.detected, 0);
    // The same front end finds its full count on texture: the plain patch, not the
    // detector, is why there were none.
    let textured = render(&ValueNoise::textured(6), 1.5, 6, |p| p);
    assert_eq!(
        front_end
            .process(&textured, &textured)
            .unwrap()
            .tracks
            .len(),
        25
    );
}

#[test]
fn an_unrelated_image_fails_the_forward_backward_check() {
    let first = render(&ValueNoise::textured(41), 1.0, 7, |p| p);
    let other = render(&ValueNoise::textured(42), 1.0, 8, |p| p);
    // The photometric gate off: the forward–backward check alone must drop them.
    let config = FrontEndConfig {
        max_photometric_error_dn: f32::INFINITY,
        ..FrontEndConfig::default()
    };
    let survivors = |config: FrontEndConfig| {
        let mut front_end = FrontEnd::new(&camera(), config).unwrap();
        front_end.process(&first, &first).unwrap();
        let frame = front_end.process(&other, &other).unwrap();
        let kept = frame.tracks.iter().filter(|t| t.age_frames == 2).count();
        (kept, frame.lost)
    };
    let (kept, lost) = survivors(config);
    let (kept_unchecked, lost_unchecked) = survivors(FrontEndConfig {
        fb_threshold_px: f32::INFINITY,
        ..config
    });
    let (kept_default, lost_default) = survivors(FrontEndConfig::default());
    eprintln!(
        "unrelated image: forward-backward check alone kept {kept} of 25 ({lost:?}); \
         without the check kept {kept_unchecked} ({lost_unchecked:?}); \
         default config kept {kept_default} ({lost_default:?})"
    );
    // Without the check, LK "tracks" several of them into the unrelated texture...
    assert!(kept_unchecked >= 5, "{lost_unchecked:?}");
    // ...which the check drops: a round trip that lands within 1 px by chance is rare
    // (one of 25 here, which the photometric gate lets through too: the VO's RANSAC is
    // the last line).
    assert!(kept <= 1, "{lost:?}");
    assert!(
        lost.forward_backward as usize + kept >= kept_unchecked,
        "{lost:?}"
    );
    assert!(kept_default <= 1, "{lost_default:?}");
}

#[test]
fn tracks_keep_their_ids_and_new_ones_keep_away_from_them() {
    let texture = ValueNoise::textured(51);
    let other = ValueNoise::textured(52);
    let first = render(&texture, 1.0, 9, |p| p);
    // The left half moves by (2, 1) px; the right half shows another surface.
    let second = render(&texture, 1.0, 10, |p| {
        if p.x < W as f64 / 2.0 {
            p - Vector2::new(2.0, 1.0)
        } else {
            p
        }
    });
    let second: Vec<u8> = second
        .iter()
        .zip(render(&other, 1.0, 11, |p| p))
        .enumerate()
        .map(|(i, (&a, b))| if i % W < W / 2 { a } else { b })
        .collect();
    let config = FrontEndConfig::default();
    let mut front_end = FrontEnd::new(&camera(), config).unwrap();
    let started = front_end.process(&first, &first).unwrap();
    let frame = front_end.process(&second, &second).unwrap();
    let (kept, new): (Vec<&ImageTrack>, Vec<&ImageTrack>) =
        frame.tracks.iter().partition(|t| t.age_frames == 2);
    eprintln!(
        "half changed: kept {}, lost {:?}, detected {}",
        kept.len(),
        frame.lost,
        frame.detected
    );
    assert!(
        kept.len() >= 5 && frame.lost.total() >= 5,
        "kept {} lost {:?}",
        kept.len(),
        frame.lost
    );
    for t in &kept {
        let before = started
            .tracks
            .iter()
            .find(|s| s.id == t.id)
            .expect("a kept id existed");
        assert!(
            before.cam0_px.x < W as f64 / 2.0 + 20.0,
            "track {} kept on the changed half",
            t.id
        );
        assert!((t.cam0_px - before.cam0_px - Vector2::new(2.0, 1.0)).norm() < 0.2);
    }
    assert_eq!(frame.tracks.len(), 25, "topped up to max_features");
    assert_eq!(new.len() as u32, frame.detected);
    let first_new_id = started.tracks.iter().map(|t| t.id).max().unwrap() + 1;
    for n in &new {
        assert!(n.id >= first_new_id, "new track reuses id {}", n.id);
        for t in &kept {
            let gap = (n.cam0_px - t.cam0_px).norm();
            assert!(
                gap >= f64::from(config.min_distance_px),
                "new {} is {gap:.1} px from {}",
                n.id,
                t.id
            );
        }
    }
    // Spread: the 25 tracks sit in many of the 30 cells.
    let cells: std::collections::BTreeSet<(u32, u32)> = frame
        .tracks
        .iter()
        .map(|t| {
            (
                (t.cam0_px.x / (W as f64 / 6.0)) as u32,
                (t.cam0_px.y / (H as f64 / 5.0)) as u32,
            )
        })
        .collect();
    assert!(cells.len() >= 18, "tracks in only {} cells", cells.len());
}

#[test]
fn same_images_give_the_same_output() {
    let texture = ValueNoise::textured(61);
    let frames: Vec<(Vec<u8>, Vec<u8>)> = (0..4)
        .map(|k| {
            let shift = Vector2::new(1.7 * k as f64, -0.4 * k as f64);
            (
                render(&texture, 1.0, 100 + k, |p| p - shift),
                render(&texture, 1.0, 200 + k, |p| {
                    p - shift + Vector2::new(20.0, 0.0)
                }),
            )
        })
        .collect();
    let run = || {
        let mut front_end = FrontEnd::new(&camera(), FrontEndConfig::default()).unwrap();
        frames
            .iter()
            .map(|(l, r)| front_end.process(l, r).unwrap())
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b);
    let last = a.last().unwrap();
    let old = last.tracks.iter().filter(|t| t.age_frames == 4).count();
    assert!(
        old >= 20,
        "only {old} tracks lasted 4 frames: {:?}",
        last.lost
    );
}

#[test]
fn bad_config_and_images_are_named() {
    let config = FrontEndConfig {
        window_px: 20,
        ..FrontEndConfig::default()
    };
    let err = FrontEnd::new(&camera(), config).err().unwrap();
    assert_eq!(
        err.to_string(),
        "front end config: window_px = 20: must be odd, 3..=63"
    );
    let mut front_end = FrontEnd::new(&camera(), FrontEndConfig::default()).unwrap();
    let err = front_end.process(&[0; 10], &vec![0; W * H]).unwrap_err();
    assert_eq!(
        err,
        FrontEndError::ImageSize {
            camera: "cam0",
            expected: W * H,
            got: 10
        }
    );
}

#[test]
fn every_setting_out_of_range_is_refused_by_its_name() {
    assert_eq!(FrontEndConfig::default().validate(), Ok(()));
    type Edit = fn(&mut FrontEndConfig);
    let cases: [(&str, Edit); 22] = [
        ("max_features", |c| c.max_features = 0),
        ("grid_cols", |c| c.grid_cols = 0),
        ("grid_rows", |c| c.grid_rows = 65),
        ("min_distance_px", |c| c.min_distance_px = 1001),
        ("quality_level", |c| c.quality_level = 0.0),
        ("quality_level", |c| c.quality_level = 1.5),
        ("min_corner_score", |c| c.min_corner_score = -1.0),
        ("min_corner_score", |c| c.min_corner_score = f32::NAN),
        ("window_px", |c| c.window_px = 21 + 1),
        ("pyramid_levels", |c| c.pyramid_levels = 9),
        ("max_iterations", |c| c.max_iterations = 0),
        ("fb_threshold_px", |c| c.fb_threshold_px = 0.0),
        ("max_photometric_error_dn", |c| {
            c.max_photometric_error_dn = f32::NAN
        }),
        ("anchor.half_window_px", |c| {
            c.anchor.as_mut().unwrap().half_window_px = 0
        }),
        ("anchor.max_iterations", |c| {
            c.anchor.as_mut().unwrap().max_iterations = 1001
        }),
        ("anchor.max_shift_px", |c| {
            c.anchor.as_mut().unwrap().max_shift_px = -2.0
        }),
        ("anchor.max_residual_dn", |c| {
            c.anchor.as_mut().unwrap().max_residual_dn = 0.0
        }),
        ("stereo.min_disparity_px", |c| {
            c.stereo.min_disparity_px = -1.0
        }),
        ("stereo.max_disparity_px", |c| {
            c.stereo.max_disparity_px = f64::INFINITY
        }),
        ("stereo.half_window_px", |c| c.stereo.half_window_px = 32),
        ("stereo.min_zncc", |c| c.stereo.min_zncc = 1.1),
        ("stereo.max_iterations", |c| c.stereo.max_iterations = 0),
    ];
    for (field, edit) in cases {
        let mut config = FrontEndConfig::default();
        edit(&mut config);
        match config.validate() {
            Err(FrontEndError::InvalidConfig { field: named, .. }) => {
                assert_eq!(named, field, "{config:?}")
            }
            other => panic!("{field}: {other:?}"),
        }
    }
    // The bounds themselves pass, and infinite thresholds (a check turned off).
    let mut edge = FrontEndConfig {
        grid_cols: 64,
        min_distance_px: 0,
        quality_level: 1.0,
        min_corner_score: 0.0,
        window_px: 3,
        fb_threshold_px: f32::INFINITY,
        anchor: None,
        ..FrontEndConfig::default()
    };
    edge.stereo.min_zncc = -1.0;
    edge.stereo.max_disparity_px = 0.0;
    assert_eq!(edge.validate(), Ok(()));
}

#[test]
fn without_fill_anywhere_a_lone_textured_cell_gives_its_share_only() {
    // Texture inside one grid cell (the 6 × 5 grid's cells are 125.3 × 96 px; the patch
    // keeps 15 px from the cell's borders, since its own edges are corners), grey elsewhere.
    let textured = render(&ValueNoise::textured(7), 1.5, 7, |p| p);
    let mut image = vec![128u8; W * H];
    add_sensor_noise(&mut image, 1.5, &mut ChaCha8Rng::seed_from_u64(8));
    for v in 111..177 {
        for u in 141..236 {
            image[v * W + u] = textured[v * W + u];
        }
    }
    let detected = |fill_anywhere| {
        let config = FrontEndConfig {
            fill_anywhere,
            ..FrontEndConfig::default()
        };
        let mut front_end = FrontEnd::new(&camera(), config).unwrap();
        front_end.process(&image, &image).unwrap().detected
    };
    let (filled, shared) = (detected(true), detected(false));
    eprintln!("one textured cell: {filled} corners filling anywhere, {shared} on the grid alone");
    // ⌈25 / 30⌉ = 1 corner per cell on the grid alone; the fill takes many more from it.
    assert_eq!(shared, 1);
    assert!(filled >= 5, "{filled}");
}
