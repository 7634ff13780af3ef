//! The report's chapter-4 studies, run from the shipped files in `experiments/seed/`, with
//! the outcome each must reproduce. Where our result differs from the report, the test
//! asserts our result and says why.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::PathBuf;

use gaze::controller::{FeatureInCamera, JointRole, Tuning, angular_error, in_field_of_view};
use gaze::study::{self, RunSummary, Study};
use nalgebra::Vector3;

fn seed_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("experiments/seed")
        .join(format!("{name}.toml"))
}

fn load(name: &str) -> Study {
    gaze::config::load_experiment(&seed_file(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

/// Runs a study (gaze as in the file, or forced) and returns its summaries and, per run,
/// the score S of every row.
fn run(name: &str, gaze_on: Option<bool>) -> (Study, Vec<RunSummary>, Vec<Vec<f64>>) {
    let mut s = load(name);
    if let Some(on) = gaze_on {
        s.controller.gaze_on = on;
    }
    let mut scores: Vec<Vec<f64>> = vec![Vec::new(); s.motion.speeds().len()];
    let summaries =
        study::run(&s, &mut |i, row| scores[i].push(row.gaze.last_sample.score)).unwrap();
    (s, summaries, scores)
}

/// The features in the camera frame at the run's final angles (static base).
fn features_at_end(s: &Study, r: &RunSummary) -> Vec<FeatureInCamera> {
    let mut q = [0.0; 2];
    q[s.pan_tilt.joint(JointRole::Pan)] = r.r#final.pan_rad;
    q[s.pan_tilt.joint(JointRole::Tilt)] = r.r#final.tilt_rad;
    let base = match &s.motion {
        study::Motion::Static { position_m, .. } => *position_m,
        study::Motion::Line { end_m, .. } => *end_m,
    };
    let camera_from_world = study::world_from_camera(&s.pan_tilt, &base, &q).inverse();
    s.scene
        .generate(s.seed)
        .features
        .iter()
        .map(|f| FeatureInCamera {
            id: f.id,
            position: camera_from_world
                .transform_point(&f.position_in_world.into())
                .coords,
        })
        .collect()
}

/// Same hand computation as the unit test in `controller::model`, here from the shipped
/// profile file: I_1 = 3.598756e-3, I_2 = 1.203289e-3 kg·m²; x₀ e⁻¹ = 0.5778637 rad;
/// c_1 = 6.18 · 2 · I_1 / 0.5778637 = 7.697426e-2, c_2 = 2.573730e-2 N·m·s/rad;
/// k_1 = c_1² / (4 I_1) = 0.4116031, k_2 = 0.1376246 N·m/rad.
#[test]
fn default_profile_tuning_matches_eq_4_10_and_4_11() {
    let profile = gaze::config::load_profile(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("profiles/report-tilt-first.toml"),
    )
    .unwrap();
    let t = Tuning::from_inertia(
        profile.body.inertia_kg_m2(),
        profile.servo_max_speed_rad_s,
        FRAC_PI_2,
    );
    assert!((t.damping_n_m_s_rad[0] - 7.697426e-2).abs() < 1e-7);
    assert!((t.damping_n_m_s_rad[1] - 2.573730e-2).abs() < 1e-7);
    assert!((t.stiffness_n_m_rad[0] - 0.4116031).abs() < 1e-6);
    assert!((t.stiffness_n_m_rad[1] - 0.1376246).abs() < 1e-6);
    // And the experiment files use exactly this tuning.
    assert_eq!(load("single-feature-continuous").controller.tuning, t);
}

/// Report §4.2.1: the camera ends pointing at the feature. With the tilt-first (X–Y′) chain
/// that is tilt = −atan(2.58/3.5) = −0.6353 and pan = asin(4.02/|p|) = 0.7459 — the report
/// prints 0.637 and 0.747 (the magnitude of the tilt: by eq. 3.10 a feature at +y, below the
/// optical axis, tilts the camera by a negative angle about +x) and explains the pan being
/// lower than atan(4.02/3.5) = 0.856 by "energy"; it is plain geometry of the chain.
///
/// Settling: the pan settles in ≈ 0.5 s as in the report. The tilt takes ≈ 1.07 s: at
/// 0.75 rad of pan the tilt joint turns the camera partly about its optical axis, which no
/// spring resists, so its effective stiffness drops by cos²(pan) while its joint damping
/// stays — it is overdamped (ζ ≈ 1.7). The report's free-body model with penalty
/// constraints hides this; the exact joint-space model shows it.
#[test]
fn single_feature_continuous_points_at_the_feature() {
    let (s, runs, _) = run("single-feature-continuous", None);
    let r = &runs[0];
    let f = features_at_end(&s, r);
    let e = angular_error(&f[0].position);
    assert!(e[0].abs() < 1e-3 && e[1].abs() < 1e-3, "final error {e:?}");
    let p = Vector3::new(4.02f64, 2.58, 3.5);
    assert!(
        (r.r#final.tilt_rad + (2.58f64 / 3.5).atan()).abs() < 1e-3,
        "tilt {}",
        r.r#final.tilt_rad
    );
    assert!(
        (r.r#final.pan_rad - (4.02 / p.norm()).asin()).abs() < 1e-3,
        "pan {}",
        r.r#final.pan_rad
    );
    assert!((r.r#final.tilt_rad + 0.635).abs() < 2e-3 && (r.r#final.pan_rad - 0.746).abs() < 2e-3);
    assert!(
        r.max_speed_rad_s.pan <= 6.18 && r.max_speed_rad_s.tilt <= 6.18,
        "{:?}",
        r.max_speed_rad_s
    );
    assert!(
        (0.4..0.65).contains(&r.settling_time_s.pan),
        "pan settling {}",
        r.settling_time_s.pan
    );
    assert!(
        (0.9..1.25).contains(&r.settling_time_s.tilt),
        "tilt settling {}",
        r.settling_time_s.tilt
    );
    assert!(r.overshoot_frac.pan < 0.02 && r.overshoot_frac.tilt < 0.02);
}

/// Report §4.2.1: sample-and-hold at 20 Hz with one period of delay makes the response
/// underdamped; c_comp = (3, 2.3) brings the overshoot back under 2 %.
#[test]
fn discrete_overshoots_without_ccomp_and_not_with_it() {
    let (_, plain, _) = run("single-feature-discrete", None);
    let (_, compensated, _) = run("single-feature-discrete-ccomp", None);
    let plain = &plain[0];
    let compensated = &compensated[0];
    assert!(
        plain.overshoot_frac.pan > 0.05,
        "without c_comp: {:?}",
        plain.overshoot_frac
    );
    assert!(
        compensated.overshoot_frac.pan < 0.02 && compensated.overshoot_frac.tilt < 0.02,
        "{:?}",
        compensated.overshoot_frac
    );
    // Both still end on the feature.
    for r in [plain, compensated] {
        assert!(
            (r.r#final.pan_rad - 0.746).abs() < 5e-3,
            "pan {}",
            r.r#final.pan_rad
        );
    }
}

/// Report §4.2.2: the single feature still pulls, so the pan ends at ≈ 10/11 of the
/// cluster's pan angle (π/4 for the cluster's centre).
#[test]
fn asymmetric_cluster_ends_at_ten_elevenths() {
    let (_, runs, _) = run("asymmetric-cluster", None);
    let pan = runs[0].r#final.pan_rad;
    assert!(
        (pan - 10.0 / 11.0 * FRAC_PI_4).abs() < 0.01,
        "pan {pan} vs {}",
        10.0 / 11.0 * FRAC_PI_4
    );
    assert!(runs[0].r#final.tilt_rad.abs() < 0.05);
}

/// Report §4.3: with the field of view, the three moved features come into view as the
/// camera turns, and pull it further than the cluster alone.
#[test]
fn two_clusters_with_field_of_view_pull_further() {
    let (_, two, _) = run("two-clusters-fov", None);
    let (_, one, _) = run("asymmetric-cluster", None);
    assert!(
        two[0].r#final.pan_rad > one[0].r#final.pan_rad,
        "{} vs {}",
        two[0].r#final.pan_rad,
        one[0].r#final.pan_rad
    );
}

/// Report §4.3.1: without the field of view the camera turns to the torus centre (small
/// angles); with it and no offset nothing is in view and nothing moves; with the 0.2 rad
/// offset S rises over time.
#[test]
fn torus_field_of_view_and_offset() {
    let (_, free, _) = run("torus-no-fov", None);
    assert!(
        free[0].r#final.pan_rad.abs() < 0.2 && free[0].r#final.tilt_rad.abs() < 0.2,
        "{:?}",
        free[0].r#final
    );
    let (_, fov, _) = run("torus-fov", None);
    assert_eq!(
        (fov[0].r#final.pan_rad, fov[0].r#final.tilt_rad),
        (0.0, 0.0)
    );
    assert_eq!(
        fov[0].max_speed_rad_s.pan + fov[0].max_speed_rad_s.tilt,
        0.0
    );
    let (_, offset, scores) = run("torus-fov-offset", None);
    let first = scores[0][0];
    assert!(first > 0.0, "some features in the corner at the start");
    assert!(
        offset[0].score.r#final > 2.0 * first,
        "S {first} -> {}",
        offset[0].score.r#final
    );
    let (_, off, _) = run("torus-fov-offset", Some(false));
    assert_eq!(
        off[0].score.r#final, first,
        "gaze off: the score does not change"
    );
}

/// Report §4.4.1, fig. 4.35: without α the camera stays on the far sphere, with α it turns
/// to the near torus, and S(with α) > S(without α) > S(gaze off).
///
/// The report has S(gaze off) = 5 (50 sphere features at α = 0.1); our torus, generated
/// as the report describes, puts one feature just inside a corner of the view, so S = 6.
#[test]
fn distance_penalty_prefers_the_near_torus() {
    let (s, without, _) = run("distance-no-alpha", None);
    let (_, with, _) = run("distance-alpha", None);
    let (_, off, _) = run("distance-alpha", Some(false));
    let torus_in_view = |r: &RunSummary| {
        features_at_end(&s, r)
            .iter()
            .filter(|f| {
                f.id >= 50 && in_field_of_view(&f.position, &s.controller.field_of_view_rad)
            })
            .count()
    };
    // Without α: still looking at the sphere straight ahead.
    assert!(
        without[0].r#final.pan_rad.abs() < 0.1 && without[0].r#final.tilt_rad.abs() < 0.1,
        "{:?}",
        without[0].r#final
    );
    // With α: turned well toward the torus (at ≈ 0.99 rad off-axis), with more of it in view.
    assert!(
        with[0]
            .r#final
            .pan_rad
            .abs()
            .max(with[0].r#final.tilt_rad.abs())
            > 0.5,
        "{:?}",
        with[0].r#final
    );
    assert!(torus_in_view(&with[0]) > 3 * torus_in_view(&without[0]).max(1));
    let (sw, so, sf) = (with[0].score.mean, without[0].score.mean, off[0].score.mean);
    assert!(
        sw > so && so > sf,
        "S with α {sw}, without {so}, gaze off {sf}"
    );
    assert!((off[0].score.r#final - 6.0).abs() < 1e-9);
}

/// Report §4.4.2: without β the pan goes to the mean of the three features' pan angles
/// (≈ 1.49 rad); with β the two at and beyond π/2 weigh nothing and the camera ends on the
/// top feature.
#[test]
fn joint_limit_penalty_keeps_the_top_feature() {
    let angles = [
        f64::atan2(4.0, 3.5),
        f64::atan2(4.0, 0.0),
        f64::atan2(4.0, -2.0),
    ];
    let mean = angles.iter().sum::<f64>() / 3.0;
    assert!((mean - 1.49).abs() < 0.005);
    let (_, off, _) = run("beta-off", None);
    let (_, on, _) = run("beta-on", None);
    assert!(
        (off[0].r#final.pan_rad - mean).abs() < 0.01,
        "without β pan {}",
        off[0].r#final.pan_rad
    );
    assert!(
        (on[0].r#final.pan_rad - angles[0]).abs() < 0.01,
        "with β pan {}",
        on[0].r#final.pan_rad
    );
    // "The response including β is slower" (normalisation by n = 3 with two features off).
    assert!(on[0].max_speed_rad_s.pan < off[0].max_speed_rad_s.pan);
}

/// Report §4.4.3: γ smooths the arrival of new features — lower peak angular
/// acceleration — at the price of a longer settling time.
#[test]
fn initialisation_penalty_smooths_and_slows() {
    let (_, off, _) = run("gamma-off", None);
    let (_, on, _) = run("gamma-on", None);
    let (a_off, a_on) = (
        off[0].max_acceleration_rad_s2.tilt,
        on[0].max_acceleration_rad_s2.tilt,
    );
    assert!(
        a_on < a_off / 2.0,
        "peak tilt acceleration {a_on} with γ vs {a_off} without"
    );
    assert!(on[0].settling_time_s.tilt > off[0].settling_time_s.tilt);
    // Both settle between the two features that come into view.
    for r in [&off[0], &on[0]] {
        assert!(
            r.r#final.tilt_rad > 0.5 && r.r#final.tilt_rad < FRAC_PI_4,
            "{}",
            r.r#final.tilt_rad
        );
    }
}

/// Gaze on vs off, S averaged over the stroke distance, per base speed of a sweep.
fn stroke_scores(name: &str) -> Vec<(f64, f64, f64)> {
    let (_, on, _) = run(name, Some(true));
    let (_, off, _) = run(name, Some(false));
    on.iter()
        .zip(&off)
        .map(|(a, b)| {
            (
                a.base_speed_m_s.unwrap(),
                a.score.mean_over_stroke.unwrap(),
                b.score.mean_over_stroke.unwrap(),
            )
        })
        .collect()
}

/// Report §4.5.1, fig. 4.53: moving past the sphere, gaze on keeps more in view over the
/// stroke than the baseline at the slow speeds.
#[test]
fn motion_past_sphere_beats_baseline_when_slow() {
    for (v, on, off) in stroke_scores("motion-sphere-sweep") {
        if v <= 15.0 {
            assert!(on >= off, "v = {v}: gaze on {on} < off {off}");
        }
    }
}

/// Report §4.5.2, fig. 4.61: through the torus, gaze on beats the baseline when slow.
#[test]
fn motion_through_torus_beats_baseline_when_slow() {
    for (v, on, off) in stroke_scores("motion-torus-sweep") {
        if v <= 1.0 {
            assert!(on >= off, "v = {v}: gaze on {on} < off {off}");
        }
    }
}

/// Report §4.5.3, fig. 4.74: under the patched wall with δ, gaze on beats the baseline
/// below the tipping point (between 0.8 and 2 m/s in the report, and here), and at 2 and
/// 4 m/s it does a little worse than the baseline, as the report found for 4 and 8 m/s.
#[test]
fn motion_under_wall_has_a_tipping_point() {
    for (v, on, off) in stroke_scores("motion-wall-delta-sweep") {
        if v <= 0.8 {
            assert!(on >= off, "v = {v}: gaze on {on} < off {off}");
        }
        if v == 2.0 || v == 4.0 {
            assert!(on < off, "v = {v}: gaze on {on} vs off {off}");
        }
    }
}

/// The motion studies without sweeps run and are consistent with their sweeps.
#[test]
fn single_speed_motion_studies_match_their_sweeps() {
    for (single, sweep) in [
        ("motion-sphere", "motion-sphere-sweep"),
        ("motion-torus", "motion-torus-sweep"),
    ] {
        let (_, one, _) = run(single, None);
        let (_, many, _) = run(sweep, None);
        let same = many
            .iter()
            .find(|r| r.base_speed_m_s == one[0].base_speed_m_s)
            .expect("speed in sweep");
        assert_eq!(&one[0], same);
    }
    let (_, wall, _) = run("motion-wall", None);
    let (_, base, _) = run("motion-wall", Some(false));
    assert!(wall[0].score.mean_over_stroke > base[0].score.mean_over_stroke);
    // Report: the pan swings to ≈ −1.22 rad as the first patch recedes and ends at ≈ −1.1.
    assert!(
        (wall[0].r#final.pan_rad + 1.1).abs() < 0.05,
        "final pan {}",
        wall[0].r#final.pan_rad
    );
    assert!(
        wall[0].peak_rad.pan < -1.05,
        "peak pan {}",
        wall[0].peak_rad.pan
    );
}
