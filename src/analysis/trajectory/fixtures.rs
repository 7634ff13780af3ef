//! Test fixtures shared by the trajectory unit tests: poses from position and axis-angle,
//! a winding reference at 10 Hz, stamped trajectories and pose maps. Units: seconds,
//! metres, radians.

use nalgebra::{Isometry3, Vector3};

use super::Trajectory;

pub(super) fn pose(position: [f64; 3], axis_angle: [f64; 3]) -> Isometry3<f64> {
    Isometry3::new(Vector3::from(position), Vector3::from(axis_angle))
}

/// A reference that turns and climbs, with stamps at 10 Hz.
pub(super) fn winding_reference(n: usize) -> Trajectory {
    let stamps_s = (0..n).map(|i| i as f64 * 0.1).collect();
    let poses = (0..n)
        .map(|i| {
            let t = i as f64 * 0.1;
            pose(
                [
                    3.0 * t.cos(),
                    2.0 * (0.7 * t).sin(),
                    0.3 * t + 0.2 * (1.3 * t).sin(),
                ],
                [0.1 * t.sin(), 0.05 * t, 0.4 * t],
            )
        })
        .collect();
    Trajectory { stamps_s, poses }
}

pub(super) fn with_poses(
    trajectory: &Trajectory,
    f: impl Fn(&Isometry3<f64>) -> Isometry3<f64>,
) -> Trajectory {
    Trajectory {
        stamps_s: trajectory.stamps_s.clone(),
        poses: trajectory.poses.iter().map(f).collect(),
    }
}

pub(super) fn stamped(stamps_s: &[f64]) -> Trajectory {
    Trajectory {
        stamps_s: stamps_s.to_vec(),
        poses: stamps_s
            .iter()
            .map(|&s| pose([s, 0.0, 0.0], [0.0; 3]))
            .collect(),
    }
}
