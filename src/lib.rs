//! gaze: perception-aware visual odometry experiments. A virtual mass-spring-damper model,
//! pulled by the features the VO tracks, steers a pan-tilt stereo camera toward
//! feature-rich regions (the report in `shared/reference`, chapters 3–5; `DESIGN.md`).
//!
//! Rooms: [`geometry`] (screw theory, the pan-tilt chain), [`config`] (TOML files into
//! validated configuration), [`controller`] (the virtual model), [`scene`] (feature sets),
//! [`study`] (the report's chapter-4 studies), [`record`] (MCAP recordings), [`rig`] (the
//! rail profile and servo models), [`perception`] (camera, tracker, IMU, VO), [`analysis`]
//! (ground truth, trajectory metrics computed as evo computes them) and [`commands`] (one
//! file per subcommand).
//! Nothing below `commands` reads the wall clock or the environment: time and seeds are
//! passed in, so the same seed gives the same run.

pub mod analysis;
pub mod commands;
pub mod config;
pub mod controller;
pub mod experiment;
pub mod geometry;
pub mod perception;
pub mod record;
pub mod rig;
pub mod scene;
pub mod study;
