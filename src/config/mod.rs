//! Configuration: experiment, sweep and rig-profile files (TOML) parsed into raw structs that
//! mirror the file (`deny_unknown_fields`), then validated into the typed configuration the
//! rest of the library uses — the rig types of [`crate::profile`], the experiments of
//! [`crate::experiment`] and [`crate::study`]. This room only reads files; no domain room
//! imports it.
//!
//! Invariants of a validated configuration: every number is finite and in range, every
//! vector that must be a direction is a unit vector, and the profile's joint axes are the
//! camera's x and y axes at zero configuration (the report's physical experiment was lost
//! to a mounting that did not follow the chosen convention, §5.2.1; we check it instead).
//! Errors name the file, the field path and the offending value. Units: SI and radians,
//! except where a field name says `_deg`.

mod experiment;
mod kalibr;
mod profile;
mod rail;
mod sweep;

pub use experiment::{load_experiment, parse_experiment};
pub use kalibr::{parse_kalibr, profile_from_kalibr};
pub use profile::{load_profile, parse_profile};
pub use rail::{
    is_rail_experiment, load_rail_experiment, parse_rail_experiment, parse_rail_experiment_with,
};
pub(crate) use sweep::with_keys;
pub use sweep::{Cell, MAX_RUNS, Sweep, cell_settings, load_sweep, parse_sweep};

use std::path::{Path, PathBuf};

/// A configuration error: which file, which field, what value, and why.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{file}: cannot read")]
    Read {
        file: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: {field} = {value}: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        value: String,
        reason: String,
    },
    #[error("{file}: {field}: {reason}")]
    Missing {
        file: PathBuf,
        field: String,
        reason: String,
    },
}

/// Loads the profile an experiment file names in `rig.profile`: a profile that cannot be read
/// is an error of the experiment's field (which file asked for it, and as what), not only of
/// a path the user never typed.
pub(crate) fn load_named_profile(
    experiment: &Path,
    named: &str,
) -> Result<crate::profile::RigProfile, ConfigError> {
    let path = relative_to(experiment, named);
    profile::load_profile(&path).map_err(|e| match e {
        ConfigError::Read { source, .. } => ConfigError::Invalid {
            file: experiment.to_path_buf(),
            field: "rig.profile".to_string(),
            value: format!("{named:?}"),
            reason: format!("cannot read {}: {source}", path.display()),
        },
        other => other,
    })
}

/// The largest configuration file read: ours are a few kB; a device (`/dev/zero`) or a
/// mistaken path to a recording would otherwise be read until memory runs out.
const MAX_CONFIG_BYTES: u64 = 16 << 20;

/// Reads a file, mapping failure to [`ConfigError::Read`]. Only a regular file of at most
/// 16 MiB is read.
pub fn read(path: &Path) -> Result<String, ConfigError> {
    let fail = |source| ConfigError::Read {
        file: path.to_path_buf(),
        source,
    };
    let metadata = std::fs::metadata(path).map_err(fail)?;
    if !metadata.is_file() {
        return Err(fail(std::io::Error::other("not a regular file")));
    }
    if metadata.len() > MAX_CONFIG_BYTES {
        let why = format!(
            "{} bytes: more than a configuration file holds (16 MiB)",
            metadata.len()
        );
        return Err(fail(std::io::Error::other(why)));
    }
    std::fs::read_to_string(path).map_err(fail)
}

/// Parses TOML into a raw struct. The `toml` error already names the line, column and key
/// (for unknown fields: the field and the ones expected).
pub(crate) fn parse_toml<T: serde::de::DeserializeOwned>(
    file: &Path,
    text: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| ConfigError::Parse {
        file: file.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })
}

/// Validation helper bound to one file, so that checks read as one line each.
pub(crate) struct Checker<'a> {
    pub file: &'a Path,
}

impl Checker<'_> {
    pub fn invalid(&self, field: &str, value: impl std::fmt::Display, reason: &str) -> ConfigError {
        ConfigError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    pub fn missing(&self, field: &str, reason: &str) -> ConfigError {
        ConfigError::Missing {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            reason: reason.to_string(),
        }
    }

    pub fn finite(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() {
            Ok(v)
        } else {
            Err(self.invalid(field, v, "must be a finite number"))
        }
    }

    pub fn positive(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(field, v, "must be a positive number"))
        }
    }

    pub(crate) fn non_negative(&self, field: &str, v: f64) -> Result<f64, ConfigError> {
        if v.is_finite() && v >= 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(field, v, "must be zero or positive"))
        }
    }

    /// A number in `range` (finite); `why` says where the bound comes from.
    pub fn within(
        &self,
        field: &str,
        v: f64,
        range: std::ops::RangeInclusive<f64>,
        why: &str,
    ) -> Result<f64, ConfigError> {
        if range.contains(&v) {
            Ok(v)
        } else {
            let reason = format!(
                "must be between {} and {} ({why})",
                range.start(),
                range.end()
            );
            Err(self.invalid(field, v, &reason))
        }
    }

    /// A positive number of at most `max`; `why` says where the bound comes from.
    pub(crate) fn positive_at_most(
        &self,
        field: &str,
        v: f64,
        max: f64,
        why: &str,
    ) -> Result<f64, ConfigError> {
        let v = self.positive(field, v)?;
        if v <= max {
            Ok(v)
        } else {
            Err(self.invalid(field, v, &format!("must be at most {max} ({why})")))
        }
    }

    /// A count of at most `max`; `why` says where the bound comes from.
    pub(crate) fn at_most(
        &self,
        field: &str,
        v: usize,
        max: usize,
        why: &str,
    ) -> Result<usize, ConfigError> {
        if v <= max {
            Ok(v)
        } else {
            Err(self.invalid(field, v, &format!("must be at most {max} ({why})")))
        }
    }

    pub(crate) fn positive_each<const N: usize>(
        &self,
        field: &str,
        v: [f64; N],
    ) -> Result<[f64; N], ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.positive(&format!("{field}[{i}]"), *x)?;
        }
        Ok(v)
    }

    pub(crate) fn finite_each<const N: usize>(
        &self,
        field: &str,
        v: [f64; N],
    ) -> Result<[f64; N], ConfigError> {
        for (i, x) in v.iter().enumerate() {
            self.finite(&format!("{field}[{i}]"), *x)?;
        }
        Ok(v)
    }

    /// A direction: finite, non-zero; returned normalised.
    pub fn direction(
        &self,
        field: &str,
        v: [f64; 3],
    ) -> Result<nalgebra::Unit<nalgebra::Vector3<f64>>, ConfigError> {
        let v = nalgebra::Vector3::from(self.finite_each(field, v)?);
        nalgebra::Unit::try_new(v, 1e-9)
            .ok_or_else(|| self.invalid(field, format!("{v:?}"), "must be a non-zero direction"))
    }
}

/// Resolves `reference` relative to the directory of `file` (as a shell user expects of a
/// path written inside a file).
pub(crate) fn relative_to(file: &Path, reference: &str) -> PathBuf {
    let r = Path::new(reference);
    if r.is_absolute() {
        r.to_path_buf()
    } else {
        file.parent().unwrap_or(Path::new(".")).join(r)
    }
}
