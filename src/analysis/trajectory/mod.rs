//! Trajectories and trajectory metrics computed the way the Python tool `evo` (1.38.1)
//! computes them, so that our numbers and `evo_ape` / `evo_rpe` numbers agree: TUM and
//! EuRoC readers, a TUM writer, nearest-time association, Umeyama SE(3)/Sim(3) alignment
//! (plus a position-and-yaw alignment evo does not have), APE and RPE on the translation
//! part with evo's statistics, and the final drift.
//!
//! Invariants: a [`Trajectory`] has as many stamps as poses; poses are `world_from_body`
//! (TUM and EuRoC ground truth both store the body's position and orientation in the world
//! frame). Units: stamps in seconds (`stamps_s`), positions and errors in metres, drift
//! percentages of the reference path length. Each function that mirrors evo names the evo
//! file and function it follows (paths relative to the `evo` package).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Matrix3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// Stamps above this cannot be seconds since the Unix epoch (it is the year 33658); they are
/// almost always nanoseconds (EuRoC ground truth) written into a TUM file.
const NANOSECOND_STAMP_THRESHOLD: f64 = 1e12;

/// A median spacing above this (s, a day) means the stamps are not seconds either.
const NANOSECOND_SPACING_THRESHOLD_S: f64 = 86_400.0;

/// A trajectory error: which file, which line, what text, and why; or which metric could
/// not be computed and why.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    #[error("{file}: cannot read")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: cannot write")]
    Write {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}:{line}: {reason}: `{text}`")]
    Parse {
        file: PathBuf,
        line: usize,
        text: String,
        reason: String,
    },
    #[error(
        "{file}:{line}: stamp {stamp} looks like nanoseconds, not seconds (median spacing \
         {median_spacing}); divide the stamps by 1e9, or read EuRoC ground truth with the \
         EuRoC reader"
    )]
    NanosecondStamps {
        file: PathBuf,
        line: usize,
        stamp: f64,
        median_spacing: f64,
    },
    #[error("{file}: no poses")]
    Empty { file: PathBuf },
    #[error("{stamps} stamps but {poses} poses")]
    LengthMismatch { stamps: usize, poses: usize },
    #[error("trajectories have {reference} and {estimate} poses; associate them first")]
    Unassociated { reference: usize, estimate: usize },
    #[error(
        "found no matching timestamps with max. time diff {max_diff_s} s and time offset \
         {offset_s} s"
    )]
    NoMatches { max_diff_s: f64, offset_s: f64 },
    #[error("alignment needs at least {needed} poses, got {got}")]
    TooFewPoses { needed: usize, got: usize },
    #[error("degenerate covariance rank, {alignment:?} alignment is not possible")]
    Degenerate { alignment: Alignment },
    #[error("rpe delta {delta} {unit} is invalid: {reason}")]
    InvalidDelta {
        delta: f64,
        unit: &'static str,
        reason: &'static str,
    },
    #[error("rpe delta {delta} {unit} produced an empty list of pose pairs")]
    NoPairs { delta: f64, unit: &'static str },
    #[error("no errors to summarise")]
    NoErrors,
}

/// Stamped `world_from_body` poses.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trajectory {
    pub stamps_s: Vec<f64>,
    pub poses: Vec<Isometry3<f64>>,
}

impl Trajectory {
    pub fn new(
        stamps_s: Vec<f64>,
        poses: Vec<Isometry3<f64>>,
    ) -> Result<Trajectory, TrajectoryError> {
        if stamps_s.len() != poses.len() {
            return Err(TrajectoryError::LengthMismatch {
                stamps: stamps_s.len(),
                poses: poses.len(),
            });
        }
        Ok(Trajectory { stamps_s, poses })
    }

    pub fn len(&self) -> usize {
        self.poses.len()
    }

    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Body positions in the world frame (m).
    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.poses.iter().map(|p| p.translation.vector).collect()
    }

    /// Arc length of the position sequence (m), as evo's `core/geometry.py: arc_len`.
    pub fn path_length_m(&self) -> f64 {
        self.poses
            .windows(2)
            .map(|w| (w[1].translation.vector - w[0].translation.vector).norm())
            .fold(0.0, |a, d| a + d) // not sum(): an empty f64 sum is −0.0
    }

    /// The poses at `ids`, in that order (evo's `PosePath3D.reduce_to_ids`).
    pub fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps_s: ids.iter().map(|&i| self.stamps_s[i]).collect(),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }
}

fn pose_from(position_m: [f64; 3], q_wxyz: [f64; 4]) -> Isometry3<f64> {
    // Normalised like evo's `transformations.quaternion_matrix`, which normalises too.
    let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    Isometry3::from_parts(
        Translation3::new(position_m[0], position_m[1], position_m[2]),
        UnitQuaternion::from_quaternion(q),
    )
}

fn parse_error(file: &Path, line: usize, text: &str, reason: impl Into<String>) -> TrajectoryError {
    TrajectoryError::Parse {
        file: file.to_path_buf(),
        line,
        text: text.to_string(),
        reason: reason.into(),
    }
}

fn parse_f64(file: &Path, line: usize, field: &str, what: &str) -> Result<f64, TrajectoryError> {
    match field.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(parse_error(
            file,
            line,
            field,
            format!("{what} is not finite"),
        )),
        Err(_) => Err(parse_error(
            file,
            line,
            field,
            format!("{what} is not a number"),
        )),
    }
}

const TUM_FIELDS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

/// Parses a TUM trajectory (`timestamp tx ty tz qx qy qz qw` per line, whitespace separated,
/// `#` starts a comment line, stamps in seconds). `file` only names the source in errors.
pub fn parse_tum(text: &str, file: &Path) -> Result<Trajectory, TrajectoryError> {
    let mut trajectory = Trajectory::default();
    // About 60 bytes a line: reserve once instead of growing through 100 000 poses.
    trajectory.stamps_s.reserve(text.len() / 60);
    trajectory.poses.reserve(text.len() / 60);
    let mut first_line = 0;
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        // Fields into a fixed array: no allocation per line (parsing is most of the time).
        let mut fields = [""; 8];
        let mut count = 0;
        for field in trimmed.split_ascii_whitespace() {
            if count < fields.len() {
                fields[count] = field;
            }
            count += 1;
        }
        if count != TUM_FIELDS.len() {
            return Err(parse_error(
                file,
                line,
                trimmed,
                format!("expected 8 fields (timestamp tx ty tz qx qy qz qw), got {count}"),
            ));
        }
        let mut v = [0.0; 8];
        for (k, field) in fields.iter().enumerate() {
            v[k] = parse_f64(file, line, field, TUM_FIELDS[k])?;
        }
        if trajectory.is_empty() {
            first_line = line;
        }
        trajectory.stamps_s.push(v[0]);
        // TUM stores the quaternion x y z w; w goes first for nalgebra (and evo's np.roll).
        trajectory
            .poses
            .push(pose_from([v[1], v[2], v[3]], [v[7], v[4], v[5], v[6]]));
    }
    if trajectory.is_empty() {
        return Err(TrajectoryError::Empty {
            file: file.to_path_buf(),
        });
    }
    check_not_nanoseconds(&trajectory.stamps_s, file, first_line)?;
    Ok(trajectory)
}

