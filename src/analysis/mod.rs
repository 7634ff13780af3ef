//! Analysis: ground truth from the recordings ([`ground_truth`]: the base position from the
//! belt servo), and trajectory metrics ([`trajectory`]: TUM and EuRoC trajectories, and the
//! metrics the Python tool `evo` computes — association, Umeyama alignment, APE, RPE —
//! mirroring its semantics so that numbers from `gaze` and from `evo` can be compared
//! directly). Comparisons, plots and tables are to come. Reads recordings through
//! [`crate::record`]; never loads images for the metrics.

pub mod ground_truth;
pub mod trajectory;
