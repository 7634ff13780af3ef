//! `gaze check-rig`: moves each joint of a powered rig a small step and back, and reports
//! what the encoders saw against what the profile's conventions predict, so that a wrong
//! servo id, direction, zero offset or mounting is caught before a run (the report's rail
//! experiment was lost to a mounting that did not follow the chosen convention, §5.2.1).
//!
//! The check drives any [`Rig`] through the same four calls as the control loop, at the
//! camera's control rate, so it runs on the Dynamixel rig and, in tests, on a simulated one.
//! For each pan/tilt joint: step `joint_step_rad` in the profile's positive sense (negative
//! when the positive step would leave the joint's limits), hold `settle_s`, read, return,
//! hold, read. For the belt: drive `belt_step_m` forward at `belt_speed_m_s`, stop, hold,
//! read, and drive back the same way.
//!
//! What the encoders can and cannot tell: they confirm that the servo with the profile's id
//! answers, moves, reaches the commanded angle (a blocked joint, a wrong model or
//! resolution, or limits that clip the step fail here) and that the other joint stays put.
//! They cannot tell whether the positive sense the profile gives a joint is the physical
//! one: the encoder agrees with whatever it was told. That part is for the eyes (each step
//! says which way the optical axis, or the cart, should go) — or for live perception (the
//! ROS bridge's IMU), never for the hardware-in-the-loop camera, which looks through these
//! same encoders.
//!
//! Units: rad, m, s; joint angles in the profile's joint convention.

use nalgebra::Vector3;
use serde::Serialize;

use super::{Rig, RigError, RigPose};
use crate::profile::{RigProfile, ServoRole};

/// How far and how slowly to move.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CheckOptions {
    pub joint_step_rad: f64,
    pub belt_step_m: f64,
    pub belt_speed_m_s: f64,
    /// The hold after each move before the reading.
    pub settle_s: f64,
    /// A joint has reached its goal when the reading is this close, rad.
    pub joint_tolerance_rad: f64,
    /// The belt's reading may differ from the commanded step by this share of it.
    pub belt_tolerance: f64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions {
            joint_step_rad: 5f64.to_radians(),
            belt_step_m: 0.02,
            belt_speed_m_s: 0.02,
            settle_s: 1.0,
            // About 6 ticks of a 4096-tick encoder: backlash and the position P gain's
            // residual stay inside it, a step that was clipped or blocked does not.
            joint_tolerance_rad: 0.5f64.to_radians(),
            // The belt runs open-loop in velocity mode: its ramps lose or add a little.
            belt_tolerance: 0.25,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum CheckError {
    #[error("rig: {0}")]
    Rig(#[from] RigError),
    #[error("the profile describes no rail rig (no [belt] and [mount])")]
    NotARailRig,
    #[error("check option {field} = {value}: must be positive and finite")]
    InvalidOption { field: &'static str, value: f64 },
}

/// An IMU on the camera, for checking the directions the encoders cannot: what it saw
/// turn between [`RotationSense::start`] and [`RotationSense::rotation`].
pub trait RotationSense {
    /// Forgets everything so far and starts integrating.
    fn start(&mut self);
    /// The rotation integrated since `start`, as a rotation vector in the IMU frame (rad),
    /// and the number of samples it came from.
    fn rotation(&mut self) -> (Vector3<f64>, usize);
}

/// What the IMU saw of one joint move, against what the profile predicts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ImuCheck {
    /// Integrated rotation, IMU frame, rad.
    pub seen_rad: [f64; 3],
    /// The profile's prediction: the camera's rotation through the chain, in the IMU frame.
    pub expected_rad: [f64; 3],
    /// cos of the angle between the two (1: the same way, −1: the opposite way).
    pub agreement: f64,
    pub samples: usize,
}

/// One move and what was seen.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MoveCheck {
    pub role: &'static str,
    pub servo_id: Option<u8>,
    /// "out" (the step) or "back" (the return).
    pub leg: &'static str,
    /// In the joint's convention: rad for pan and tilt, m of base travel for the belt.
    pub commanded: f64,
    pub seen: f64,
    /// The servo's own encoder change, ticks (direction × joint change / tick size).
    pub servo_ticks: Option<i64>,
    /// How far the other joint moved meanwhile, rad (joints only).
    pub other_joint_rad: Option<f64>,
    pub passed: bool,
    /// What a person watching should have seen.
    pub expected_motion: String,
    /// Why it failed, if it did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
    /// With an IMU: what it saw turn (pan and tilt moves).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub imu: Option<ImuCheck>,
}

/// The whole check.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RigCheck {
    pub moves: Vec<MoveCheck>,
    pub passed: bool,
}