/// Rejects stamps that are nanoseconds in a seconds field: with them no stamp associates
/// within 0.01 s and evo fails with "found no matching timestamps", far from the cause.
fn check_not_nanoseconds(
    stamps_s: &[f64],
    file: &Path,
    first_line: usize,
) -> Result<(), TrajectoryError> {
    let mut spacings: Vec<f64> = stamps_s.windows(2).map(|w| w[1] - w[0]).collect();
    let median_spacing = if spacings.is_empty() {
        f64::NAN
    } else {
        median(&mut spacings)
    };
    // Epoch nanoseconds are caught by their size; run-relative nanoseconds (a clock from
    // zero, as `gaze` records) by their spacing: no sensor trajectory has a median of more
    // than a day between poses.
    let epoch_ns = stamps_s[0] > NANOSECOND_STAMP_THRESHOLD;
    let relative_ns = spacings.len() >= 2 && median_spacing >= NANOSECOND_SPACING_THRESHOLD_S;
    if !epoch_ns && !relative_ns {
        return Ok(());
    }
    Err(TrajectoryError::NanosecondStamps {
        file: file.to_path_buf(),
        line: first_line,
        stamp: stamps_s[0],
        median_spacing,
    })
}

/// Parses EuRoC ground truth (`state_groundtruth_estimate0/data.csv`): comma separated,
/// `#` header, first column integer nanoseconds, then `p_RS_R` x y z (m), then `q_RS` w x y z
/// (w first); further columns (velocity, biases) are ignored, as in evo's
/// `tools/file_interface.py: read_euroc_csv_trajectory`, which divides the stamps by 1e9.
pub fn parse_euroc_csv(text: &str, file: &Path) -> Result<Trajectory, TrajectoryError> {
    const NAMES: [&str; 7] = ["p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"];
    let mut trajectory = Trajectory::default();
    for (index, raw) in text.lines().enumerate() {
        let line = index + 1;
        let trimmed = raw.trim();
        if trimmed.is_empty() || trimmed.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = trimmed.split(',').map(str::trim).collect();
        if fields.len() < 8 {
            return Err(parse_error(
                file,
                line,
                trimmed,
                format!(
                    "expected at least 8 comma-separated fields, got {}",
                    fields.len()
                ),
            ));
        }
        let stamp_ns: u64 = fields[0].parse().map_err(|_| {
            parse_error(
                file,
                line,
                fields[0],
                "timestamp is not an integer number of nanoseconds",
            )
        })?;
        let mut v = [0.0; 7];
        for k in 0..7 {
            v[k] = parse_f64(file, line, fields[k + 1], NAMES[k])?;
        }
        // Same rounding as evo: the integer becomes the nearest f64, then divides by 1e9.
        trajectory.stamps_s.push(stamp_ns as f64 / 1e9);
        trajectory
            .poses
            .push(pose_from([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]]));
    }
    if trajectory.is_empty() {
        return Err(TrajectoryError::Empty {
            file: file.to_path_buf(),
        });
    }
    Ok(trajectory)
}

fn read_text(path: &Path) -> Result<String, TrajectoryError> {
    std::fs::read_to_string(path).map_err(|source| TrajectoryError::Read {
        file: path.to_path_buf(),
        source,
    })
}

pub fn read_tum(path: &Path) -> Result<Trajectory, TrajectoryError> {
    parse_tum(&read_text(path)?, path)
}

pub fn read_euroc_csv(path: &Path) -> Result<Trajectory, TrajectoryError> {
    parse_euroc_csv(&read_text(path)?, path)
}

/// TUM text for `trajectory`. Numbers use Rust's shortest round-trip formatting, so reading
/// the text back gives the same stamps and positions bit for bit.
pub fn format_tum(trajectory: &Trajectory) -> String {
    let mut out = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for (stamp_s, pose) in trajectory.stamps_s.iter().zip(&trajectory.poses) {
        let t = pose.translation.vector;
        let q = pose.rotation.quaternion();
        // Writing to a String cannot fail.
        let _ = writeln!(
            out,
            "{stamp_s} {} {} {} {} {} {} {}",
            t.x, t.y, t.z, q.i, q.j, q.k, q.w
        );
    }
    out
}

pub fn write_tum(path: &Path, trajectory: &Trajectory) -> Result<(), TrajectoryError> {
    std::fs::write(path, format_tum(trajectory)).map_err(|source| TrajectoryError::Write {
        file: path.to_path_buf(),
        source,
    })
}

/// Indices of the best-matching stamps, as evo's `core/sync.py: matching_time_indices`: for
/// each stamp of `stamps_1`, the nearest of `stamps_2 + offset_2_s`, kept if the difference
/// is at most `max_diff_s`. Several stamps of `stamps_1` may match the same one of
/// `stamps_2`. Ties go to the earlier stamp of `stamps_2`. Unsorted `stamps_2` fall back to
/// a linear search (first minimum, like `np.argmin`).
pub fn matching_time_indices(
    stamps_1: &[f64],
    stamps_2: &[f64],
    max_diff_s: f64,
    offset_2_s: f64,
) -> (Vec<usize>, Vec<usize>) {
    let stamps_2: Vec<f64> = stamps_2.iter().map(|s| s + offset_2_s).collect();
    let mut ids_1 = Vec::new();
    let mut ids_2 = Vec::new();
    if stamps_2.is_empty() {
        return (ids_1, ids_2);
    }
    let sorted = stamps_2.windows(2).all(|w| w[1] - w[0] >= 0.0);
    if !sorted {
        for (i1, &s1) in stamps_1.iter().enumerate() {
            let mut best = 0;
            for (i2, &s2) in stamps_2.iter().enumerate() {
                if (s2 - s1).abs() < (stamps_2[best] - s1).abs() {
                    best = i2;
                }
            }
            if (stamps_2[best] - s1).abs() <= max_diff_s {
                ids_1.push(i1);
                ids_2.push(best);
            }
        }
        return (ids_1, ids_2);
    }
    let last = stamps_2.len() - 1;
    for (i1, &s1) in stamps_1.iter().enumerate() {
        if s1 < stamps_2[0] - max_diff_s || s1 > stamps_2[last] + max_diff_s {
            continue;
        }
        // np.searchsorted(side="right"): the first index whose stamp exceeds s1, clamped.
        let i2 = stamps_2.partition_point(|&s2| s2 <= s1).min(last);
        let diff_ub = stamps_2[i2] - s1;
        let diff_lb = if i2 > 0 {
            s1 - stamps_2[i2 - 1]
        } else {
            f64::INFINITY
        };
        let best = if diff_ub <= max_diff_s && diff_ub < diff_lb {
            i2
        } else if diff_lb <= max_diff_s && diff_lb <= diff_ub {
            i2 - 1
        } else {
            continue;
        };
        ids_1.push(i1);
        ids_2.push(best);
    }
    (ids_1, ids_2)
}

