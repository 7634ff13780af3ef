//! Trajectory files: the TUM reader and writer and the EuRoC ground-truth reader, with
//! evo's parsing semantics (`tools/file_interface.py`).
//!
//! Invariants: every error names the file, the line and the offending text; stamps that
//! are nanoseconds in a seconds field are rejected with a hint rather than read as seconds;
//! writing then reading a TUM file gives the same stamps and positions bit for bit.
//! Quaternions are normalised on reading. Units: stamps in seconds (EuRoC's integer
//! nanoseconds are divided by 1e9, as evo does), positions in metres.

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use super::metrics::median;
use super::{Trajectory, TrajectoryError};

/// Stamps above this cannot be seconds since the Unix epoch (it is the year 33658); they are
/// almost always nanoseconds (EuRoC ground truth) written into a TUM file.
const NANOSECOND_STAMP_THRESHOLD: f64 = 1e12;

/// A median spacing above this (s, a day) means the stamps are not seconds either.
const NANOSECOND_SPACING_THRESHOLD_S: f64 = 86_400.0;

fn pose_from(position_m: [f64; 3], q_wxyz: [f64; 4]) -> Isometry3<f64> {
    // Normalised like evo's `transformations.quaternion_matrix`, which normalises too.
    let q = Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]);
    Isometry3::from_parts(
        Translation3::new(position_m[0], position_m[1], position_m[2]),
        UnitQuaternion::from_quaternion(q),
    )
}

/// A trajectory as read from a file, with what the reader noticed but accepted.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryFile {
    pub trajectory: Trajectory,
    /// The first stamp that repeats the one before it, if any: real recorders write them
    /// (evo's test data: the EuRoC VIO estimate `V102.txt` has 4, the TUM `fr2_desk` ground
    /// truth 3), and evo reads them; a caller warns once.
    pub repeated_stamps: Option<RepeatedStamps>,
}

/// Where a file first repeats a stamp, and how many poses in all repeat their predecessor's.
#[derive(Clone, Debug, PartialEq)]
pub struct RepeatedStamps {
    pub first_line: usize,
    pub stamp_s: f64,
    pub count: usize,
}

impl std::fmt::Display for RepeatedStamps {
    /// What association then does is evo's `matching_time_indices`: each pose finds its
    /// nearest partner on its own, so the poses of one repeated stamp may pair with the same
    /// pose of the other trajectory; a stamp that meets repeats in the trajectory searched
    /// pairs with the last of them on an exact match, with the first when it comes from
    /// before them.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let all = match self.count {
            1 => String::new(),
            n => format!(" ({n} poses in all repeat the stamp before them)"),
        };
        write!(
            f,
            "line {}: stamp {} repeats the one before it{all}; all poses are kept and \
             associated one by one, as evo does",
            self.first_line, self.stamp_s
        )
    }
}

/// Builds a [`TrajectoryFile`] line by line, with the checks every trajectory must pass.
#[derive(Default)]
struct Reader {
    trajectory: Trajectory,
    repeated_stamps: Option<RepeatedStamps>,
}

impl Reader {
    /// Adds one pose, after the checks: stamps that do not go back (association and RPE
    /// need an order in time; a stamp that falls is a broken file), and a quaternion that
    /// is a rotation (a zero or non-finite quaternion has no direction to normalise to, and
    /// would make every error NaN). A stamp equal to the one before is accepted, as evo
    /// accepts it, and noted.
    fn push(
        &mut self,
        (file, line, text): (&Path, usize, &str),
        stamp_s: f64,
        position_m: [f64; 3],
        q_wxyz: [f64; 4],
    ) -> Result<(), TrajectoryError> {
        if let Some(&previous) = self.trajectory.stamps_s.last() {
            if stamp_s == previous {
                match &mut self.repeated_stamps {
                    Some(repeated) => repeated.count += 1,
                    None => {
                        self.repeated_stamps = Some(RepeatedStamps {
                            first_line: line,
                            stamp_s,
                            count: 1,
                        })
                    }
                }
            } else if !(stamp_s > previous) {
                let reason = format!(
                    "stamp {stamp_s} is before the previous one ({previous}): stamps must not \
                     go back"
                );
                return Err(parse_error(file, line, text, reason));
            }
        }
        let norm = q_wxyz.iter().map(|c| c * c).sum::<f64>().sqrt();
        if !(norm > 1e-6) {
            let reason = format!("the quaternion has norm {norm}: not a rotation");
            return Err(parse_error(file, line, text, reason));
        }
        self.trajectory.stamps_s.push(stamp_s);
        self.trajectory.poses.push(pose_from(position_m, q_wxyz));
        Ok(())
    }

