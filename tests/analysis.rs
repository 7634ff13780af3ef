//! `gaze analyze --reference … --estimate …` against `evo` itself: trajectories with known
//! noise are written as TUM files, `tests/evo_check.py` runs evo's own APE/RPE on them (evo
//! from PyPI, in the virtualenv that `scripts/test.sh` makes), and our statistics must agree
//! to 1e-6. Bad input gets exit code 2 with a hint.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{gaze, python, root, stderr};
use gaze::analysis::trajectory::{Trajectory, write_tum};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A 20 s reference at 100 Hz and an estimate at 30 Hz (jittered stamps) that is the
/// reference seen through a similarity (scale 0.8), with a random-walk drift and noise.
fn trajectories(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let truth = |t: f64| {
        Isometry3::from_parts(
            Translation3::new(2.0 * (0.3 * t).sin(), 1.5 * (0.2 * t).cos(), 0.1 * t),
            UnitQuaternion::from_euler_angles(0.1 * (0.5 * t).sin(), 0.05 * t.cos(), 0.3 * t),
        )
    };
    let reference_stamps: Vec<f64> = (0..2000).map(|i| 100.0 + i as f64 * 0.01).collect();
    let reference = Trajectory::new(
        reference_stamps.clone(),
        reference_stamps.iter().map(|t| truth(*t - 100.0)).collect(),
    )
    .unwrap();
    let similarity = Isometry3::from_parts(
        Translation3::new(0.5, -0.2, 0.1),
        UnitQuaternion::from_euler_angles(0.02, -0.01, 0.4),
    );
    let mut drift = Vector3::zeros();
    let mut stamps = Vec::new();
    let mut poses = Vec::new();
    for i in 0..600 {
        let t = 100.0 + i as f64 / 30.0 + rng.random_range(-0.004..0.004);
        drift += Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * 0.002;
        let noise = Vector3::new(
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
            rng.random_range(-0.01..0.01),
        );
        let p = truth(t - 100.0);
        let moved = similarity * p;
        let position = moved.translation.vector * 0.8 + drift + noise;
        stamps.push(t);
        poses.push(Isometry3::from_parts(
            Translation3::from(position),
            moved.rotation,
        ));
    }
    let estimate = Trajectory::new(stamps, poses).unwrap();
    let (r, e) = (dir.join("ref.tum"), dir.join("est.tum"));
    write_tum(&r, &reference).unwrap();
    write_tum(&e, &estimate).unwrap();
    (r, e)
}

/// A command run as evo needs: evo writes its settings under `$HOME` on first use, and
/// matplotlib must not look for a display. It runs in that scratch `$HOME` too.
fn evo_command(program: PathBuf, home: &Path) -> Command {
    let mut cmd = Command::new(program);
    cmd.env("HOME", home)
        .env("MPLBACKEND", "Agg")
        .current_dir(home);
    cmd
}

fn evo(args: &[&str], home: &Path) -> serde_json::Value {
    let o = common::output(
        evo_command(python(), home)
            .arg(root().join("tests/evo_check.py"))
            .args(args),
    );
    assert!(o.status.success(), "evo: {}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn statistics_agree_with_evo_to_1e_6() {
    let dir = tempfile::tempdir().unwrap();
    let (r, e) = trajectories(dir.path());
    let (r, e) = (r.to_str().unwrap(), e.to_str().unwrap());
    for (align, delta, unit) in [
        ("none", "1", "f"),
        ("se3", "1", "f"),
        ("sim3", "1", "f"),
        ("se3", "2", "m"),
    ] {
        let ours = gaze(&[
            "analyze",
            "--reference",
            r,
            "--estimate",
            e,
            "--align",
            align,
            "--delta",
            delta,
            "--delta-unit",
            unit,
            "--json",
        ]);
        assert!(ours.status.success(), "{}", stderr(&ours));
        let ours: serde_json::Value = serde_json::from_slice(&ours.stdout).unwrap();
        let theirs = evo(
            &[
                r,
                e,
                "--align",
                align,
                "--delta",
                delta,
                "--delta-unit",
                unit,
            ],
            dir.path(),
        );
        assert_eq!(ours["associated"], theirs["associated"], "{align}");
        assert_eq!(
            ours["rpe_pairs"], theirs["rpe"]["count"],
            "{align} {delta}{unit}"
        );
        let close = |a: &serde_json::Value, b: &serde_json::Value, what: &str| {
            let (a, b) = (a.as_f64().unwrap(), b.as_f64().unwrap());
            assert!(
                (a - b).abs() <= 1e-6,
                "{align} {delta}{unit} {what}: ours {a}, evo {b}"
            );
        };
        close(&ours["scale"], &theirs["scale"], "scale");
        for metric in ["ape", "rpe"] {
            for stat in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
                close(
                    &ours[metric][stat],
                    &theirs[metric][stat],
                    &format!("{metric}.{stat}"),
                );
            }
        }
        eprintln!(
            "{align} {delta}{unit}: {} poses, APE rmse {} (evo {}), RPE rmse {} (evo {})",
            ours["associated"],
            ours["ape"]["rmse"],
            theirs["ape"]["rmse"],
            ours["rpe"]["rmse"],
            theirs["rpe"]["rmse"]
        );
    }
}

