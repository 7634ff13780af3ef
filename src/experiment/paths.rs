//! The camera's path so far, for Foxglove's 3D panel (`/vo/path`, `/ground_truth/path`): a
//! `foxglove.PosesInFrame` in `world`, which the panel draws as a line (its "Line" type).
//! Studio 1.48 keeps no history of a pose topic, so the path is recorded as a whole.
//!
//! A pose is kept every `KEEP_EVERY` frames and the path is logged every `LOG_EVERY`
//! frames; when it holds `MAX_POSES`, every other pose goes (the path keeps its whole
//! length at half the density). So a message stays below ~40 KB however long the run,
//! and the recording grows linearly with it.

use nalgebra::Isometry3;

use crate::record::messages::{Pose, PosesInFrame, Quaternion, Vector3, timestamp};

/// Every 5th frame: 4 poses per second at 20 Hz.
pub(crate) const KEEP_EVERY: u64 = 5;
/// Every 20th frame: once per second at 20 Hz.
pub(crate) const LOG_EVERY: u64 = 20;
pub(crate) const MAX_POSES: usize = 512;

/// One path being built.
#[derive(Debug)]
pub(crate) struct PathHistory {
    poses: Vec<Pose>,
    /// Keep one pose in `stride` kept-frame slots (doubled at each thinning).
    stride: u64,
    kept: u64,
}

impl Default for PathHistory {
    fn default() -> PathHistory {
        PathHistory::new()
    }
}

impl PathHistory {
    pub fn new() -> PathHistory {
        PathHistory {
            poses: Vec::new(),
            stride: 1,
            kept: 0,
        }
    }

    /// Adds frame `index`'s pose; returns the path to log (stamped `stamp_ns`) when one is
    /// due.
    pub fn frame(
        &mut self,
        stamp_ns: u64,
        index: u64,
        world_from_camera: &Isometry3<f64>,
    ) -> Option<PosesInFrame> {
        if index.is_multiple_of(KEEP_EVERY) {
            if self.kept.is_multiple_of(self.stride) {
                self.poses.push(pose(world_from_camera));
            }
            self.kept += 1;
            if self.poses.len() >= MAX_POSES {
                self.poses = self.poses.iter().step_by(2).cloned().collect();
                self.stride *= 2;
            }
        }
        index.is_multiple_of(LOG_EVERY).then(|| PosesInFrame {
            timestamp: Some(timestamp(stamp_ns)),
            frame_id: "world".to_string(),
            poses: self.poses.clone(),
        })
    }
}

fn pose(world_from_camera: &Isometry3<f64>) -> Pose {
    let t = world_from_camera.translation.vector;
    let q = world_from_camera.rotation.quaternion();
    Pose {
        position: Some(Vector3 {
            x: t.x,
            y: t.y,
            z: t.z,
        }),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(x: f64) -> Isometry3<f64> {
        Isometry3::translation(x, 0.0, 0.5)
    }

    #[test]
    fn the_path_is_logged_once_per_second_with_four_poses_per_second() {
        let mut path = PathHistory::new();
        let logged: Vec<(u64, usize, f64)> = (0..=60u64)
            .filter_map(|i| {
                let p = path.frame(i * 50_000_000, i, &at(i as f64))?;
                let last = p.poses.last().unwrap().position.unwrap().x;
                Some((i, p.poses.len(), last))
            })
            .collect();
        assert_eq!(
            logged,
            [(0, 1, 0.0), (20, 5, 20.0), (40, 9, 40.0), (60, 13, 60.0)]
        );
    }

    #[test]
    fn a_long_run_keeps_its_whole_path_at_a_bounded_size() {
        let mut path = PathHistory::new();
        let mut last = None;
        let frames = 20 * 3600; // an hour at 20 Hz
        for i in 0..frames {
            if let Some(p) = path.frame(i * 50_000_000, i, &at(i as f64)) {
                assert!(p.poses.len() <= MAX_POSES, "{}", p.poses.len());
                last = Some(p);
            }
        }
        let last = last.unwrap();
        let xs: Vec<f64> = last.poses.iter().map(|p| p.position.unwrap().x).collect();
        assert_eq!(xs[0], 0.0, "the start is kept");
        assert!(xs.windows(2).all(|w| w[0] < w[1]), "in order");
        let end = (frames - 1) as f64;
        assert!(
            end - xs.last().unwrap() < 2000.0,
            "reaches near the end: {xs:?}"
        );
        assert!(last.poses.len() > MAX_POSES / 4, "{}", last.poses.len());
    }
}