    fn finish(self, file: &Path) -> Result<TrajectoryFile, TrajectoryError> {
        if self.trajectory.is_empty() {
            return Err(TrajectoryError::Empty {
                file: file.to_path_buf(),
            });
        }
        Ok(TrajectoryFile {
            trajectory: self.trajectory,
            repeated_stamps: self.repeated_stamps,
        })
    }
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
pub fn parse_tum(text: &str, file: &Path) -> Result<TrajectoryFile, TrajectoryError> {
    let mut reader = Reader::default();
    // About 60 bytes a line: reserve once instead of growing through 100 000 poses.
    reader.trajectory.stamps_s.reserve(text.len() / 60);
    reader.trajectory.poses.reserve(text.len() / 60);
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
        if reader.trajectory.is_empty() {
            first_line = line;
        }
        // TUM stores the quaternion x y z w; w goes first for nalgebra (and evo's np.roll).
        reader.push(
            (file, line, trimmed),
            v[0],
            [v[1], v[2], v[3]],
            [v[7], v[4], v[5], v[6]],
        )?;
    }
    let read = reader.finish(file)?;
    check_not_nanoseconds(&read.trajectory.stamps_s, file, first_line)?;
    Ok(read)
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
pub fn parse_euroc_csv(text: &str, file: &Path) -> Result<TrajectoryFile, TrajectoryError> {
    const NAMES: [&str; 7] = ["p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z"];
    let mut reader = Reader::default();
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
        reader.push(
            (file, line, trimmed),
            stamp_ns as f64 / 1e9,
            [v[0], v[1], v[2]],
            [v[3], v[4], v[5], v[6]],
        )?;
    }
    reader.finish(file)
}

/// A regular file's text; a device or a pipe (`/dev/zero`) is refused, since it would be
/// read until memory runs out.
fn read_text(path: &Path) -> Result<String, TrajectoryError> {
    let fail = |source| TrajectoryError::Read {
        file: path.to_path_buf(),
        source,
    };
    if !std::fs::metadata(path).map_err(fail)?.is_file() {
        return Err(fail(std::io::Error::other("not a regular file")));
    }
    std::fs::read_to_string(path).map_err(fail)
}

pub fn read_tum(path: &Path) -> Result<TrajectoryFile, TrajectoryError> {
    parse_tum(&read_text(path)?, path)
}

pub fn read_euroc_csv(path: &Path) -> Result<TrajectoryFile, TrajectoryError> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    use crate::analysis::trajectory::fixtures::winding_reference;

    #[test]
    fn tum_round_trip_is_exact_in_stamps_and_positions() {
        let reference = winding_reference(20);
        let text = format_tum(&reference);
        let back = parse_tum(&text, Path::new("round.tum")).unwrap().trajectory;
        assert_eq!(back.stamps_s, reference.stamps_s);
        assert_eq!(back.positions(), reference.positions());
        for (a, b) in back.poses.iter().zip(&reference.poses) {
            assert!((a.inverse() * b).rotation.angle() < 1e-15);
        }
    }

    #[test]
    fn tum_parse_skips_comments_and_reads_xyzw() {
        let text = "# timestamp tx ty tz qx qy qz qw\n\n1.5 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n  # late comment\n1.6\t1 2 3 0 0 0 1\n";
        let t = parse_tum(text, Path::new("a.tum")).unwrap().trajectory;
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
    fn repeated_stamps_are_read_and_noted_and_falling_stamps_are_refused() {
        // Two repeats, the first on line 4 (comments count as lines): every pose is kept.
        let text = "# t x y z qx qy qz qw\n0.0 0 0 0 0 0 0 1\n0.1 1 0 0 0 0 0 1\n0.1 2 0 0 0 0 0 1\n0.2 3 0 0 0 0 0 1\n0.2 4 0 0 0 0 0 1\n";
        let read = parse_tum(text, Path::new("est.tum")).unwrap();
        assert_eq!(read.trajectory.stamps_s, vec![0.0, 0.1, 0.1, 0.2, 0.2]);
        assert_eq!(read.trajectory.positions()[2], Vector3::new(2.0, 0.0, 0.0));
        let repeated = read.repeated_stamps.unwrap();
        assert_eq!(
            (repeated.first_line, repeated.stamp_s, repeated.count),
            (4, 0.1, 2)
        );
        assert!(
            repeated
                .to_string()
                .starts_with("line 4: stamp 0.1 repeats"),
            "{repeated}"
        );
        // EuRoC's integer nanoseconds, likewise.
        let csv = "#t\n1403636579758555392,1,2,3,1,0,0,0\n1403636579758555392,1,2,3,1,0,0,0\n";
        let read = parse_euroc_csv(csv, Path::new("gt.csv")).unwrap();
        assert_eq!(read.trajectory.len(), 2);
        assert_eq!(read.repeated_stamps.unwrap().first_line, 3);
        assert_eq!(
            parse_tum("0 0 0 0 0 0 0 1\n", Path::new("one.tum"))
                .unwrap()
                .repeated_stamps,
            None
        );
        // A stamp that goes back is a broken file, named by its line.
        let text = "0.0 0 0 0 0 0 0 1\n0.2 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0 1\n";
        let message = parse_tum(text, Path::new("back.tum"))
            .unwrap_err()
            .to_string();
        assert_eq!(
            message,
            "back.tum:3: stamp 0.1 is before the previous one (0.2): stamps must not go back: `0.1 0 0 0 0 0 0 1`"
        );
        let csv = "2000000000,1,2,3,1,0,0,0\n1000000000,1,2,3,1,0,0,0\n";
        let message = parse_euroc_csv(csv, Path::new("gt.csv"))
            .unwrap_err()
            .to_string();
        assert!(
            message.starts_with("gt.csv:2: stamp 1 is before the previous one (2)"),
            "{message}"
        );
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
        let t = parse_euroc_csv(text, Path::new("data.csv"))
            .unwrap()
            .trajectory;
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
}
