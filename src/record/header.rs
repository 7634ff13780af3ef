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
/// The layout version of `gaze.config`, written beside the configuration (its readers are
/// in `crate::recorded`, which says what each version holds). Bump it when the layout
/// changes in a way an older reader would misread.
pub const CONFIG_VERSION: u32 = 1;

/// A file a run's configuration was read from, kept verbatim for the recording.
#[derive(Clone, Debug, PartialEq)]
pub struct SourceFile {
    /// The path as it was given (or resolved relative to the experiment).
    pub path: std::path::PathBuf,
    pub text: String,
}

/// Where a run came from, beyond its configuration: the build, the rig it ran on and when
/// it started.
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    pub tool_version: String,
    pub git_revision: Option<String>,
    pub backend: Backend,
    /// RFC 3339, UTC.
    pub start_wall_time: String,
    /// Metadata records beyond the header's, written after it (`gaze reprocess`'s account
    /// of what it did): name, entries.
    pub extra_metadata: Vec<(String, BTreeMap<String, String>)>,
}

/// What a run ran on, as the `gaze` metadata's `backend` names it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// The simulated rail rig (`sim`).
    #[default]
    Sim,
    /// A chapter-4 study (`sim-study`).
    SimStudy,
    /// The Dynamixel servos of a real rig, or their emulator (`dynamixel`).
    Dynamixel,
    /// A real rig's recording gaze did not write (an MCAP of a ROS 1 bag), reprocessed:
    /// no rig and no ground truth in it (`recording`).
    Recording,
}

impl Backend {
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::SimStudy => "sim-study",
            Backend::Dynamixel => "dynamixel",
            Backend::Recording => "recording",
        }
    }
}

/// Writes what every recording starts with: the `gaze` metadata record (`run`, completed
/// with the tool's version, git revision and the experiment file), `gaze.config` (the
/// resolved configuration as JSON under `config.0`, and its layout's `version`), and the
/// source files as attachments.
pub fn write_run_header<T: serde::Serialize>(
    b: &mut RecorderBuilder,
    info: &Provenance,
    mut run: BTreeMap<String, String>,
    config: (&str, &T),
    sources: &[SourceFile],
) -> Result<(), RecordError> {
    run.insert("tool".to_string(), "gaze".to_string());
    run.insert("version".to_string(), info.tool_version.clone());
    run.insert("backend".to_string(), info.backend.as_str().to_string());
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
        BTreeMap::from([
            (config.0.to_string(), json),
            ("version".to_string(), CONFIG_VERSION.to_string()),
        ]),
    )?;
    for (name, entries) in &info.extra_metadata {
        b.metadata(name, entries.clone())?;
    }
    for source in sources {
        b.attach(
            &source.path.display().to_string(),
            "application/toml",
            source.text.as_bytes(),
        )?;
    }
    Ok(())
}