/// Runs one of evo's command-line programs (`evo_ape`, `evo_rpe`, from the virtualenv
/// beside `GAZE_PYTHON`) with `--save_results` and returns the `stats.json` it saved.
fn evo_cli(program: &str, args: &[&str], dir: &Path, name: &str) -> serde_json::Value {
    let python = python();
    let zip = dir.join(format!("{name}.zip"));
    let o = common::output(
        evo_command(python.with_file_name(program), dir)
            .args(args)
            .arg("--save_results")
            .arg(&zip),
    );
    assert!(o.status.success(), "{program}: {}", stderr(&o));
    let o = common::output(
        Command::new(&python)
            .args(["-c", "import json, sys, zipfile; print(zipfile.ZipFile(sys.argv[1]).read('stats.json').decode())"])
            .arg(&zip),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn the_evo_ape_and_evo_rpe_programs_agree_to_1e_6() {
    // The programs themselves, as a user runs them: evo_ape without alignment, with -a
    // (SE(3)) and -as (Sim(3)), and evo_rpe (1 frame, -a).
    let dir = tempfile::tempdir().unwrap();
    let (r, e) = trajectories(dir.path());
    let (r, e) = (r.to_str().unwrap(), e.to_str().unwrap());
    for (program, flags, align, metric) in [
        ("evo_ape", &[][..], "none", "ape"),
        ("evo_ape", &["-a"][..], "se3", "ape"),
        ("evo_ape", &["-as"][..], "sim3", "ape"),
        (
            "evo_rpe",
            &["-a", "--delta", "1", "--delta_unit", "f"][..],
            "se3",
            "rpe",
        ),
    ] {
        let mut args = vec!["tum", r, e];
        args.extend_from_slice(flags);
        let theirs = evo_cli(program, &args, dir.path(), &format!("{program}-{align}"));
        let ours = gaze(&[
            "analyze",
            "--reference",
            r,
            "--estimate",
            e,
            "--align",
            align,
            "--json",
        ]);
        assert!(ours.status.success(), "{}", stderr(&ours));
        let ours: serde_json::Value = serde_json::from_slice(&ours.stdout).unwrap();
        for stat in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
            let (a, b) = (
                ours[metric][stat].as_f64().unwrap(),
                theirs[stat].as_f64().unwrap(),
            );
            assert!(
                (a - b).abs() <= 1e-6,
                "{program} {flags:?} {stat}: ours {a}, evo {b}"
            );
        }
        eprintln!(
            "{program} {flags:?}: rmse ours {} evo {}",
            ours[metric]["rmse"], theirs["rmse"]
        );
    }
}

#[test]
fn bad_trajectories_are_refused_with_a_hint() {
    let dir = tempfile::tempdir().unwrap();
    let (r, e) = trajectories(dir.path());
    // Nanosecond stamps in a TUM file.
    let text = std::fs::read_to_string(&e).unwrap();
    // The estimate's rows with their stamps rewritten.
    let restamped = |f: &dyn Fn(f64) -> String| -> String {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let (t, rest) = l.split_once(' ').unwrap();
                format!("{} {rest}\n", f(t.parse::<f64>().unwrap()))
            })
            .collect()
    };
    let ns = restamped(&|t| ((t * 1e9) as u64).to_string());
    let ns_file = dir.path().join("ns.tum");
    std::fs::write(&ns_file, ns).unwrap();
    let o = gaze(&[
        "analyze",
        "--reference",
        r.to_str().unwrap(),
        "--estimate",
        ns_file.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("ns.tum"), "{}", stderr(&o));
    // No overlap in time.
    let shifted = restamped(&|t| (t + 1000.0).to_string());
    let late = dir.path().join("late.tum");
    std::fs::write(&late, shifted).unwrap();
    let o = gaze(&[
        "analyze",
        "--reference",
        r.to_str().unwrap(),
        "--estimate",
        late.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("hint"), "{}", stderr(&o));
    // A missing file.
    let o = gaze(&[
        "analyze",
        "--reference",
        "/no/such.tum",
        "--estimate",
        "/no/such.tum",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("/no/such.tum"), "{}", stderr(&o));
}

/// `lines` of a TUM file without its comment lines, each `(stamp text, rest)`.
fn tum_rows(path: &Path) -> Vec<(String, String)> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            let (t, rest) = l.split_once(' ').unwrap();
            (t.to_string(), rest.to_string())
        })
        .collect()
}