/// Synchronised copies `(reference, estimate)`, as evo's `core/sync.py:
/// associate_trajectories(traj_ref, traj_est, max_diff, offset_2)` with the default
/// `nearest_time` method (evo_ape / evo_rpe: `--t_max_diff 0.01 --t_offset 0.0`).
/// evo iterates over the trajectory with FEWER poses, the estimate when both have as many,
/// and looks up its nearest stamp in the other; `offset_s` is added to the estimate's stamps
/// (subtracted from the reference's when the reference is the one searched).
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff_s: f64,
    offset_s: f64,
) -> Result<(Trajectory, Trajectory), TrajectoryError> {
    let (ids_reference, ids_estimate) =
        associate_indices(reference, estimate, max_diff_s, offset_s)?;
    Ok((
        reference.select(&ids_reference),
        estimate.select(&ids_estimate),
    ))
}

/// The indices [`associate`] keeps: `(reference ids, estimate ids)`, pairwise.
pub fn associate_indices(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff_s: f64,
    offset_s: f64,
) -> Result<(Vec<usize>, Vec<usize>), TrajectoryError> {
    let estimate_longer = estimate.len() > reference.len();
    let (short, long, offset) = if estimate_longer {
        (reference, estimate, offset_s)
    } else {
        (estimate, reference, -offset_s)
    };
    let (ids_short, ids_long) =
        matching_time_indices(&short.stamps_s, &long.stamps_s, max_diff_s, offset);
    if ids_short.is_empty() {
        return Err(TrajectoryError::NoMatches {
            max_diff_s,
            offset_s,
        });
    }
    Ok(if estimate_longer {
        (ids_short, ids_long)
    } else {
        (ids_long, ids_short)
    })
}

/// How estimate poses find their reference partner.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Association {
    /// evo's nearest-time association within `max_diff_s` ([`associate`]).
    Nearest { max_diff_s: f64 },
    /// The reference interpolated at each estimate stamp (linear in position, slerp in
    /// rotation) between the two reference poses around it; estimate poses outside the
    /// reference's span, or in a gap longer than [`MAX_INTERPOLATION_GAP`] reference
    /// spacings, are left out.
    Interpolate,
}

/// The longest reference gap interpolated across, in median reference spacings.
pub const MAX_INTERPOLATION_GAP: f64 = 10.0;

/// The reference at (or interpolated to) the kept estimate poses, and their indices in the
/// estimate. `offset_s` is added to the estimate's stamps.
pub fn associate_with(
    reference: &Trajectory,
    estimate: &Trajectory,
    association: Association,
    offset_s: f64,
) -> Result<(Trajectory, Vec<usize>), TrajectoryError> {
    let max_diff_s = match association {
        Association::Nearest { max_diff_s } => {
            let (ids_reference, ids_estimate) =
                associate_indices(reference, estimate, max_diff_s, offset_s)?;
            return Ok((reference.select(&ids_reference), ids_estimate));
        }
        Association::Interpolate => 0.0,
    };
    let stamps = &reference.stamps_s;
    let mut spacings: Vec<f64> = stamps.windows(2).map(|w| w[1] - w[0]).collect();
    spacings.sort_by(f64::total_cmp);
    let max_gap_s = spacings
        .get(spacings.len() / 2)
        .map_or(0.0, |m| MAX_INTERPOLATION_GAP * m);
    let mut out = Trajectory::default();
    let mut ids = Vec::new();
    for (i, &t) in estimate.stamps_s.iter().enumerate() {
        let t = t + offset_s;
        let k = stamps.partition_point(|&s| s <= t);
        let pose = if k > 0 && stamps[k - 1] == t {
            reference.poses[k - 1]
        } else if k == 0 || k == stamps.len() || stamps[k] - stamps[k - 1] > max_gap_s {
            continue;
        } else {
            let w = (t - stamps[k - 1]) / (stamps[k] - stamps[k - 1]);
            let (a, b) = (&reference.poses[k - 1], &reference.poses[k]);
            let p = a.translation.vector.lerp(&b.translation.vector, w);
            let q = a
                .rotation
                .try_slerp(&b.rotation, w, 1e-12)
                .unwrap_or(a.rotation);
            Isometry3::from_parts(Translation3::from(p), q)
        };
        out.stamps_s.push(t);
        out.poses.push(pose);
        ids.push(i);
    }
    if ids.is_empty() {
        return Err(TrajectoryError::NoMatches {
            max_diff_s,
            offset_s,
        });
    }
    Ok((out, ids))
}

/// How the estimate is aligned to the reference before APE/RPE.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Alignment {
    /// Compare as is (evo without `--align`).
    None,
    /// Rotation and translation by Umeyama (evo `--align`).
    Se3,
    /// Rotation, translation and scale by Umeyama (evo `--align --correct_scale`).
    Sim3,
    /// Translation and a rotation about the world z axis only: for a world frame whose z is
    /// gravity-aligned in both trajectories (VIO), where roll and pitch are observable and must
    /// not be fitted away. Not in evo.
    PosYaw,
}

/// The similarity `reference_from_estimate`: `p_ref ≈ scale · rotation · p_est + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sim3 {
    pub rotation: Matrix3<f64>,
    pub translation_m: Vector3<f64>,
    pub scale: f64,
}

