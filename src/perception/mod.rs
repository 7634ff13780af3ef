//! What the VO sees and estimates: the camera model, the feature tracker, the IMU, image
//! rendering and the stereo VO estimator. Pure models: time, poses and random generators
//! are passed in.

pub mod camera;
pub mod imu;
pub mod render;
pub mod tracker;
pub mod vo;
