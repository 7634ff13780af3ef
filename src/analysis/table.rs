//! Tables out: a run's per-frame series (and a comparison's per-run metrics) as Parquet and
//! CSV, through polars. Columns carry their unit in the name (`t_s`, `vo_error_m`); a value
//! that is unknown at a frame is null, never NaN or 0.
//!
//! Files are written under a temporary name and renamed into place, so a failure never
//! leaves a half-written table where a reader would take it for a whole one.

use std::fs::File;
use std::path::Path;

use polars::prelude::{Column, CsvWriter, DataFrame, ParquetCompression, ParquetWriter, SerWriter};

use super::AnalysisError;
use super::metrics::FrameRow;

/// One column of a table.
pub enum Values {
    F64(Vec<Option<f64>>),
    U64(Vec<Option<u64>>),
    Text(Vec<Option<String>>),
    Bool(Vec<Option<bool>>),
}

/// Named columns of equal length.
pub struct Table {
    pub columns: Vec<(String, Values)>,
}

impl Table {
    fn frame(&self, path: &Path) -> Result<DataFrame, AnalysisError> {
        let columns: Vec<Column> = self
            .columns
            .iter()
            .map(|(name, values)| {
                let name = name.as_str().into();
                match values {
                    Values::F64(v) => Column::new(name, v),
                    Values::U64(v) => Column::new(name, v),
                    Values::Text(v) => Column::new(name, v),
                    Values::Bool(v) => Column::new(name, v),
                }
            })
            .collect();
        DataFrame::new_infer_height(columns).map_err(|e| AnalysisError::Table {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
    }

    /// Writes `<stem>.parquet` and `<stem>.csv` in `dir`.
    pub fn write(&self, dir: &Path, stem: &str) -> Result<(), AnalysisError> {
        let parquet = dir.join(format!("{stem}.parquet"));
        let mut df = self.frame(&parquet)?;
        write_table(&parquet, |file| {
            ParquetWriter::new(file)
                .with_compression(ParquetCompression::Uncompressed)
                .finish(&mut df)
                .map(|_| ())
        })?;
        let csv = dir.join(format!("{stem}.csv"));
        write_table(&csv, |file| {
            CsvWriter::new(file).include_header(true).finish(&mut df)
        })
    }
}

/// Writes `path` atomically (`plan::write_atomically`) with `write`, a polars writer.
fn write_table(
    path: &Path,
    write: impl FnOnce(&mut File) -> polars::prelude::PolarsResult<()>,
) -> Result<(), AnalysisError> {
    crate::plan::write_atomically(path, |file| write(file).map_err(std::io::Error::other)).map_err(
        |source| AnalysisError::Write {
            path: path.to_path_buf(),
            source,
        },
    )
}

/// The per-frame table of a run (one row per VO frame).
pub(crate) fn frame_table(frames: &[FrameRow]) -> Table {
    let f = |g: &dyn Fn(&FrameRow) -> Option<f64>| Values::F64(frames.iter().map(g).collect());
    let n = |g: &dyn Fn(&FrameRow) -> Option<usize>| {
        Values::U64(frames.iter().map(|r| g(r).map(|v| v as u64)).collect())
    };
    Table {
        columns: vec![
            ("t_s".into(), f(&|r| Some(r.t_s))),
            ("truth_x_m".into(), f(&|r| Some(r.truth_x_m))),
            ("stroke_m".into(), f(&|r| Some(r.stroke_m))),
            ("vo_base_x_m".into(), f(&|r| Some(r.vo_base_m[0]))),
            ("vo_base_y_m".into(), f(&|r| Some(r.vo_base_m[1]))),
            ("vo_base_z_m".into(), f(&|r| Some(r.vo_base_m[2]))),
            ("vo_error_m".into(), f(&|r| r.vo_error_m)),
            (
                "vo_state".into(),
                Values::Text(frames.iter().map(|r| r.vo_state.clone()).collect()),
            ),
            ("tracked".into(), n(&|r| r.tracked)),
            ("inliers".into(), n(&|r| r.inliers)),
            ("reprojection_rms_px".into(), f(&|r| r.reprojection_rms_px)),
            ("track_error_p50_px".into(), f(&|r| r.track_error_p50_px)),
            ("track_error_max_px".into(), f(&|r| r.track_error_max_px)),
            ("occlusion_share".into(), f(&|r| r.occlusion_share)),
            ("coverage".into(), f(&|r| r.coverage)),
            ("pose_information".into(), f(&|r| r.pose_information)),
            (
                "position_information".into(),
                f(&|r| r.position_information),
            ),
            ("score".into(), f(&|r| r.score)),
            ("pan_goal_rad".into(), f(&|r| r.pan_goal_rad)),
            ("pan_rad".into(), f(&|r| Some(r.pan_rad))),
            ("tilt_goal_rad".into(), f(&|r| r.tilt_goal_rad)),
            ("tilt_rad".into(), f(&|r| Some(r.tilt_rad))),
            (
                "base_velocity_m_s".into(),
                f(&|r| Some(r.base_velocity_m_s)),
            ),
            (
                "base_velocity_command_m_s".into(),
                f(&|r| r.base_velocity_command_m_s),
            ),
        ],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_are_written_as_parquet_and_csv_with_nulls() {
        let dir = tempfile::tempdir().unwrap();
        let table = Table {
            columns: vec![
                ("t_s".into(), Values::F64(vec![Some(0.0), Some(0.05)])),
                ("tracked".into(), Values::U64(vec![Some(25), None])),
                (
                    "vo_state".into(),
                    Values::Text(vec![Some("tracking".into()), Some("lost".into())]),
                ),
                ("lost".into(), Values::Bool(vec![Some(false), Some(true)])),
            ],
        };
        table.write(dir.path(), "frames").unwrap();
        let csv = std::fs::read_to_string(dir.path().join("frames.csv")).unwrap();
        assert_eq!(
            csv,
            "t_s,tracked,vo_state,lost\n0.0,25,tracking,false\n0.05,,lost,true\n"
        );
        // Read back through polars' own Parquet reader: the same values and nulls.
        use polars::prelude::{ParquetReader, SerReader};
        let file = File::open(dir.path().join("frames.parquet")).unwrap();
        let df = ParquetReader::new(file).finish().unwrap();
        assert_eq!(df.shape(), (2, 4));
        let tracked = df.column("tracked").unwrap().u64().unwrap();
        assert_eq!((tracked.get(0), tracked.get(1)), (Some(25), None));
        let t = df.column("t_s").unwrap().f64().unwrap();
        assert_eq!(t.get(1), Some(0.05));
        let state = df.column("vo_state").unwrap().str().unwrap();
        assert_eq!(state.get(1), Some("lost"));
        assert!(!dir.path().join("frames.parquet.partial").exists());
    }

    #[test]
    fn columns_of_unequal_length_are_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let table = Table {
            columns: vec![
                ("a".into(), Values::F64(vec![Some(1.0)])),
                ("b".into(), Values::F64(vec![Some(1.0), Some(2.0)])),
            ],
        };
        let e = table.write(dir.path(), "bad").unwrap_err();
        assert!(e.to_string().contains("bad.parquet"), "{e}");
    }
}