impl Sim3 {
    pub fn identity() -> Sim3 {
        Sim3 {
            rotation: Matrix3::identity(),
            translation_m: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// Applies the similarity to a `world_from_body` pose the way evo's `PosePath3D.align`
    /// does: scale the translation (`scale`), then left-multiply by SE(3)(rotation,
    /// translation) (`transform`). The body orientation is rotated, never scaled.
    pub fn apply(&self, pose: &Isometry3<f64>) -> Isometry3<f64> {
        // Umeyama's R is orthonormal to rounding: the direct conversion (not the iterative
        // `from_matrix`, which made this most of an APE run on 100 000 poses).
        let rotation = UnitQuaternion::new_normalize(
            *UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(
                self.rotation,
            ))
            .quaternion(),
        );
        let position = self.rotation * (self.scale * pose.translation.vector) + self.translation_m;
        Isometry3::from_parts(Translation3::from(position), rotation * pose.rotation)
    }
}

fn centred(points: &[Vector3<f64>]) -> (Vector3<f64>, Vec<Vector3<f64>>) {
    let mean = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    (mean, points.iter().map(|p| p - mean).collect())
}

/// Umeyama's least-squares similarity from `x` to `y` (`y ≈ c R x + t`), transcribing evo's
/// `core/geometry.py: umeyama_alignment`: σ²ₓ = (1/n) Σ|xᵢ − x̄|², Σ_xy = (1/n) Σ (yᵢ − ȳ)(xᵢ − x̄)ᵀ
/// = U D Vᵀ, S = diag(1, 1, −1) if det U · det V < 0 (else I), R = U S Vᵀ,
/// c = tr(D S) / σ²ₓ (1 without scale), t = ȳ − c R x̄. Rank below 2 is degenerate.
pub fn umeyama(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Sim3, TrajectoryError> {
    let alignment = if with_scale {
        Alignment::Sim3
    } else {
        Alignment::Se3
    };
    let n = x.len();
    if n != y.len() || n == 0 {
        return Err(TrajectoryError::TooFewPoses {
            needed: 1,
            got: n.min(y.len()),
        });
    }
    let (mean_x, xc) = centred(x);
    let (mean_y, yc) = centred(y);
    let sigma_x = xc.iter().map(|v| v.norm_squared()).sum::<f64>() / n as f64;
    let cov_xy = yc
        .iter()
        .zip(&xc)
        .map(|(yi, xi)| yi * xi.transpose())
        .sum::<Matrix3<f64>>()
        / n as f64;
    // `SVD::new` sorts the singular values in decreasing order, like numpy, so the sign
    // correction below lands on the smallest one.
    let svd = cov_xy.svd(true, true);
    let (u, v_t, d) = match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => (u, v_t, svd.singular_values),
        _ => return Err(TrajectoryError::Degenerate { alignment }),
    };
    if d.iter().filter(|&&s| s > f64::EPSILON).count() < 2 {
        return Err(TrajectoryError::Degenerate { alignment });
    }
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = u * s * v_t;
    let scale = if with_scale {
        (Matrix3::from_diagonal(&d) * s).trace() / sigma_x
    } else {
        1.0
    };
    let translation_m = mean_y - scale * (rotation * mean_x);
    Ok(Sim3 {
        rotation,
        translation_m,
        scale,
    })
}

/// The rotation about z and the translation that best map `x` onto `y` in least squares.
/// With centred points x', y', the cost Σ|y' − R_z(θ) x'|² depends on θ only through the xy
/// components and is minimal at θ = atan2(Σ (x'ₓ y'ᵧ − x'ᵧ y'ₓ), Σ (x'ₓ y'ₓ + x'ᵧ y'ᵧ));
/// then t = ȳ − R_z(θ) x̄ (all three axes). Degenerate when both sums vanish (e.g. all
/// points on the z axis).
pub fn pos_yaw_alignment(x: &[Vector3<f64>], y: &[Vector3<f64>]) -> Result<Sim3, TrajectoryError> {
    let n = x.len();
    if n != y.len() || n == 0 {
        return Err(TrajectoryError::TooFewPoses {
            needed: 1,
            got: n.min(y.len()),
        });
    }
    let (mean_x, xc) = centred(x);
    let (mean_y, yc) = centred(y);
    let (mut cos_sum, mut sin_sum) = (0.0, 0.0);
    for (a, b) in xc.iter().zip(&yc) {
        cos_sum += a.x * b.x + a.y * b.y;
        sin_sum += a.x * b.y - a.y * b.x;
    }
    let magnitude = cos_sum.hypot(sin_sum);
    let spread = xc
        .iter()
        .chain(&yc)
        .map(|v| v.xy().norm_squared())
        .sum::<f64>();
    if magnitude <= f64::EPSILON * spread.max(f64::MIN_POSITIVE) || magnitude == 0.0 {
        return Err(TrajectoryError::Degenerate {
            alignment: Alignment::PosYaw,
        });
    }
    let yaw_rad = sin_sum.atan2(cos_sum);
    let rotation = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw_rad).matrix();
    Ok(Sim3 {
        rotation,
        translation_m: mean_y - rotation * mean_x,
        scale: 1.0,
    })
}

/// `estimate` aligned to `reference` (both already associated, same length), and the
/// similarity used. Uses all poses, as evo's default `--n_to_align -1`.
pub fn align(
    reference: &Trajectory,
    estimate: &Trajectory,
    alignment: Alignment,
) -> Result<(Trajectory, Sim3), TrajectoryError> {
    check_same_length(reference, estimate)?;
    let (x, y) = (estimate.positions(), reference.positions());
    let sim3 = match alignment {
        Alignment::None => return Ok((estimate.clone(), Sim3::identity())),
        Alignment::Se3 => umeyama(&x, &y, false)?,
        Alignment::Sim3 => umeyama(&x, &y, true)?,
        Alignment::PosYaw => pos_yaw_alignment(&x, &y)?,
    };
    let aligned = Trajectory {
        stamps_s: estimate.stamps_s.clone(),
        poses: estimate.poses.iter().map(|p| sim3.apply(p)).collect(),
    };
    Ok((aligned, sim3))
}

fn check_same_length(reference: &Trajectory, estimate: &Trajectory) -> Result<(), TrajectoryError> {
    if reference.len() != estimate.len() {
        return Err(TrajectoryError::Unassociated {
            reference: reference.len(),
            estimate: estimate.len(),
        });
    }
    Ok(())
}

/// Summary statistics with evo's definitions (`core/metrics.py: PE.get_statistic`): rmse
/// = √(mean e²), sse = Σ e², `std` is the population deviation (`np.std`, ddof = 0), median
/// averages the two middle values of an even count (`np.median`).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Statistics {
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

impl Statistics {
    pub fn from_errors(errors: &[f64]) -> Result<Statistics, TrajectoryError> {
        if errors.is_empty() {
            return Err(TrajectoryError::NoErrors);
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let variance = errors.iter().map(|e| (e - mean).powi(2)).sum::<f64>() / n;
        Ok(Statistics {
            rmse: (sse / n).sqrt(),
            mean,
            median: median(&mut errors.to_vec()),
            std: variance.sqrt(),
            min: errors.iter().copied().fold(f64::INFINITY, f64::min),
            max: errors.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            sse,
        })
    }
}

fn median(values: &mut [f64]) -> f64 {
    values.sort_by(f64::total_cmp);
    let mid = values.len() / 2;
    if values.len() % 2 == 1 {
        values[mid]
    } else {
        (values[mid - 1] + values[mid]) / 2.0
    }
}

/// Absolute position errors |p_est − p_ref| (m) of associated, aligned trajectories, as
/// evo's `core/metrics.py: APE.process_data` with `PoseRelation.translation_part` (evo_ape's
/// default `--pose_relation trans_part`).
pub fn ape_translation(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<Vec<f64>, TrajectoryError> {
    check_same_length(reference, estimate)?;
    Ok(reference
        .poses
        .iter()
        .zip(&estimate.poses)
        .map(|(r, e)| (e.translation.vector - r.translation.vector).norm())
        .collect())
}

/// The spacing of RPE pose pairs (evo_rpe `--delta` with `--delta_unit`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RpeDelta {
    /// `--delta_unit f`: pairs `delta` poses apart (evo's default: 1 frame).
    Frames(usize),
    /// `--delta_unit m`: pairs `delta_m` of travelled path apart; `rel_tol` (`--delta_tol`,
    /// default 0.1) is the relative tolerance used in all-pairs mode only.
    Metres { delta_m: f64, rel_tol: f64 },
}

/// RPE options with evo_rpe's defaults: `--delta 1 --delta_unit f`, consecutive pairs, pairs
/// chosen on the estimate (no `--pairs_from_reference`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RpeOptions {
    pub delta: RpeDelta,
    pub all_pairs: bool,
    pub pairs_from_reference: bool,
}

