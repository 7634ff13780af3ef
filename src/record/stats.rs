//! Summary statistics of what a recording holds, shared by the run's own summary (as it
//! runs) and by its analysis (read back from the file), so that the two say the same thing
//! the same way.

use serde::{Deserialize, Serialize};

/// Percentiles of a sample: linear interpolation between order statistics (numpy's
/// default), over the finite values.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
    pub samples: usize,
}

impl Percentiles {
    /// `None` when no value is finite.
    pub fn of(values: impl IntoIterator<Item = f64>) -> Option<Percentiles> {
        let mut sorted: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
        if sorted.is_empty() {
            return None;
        }
        sorted.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let x = q * (sorted.len() - 1) as f64;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            sorted[lo] + (sorted[hi] - sorted[lo]) * (x - lo as f64)
        };
        Some(Percentiles {
            p50: at(0.5),
            p95: at(0.95),
            max: sorted[sorted.len() - 1],
            samples: sorted.len(),
        })
    }
}

/// How many of the `previous` frame's track ids are gone from the `current` one: the
/// tracks that ended (a frame holds at most a few dozen, so a scan is the fastest).
pub fn tracks_ended(previous: &[u64], current: &[u64]) -> usize {
    previous.iter().filter(|id| !current.contains(id)).count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_interpolate_between_order_statistics() {
        let p = Percentiles::of([4.0, 1.0, 3.0, 2.0, f64::NAN, 5.0]).unwrap();
        assert_eq!((p.p50, p.max, p.samples), (3.0, 5.0, 5));
        // 0.95 × 4 = 3.8: between 4 and 5.
        assert!((p.p95 - 4.8).abs() < 1e-12);
        assert_eq!(Percentiles::of([f64::NAN]), None);
        assert_eq!(Percentiles::of([]), None);
    }

    #[test]
    fn an_ended_track_is_one_that_was_there_and_is_not_any_more() {
        assert_eq!(tracks_ended(&[1, 2, 3], &[3, 4, 1]), 1);
        assert_eq!(tracks_ended(&[], &[1]), 0);
        assert_eq!(tracks_ended(&[5, 6], &[]), 2);
    }
}
