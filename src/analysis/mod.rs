//! Analysis: ground truth from the recordings, and (to come) trajectory metrics,
//! comparisons, plots and tables. Reads recordings through [`crate::record`]; never loads
//! images for the metrics.

pub mod ground_truth;