#[test]
fn repeated_stamps_are_read_as_evo_reads_them() {
    // Real recorders repeat stamps (evo's own test data: the EuRoC VIO estimate V102.txt 4
    // times, the TUM fr2_desk ground truth 3 times). Here: the reference writes a few poses
    // twice with the same stamp (the second a millimetre away), the estimate gives a few
    // poses the stamp of the one before; and the reference once more as EuRoC CSV. evo_ape
    // and evo_rpe, the programs, must give our numbers to 1e-6.
    let dir = tempfile::tempdir().unwrap();
    let (r, e) = trajectories(dir.path());
    let mut reference = Vec::new();
    for (i, (t, rest)) in tum_rows(&r).into_iter().enumerate() {
        reference.push(format!("{t} {rest}"));
        if i % 97 == 5 {
            let v: Vec<f64> = rest.split(' ').map(|x| x.parse().unwrap()).collect();
            let moved: Vec<String> = v
                .iter()
                .enumerate()
                .map(|(k, x)| if k == 0 { x + 0.001 } else { *x }.to_string())
                .collect();
            reference.push(format!("{t} {}", moved.join(" ")));
        }
    }
    let estimate_rows = tum_rows(&e);
    let mut estimate = Vec::new();
    for (i, (t, rest)) in estimate_rows.iter().enumerate() {
        let stamp = if i % 53 == 7 {
            &estimate_rows[i - 1].0
        } else {
            t
        };
        estimate.push(format!("{stamp} {rest}"));
    }
    let r_rep = dir.path().join("ref-repeated.tum");
    let e_rep = dir.path().join("est-repeated.tum");
    std::fs::write(&r_rep, reference.join("\n") + "\n").unwrap();
    std::fs::write(&e_rep, estimate.join("\n") + "\n").unwrap();
    // The reference as EuRoC ground truth: integer nanoseconds, w first.
    let csv: Vec<String> = reference
        .iter()
        .map(|row| {
            let v: Vec<f64> = row.split(' ').map(|x| x.parse().unwrap()).collect();
            format!(
                "{},{},{},{},{},{},{},{}",
                (v[0] * 1e9).round() as u64,
                v[1],
                v[2],
                v[3],
                v[7],
                v[4],
                v[5],
                v[6]
            )
        })
        .collect();
    let r_csv = dir.path().join("ref-repeated.csv");
    std::fs::write(
        &r_csv,
        format!("#timestamp,x,y,z,qw,qx,qy,qz\n{}\n", csv.join("\n")),
    )
    .unwrap();
    let (r_rep, e_rep, r_csv) = (
        r_rep.to_str().unwrap(),
        e_rep.to_str().unwrap(),
        r_csv.to_str().unwrap(),
    );
    for (program, format, reference, flags, align, metric) in [
        ("evo_ape", "tum", r_rep, &[][..], "none", "ape"),
        ("evo_ape", "tum", r_rep, &["-a"][..], "se3", "ape"),
        ("evo_ape", "tum", r_rep, &["-as"][..], "sim3", "ape"),
        ("evo_ape", "euroc", r_csv, &["-a"][..], "se3", "ape"),
        (
            "evo_rpe",
            "tum",
            r_rep,
            &["-a", "--delta", "1", "--delta_unit", "f"][..],
            "se3",
            "rpe",
        ),
    ] {
        let mut args = vec![format, reference, e_rep];
        args.extend_from_slice(flags);
        let name = format!("{program}-{format}-{align}");
        let theirs = evo_cli(program, &args, dir.path(), &name);
        let o = gaze(&[
            "analyze",
            "--reference",
            reference,
            "--estimate",
            e_rep,
            "--align",
            align,
            "--json",
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        // One warning per file that repeats stamps, naming it and the first repeat's line.
        let warnings: Vec<&str> = std::str::from_utf8(&o.stderr)
            .unwrap()
            .lines()
            .filter(|l| l.starts_with("gaze: warning:"))
            .collect();
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        let line = if format == "euroc" { 8 } else { 7 };
        assert!(
            warnings[0].contains(&format!("{reference}: line {line}: stamp"))
                && warnings[1].contains(&format!("{e_rep}: line 8: stamp")),
            "{warnings:?}"
        );
        let ours: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        for stat in ["rmse", "mean", "median", "std", "min", "max", "sse"] {
            let (a, b) = (
                ours[metric][stat].as_f64().unwrap(),
                theirs[stat].as_f64().unwrap(),
            );
            assert!((a - b).abs() <= 1e-6, "{name} {stat}: ours {a}, evo {b}");
        }
        eprintln!(
            "{name}: rmse ours {} evo {}",
            ours[metric]["rmse"], theirs["rmse"]
        );
    }
}