impl Default for RpeOptions {
    fn default() -> RpeOptions {
        RpeOptions {
            delta: RpeDelta::Frames(1),
            all_pairs: false,
            pairs_from_reference: false,
        }
    }
}

/// Index pairs as evo's `core/metrics.py: id_pairs_from_delta` with
/// `core/filters.py: filter_pairs_by_index` / `filter_pairs_by_path`.
/// Frames, consecutive: ids 0, δ, 2δ, … paired neighbour to neighbour; all pairs: (i, i+δ)
/// for every i. Metres, consecutive: walk the path, start a new id whenever the distance
/// accumulated since the last id reaches δ (no tolerance); all pairs: for each i the later
/// pose whose accumulated distance from i is nearest δ, kept if within δ·rel_tol.
pub fn rpe_pairs(
    positions: &[Vector3<f64>],
    delta: RpeDelta,
    all_pairs: bool,
) -> Result<Vec<(usize, usize)>, TrajectoryError> {
    let n = positions.len();
    let (delta_value, unit) = match delta {
        RpeDelta::Frames(d) => (d as f64, "frames"),
        RpeDelta::Metres { delta_m, .. } => (delta_m, "m"),
    };
    let pairs: Vec<(usize, usize)> = match delta {
        // np.arange with a zero step raises in evo; say so instead.
        RpeDelta::Frames(0) => {
            return Err(TrajectoryError::InvalidDelta {
                delta: 0.0,
                unit,
                reason: "must be at least one frame",
            });
        }
        RpeDelta::Frames(d) if all_pairs => {
            (0..n).filter(|i| i + d < n).map(|i| (i, i + d)).collect()
        }
        RpeDelta::Frames(d) => {
            let ids: Vec<usize> = (0..n).step_by(d).collect();
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
        RpeDelta::Metres { delta_m, .. } if !delta_m.is_finite() || delta_m < 0.0 => {
            return Err(TrajectoryError::InvalidDelta {
                delta: delta_m,
                unit,
                reason: "must be a finite, non-negative distance",
            });
        }
        RpeDelta::Metres { delta_m, rel_tol } if all_pairs => {
            let tol = delta_m * rel_tol;
            let mut accumulated = vec![0.0; n];
            for i in 1..n {
                accumulated[i] = accumulated[i - 1] + (positions[i] - positions[i - 1]).norm();
            }
            let mut pairs = Vec::new();
            for i in 0..n.saturating_sub(1) {
                // np.argmin: the first index of the smallest |distance − δ|.
                let mut best = i + 1;
                for j in i + 1..n {
                    let gap = (accumulated[j] - accumulated[i] - delta_m).abs();
                    if gap < (accumulated[best] - accumulated[i] - delta_m).abs() {
                        best = j;
                    }
                }
                if (accumulated[best] - accumulated[i] - delta_m).abs() <= tol {
                    pairs.push((i, best));
                }
            }
            pairs
        }
        RpeDelta::Metres { delta_m, .. } => {
            let mut ids = vec![0];
            let mut current_path_m = 0.0;
            for i in 1..n {
                current_path_m += (positions[i] - positions[i - 1]).norm();
                if current_path_m >= delta_m {
                    ids.push(i);
                    current_path_m = 0.0;
                }
            }
            ids.windows(2).map(|w| (w[0], w[1])).collect()
        }
    };
    if pairs.is_empty() {
        return Err(TrajectoryError::NoPairs {
            delta: delta_value,
            unit,
        });
    }
    Ok(pairs)
}

/// Relative translation errors (m), as evo's `core/metrics.py: RPE.process_data` with
/// `PoseRelation.translation_part`: for each pair (i, j), E = (Qᵢ⁻¹Qⱼ)⁻¹ (Pᵢ⁻¹Pⱼ) with Q the
/// reference and P the estimate (`RPE.rpe_base`), and the error is |translation(E)|.
pub fn rpe_translation(
    reference: &Trajectory,
    estimate: &Trajectory,
    options: RpeOptions,
) -> Result<Vec<f64>, TrajectoryError> {
    check_same_length(reference, estimate)?;
    let chooser = if options.pairs_from_reference {
        reference
    } else {
        estimate
    };
    let pairs = rpe_pairs(&chooser.positions(), options.delta, options.all_pairs)?;
    Ok(pairs
        .iter()
        .map(|&(i, j)| {
            let ref_rel = reference.poses[i].inverse() * reference.poses[j];
            let est_rel = estimate.poses[i].inverse() * estimate.poses[j];
            (ref_rel.inverse() * est_rel).translation.vector.norm()
        })
        .collect())
}

/// End-point error of associated, aligned trajectories.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FinalDrift {
    /// |p_est − p_ref| at the last associated pose (m).
    pub end_error_m: f64,
    /// Arc length of the (associated) reference (m).
    pub reference_path_length_m: f64,
    /// `end_error_m` as a percentage of `reference_path_length_m`; `None` for a reference
    /// that does not move.
    pub percent_of_path: Option<f64>,
}

