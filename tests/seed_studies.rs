//! The report's chapter-4 studies, run from the shipped files in `experiments/seed/`, with
//! the outcome each must reproduce. Where our result differs from the report, the test
//! asserts our result and says why.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
use std::path::PathBuf;

use gaze::controller::{FeatureInCamera, JointRole, Tuning, angular_error, in_field_of_view};
use gaze::study::{self, Study, StudySummary};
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
fn run(name: &str, gaze_on: Option<bool>) -> (Study, Vec<StudySummary>, Vec<Vec<f64>>) {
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
fn features_at_end(s: &Study, r: &StudySummary) -> Vec<FeatureInCamera> {
    features_at(s, r.r#final.pan_rad, r.r#final.tilt_rad)
}

/// The features in the camera frame at the given angles, the base where the run ends.
fn features_at(s: &Study, pan_rad: f64, tilt_rad: f64) -> Vec<FeatureInCamera> {
    let camera_from_world = world_from_camera_at(s, pan_rad, tilt_rad).inverse();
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

fn world_from_camera_at(s: &Study, pan_rad: f64, tilt_rad: f64) -> nalgebra::Isometry3<f64> {
    let mut q = [0.0; 2];
    q[s.pan_tilt.joint(JointRole::Pan)] = pan_rad;
    q[s.pan_tilt.joint(JointRole::Tilt)] = tilt_rad;
    let base = match &s.motion {
        study::Motion::Static { position_m, .. } => *position_m,
        study::Motion::Line { end_m, .. } => *end_m,
    };
    study::world_from_camera(&s.pan_tilt, &base, &q)
}

/// The angle between the optical axis at the given angles and the neutral one (the study
/// files' world z, `coordinates = "neutral-camera"`), rad.
fn off_neutral_rad(s: &Study, pan_rad: f64, tilt_rad: f64) -> f64 {
    let axis = world_from_camera_at(s, pan_rad, tilt_rad).rotation * Vector3::z();
    axis.angle(&Vector3::z())
}

/// The mean angular error (eq. 3.10) over every feature, field of view or not: the spring
/// torque's direction when α, β, γ and δ are off, zero where the springs balance.
fn mean_error(features: &[FeatureInCamera]) -> [f64; 2] {
    let n = features.len() as f64;
    let sum = features.iter().fold([0.0; 2], |acc, f| {
        let e = angular_error(&f.position);
        [acc[0] + e[0], acc[1] + e[1]]
    });
    [sum[0] / n, sum[1] / n]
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
    println!(
        "two clusters: final pan {:.4} rad, the cluster alone {:.4}",
        two[0].r#final.pan_rad, one[0].r#final.pan_rad
    );
    // Further by at least 0.03 rad: our own output is 0.780 vs 0.712 (the report shows the
    // curves, fig. 4.19, without the final angle); a camera that does not move fails both.
    assert!(
        two[0].r#final.pan_rad > one[0].r#final.pan_rad + 0.03,
        "{} vs {}",
        two[0].r#final.pan_rad,
        one[0].r#final.pan_rad
    );
}

/// Report §4.3.1: without the field of view the camera turns to the torus centre (small
/// angles); with it and no offset nothing is in view and nothing moves; with the 0.2 rad
/// offset the features in the corner draw the camera toward that side of the torus, and S
/// rises over time.
#[test]
fn torus_field_of_view_and_offset() {
    let (s, free, _) = run("torus-no-fov", None);
    let f = &free[0].r#final;
    let start = mean_error(&features_at(&s, 0.0, 0.0));
    let end = mean_error(&features_at_end(&s, &free[0]));
    println!(
        "torus-no-fov: final pan {:.4} tilt {:.4}; mean error at the start {start:?}, at the end {end:?}",
        f.pan_rad, f.tilt_rad
    );
    // "The resulting angles should be minimal" (the torus's axis is the optical axis) …
    assert!(f.pan_rad.abs() < 0.2 && f.tilt_rad.abs() < 0.2, "{f:?}");
    // … but not zero: "eccentricities of the generated torus skew this result". The camera
    // ends where the features' springs balance (α, β, γ, δ off: the torque is proportional to
    // the mean error, eq. 3.11–3.12), which the starting pose is not — so it moved there.
    assert!(
        end[0].abs() < 1e-3 && end[1].abs() < 1e-3,
        "the springs balance at the end: mean error {end:?}"
    );
    assert!(
        start[0].abs().max(start[1].abs()) > 1e-2,
        "the neutral pose is not the balance: mean error {start:?}"
    );

    let (s, fov, _) = run("torus-fov", None);
    // The torus is placed so that it is just outside the field of view in the neutral pose
    // (r1 − r2,max > |(4.02, 2.58)| at z = 3.5, §4.3.1): no feature pulls, nothing moves.
    let in_view = |q: (f64, f64)| {
        features_at(&s, q.0, q.1)
            .iter()
            .filter(|f| in_field_of_view(&f.position, &s.controller.field_of_view_rad))
            .count()
    };
    assert_eq!(in_view((0.0, 0.0)), 0);
    assert_eq!(
        (fov[0].r#final.pan_rad, fov[0].r#final.tilt_rad),
        (0.0, 0.0)
    );
    assert_eq!(
        fov[0].max_speed_rad_s.pan + fov[0].max_speed_rad_s.tilt,
        0.0
    );

    let (s, offset, scores) = run("torus-fov-offset", None);
    let r = &offset[0];
    let (pan0, tilt0) = (0.2, 0.2); // the file's initial_angles_rad (§4.3.1: 0.2 rad about x and y)
    let first = scores[0][0];
    // The torus's tube seen from the camera: its centre line at atan(r1 / z) off the
    // neutral axis, its features between atan((r1 − r2,max) / z) and atan((r1 + r2,max) / z)
    // (r1 = 6.35, r2,max = 0.4, z = 3.5 m: 1.039 … 1.092 rad).
    let ring_rad = (6.35f64 / 3.5).atan();
    let (off0, off1) = (
        off_neutral_rad(&s, pan0, tilt0),
        off_neutral_rad(&s, r.r#final.pan_rad, r.r#final.tilt_rad),
    );
    // The side: the optical axis's direction across the view, at the start and the end.
    let across = |pan: f64, tilt: f64| {
        let axis = world_from_camera_at(&s, pan, tilt).rotation * Vector3::z();
        nalgebra::Vector2::new(axis.x, axis.y).normalize()
    };
    let same_side = across(pan0, tilt0).dot(&across(r.r#final.pan_rad, r.r#final.tilt_rad));
    println!(
        "torus-fov-offset: final {:?}; optical axis {off0:.3} rad off neutral at the start, {off1:.3} at the end \
         (ring at {ring_rad:.3}); same side {same_side:.3}; S {first} -> {}, in view {} -> {}",
        r.r#final,
        r.score.r#final,
        in_view((pan0, tilt0)),
        in_view((r.r#final.pan_rad, r.r#final.tilt_rad)),
    );
    assert!(first > 0.0, "some features in the corner at the start");
    // Drawn onto the torus: the optical axis ends within 0.1 rad of the ring (the geometry
    // above, not a number the report prints; our own output is 1.031 rad, just inside the
    // tube's inner edge), from 0.28 rad at the start …
    assert!(
        (off1 - ring_rad).abs() < 0.1,
        "the optical axis ends {off1:.3} rad off neutral, the ring is at {ring_rad:.3}"
    );
    // … on the side of the corner it started toward: the optical axis's direction across
    // the view within 60° of the initial one (cos > 0.5). The report notes the camera
    // "changes direction during its motion"; our own output is 0.748 (≈ 42°: it starts at
    // 45° between x and y and ends mostly panned).
    assert!(same_side > 0.5, "ended on another side: {same_side}");
    assert!(
        r.score.r#final > 2.0 * first,
        "S {first} -> {}",
        r.score.r#final
    );
    let (_, off, _) = run("torus-fov-offset", Some(false));
    assert_eq!(
        off[0].score.r#final, first,
        "gaze off: the score does not change"
    );
    assert_eq!(
        (off[0].r#final.pan_rad, off[0].r#final.tilt_rad),
        (pan0, tilt0),
        "gaze off: the camera stays where it started"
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
    let torus_in_view = |r: &StudySummary| {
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
    println!(
        "distance: mean S with α {sw:.2}, without {so:.2}, gaze off {sf:.2}; torus features in view {} with α, {} without",
        torus_in_view(&with[0]),
        torus_in_view(&without[0])
    );
    assert!(
        sw > so && so > sf,
        "S with α {sw}, without {so}, gaze off {sf}"
    );
    // "The influence of α improves the performance metric": by at least 5 (our own output
    // is 19.0 vs 6.9; the report's figure shows the gap, not its size).
    assert!(sw > so + 5.0, "S with α {sw}, without {so}");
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
            let row = (
                a.base_speed_m_s.unwrap(),
                a.score.mean_over_stroke.unwrap(),
                b.score.mean_over_stroke.unwrap(),
            );
            println!(
                "{name}: v = {} m/s: S over the stroke, gaze on {:.2}, off {:.2} ({:.3}x)",
                row.0,
                row.1,
                row.2,
                row.1 / row.2
            );
            row
        })
        .collect()
}

/// Gaze on beats the baseline at speed `v`: S over the stroke at least `factor` times the
/// baseline's (a controller that does not move scores exactly the baseline).
fn assert_beats(v: f64, on: f64, off: f64, factor: f64) {
    assert!(
        on >= factor * off,
        "v = {v} m/s: gaze on {on:.3} is not {factor} × the baseline {off:.3} ({:.3}x)",
        on / off
    );
}

/// Report §4.5.1, fig. 4.53: moving past the sphere, gaze on keeps more in view over the
/// stroke than the baseline at the slow speeds.
///
/// The margin is ours: the report gives curves, not numbers. Our S over the stroke, gaze on
/// vs off (seed 1), is 92.6 vs 55.4 (1.67×) at 0.5 m/s, 80.5 vs 55.3 (1.45×) at 5 and 66.1
/// vs 54.9 (1.20×) at 15; 1.10× is half the smallest of these gains. (At 25 and 35 m/s,
/// past the inertia limit the report finds between 25 and 35, the gain is 1.03× and 1.01×.)
#[test]
fn motion_past_sphere_beats_baseline_when_slow() {
    let rows = stroke_scores("motion-sphere-sweep");
    assert_eq!(rows.len(), 5, "the report's five speeds");
    for (v, on, off) in rows {
        if v <= 15.0 {
            assert_beats(v, on, off, 1.10);
        }
    }
}

/// Report §4.5.2, fig. 4.61: through the torus, gaze on beats the baseline when slow.
///
/// The margin is ours: S over the stroke, gaze on vs off (seed 1), is 42.5 vs 31.5 (1.35×)
/// at 0.25 m/s, 39.9 vs 31.4 (1.27×) at 0.5 and 35.6 vs 31.1 (1.14×) at 1; 1.07× is half
/// the smallest gain. (At 2 and 4 m/s it is 1.03× and 1.02×.)
#[test]
fn motion_through_torus_beats_baseline_when_slow() {
    let rows = stroke_scores("motion-torus-sweep");
    assert!(rows.iter().filter(|r| r.0 <= 1.0).count() >= 3, "{rows:?}");
    for (v, on, off) in rows {
        if v <= 1.0 {
            assert_beats(v, on, off, 1.07);
        }
    }
}

/// Report §4.5.3, fig. 4.74: under the patched wall with δ, gaze on beats the baseline
/// below the tipping point (between 0.8 and 2 m/s in the report, and here), and at 2 and
/// 4 m/s it does a little worse than the baseline, as the report found for 4 and 8 m/s.
///
/// The margins are ours. S over the stroke, gaze on vs off (seed 1): 49.8 vs 24.1 (2.06×)
/// at 0.2 m/s, 50.6 vs 24.2 (2.10×) at 0.4, 33.6 vs 24.2 (1.39×) at 0.8 — 1.2× is about
/// half the smallest gain; 23.8 vs 24.3 (0.977×) at 2 and 23.8 vs 24.9 (0.956×) at 4 —
/// worse, strictly (a camera that does not move scores the baseline exactly), but "a
/// little": within 10 %.
#[test]
fn motion_under_wall_has_a_tipping_point() {
    let rows = stroke_scores("motion-wall-delta-sweep");
    assert!(
        [0.8, 2.0, 4.0]
            .iter()
            .all(|v| rows.iter().any(|r| r.0 == *v)),
        "{rows:?}"
    );
    for (v, on, off) in rows {
        if v <= 0.8 {
            assert_beats(v, on, off, 1.2);
        }
        if v == 2.0 || v == 4.0 {
            assert!(on < off, "v = {v}: gaze on {on} vs off {off}");
            assert!(
                on > 0.9 * off,
                "v = {v}: gaze on {on} is not a little below {off}"
            );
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
    let (on, off) = (
        wall[0].score.mean_over_stroke.unwrap(),
        base[0].score.mean_over_stroke.unwrap(),
    );
    println!(
        "motion-wall: S over the stroke {on:.2} vs {off:.2}; final {:?}, peak {:?}",
        wall[0].r#final, wall[0].peak_rad
    );
    // Report fig. 4.66: "valuable features remain in view for a longer period of time".
    // Our own output is 47.9 vs 24.2 (1.98×); 1.5× leaves room.
    assert_beats(0.4, on, off, 1.5);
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