/// Runs the check on `rig` (started, torque on, at rest). `progress` hears each move.
pub fn check_rig(
    rig: &mut dyn Rig,
    profile: &RigProfile,
    options: &CheckOptions,
    progress: &mut dyn FnMut(&MoveCheck),
) -> Result<RigCheck, CheckError> {
    check_rig_with(rig, profile, options, None, progress)
}

/// [`check_rig`], and with `imu` (the live IMU on the camera, whose frame is the profile's
/// `[live] imu_from_cam0` away from `cam0`) each pan/tilt move is also checked against what
/// the IMU saw turn: the check that catches a joint whose positive sense, axis or mounting
/// differs from the profile's, which the encoders cannot.
pub fn check_rig_with(
    rig: &mut dyn Rig,
    profile: &RigProfile,
    options: &CheckOptions,
    mut imu: Option<&mut dyn RotationSense>,
    progress: &mut dyn FnMut(&MoveCheck),
) -> Result<RigCheck, CheckError> {
    for (field, value) in [
        ("joint_step_rad", options.joint_step_rad),
        ("belt_step_m", options.belt_step_m),
        ("belt_speed_m_s", options.belt_speed_m_s),
        ("settle_s", options.settle_s),
        ("joint_tolerance_rad", options.joint_tolerance_rad),
        ("belt_tolerance", options.belt_tolerance),
    ] {
        if !(value.is_finite() && value > 0.0) {
            return Err(CheckError::InvalidOption { field, value });
        }
    }
    let rail = profile.rail.ok_or(CheckError::NotARailRig)?;
    let period_ns = (1e9 / rail.stereo.rate_hz).round() as u64;
    let mut driver = Driver {
        rig,
        t_ns: 0,
        period_ns,
    };
    driver.rig.status()?;
    let start = driver.rig.pose();
    let mut moves = Vec::new();
    for k in 0..2 {
        check_joint(
            &mut driver,
            profile,
            options,
            k,
            &start,
            imu.as_deref_mut(),
            &mut |m| {
                progress(&m);
                moves.push(m);
            },
        )?;
    }
    check_belt(&mut driver, profile, options, &start, &mut |m| {
        progress(&m);
        moves.push(m);
    })?;
    let passed = moves.iter().all(|m| m.passed);
    Ok(RigCheck { moves, passed })
}

