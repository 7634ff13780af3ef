//! `gaze reprocess RUN.mcap --out NEW.mcap [--set tracker.KEY=VALUE …] [--experiment FILE]`:
//! the image front end and the stereo VO again on a rail recording's images, open loop,
//! into a new recording (`crate::reprocess`). The input is only read; the output must not
//! exist. An MCAP file converted from a ROS 1 bag is reprocessed too, with `--experiment`.

use std::path::PathBuf;

use anyhow::Context as _;

use super::{Context, Outcome, UsageError};
use crate::reprocess::{ReprocessOptions, reprocess};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The rail recording (read only): gaze's own, recorded with images.
    pub input: PathBuf,
    /// Where to write the reprocessed recording (must not exist).
    #[arg(long)]
    pub out: PathBuf,
    /// A perception setting changed from the run's, `tracker.KEY=VALUE` or `vo.KEY=VALUE`
    /// (a TOML value; a bare word is a string). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// The experiment file to use instead of the one attached to the recording (required
    /// for a recording gaze did not write: an MCAP converted from a ROS 1 bag).
    #[arg(long)]
    pub experiment: Option<PathBuf>,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
}

/// `KEY=VALUE` into a key and a TOML value (a bare word that is no TOML value a string).
fn setting(text: &str) -> Result<(String, toml::Value), UsageError> {
    let Some((key, value)) = text.split_once('=') else {
        return Err(UsageError(format!("--set {text}: expected KEY=VALUE")));
    };
    let (key, value) = (key.trim(), value.trim());
    if key.is_empty() || value.is_empty() {
        return Err(UsageError(format!("--set {text}: expected KEY=VALUE")));
    }
    let parsed = format!("v = {value}")
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"));
    let value = match parsed {
        Some(v) => v,
        None if value
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-') =>
        {
            toml::Value::String(value.to_string())
        }
        None => {
            return Err(UsageError(format!(
                "--set {text}: {value} is not a TOML value (quote a string)"
            )));
        }
    };
    Ok((key.to_string(), value))
}

pub fn run(_ctx: &Context, args: Args) -> anyhow::Result<Outcome> {
    let sets = args
        .sets
        .iter()
        .map(|s| setting(s))
        .collect::<Result<Vec<_>, _>>()?;
    let options = ReprocessOptions {
        sets,
        experiment: args.experiment.clone(),
    };
    let tool = (env!("CARGO_PKG_VERSION"), option_env!("GAZE_GIT_REVISION"));
    let report = match reprocess(&args.input, &args.out, &options, tool) {
        Ok(report) => report,
        Err(e) if e.is_bad_input() => {
            return Err(UsageError(crate::text::error_text(&e)).into());
        }
        Err(e) => {
            return Err(anyhow::Error::from(e))
                .with_context(|| format!("{}: cannot reprocess", args.input.display()));
        }
    };
    let (incomplete, without_images) = if report.foreign {
        (
            "it has no index (a truncated file?)",
            "images lack their partner of the same stamp",
        )
    } else {
        (
            "its recorder did not close it (an interrupted run)",
            "frames lack an image (dropped by the run's image budget)",
        )
    };
    if !report.input_complete {
        eprintln!(
            "gaze: warning: {}: {incomplete}: reprocessed what it holds",
            args.input.display()
        );
    }
    if report.frames_without_images > 0 {
        eprintln!(
            "gaze: warning: {}: {} {without_images}: not tracked",
            args.input.display(),
            report.frames_without_images
        );
    }
    if !report.topics_left_out.is_empty() {
        eprintln!(
            "gaze: warning: {}: topics this build does not record, left out: {}",
            args.input.display(),
            report.topics_left_out.join(", ")
        );
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let settings = if report.settings.is_empty() {
            "the run's settings".to_string()
        } else {
            report.settings.join(", ")
        };
        println!(
            "{} → {}: {} frames tracked with {settings}; the VO lost track {} times; {} messages copied, {} replaced",
            report.input.display(),
            report.output.display(),
            report.frames,
            report.tracking_lost,
            report.messages_copied,
            report.messages_replaced
        );
    }
    Ok(Outcome::Success)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_is_a_toml_value_or_a_bare_word() {
        assert_eq!(
            setting("tracker.window_px=9").unwrap(),
            ("tracker.window_px".to_string(), toml::Value::Integer(9))
        );
        assert_eq!(
            setting("tracker.stereo.min_zncc = 0.7").unwrap().1,
            toml::Value::Float(0.7)
        );
        assert_eq!(
            setting("tracker.fill_anywhere=false").unwrap().1,
            toml::Value::Boolean(false)
        );
        assert_eq!(
            setting("tracker.x=image").unwrap().1,
            toml::Value::String("image".to_string())
        );
        for bad in ["tracker.window_px", "=3", "tracker.x=", "tracker.x=[1,"] {
            assert!(setting(bad).is_err(), "{bad}");
        }
    }
}
