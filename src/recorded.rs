//! What a recording says about the configuration of the run that made it: the `gaze.config`
//! metadata record read back into types, for every reader that rebuilds part of a run from
//! its recording (the analysis: the pan-tilt chain, the base height, the stereo baseline,
//! the VO's minimum inliers, the front end; the replay: the controller, its schedule's
//! rates and the motion).
//!
//! The record's layout is a contract between builds: `gaze.config` holds the resolved
//! configuration as JSON under one key — `experiment` for a rail run (the serialised
//! `RailExperiment`), `study` for a chapter-4 study — and `version` (written since version
//! 1 was named; [`CONFIG_VERSION`]). A record without `version` is version 1: every
//! recording made before the key existed has exactly this layout (`tests/data/` keeps one
//! such recording, and a test reads it). A version this build does not know is refused,
//! naming it, rather than half read: a later build that changes the layout bumps the
//! version and reads the older ones here, by number. Fields this reader does not use are
//! ignored, so a configuration may grow within a version; one a reader needs and does not
//! find is an error naming it.
//!
//! Units are the configuration's own: m, s, rad, Hz, kg·m².

use serde::Deserialize;

use crate::controller::{ControllerConfig, PanTilt};
use crate::record::Recording;
use crate::record::header::{CONFIG_METADATA, CONFIG_VERSION};

/// The `gaze.config` key of a rail run's configuration.
pub(crate) const RAIL_KEY: &str = "experiment";
/// The `gaze.config` key of a study's configuration.
pub(crate) const STUDY_KEY: &str = "study";
/// The `gaze.config` key of the layout's version.
pub(crate) const VERSION_KEY: &str = "version";

#[derive(Debug, thiserror::Error)]
pub enum RecordedError {
    #[error(
        "{path}: metadata {CONFIG_METADATA}: missing (the recording holds no configuration: not one gaze made?)"
    )]
    Missing { path: String },
    #[error(
        "{path}: metadata {CONFIG_METADATA}/{VERSION_KEY}: {version:?}: this build reads layouts 1 to {CONFIG_VERSION} (a newer gaze wrote it?)"
    )]
    Version { path: String, version: String },
    #[error(
        "{path}: metadata {CONFIG_METADATA}: a study's configuration, not a rail experiment's (is this a rail run?)"
    )]
    Study { path: String },
    #[error("{path}: metadata {CONFIG_METADATA}/{RAIL_KEY}: {reason}")]
    Invalid { path: String, reason: String },
}

/// A rail run's recorded configuration: the parts of the serialised `RailExperiment` that
/// readers rebuild from.
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct RailConfig {
    /// The layout version the record said (1 when it said none).
    #[serde(skip)]
    pub version: u32,
    pub rig: RigConfig,
    pub pan_tilt: PanTilt,
    pub inertia_kg_m2: [f64; 3],
    pub controller: ControllerConfig,
    pub motion: MotionConfig,
    pub recording: RecordingConfig,
    /// Absent from recordings made before the VO settings were configurable.
    #[serde(default)]
    pub vo: Option<VoConfig>,
    /// `image` or `model`; absent from recordings made before the image front end.
    #[serde(default)]
    pub front_end: Option<String>,
}

/// The rail rig as recorded (`rig`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct RigConfig {
    /// Height of the pan-tilt base above the world origin, m.
    pub base_height_m: f64,
    pub stereo: StereoConfig,
}

/// The stereo camera as recorded (`rig.stereo`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct StereoConfig {
    /// Camera frames per second, Hz: the loop's control and camera rate.
    pub rate_hz: f64,
    pub camera: StereoCameraConfig,
}

/// The stereo pair as recorded (`rig.stereo.camera`): what the analysis's view measures need.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct StereoCameraConfig {
    /// The stereo baseline, m.
    pub baseline_m: f64,
}

/// The belt's requested motion as recorded (`motion`, the experiment's `[rail]` section):
/// the fields of `experiment::motion::Trapezoid`, which the replay rebuilds from these.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct MotionConfig {
    pub cruise_speed_m_s: f64,
    pub acceleration_m_s2: f64,
    pub stroke_m: f64,
    pub dwell_s: f64,
    pub start_s: f64,
    pub end_s: f64,
}

/// What went into the recording (`recording`).
#[derive(Clone, Debug, PartialEq, Deserialize)]
pub struct RecordingConfig {
    /// Rate of `/gaze/state` and `/tf`, Hz.
    pub state_rate_hz: f64,
}

/// The VO's settings (`vo`).
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
pub struct VoConfig {
    /// Tracking is lost below this many inliers.
    pub min_inliers: usize,
}

/// The layout version of `recording`'s `gaze.config` (1 when it names none), refused when
/// this build does not know it.
pub fn version(recording: &Recording) -> Result<u32, RecordedError> {
    let path = recording.path().display().to_string();
    let record = recording
        .metadata()
        .get(CONFIG_METADATA)
        .ok_or_else(|| RecordedError::Missing { path: path.clone() })?;
    version_of(record.get(VERSION_KEY).map(String::as_str), &path)
}

fn version_of(text: Option<&str>, path: &str) -> Result<u32, RecordedError> {
    let Some(text) = text else {
        return Ok(1);
    };
    match text.parse::<u32>() {
        Ok(v) if (1..=CONFIG_VERSION).contains(&v) => Ok(v),
        _ => Err(RecordedError::Version {
            path: path.to_string(),
            version: text.to_string(),
        }),
    }
}

/// The rail run's configuration recorded in `recording` (module doc).
pub fn rail(recording: &Recording) -> Result<RailConfig, RecordedError> {
    let path = recording.path().display().to_string();
    let version = version(recording)?;
    let record = &recording.metadata()[CONFIG_METADATA];
    let Some(text) = record.get(RAIL_KEY) else {
        if record.contains_key(STUDY_KEY) {
            return Err(RecordedError::Study { path });
        }
        return Err(RecordedError::Invalid {
            path,
            reason: "missing".to_string(),
        });
    };
    parse_rail(text, version, &path)
}

/// Version `version`'s rail layout from its JSON text. Every known version has the same
/// layout today; a later one is read here by its number.
fn parse_rail(text: &str, version: u32, path: &str) -> Result<RailConfig, RecordedError> {
    let mut config: RailConfig =
        serde_json::from_str(text).map_err(|e| RecordedError::Invalid {
            path: path.to_string(),
            reason: format!("not a rail experiment's configuration: {e}"),
        })?;
    config.version = version;
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_record_without_a_version_is_version_1_and_an_unknown_one_is_refused() {
        assert_eq!(version_of(None, "r.mcap").unwrap(), 1);
        assert_eq!(version_of(Some("1"), "r.mcap").unwrap(), 1);
        for bad in ["0", "2", "-1", "one", ""] {
            let e = version_of(Some(bad), "r.mcap").unwrap_err().to_string();
            assert!(
                e.contains("r.mcap") && e.contains(&format!("{bad:?}")),
                "{bad}: {e}"
            );
        }
    }

    #[test]
    fn a_configuration_missing_a_field_a_reader_needs_names_it() {
        let e = parse_rail(r#"{"rig": {"base_height_m": 1.0}}"#, 1, "r.mcap")
            .unwrap_err()
            .to_string();
        assert!(e.contains("r.mcap") && e.contains("stereo"), "{e}");
    }
}