/// Moves joint `k` by the step and back from `start`, checking each leg.
fn check_joint<'s>(
    driver: &mut Driver<'_>,
    profile: &RigProfile,
    options: &CheckOptions,
    k: usize,
    start: &RigPose,
    mut imu: Option<&mut (dyn RotationSense + 's)>,
    done: &mut dyn FnMut(MoveCheck),
) -> Result<(), CheckError> {
    let joint = &profile.pan_tilt.joints[k];
    let role = match joint.role {
        crate::controller::JointRole::Pan => ServoRole::Pan,
        crate::controller::JointRole::Tilt => ServoRole::Tilt,
    };
    let servo = profile.servo_bus.as_ref().and_then(|b| b.by_role(role));
    let [lo, hi] = joint.limits_rad;
    let q0 = start.q_rad;
    let step = if q0[k] + options.joint_step_rad <= hi {
        options.joint_step_rad
    } else if q0[k] - options.joint_step_rad >= lo {
        -options.joint_step_rad
    } else {
        // A joint range narrower than the step: half the range, towards the middle.
        0.5 * (hi - lo) * if q0[k] < 0.5 * (lo + hi) { 1.0 } else { -1.0 }
    };
    for (leg, from, to) in [("out", q0[k], q0[k] + step), ("back", q0[k] + step, q0[k])] {
        let mut goal = q0;
        goal[k] = to;
        let before = driver.rig.pose();
        if let Some(sense) = imu.as_deref_mut() {
            sense.start();
        }
        driver.hold(&goal, 0.0, options.settle_s)?;
        let after = driver.rig.pose();
        let imu_check = imu.as_deref_mut().map(|sense| {
            let (seen, samples) = sense.rotation();
            let expected = expected_imu_rotation(profile, &before.q_rad, &after.q_rad);
            let agreement = seen.dot(&expected) / (seen.norm() * expected.norm()).max(1e-12);
            ImuCheck {
                seen_rad: seen.into(),
                expected_rad: expected.into(),
                agreement,
                samples,
            }
        });
        let commanded = to - from;
        let seen = after.q_rad[k] - before.q_rad[k];
        let other = (after.q_rad[1 - k] - before.q_rad[1 - k]).abs();
        let servo_ticks = servo.map(|s| {
            let tick_rad = std::f64::consts::TAU / s.model.ticks_per_rev();
            (f64::from(s.direction) * seen / tick_rad).round() as i64
        });
        let mut problem = None;
        if (after.q_rad[k] - to).abs() > options.joint_tolerance_rad {
            problem = Some(format!(
                "did not reach its goal: {:+.2}° commanded, {:+.2}° seen",
                commanded.to_degrees(),
                seen.to_degrees()
            ));
        } else if other > options.joint_tolerance_rad {
            problem = Some(format!(
                "the other joint moved {:.2}° as well (one servo answering for two roles?)",
                other.to_degrees()
            ));
        } else if let Some(c) = &imu_check {
            problem = imu_problem(c);
        }
        let m = MoveCheck {
            role: role.name(),
            servo_id: servo.map(|s| s.id),
            leg,
            commanded,
            seen,
            servo_ticks,
            other_joint_rad: Some(other),
            passed: problem.is_none(),
            expected_motion: optical_axis_motion(profile, &goal_from(&q0, k, from), &goal),
            problem,
            imu: imu_check,
        };
        done(m);
    }
    Ok(())
}

/// Drives the belt the step out and back from `start`, checking each leg.
fn check_belt(
    driver: &mut Driver<'_>,
    profile: &RigProfile,
    options: &CheckOptions,
    start: &RigPose,
    done: &mut dyn FnMut(MoveCheck),
) -> Result<(), CheckError> {
    let rail = profile.rail.ok_or(CheckError::NotARailRig)?;
    let pulley_radius_m = 0.5 * rail.belt.pulley_diameter_m;
    let drive_s = options.belt_step_m / options.belt_speed_m_s;
    let servo = profile
        .servo_bus
        .as_ref()
        .and_then(|b| b.by_role(ServoRole::Belt));
    for (leg, sign) in [("out", 1.0), ("back", -1.0)] {
        let before = driver.rig.pose();
        let rate = sign * options.belt_speed_m_s / pulley_radius_m;
        driver.hold(&start.q_rad, rate, drive_s)?;
        driver.hold(&start.q_rad, 0.0, options.settle_s)?;
        let after = driver.rig.pose();
        let commanded = sign * options.belt_step_m;
        let seen = after.base_m - before.base_m;
        let metres_per_tick = rail.belt.metres_per_tick();
        let servo_ticks =
            servo.map(|s| (f64::from(s.direction) * seen / metres_per_tick).round() as i64);
        let problem =
            ((seen - commanded).abs() > options.belt_tolerance * commanded.abs()).then(|| {
                format!(
                    "the cart moved {:+.1} mm for {:+.1} mm commanded",
                    seen * 1e3,
                    commanded * 1e3
                )
            });
        let m = MoveCheck {
            role: "belt",
            servo_id: servo.map(|s| s.id),
            leg,
            commanded,
            seen,
            servo_ticks,
            other_joint_rad: None,
            passed: problem.is_none(),
            imu: None,
            expected_motion: if sign > 0.0 {
                "the cart moves along +x (the first stroke's way, away from the start)".to_string()
            } else {
                "the cart moves back along −x (to the start)".to_string()
            },
            problem,
        };
        done(m);
    }
    Ok(())
}

