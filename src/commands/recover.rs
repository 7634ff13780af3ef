//! `gaze recover IN.mcap OUT.mcap`: rewrites a recording that has no summary (a crashed or
//! truncated run) into a new file with every recoverable message and a full index. The
//! input is only read; the output must not exist.

use std::path::PathBuf;

use super::{Context, Outcome, UsageError};
use crate::record::{RecordError, recover};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The damaged recording (read only).
    pub input: PathBuf,
    /// Where to write the rebuilt recording (must not exist).
    pub output: PathBuf,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let report = recover(&args.input, &args.output).map_err(|e| match e {
        RecordError::Exists { .. } => anyhow::Error::from(UsageError(e.to_string())),
        other => anyhow::Error::from(other).context("cannot recover the recording"),
    })?;
    if let Some(reason) = &report.stopped {
        eprintln!(
            "gaze: warning: {}: the scan stopped early: {reason}",
            args.input.display()
        );
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "{} → {}: {} messages on {} channels, {} metadata records, {} attachments",
            report.input.display(),
            report.output.display(),
            report.messages,
            report.channels,
            report.metadata,
            report.attachments
        );
    }
    Ok(Outcome::Success)
}
