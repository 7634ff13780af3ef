//! What every recording starts with, whichever run made it: the `gaze` metadata record
//! (tool, version, git revision, backend, start wall time, the experiment file, and the
//! run's own keys), `gaze.config` (the resolved configuration as JSON) and the source files
//! (experiment and profile) attached verbatim. The caller knows the wall clock and the
//! build; this module does not look.

use std::collections::BTreeMap;

use super::{RecordError, RecorderBuilder};

/// The metadata record naming the run.
pub const RUN_METADATA: &str = "gaze";
/// The metadata record holding the resolved configuration.
pub const CONFIG_METADATA: &str = "gaze.config";

/// A file a run's configuration was read from, kept verbatim for the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceFile {
    /// The path as it was given (or resolved relative to the experiment).
    pub path: std::path::PathBuf,
    pub text: String,
}

/// What the recording says about the run beyond its configuration.
#[derive(Clone, Debug, Default)]
pub struct RunInfo {
    pub tool_version: String,
    pub git_revision: Option<String>,
    /// `sim-study` for the chapter-4 studies, `sim` or `dynamixel` for the rail.
    pub backend: String,
    /// RFC 3339, UTC.
    pub start_wall_time: String,
}

/// Writes what every recording starts with: the `gaze` metadata record (`run`, completed
/// with the tool's version, git revision and the experiment file), `gaze.config` (the
/// resolved configuration as JSON under `config.0`), and the source files as attachments.
pub fn write_run_header<T: serde::Serialize>(
    b: &mut RecorderBuilder,
    info: &RunInfo,
    mut run: BTreeMap<String, String>,
    config: (&str, &T),
    sources: &[SourceFile],
) -> Result<(), RecordError> {
    run.insert("tool".to_string(), "gaze".to_string());
    run.insert("version".to_string(), info.tool_version.clone());
    run.insert("backend".to_string(), info.backend.clone());
    run.insert("start_wall_time".to_string(), info.start_wall_time.clone());
    if let Some(rev) = &info.git_revision {
        run.insert("git_revision".to_string(), rev.clone());
    }
    if let Some(experiment) = sources.first() {
        run.insert(
            "experiment".to_string(),
            experiment.path.display().to_string(),
        );
    }
    b.metadata(RUN_METADATA, run)?;
    let json = serde_json::to_string(config.1).map_err(|e| RecordError::Encode {
        topic: "(metadata gaze.config)".to_string(),
        reason: e.to_string(),
    })?;
    b.metadata(
        CONFIG_METADATA,
        BTreeMap::from([(config.0.to_string(), json)]),
    )?;
    for source in sources {
        b.attach(
            &source.path.display().to_string(),
            "application/toml",
            source.text.as_bytes(),
        )?;
    }
    Ok(())
}