/// The camera's rotation from joint angles `from` to `to`, as the IMU would see it: the
/// rotation vector of `R_bc(from)ᵀ R_bc(to)` (in `cam0`), turned into the IMU frame.
fn expected_imu_rotation(profile: &RigProfile, from: &[f64; 2], to: &[f64; 2]) -> Vector3<f64> {
    let chain = &profile.pan_tilt.chain;
    let relative =
        chain.base_from_camera_rotation(from).transpose() * chain.base_from_camera_rotation(to);
    let in_cam0 = relative.scaled_axis();
    profile.live.imu_from_cam0.rotation * in_cam0
}

/// What is wrong when the IMU disagrees with the profile, if anything. The IMU's rotation
/// is small next to its noise only for tiny steps, so a sample-less or still IMU is named.
fn imu_problem(c: &ImuCheck) -> Option<String> {
    let seen = Vector3::from(c.seen_rad).norm();
    let expected = Vector3::from(c.expected_rad).norm();
    if c.samples == 0 {
        return Some("the IMU sent nothing during the move".to_string());
    }
    if seen < 0.3 * expected {
        return Some(format!(
            "the IMU saw {:.2}° of rotation for {:.2}° expected (is the IMU on the camera?)",
            seen.to_degrees(),
            expected.to_degrees()
        ));
    }
    if c.agreement < -0.7 {
        return Some(format!(
            "the IMU saw the camera turn the other way (agreement {:+.2}): the joint's direction or axis in the profile is reversed",
            c.agreement
        ));
    }
    if c.agreement < 0.7 {
        return Some(format!(
            "the IMU saw the camera turn about another axis (agreement {:+.2}): check the joint axes and imu_from_cam0",
            c.agreement
        ));
    }
    None
}

fn goal_from(q0: &[f64; 2], k: usize, value: f64) -> [f64; 2] {
    let mut q = *q0;
    q[k] = value;
    q
}

/// Ticks the rig at the control rate, commanding the same goals throughout.
struct Driver<'a> {
    rig: &'a mut dyn Rig,
    t_ns: u64,
    period_ns: u64,
}

impl Driver<'_> {
    fn hold(
        &mut self,
        goals_rad: &[f64; 2],
        pulley_rate_rad_s: f64,
        for_s: f64,
    ) -> Result<(), RigError> {
        let ticks = (for_s * 1e9 / self.period_ns as f64).ceil().max(1.0) as u64;
        for _ in 0..ticks {
            self.rig.command(goals_rad, pulley_rate_rad_s)?;
            self.t_ns += self.period_ns;
            self.rig.advance_to(self.t_ns)?;
            self.rig.status()?;
        }
        Ok(())
    }
}

