//! Recording: every run goes to one MCAP file that Foxglove opens directly and that
//! `gaze analyze` reads back.
//!
//! - [`messages`] holds the message types: Foxglove's protobuf schemas for images,
//!   calibration, poses and transforms, and our own JSON-schema messages for the rest
//!   (docs/architecture.md §5). Each JSON channel carries the JSON Schema of its Rust type.
//! - [`writer`] is the [`Recorder`]: the control loop hands it encoded messages through a
//!   bounded queue and a writer thread does the disk work. Messages are grouped into chunks
//!   by [`Family`] (images apart from the small state topics), and every group is flushed
//!   every half second of log time, so a crash loses at most the last second.
//! - [`reader`] is the [`Recording`]: typed iteration by topic and time range through the
//!   chunk index, and a linear scan of every complete chunk when the file has no summary
//!   (crash, truncation). [`recover`] rewrites such a file with an index.
//!   A [`Tap`] gets a copy of every message as it is logged (the live view,
//!   `crate::live_view`, is one), never holding the loop or the file back.
//! - [`ros1`] reads the ROS 1 images and IMU samples of a recording gaze did not write
//!   (an MCAP converted from a ROS 1 bag), for `gaze reprocess`.
//!
//! Invariants: log times are nanoseconds since the start of the run (the run's clock, never
//! the wall clock); a file is created with `create_new`, so an earlier recording is never
//! overwritten; what has been flushed stays readable whatever happens later.

pub mod framing;
pub mod header;
pub mod messages;
pub mod reader;
pub mod ros1;
pub mod stats;
pub mod synthetic;
pub mod topics;
pub mod writer;

use std::path::PathBuf;

pub use reader::{ChannelInfo, Recording, RecordingInfo, TopicBatch, WriterInfo, recover};
pub use writer::{
    Channel, ChunkCompression, Overflow, PublishClock, Recorder, RecorderBuilder, RecorderOptions,
    RecorderReport, Tap, TapSource, WriterThread,
};

/// Which chunks a channel's messages go into. Readers of the state topics skip image chunks
/// through the chunk index, which works only if no chunk mixes the two.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Family {
    /// Small, high-rate topics that must never be dropped.
    State,
    /// Camera images: large; dropped first when the disk cannot keep up.
    Image,
}

impl Family {
    pub const ALL: [Family; 2] = [Family::State, Family::Image];

    /// The value of the channel metadata key `FAMILY_KEY`.
    pub fn as_str(self) -> &'static str {
        match self {
            Family::State => "state",
            Family::Image => "image",
        }
    }

    pub fn parse(s: &str) -> Option<Family> {
        match s {
            "state" => Some(Family::State),
            "image" => Some(Family::Image),
            _ => None,
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Channel metadata key that records a channel's [`Family`], so that `gaze recover` can
/// rebuild the same chunk grouping.
pub(crate) const FAMILY_KEY: &str = "gaze.family";

/// Name of the metadata record the recorder writes last, with the run's drop counts.
pub const SUMMARY_METADATA: &str = "gaze.recording";

#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("{path}: cannot create the recording: {source}")]
    Create {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: already exists; a recording is never overwritten")]
    Exists { path: PathBuf },
    #[error("{path}: cannot open: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: is a directory, not a recording")]
    Directory { path: PathBuf },
    #[error("{path}: the file is empty")]
    Empty { path: PathBuf },
    #[error("{path}: not an MCAP file (the first bytes are not the MCAP magic)")]
    NotMcap { path: PathBuf },
    /// Not a `#[source]`: the message carries the mcap error's first line, cleaned (its
    /// full text can hold a backtrace with terminal escapes).
    #[error("{path}: {}", writer::mcap_reason(error))]
    Mcap {
        path: PathBuf,
        error: mcap::McapError,
    },
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    /// A record of the file is broken (a CRC or decompression failure, a malformed record):
    /// the file's fault.
    #[error("{path}: corrupt recording: {reason}")]
    Corrupt { path: PathBuf, reason: String },
    #[error("{path}: no complete record after the header: nothing could be recovered ({reason})")]
    NothingRecovered { path: PathBuf, reason: String },
    #[error("{path}: topic {topic}: {reason}")]
    Topic {
        path: PathBuf,
        topic: String,
        reason: String,
    },
    #[error("{path}: topic {topic}: message at {log_time_ns} ns: cannot decode: {reason}")]
    Decode {
        path: PathBuf,
        topic: String,
        log_time_ns: u64,
        reason: String,
    },
    #[error("topic {topic}: cannot encode: {reason}")]
    Encode { topic: String, reason: String },
    #[error("{path}: the writer thread stopped: {reason}")]
    WriterStopped { path: PathBuf, reason: String },
    /// The tap (the live view) refused a channel.
    #[error(transparent)]
    Tap(Box<dyn std::error::Error + Send + Sync>),
}

impl RecordError {
    /// The file given is not a usable recording (as opposed to a failure while working).
    pub fn is_bad_input(&self) -> bool {
        match self {
            RecordError::Empty { .. }
            | RecordError::NotMcap { .. }
            | RecordError::Corrupt { .. }
            | RecordError::Directory { .. }
            | RecordError::NothingRecovered { .. }
            | RecordError::Exists { .. }
            | RecordError::Topic { .. }
            | RecordError::Decode { .. } => true,
            RecordError::Open { source, .. } => source.kind() == std::io::ErrorKind::NotFound,
            _ => false,
        }
    }
}
