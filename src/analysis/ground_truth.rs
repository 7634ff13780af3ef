//! Ground truth from the belt servo (report §5.2): the base position along the rail from
//! the belt servo's multi-turn present position, the pulley diameter and the encoder's
//! ticks per revolution, zero at the first status, positive in the direction of the first
//! stroke (world +x; the rig's convention: increasing ticks drive the cart toward +x).
//!
//! Resolution: one tick is `π d_p / ticks_per_rev` of belt (29 µm for the shipped rig), and
//! the reading is the nearest tick, so the position is within half of that of the truth.

use crate::record::messages::ServoStatus;
use crate::record::reader::Stamped;
use crate::record::{RecordError, Recording};

#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    #[error(transparent)]
    Record(#[from] RecordError),
    #[error(
        "{path}: no /servo/belt messages: the ground truth needs the belt servo's status (was the run recorded by gaze on a rail rig?)"
    )]
    NoBelt { path: String },
    #[error(
        "{path}: metadata gaze.{key} {}; it is needed to turn belt ticks into metres",
        describe(value)
    )]
    Metadata {
        path: String,
        key: &'static str,
        value: Option<String>,
    },
}

/// "is missing", or "= "…" is not valid" with the value escaped (it comes from the file).
fn describe(value: &Option<String>) -> String {
    match value {
        None => "is missing".to_string(),
        Some(v) => format!("= \"{}\" is not valid", v.escape_default()),
    }
}

/// The base position at one belt status.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePosition {
    pub stamp_ns: u64,
    /// Along the rail from the start, m.
    pub position_m: f64,
}

/// The belt's geometry as the recording states it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Belt {
    pub pulley_diameter_m: f64,
    pub ticks_per_rev: f64,
    /// +1 when the belt servo's ticks count along the base's +x, −1 when against it.
    pub direction: f64,
}

impl Belt {
    pub fn metres_per_tick(&self) -> f64 {
        crate::profile::metres_per_tick(self.pulley_diameter_m, self.ticks_per_rev)
    }

    /// Reads the belt's geometry from the recording's `gaze` metadata.
    pub fn from_recording(recording: &Recording) -> Result<Belt, GroundTruthError> {
        let path = recording.path().display().to_string();
        let get = |key: &'static str| -> Result<f64, GroundTruthError> {
            let value = recording
                .metadata()
                .get(crate::record::header::RUN_METADATA)
                .and_then(|m| m.get(key))
                .cloned();
            value
                .as_deref()
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or(GroundTruthError::Metadata {
                    path: path.clone(),
                    key,
                    value,
                })
        };
        // Recordings made before the key existed came from rigs whose belt counted along
        // +x (the simulated rig, and the shipped hardware profile).
        let direction_text = recording
            .metadata()
            .get(crate::record::header::RUN_METADATA)
            .and_then(|m| m.get("belt_direction"))
            .cloned();
        let direction = match direction_text.as_deref() {
            None => 1.0,
            Some("1") => 1.0,
            Some("-1") => -1.0,
            Some(_) => {
                return Err(GroundTruthError::Metadata {
                    path,
                    key: "belt_direction",
                    value: direction_text,
                });
            }
        };
        Ok(Belt {
            pulley_diameter_m: get("pulley_diameter_m")?,
            ticks_per_rev: get("ticks_per_rev")?,
            direction,
        })
    }
}

/// The base position along the rail at every belt status of the recording.
pub fn base_positions(recording: &mut Recording) -> Result<Vec<BasePosition>, GroundTruthError> {
    let belt = Belt::from_recording(recording)?;
    let statuses = recording.read_topic(crate::record::topics::SERVO_BELT, 0..u64::MAX)?;
    if statuses.is_empty() {
        return Err(GroundTruthError::NoBelt {
            path: recording.path().display().to_string(),
        });
    }
    Ok(positions_from_statuses(&belt, &statuses))
}

/// The base position at each of `statuses` (the belt servo's, in log-time order), zero at
/// the first.
pub(crate) fn positions_from_statuses(
    belt: &Belt,
    statuses: &[Stamped<ServoStatus>],
) -> Vec<BasePosition> {
    let Some(first) = statuses.first() else {
        return Vec::new();
    };
    let ticks_at_start = first.message.present_position_ticks;
    statuses
        .iter()
        .map(|s| BasePosition {
            stamp_ns: s.log_time_ns,
            position_m: belt.direction
                * (s.message.present_position_ticks - ticks_at_start) as f64
                * belt.metres_per_tick(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_of_the_shipped_belt_is_29_micrometres() {
        let belt = Belt {
            pulley_diameter_m: 0.0382,
            ticks_per_rev: 4096.0,
            direction: 1.0,
        };
        assert!((belt.metres_per_tick() - 2.9299e-5).abs() < 1e-9);
    }

    #[test]
    fn a_belt_counting_against_x_gives_positions_along_x() {
        let statuses: Vec<Stamped<ServoStatus>> = [5000, 4000, 3000]
            .iter()
            .enumerate()
            .map(|(k, ticks)| Stamped {
                log_time_ns: k as u64 * 50_000_000,
                message: ServoStatus {
                    present_position_ticks: *ticks,
                    ..ServoStatus::default()
                },
            })
            .collect();
        let belt = |direction| Belt {
            pulley_diameter_m: 0.0382,
            ticks_per_rev: 4096.0,
            direction,
        };
        let along = positions_from_statuses(&belt(-1.0), &statuses);
        let against = positions_from_statuses(&belt(1.0), &statuses);
        let tick = belt(1.0).metres_per_tick();
        assert!((along[2].position_m - 2000.0 * tick).abs() < 1e-12);
        assert!((against[2].position_m + 2000.0 * tick).abs() < 1e-12);
    }
}