/// Which way the camera's optical axis swings, in the base frame's words
/// (docs/architecture.md §2: x along the rail, the first stroke's way; z up; y to the left
/// facing along x).
fn optical_axis_motion(profile: &RigProfile, from: &[f64; 2], to: &[f64; 2]) -> String {
    let chain = &profile.pan_tilt.chain;
    let forward = |q: &[f64; 2]| chain.base_from_camera_rotation(q) * Vector3::z();
    let d = forward(to) - forward(from);
    let (i, value) = d
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
        .map(|(i, v)| (i, *v))
        .expect("three components");
    let way = match (i, value > 0.0) {
        (0, true) => "+x (forward along the rail)",
        (0, false) => "−x (back along the rail)",
        (1, true) => "+y (left, facing along the rail)",
        (1, false) => "−y (right, facing along the rail)",
        (2, true) => "+z (up)",
        _ => "−z (down)",
    };
    format!("the optical axis swings toward {way}")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::RigPose;
    use std::cell::Cell;
    use std::path::Path;
    use std::rc::Rc;

    /// An ideal rig whose joints reach their goals within a tick, unless blocked; the
    /// belt integrates its pulley rate.
    struct FakeRig {
        /// Shared with a [`FakeImu`] on its camera.
        pose: Rc<Cell<RigPose>>,
        goals: [f64; 2],
        rate_m_s: f64,
        blocked: Option<usize>,
        radius_m: f64,
    }

    impl Rig for FakeRig {
        fn command(
            &mut self,
            goals_rad: &[f64; 2],
            pulley_rate_rad_s: f64,
        ) -> Result<(), RigError> {
            self.goals = *goals_rad;
            self.rate_m_s = pulley_rate_rad_s * self.radius_m;
            Ok(())
        }
        fn advance_to(&mut self, _t_ns: u64) -> Result<(), RigError> {
            let mut pose = self.pose.get();
            for k in 0..2 {
                if self.blocked != Some(k) {
                    pose.q_rad[k] = self.goals[k];
                }
            }
            pose.base_m += self.rate_m_s * 0.05;
            self.pose.set(pose);
            Ok(())
        }
        fn status(&mut self) -> Result<[crate::record::messages::ServoStatus; 3], RigError> {
            Ok(Default::default())
        }
        fn pose(&self) -> RigPose {
            self.pose.get()
        }
    }

    fn profile() -> RigProfile {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/rail-hardware.toml");
        crate::config::load_profile(&path).unwrap()
    }

    fn fake(profile: &RigProfile, blocked: Option<usize>) -> FakeRig {
        FakeRig {
            pose: Rc::new(Cell::new(RigPose::default())),
            goals: [0.0; 2],
            rate_m_s: 0.0,
            blocked,
            radius_m: 0.5 * profile.rail.unwrap().belt.pulley_diameter_m,
        }
    }

    #[test]
    fn an_ideal_rig_passes_and_each_move_says_which_way() {
        let p = profile();
        let mut rig = fake(&p, None);
        let check = check_rig(&mut rig, &p, &CheckOptions::default(), &mut |_| {}).unwrap();
        assert!(check.passed, "{check:#?}");
        assert_eq!(check.moves.len(), 6);
        let pan_out = &check.moves[0];
        assert_eq!(
            (pan_out.role, pan_out.leg, pan_out.servo_id),
            ("pan", "out", Some(1))
        );
        assert!((pan_out.seen - 5f64.to_radians()).abs() < 1e-12);
        // 5° of a 4096-tick encoder, direction +1.
        assert_eq!(pan_out.servo_ticks, Some(57));
        // This profile's camera looks along +y at zero; a positive pan (about +z) turns
        // it toward −x.
        assert!(
            pan_out.expected_motion.contains("−x"),
            "{}",
            pan_out.expected_motion
        );
        let tilt_out = &check.moves[2];
        // Tilt about +x raises a camera looking along +y; its servo counts down (−1).
        assert!(
            tilt_out.expected_motion.contains("+z"),
            "{}",
            tilt_out.expected_motion
        );
        assert_eq!(tilt_out.servo_ticks, Some(-57));
        let belt_out = &check.moves[4];
        // 0.4 s at 0.02 m/s in 0.05 s ticks: exactly the step.
        assert!((belt_out.seen - 0.02).abs() < 1e-9, "{}", belt_out.seen);
        assert!(rig.pose.get().base_m.abs() < 1e-9, "the cart came back");
    }

    #[test]
    fn a_blocked_joint_fails_with_what_was_seen() {
        let p = profile();
        let mut rig = fake(&p, Some(1));
        let check = check_rig(&mut rig, &p, &CheckOptions::default(), &mut |_| {}).unwrap();
        assert!(!check.passed);
        let failed: Vec<_> = check.moves.iter().filter(|m| !m.passed).collect();
        assert_eq!(failed.len(), 1, "{failed:#?}");
        assert_eq!((failed[0].role, failed[0].leg), ("tilt", "out"));
        let problem = failed[0].problem.as_deref().unwrap();
        assert!(
            problem.contains("+5.00° commanded, +0.00° seen"),
            "{problem}"
        );
    }

    #[test]
    fn a_step_beyond_the_limit_goes_the_other_way() {
        let p = profile();
        let mut rig = fake(&p, None);
        let hi = p.pan_tilt.joints[0].limits_rad[1];
        let mut pose = rig.pose.get();
        pose.q_rad[0] = hi - 0.01;
        rig.pose.set(pose);
        rig.goals = pose.q_rad;
        let check = check_rig(&mut rig, &p, &CheckOptions::default(), &mut |_| {}).unwrap();
        assert!(check.passed, "{check:#?}");
        assert!(check.moves[0].commanded < 0.0);
    }

    /// An IMU on the fake rig's camera that integrates the camera's true rotation — of a
    /// rig whose `mounted` profile may differ from the one being checked.
    struct FakeImu<'a> {
        pose: Rc<Cell<RigPose>>,
        mounted: &'a RigProfile,
        start_q: [f64; 2],
    }

    impl RotationSense for FakeImu<'_> {
        fn start(&mut self) {
            self.start_q = self.pose.get().q_rad;
        }
        fn rotation(&mut self) -> (Vector3<f64>, usize) {
            let q = self.pose.get().q_rad;
            (expected_imu_rotation(self.mounted, &self.start_q, &q), 20)
        }
    }

    /// Checks `profile` on an ideal rig built as `mounted`, with an IMU on its camera.
    fn check_with_imu_on(profile: &RigProfile, mounted: &RigProfile) -> RigCheck {
        let mut rig = fake(profile, None);
        let mut imu = FakeImu {
            pose: Rc::clone(&rig.pose),
            mounted,
            start_q: [0.0; 2],
        };
        let options = CheckOptions::default();
        check_rig_with(&mut rig, profile, &options, Some(&mut imu), &mut |_| {}).unwrap()
    }

    #[test]
    fn the_imu_confirms_a_rig_mounted_as_profiled_and_catches_a_reversed_joint() {
        let p = profile();
        // As profiled: every move agrees.
        let check = check_with_imu_on(&p, &p);
        assert!(check.passed, "{check:#?}");
        let pan_imu = check.moves[0].imu.as_ref().unwrap();
        assert!(pan_imu.agreement > 0.999, "{pan_imu:?}");

        // The real tilt servo turns the other way from the profile's (its direction is
        // wrong): the encoders cannot tell, the IMU can.
        let mut mounted = p.clone();
        let axis = mounted.pan_tilt.chain.joints[1].axis;
        mounted.pan_tilt.chain.joints[1].axis = -axis;
        let check = check_with_imu_on(&p, &mounted);
        assert!(!check.passed);
        let failed: Vec<_> = check.moves.iter().filter(|m| !m.passed).collect();
        assert_eq!(failed.len(), 2, "{failed:#?}");
        assert!(failed.iter().all(|m| m.role == "tilt"));
        let problem = failed[0].problem.as_deref().unwrap();
        assert!(problem.contains("the other way"), "{problem}");
    }

    #[test]
    fn bad_options_are_named() {
        let p = profile();
        let mut rig = fake(&p, None);
        let options = CheckOptions {
            settle_s: 0.0,
            ..CheckOptions::default()
        };
        let e = check_rig(&mut rig, &p, &options, &mut |_| {}).unwrap_err();
        assert_eq!(
            e.to_string(),
            "check option settle_s = 0: must be positive and finite"
        );
    }
}