pub fn final_drift(
    reference: &Trajectory,
    estimate: &Trajectory,
) -> Result<FinalDrift, TrajectoryError> {
    check_same_length(reference, estimate)?;
    let (Some(r), Some(e)) = (reference.poses.last(), estimate.poses.last()) else {
        return Err(TrajectoryError::NoErrors);
    };
    let end_error_m = (e.translation.vector - r.translation.vector).norm();
    let reference_path_length_m = reference.path_length_m();
    let percent_of_path =
        (reference_path_length_m > 0.0).then(|| 100.0 * end_error_m / reference_path_length_m);
    Ok(FinalDrift {
        end_error_m,
        reference_path_length_m,
        percent_of_path,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_recovers_poses_between_reference_stamps() {
        // A reference at 10 Hz moving at 1 m/s and turning; an estimate at 33 Hz on the
        // very same motion. Interpolation pairs every estimate inside the span exactly (to
        // rounding); nearest-time pairs only those within 10 ms, with errors up to 1 cm.
        let motion = |t: f64| pose([t, 0.5 * t, 0.0], [0.0, 0.0, 0.3 * t]);
        let reference = Trajectory {
            stamps_s: (0..21).map(|i| i as f64 * 0.1).collect(),
            poses: (0..21).map(|i| motion(i as f64 * 0.1)).collect(),
        };
        let stamps: Vec<f64> = (0..70).map(|i| 0.013 + i as f64 / 33.0).collect();
        let estimate = Trajectory {
            poses: stamps.iter().map(|&t| motion(t)).collect(),
            stamps_s: stamps,
        };
        let (at, ids) =
            associate_with(&reference, &estimate, Association::Interpolate, 0.0).unwrap();
        let inside = estimate.stamps_s.iter().filter(|&&t| t <= 2.0).count();
        assert_eq!(ids.len(), inside);
        for (k, &i) in ids.iter().enumerate() {
            let e = estimate.poses[i].translation.vector - at.poses[k].translation.vector;
            assert!(e.norm() < 1e-12, "{i}: {e}");
            // Slerp between rotations about one axis is exact, too.
            assert!(at.poses[k].rotation.angle_to(&estimate.poses[i].rotation) < 1e-12);
        }
        let (near, ids_near) = associate_with(
            &reference,
            &estimate,
            Association::Nearest { max_diff_s: 0.01 },
            0.0,
        )
        .unwrap();
        assert!(ids_near.len() < ids.len());
        let worst = ids_near
            .iter()
            .zip(&near.poses)
            .map(|(&i, r)| (estimate.poses[i].translation.vector - r.translation.vector).norm())
            .fold(0.0, f64::max);
        assert!(worst > 1e-3, "{worst}");
        // A gap of more than ten spacings is not bridged.
        let mut gappy = reference.clone();
        gappy.stamps_s.drain(3..17);
        gappy.poses.drain(3..17);
        let (_, ids_gappy) =
            associate_with(&gappy, &estimate, Association::Interpolate, 0.0).unwrap();
        assert!(ids_gappy.len() < ids.len() / 2, "{}", ids_gappy.len());
    }

    fn pose(position: [f64; 3], axis_angle: [f64; 3]) -> Isometry3<f64> {
        Isometry3::new(Vector3::from(position), Vector3::from(axis_angle))
    }

    /// A reference that turns and climbs, with stamps at 10 Hz.
    fn winding_reference(n: usize) -> Trajectory {
        let stamps_s = (0..n).map(|i| i as f64 * 0.1).collect();
        let poses = (0..n)
            .map(|i| {
                let t = i as f64 * 0.1;
                pose(
                    [
                        3.0 * t.cos(),
                        2.0 * (0.7 * t).sin(),
                        0.3 * t + 0.2 * (1.3 * t).sin(),
                    ],
                    [0.1 * t.sin(), 0.05 * t, 0.4 * t],
                )
            })
            .collect();
        Trajectory { stamps_s, poses }
    }

    fn with_poses(
        trajectory: &Trajectory,
        f: impl Fn(&Isometry3<f64>) -> Isometry3<f64>,
    ) -> Trajectory {
        Trajectory {
            stamps_s: trajectory.stamps_s.clone(),
            poses: trajectory.poses.iter().map(f).collect(),
        }
    }

    fn assert_positions_close(a: &Trajectory, b: &Trajectory, tol: f64) {
        assert_eq!(a.len(), b.len());
        for (pa, pb) in a.positions().iter().zip(b.positions()) {
            assert!((pa - pb).norm() < tol, "{pa} vs {pb}");
        }
    }

    #[test]
    fn se3_alignment_removes_a_known_rigid_offset() {
        let reference = winding_reference(50);
        let est_from_ref = pose([1.0, -2.0, 0.5], [0.3, -0.2, 1.1]);
        let estimate = with_poses(&reference, |p| est_from_ref * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::Se3).unwrap();
        assert_positions_close(&aligned, &reference, 1e-12);
        let ref_from_est = est_from_ref.inverse();
        assert!(
            (sim3.rotation - ref_from_est.rotation.to_rotation_matrix().matrix()).norm() < 1e-12
        );
        assert!((sim3.translation_m - ref_from_est.translation.vector).norm() < 1e-12);
        assert_eq!(sim3.scale, 1.0);
        // Orientations come back too: the whole pose error vanishes.
        for (a, r) in aligned.poses.iter().zip(&reference.poses) {
            assert!((a.inverse() * r).rotation.angle() < 1e-12);
        }
        let stats =
            Statistics::from_errors(&ape_translation(&reference, &aligned).unwrap()).unwrap();
        assert!(stats.max < 1e-12);
    }

    #[test]
    fn sim3_alignment_recovers_a_known_scale() {
        let reference = winding_reference(50);
        let est_from_ref = pose([0.2, 0.1, -0.4], [0.0, 0.5, -0.7]);
        let estimate = with_poses(&reference, |p| {
            let moved = est_from_ref * p;
            Isometry3::from_parts(
                Translation3::from(0.25 * moved.translation.vector),
                moved.rotation,
            )
        });
        let (aligned, sim3) = align(&reference, &estimate, Alignment::Sim3).unwrap();
        assert!((sim3.scale - 4.0).abs() < 1e-12, "scale {}", sim3.scale);
        assert_positions_close(&aligned, &reference, 1e-12);
        // SE(3) cannot absorb the scale.
        let (rigid, _) = align(&reference, &estimate, Alignment::Se3).unwrap();
        let stats = Statistics::from_errors(&ape_translation(&reference, &rigid).unwrap()).unwrap();
        assert!(stats.rmse > 0.1);
    }

    #[test]
    fn umeyama_returns_a_rotation_for_mirrored_points() {
        // The best orthogonal map is the mirror; evo's sign correction keeps det R = +1.
        let x: Vec<Vector3<f64>> = winding_reference(30).positions();
        let y: Vec<Vector3<f64>> = x.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let sim3 = umeyama(&x, &y, false).unwrap();
        assert!((sim3.rotation.determinant() - 1.0).abs() < 1e-12);
        assert!((sim3.rotation.transpose() * sim3.rotation - Matrix3::identity()).norm() < 1e-12);
    }

    #[test]
    fn umeyama_rejects_collinear_points() {
        let x: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        let y: Vec<Vector3<f64>> = x.iter().map(|p| p + Vector3::new(0.0, 1.0, 0.0)).collect();
        assert!(matches!(
            umeyama(&x, &y, true),
            Err(TrajectoryError::Degenerate {
                alignment: Alignment::Sim3
            })
        ));
    }

    #[test]
    fn pos_yaw_alignment_removes_yaw_but_not_tilt() {
        let reference = winding_reference(50);
        let yawed = pose([4.0, -1.0, 2.0], [0.0, 0.0, 2.5]);
        let estimate = with_poses(&reference, |p| yawed * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::PosYaw).unwrap();
        assert_positions_close(&aligned, &reference, 1e-12);
        assert!(
            (sim3.rotation - yawed.inverse().rotation.to_rotation_matrix().matrix()).norm() < 1e-12
        );
        // A roll is not a yaw: it stays in the error, while SE(3) removes it.
        let tilted = pose([0.0, 0.0, 0.0], [0.2, 0.0, 0.0]);
        let estimate = with_poses(&reference, |p| tilted * p);
        let (aligned, sim3) = align(&reference, &estimate, Alignment::PosYaw).unwrap();
        assert_eq!(sim3.rotation[(2, 2)], 1.0);
        let errors = ape_translation(&reference, &aligned).unwrap();
        assert!(Statistics::from_errors(&errors).unwrap().rmse > 0.05);
    }

    #[test]
    fn statistics_match_hand_values() {
        let s = Statistics::from_errors(&[4.0, 1.0, 3.0, 2.0]).unwrap();
        assert_eq!(s.sse, 30.0);
        assert_eq!(s.rmse, 7.5f64.sqrt());
        assert_eq!(s.mean, 2.5);
        assert_eq!(s.median, 2.5);
        // Population deviation (np.std, ddof = 0): mean square deviation 5/4.
        assert_eq!(s.std, 1.25f64.sqrt());
        assert_eq!((s.min, s.max), (1.0, 4.0));
        assert_eq!(
            Statistics::from_errors(&[3.0, 1.0, 2.0]).unwrap().median,
            2.0
        );
        assert!(matches!(
            Statistics::from_errors(&[]),
            Err(TrajectoryError::NoErrors)
        ));
    }

    fn stamped(stamps_s: &[f64]) -> Trajectory {
        Trajectory {
            stamps_s: stamps_s.to_vec(),
            poses: stamps_s
                .iter()
                .map(|&s| pose([s, 0.0, 0.0], [0.0; 3]))
                .collect(),
        }
    }

    #[test]
    fn association_with_jitter_and_gaps() {
        let reference = stamped(&(0..11).map(|i| i as f64 * 0.1).collect::<Vec<_>>());
        // Jitter within 10 ms, a gap at 0.4–0.6 s, one stamp 20 ms off (dropped).
        let estimate = stamped(&[0.003, 0.098, 0.2, 0.32, 0.7041, 0.795, 0.9, 1.006]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        let expected_ref = [0.0, 0.1, 0.2, 0.7, 0.8, 0.9, 1.0];
        let expected_est = [0.003, 0.098, 0.2, 0.7041, 0.795, 0.9, 1.006];
        for (got, want) in r.stamps_s.iter().zip(expected_ref) {
            assert!((got - want).abs() < 1e-12);
        }
        assert_eq!(r.len(), expected_ref.len());
        assert_eq!(e.stamps_s, expected_est);
        // Poses travel with their stamps.
        assert_eq!(e.poses[3].translation.x, 0.7041);
        // A time offset added to the estimate's stamps.
        let late = stamped(
            &estimate
                .stamps_s
                .iter()
                .map(|s| s + 5.0)
                .collect::<Vec<_>>(),
        );
        let (r_late, e_late) = associate(&reference, &late, 0.01, -5.0).unwrap();
        assert_eq!(r_late.stamps_s, r.stamps_s);
        assert_eq!(e_late.len(), e.len());
        assert!(matches!(
            associate(&reference, &late, 0.01, 0.0),
            Err(TrajectoryError::NoMatches { .. })
        ));
    }

    #[test]
    fn association_iterates_the_shorter_trajectory_and_the_estimate_on_ties() {
        // Equal lengths: evo searches, for each ESTIMATE stamp, the nearest reference stamp.
        // Iterating the reference instead would give two pairs (0.0 and 0.007 both match 0.004).
        let reference = stamped(&[0.0, 0.007, 2.0]);
        let estimate = stamped(&[0.004, 1.0, 3.0]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        assert_eq!((r.stamps_s, e.stamps_s), (vec![0.007], vec![0.004]));
        // Longer estimate: iterate the reference; one estimate pose may serve two.
        let reference = stamped(&[0.0, 0.007]);
        let estimate = stamped(&[0.004, 1.0, 3.0]);
        let (r, e) = associate(&reference, &estimate, 0.01, 0.0).unwrap();
        assert_eq!(
            (r.stamps_s, e.stamps_s),
            (vec![0.0, 0.007], vec![0.004, 0.004])
        );
        // An exact tie goes to the earlier stamp (binary-exact values).
        let (i1, i2) = matching_time_indices(&[0.125], &[0.0, 0.25, 0.5], 0.2, 0.0);
        assert_eq!((i1, i2), (vec![0], vec![0]));
        // Unsorted stamps: linear search, same answer.
        let (i1, i2) = matching_time_indices(&[0.26, 0.125], &[0.5, 0.0, 0.25], 0.2, 0.0);
        assert_eq!((i1, i2), (vec![0, 1], vec![2, 1]));
    }

    #[test]
    fn tum_round_trip_is_exact_in_stamps_and_positions() {
        let reference = winding_reference(20);
        let text = format_tum(&reference);
        let back = parse_tum(&text, Path::new("round.tum")).unwrap();
        assert_eq!(back.stamps_s, reference.stamps_s);
        assert_eq!(back.positions(), reference.positions());
        for (a, b) in back.poses.iter().zip(&reference.poses) {
            assert!((a.inverse() * b).rotation.angle() < 1e-15);
        }
    }

    #[test]
    fn tum_parse_skips_comments_and_reads_xyzw() {
        let text = "# timestamp tx ty tz qx qy qz qw\n\n1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n  # late comment\n1.6\t1 2 3 0 0 0 1\n";
        let t = parse_tum(text, Path::new("a.tum")).unwrap();
        assert_eq!(t.stamps_s, vec![1.5, 1.6]);
        assert_eq!(t.positions()[0], Vector3::new(1.0, 2.0, 3.0));
        let yaw = t.poses[0].rotation.scaled_axis();
        assert!((yaw - Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2)).norm() < 1e-12);
    }

    #[test]
    fn tum_errors_name_file_line_and_text() {
        let text = "# header\n0.0 0 0 0 0 0 0 1\n0.1 0 0 zero 0 0 0 1\n";
        let message = parse_tum(text, Path::new("run/est.tum"))
            .unwrap_err()
            .to_string();
        assert_eq!(message, "run/est.tum:3: tz is not a number: `zero`");
        let text = "0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n";
        let message = parse_tum(text, Path::new("est.tum"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            message,
            "est.tum:2: expected 8 fields (timestamp tx ty tz qx qy qz qw), got 7: `0.1 0 0 0 0 0 1`"
        );
        let message = parse_tum("# only a comment\n", Path::new("e.tum"))
            .unwrap_err()
            .to_string();
        assert_eq!(message, "e.tum: no poses");
    }

    #[test]
    fn run_relative_nanosecond_stamps_get_the_hint_too() {
        let text = "0 0 0 0 0 0 0 1\n50000000 0 0 0 0 0 0 1\n100000000 0 0 0 0 0 0 1\n";
        let err = parse_tum(text, Path::new("run.tum")).unwrap_err();
        assert!(
            matches!(err, TrajectoryError::NanosecondStamps { .. }),
            "{err}"
        );
        // Seconds a few minutes apart are fine.
        let text = "0 0 0 0 0 0 0 1\n100 0 0 0 0 0 0 1\n200 0 0 0 0 0 0 1\n";
        assert!(parse_tum(text, Path::new("slow.tum")).is_ok());
    }

    #[test]
    fn nanosecond_stamps_in_a_tum_file_get_a_hint() {
        let text = "# ns by mistake\n1403636579758555392 0 0 0 0 0 0 1\n1403636579763555328 0 0 0 0 0 0 1\n1403636579768555520 0 0 0 0 0 0 1\n";
        let err = parse_tum(text, Path::new("gt.tum")).unwrap_err();
        let TrajectoryError::NanosecondStamps {
            line,
            median_spacing,
            ..
        } = &err
        else {
            panic!("{err}");
        };
        assert_eq!(*line, 2);
        assert!((median_spacing - 5e6).abs() < 1e3);
        let message = err.to_string();
        assert!(
            message.starts_with("gt.tum:2: stamp 1403636579758555400 looks like nanoseconds"),
            "{message}"
        );
        assert!(message.contains("divide the stamps by 1e9"), "{message}");
    }

    #[test]
    fn euroc_ground_truth_parses_with_w_first_and_extra_columns() {
        let text = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1]\n\
                    1403636579758555392,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876\n\
                    1403636579763555584,4.688177,-1.786770,0.787350,0.534640,-0.152990,-0.826976,-0.082863,-0.029272\n";
        let t = parse_euroc_csv(text, Path::new("data.csv")).unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.stamps_s[0], 1403636579758555392u64 as f64 / 1e9);
        assert!((t.stamps_s[1] - t.stamps_s[0] - 0.005).abs() < 1e-6);
        assert_eq!(
            t.positions()[1],
            Vector3::new(4.688177, -1.786770, 0.787350)
        );
        let q = t.poses[0].rotation.into_inner();
        let norm =
            (0.534108f64.powi(2) + 0.153029f64.powi(2) + 0.827383f64.powi(2) + 0.082152f64.powi(2))
                .sqrt();
        assert!((q.w - 0.534108 / norm).abs() < 1e-12 && (q.i + 0.153029 / norm).abs() < 1e-12);
        let bad = "#header\n1403636579758555392,1,2,3,1,0,0,0\n1.5e18,1,2,3,1,0,0,0\n";
        let message = parse_euroc_csv(bad, Path::new("gt/data.csv"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            message,
            "gt/data.csv:3: timestamp is not an integer number of nanoseconds: `1.5e18`"
        );
        let short = "1403636579758555392,1,2,3,1,0,0\n";
        let message = parse_euroc_csv(short, Path::new("d.csv"))
            .unwrap_err()
            .to_string();
        assert!(
            message.starts_with("d.csv:1: expected at least 8 comma-separated fields, got 7"),
            "{message}"
        );
    }

    /// A reference moving 1 m per pose along x and an estimate moving 1.1 m, both turning.
    fn stretched_pair(n: usize) -> (Trajectory, Trajectory) {
        let make = |step_m: f64| {
            let mut body = Isometry3::identity();
            let mut poses = Vec::new();
            for _ in 0..n {
                poses.push(body);
                body *= pose([step_m, 0.0, 0.0], [0.0, 0.0, 0.2]);
            }
            Trajectory {
                stamps_s: (0..n).map(|i| i as f64).collect(),
                poses,
            }
        };
        (make(1.0), make(1.1))
    }

    #[test]
    fn rpe_in_frames_measures_per_step_drift_in_the_body_frame() {
        let (reference, estimate) = stretched_pair(10);
        let errors = rpe_translation(&reference, &estimate, RpeOptions::default()).unwrap();
        assert_eq!(errors.len(), 9);
        assert!(errors.iter().all(|e| (e - 0.1).abs() < 1e-12), "{errors:?}");
        // delta 3, consecutive: ids 0 3 6 9 → three pairs; all pairs: (i, i+3) for i < 7.
        let three = RpeOptions {
            delta: RpeDelta::Frames(3),
            ..RpeOptions::default()
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, three).unwrap().len(),
            3
        );
        let all = RpeOptions {
            all_pairs: true,
            ..three
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, all).unwrap().len(),
            7
        );
        // RPE ignores a global transform of the estimate.
        let moved = with_poses(&reference, |p| pose([5.0, 1.0, 2.0], [0.3, 0.2, 0.1]) * p);
        let errors = rpe_translation(&reference, &moved, RpeOptions::default()).unwrap();
        assert!(errors.iter().all(|e| *e < 1e-12));
        assert!(matches!(
            rpe_translation(
                &reference,
                &estimate,
                RpeOptions {
                    delta: RpeDelta::Frames(0),
                    ..RpeOptions::default()
                }
            ),
            Err(TrajectoryError::InvalidDelta { .. })
        ));
        assert!(matches!(
            rpe_translation(
                &reference,
                &estimate,
                RpeOptions {
                    delta: RpeDelta::Frames(10),
                    ..RpeOptions::default()
                }
            ),
            Err(TrajectoryError::NoPairs { .. })
        ));
    }

    #[test]
    fn rpe_pairs_in_metres_follow_evo_filters() {
        let positions: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(0.4 * i as f64, 0.0, 0.0))
            .collect();
        // Consecutive: a new id once 1 m has accumulated since the last one (0.4·3 at id 3),
        // then 0.8 m more is not enough.
        let delta = RpeDelta::Metres {
            delta_m: 1.0,
            rel_tol: 0.1,
        };
        assert_eq!(rpe_pairs(&positions, delta, false).unwrap(), vec![(0, 3)]);
        // All pairs: nearest to 1 m is 1.2 m (gap 0.2 > tol 0.1): nothing.
        assert!(matches!(
            rpe_pairs(&positions, delta, true),
            Err(TrajectoryError::NoPairs { .. })
        ));
        let loose = RpeDelta::Metres {
            delta_m: 1.0,
            rel_tol: 0.25,
        };
        // 0.8 m and 1.2 m ahead are equally far from 1 m but for rounding, which favours
        // 0.8 m (i+2), exactly as evo's cumulative sums and `np.argmin` do; the last pose
        // pairs with the one 0.8 m ahead too.
        let pairs = rpe_pairs(&positions, loose, true).unwrap();
        assert_eq!(pairs, vec![(0, 2), (1, 3), (2, 4), (3, 5)]);
    }

    #[test]
    fn rpe_pairs_come_from_the_estimate_unless_asked_otherwise() {
        // 2.1 m of path: every 2nd estimate pose (1.1 m steps), every 3rd reference pose.
        let (reference, estimate) = stretched_pair(10);
        let delta = RpeDelta::Metres {
            delta_m: 2.1,
            rel_tol: 0.1,
        };
        let options = RpeOptions {
            delta,
            ..RpeOptions::default()
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, options)
                .unwrap()
                .len(),
            4
        );
        let from_reference = RpeOptions {
            pairs_from_reference: true,
            ..options
        };
        assert_eq!(
            rpe_translation(&reference, &estimate, from_reference)
                .unwrap()
                .len(),
            3
        );
    }

    #[test]
    fn final_drift_is_the_end_point_error_over_the_path_length() {
        let reference = stamped(&(0..11).map(|i| i as f64).collect::<Vec<_>>());
        let estimate = with_poses(&reference, |p| {
            pose([p.translation.x, 0.05 * p.translation.x, 0.0], [0.0; 3])
        });
        let drift = final_drift(&reference, &estimate).unwrap();
        assert_eq!(drift.reference_path_length_m, 10.0);
        assert!((drift.end_error_m - 0.5).abs() < 1e-12);
        assert!((drift.percent_of_path.unwrap() - 5.0).abs() < 1e-10);
        let still = stamped(&[0.0, 0.0]);
        assert_eq!(final_drift(&still, &still).unwrap().percent_of_path, None);
        assert!(matches!(
            final_drift(&reference, &still),
            Err(TrajectoryError::Unassociated {
                reference: 11,
                estimate: 2
            })
        ));
    }
}
