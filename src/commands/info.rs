//! `gaze info FILE.mcap`: what a recording holds — topics with schemas, message counts and
//! rates, duration, dropped images, metadata and attachments; `--json` prints the same as
//! one JSON document. A file without a summary (a crashed or cut run) is read by a linear
//! scan and the warning on stderr says how much was recovered; that is not an error. The
//! writer is named from the MCAP header; whether the recorder closed the file is said only
//! of files gaze's own recorder wrote (a ROS 2 bag has no gaze closing record to miss).

use std::path::PathBuf;

use anyhow::Context as _;

use super::{Context, Outcome};
use crate::record::{Recording, RecordingInfo};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The recording.
    pub file: PathBuf,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let mut recording = Recording::open(&args.file).context("cannot read the recording")?;
    if let Some(warning) = recording.warning() {
        eprintln!("gaze: warning: {warning}");
    }
    let info = recording
        .info()
        .context("cannot read the recording's events")?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info)?);
    } else {
        print_info(&info);
    }
    Ok(Outcome::Success)
}

/// A header's library as written, or a word for an empty one.
fn library_name(library: &str) -> &str {
    if library.is_empty() {
        "an unnamed library"
    } else {
        library
    }
}

fn print_info(info: &RecordingInfo) {
    // gaze's closing record is gaze's own: a file another writer made is not faulted for
    // lacking it.
    let status = match (info.indexed, info.complete) {
        (true, Some(true)) => "complete, indexed",
        (true, Some(false)) => "indexed, but the recorder did not close it",
        (true, None) => "indexed",
        (false, _) => "no summary: read by a linear scan (gaze recover rebuilds the index)",
    };
    let writer = match &info.writer {
        Some(w) if w.profile.is_empty() => format!("{} (no profile)", library_name(&w.library)),
        Some(w) => format!("{} (profile {})", library_name(&w.library), w.profile),
        None => "unknown (no readable MCAP header)".to_string(),
    };
    println!("file:        {}", info.path.display());
    println!("writer:      {writer}");
    println!("status:      {status}");
    if let Some(chunks) = info.chunks {
        println!("chunks:      {chunks}");
    }
    println!(
        "duration:    {:.3} s ({:.3} s → {:.3} s)",
        info.duration_s,
        info.start_ns as f64 * 1e-9,
        info.end_ns as f64 * 1e-9
    );
    println!("messages:    {}", info.messages);
    // Dropped images are counted in gaze's own /events; another writer's file has no such
    // count to lack.
    match info.images_dropped {
        Some(n) => println!("dropped:     {n} images"),
        None if info.writer.as_ref().is_some_and(|w| w.is_gaze()) => {
            println!("dropped:     unknown (no /events topic)")
        }
        None => {}
    }
    println!("topics:");
    let width = info.topics.iter().map(|t| t.topic.len()).max().unwrap_or(0);
    for t in &info.topics {
        let rate = t.rate_hz.map_or("-".to_string(), |r| format!("{r:.1} Hz"));
        println!(
            "  {:width$}  {:>8} msgs  {:>10}  {:5}  {} ({})",
            t.topic,
            t.messages,
            rate,
            t.family.as_str(),
            t.schema.as_deref().unwrap_or("(no schema)"),
            t.message_encoding,
        );
    }
    println!("metadata:");
    for (name, entries) in &info.metadata {
        let shown: Vec<String> = entries
            .iter()
            .map(|(k, v)| {
                if v.chars().count() > 60 {
                    format!("{k}=({} bytes)", v.len())
                } else {
                    format!("{k}={v}")
                }
            })
            .collect();
        println!("  {name}: {}", shown.join(", "));
    }
    println!("attachments:");
    for a in &info.attachments {
        println!("  {} ({}, {} bytes)", a.name, a.media_type, a.size_bytes);
    }
}
