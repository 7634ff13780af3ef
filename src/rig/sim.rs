//! The simulated rig: the pan and tilt position servos and the belt velocity servo of
//! [`super::servo`], on the rail of the experiment's profile, behind the same [`Rig`]
//! interface as the Dynamixel rig.
//!
//! Its clock is the run's own: [`Rig::advance_to`] integrates the servos in steps of at most
//! `SIM_STEP_S`. The pose it reports is the true one (the shafts' continuous angles and
//! the belt's continuous travel), which is what the simulated camera looks through; the
//! servo statuses report quantised encoder readings, as real servos do. Joint angles equal
//! servo angles (direction +1, zero offset 0) and the base starts at 0 m.

use super::servo::{
    PositionServo, PositionServoSpec, ServoCommon, VelocityServo, VelocityServoSpec,
};
use super::{Rig, RigError, RigPose};
use crate::controller::{JointRole, PanTilt};
use crate::profile::RigProfile;
use crate::record::messages::ServoStatus;

/// The servos' integration step, s.
pub(crate) const SIM_STEP_S: f64 = 1e-3;

pub struct SimRig {
    t_ns: u64,
    /// In the profile's joint order.
    joints: [PositionServo; 2],
    /// Index in `joints` of the pan and the tilt servo.
    pan: usize,
    tilt: usize,
    belt: VelocityServo,
    pulley_radius_m: f64,
}

impl SimRig {
    /// The rail rig of `profile` with the joints of `pan_tilt` (in its order), starting at
    /// `initial_angles_rad`.
    pub fn new(
        profile: &RigProfile,
        pan_tilt: &PanTilt,
        initial_angles_rad: [f64; 2],
    ) -> Result<SimRig, RigError> {
        let Some(rail) = profile.rail else {
            return Err(RigError::Servo {
                name: "sim".to_string(),
                reason: format!("profile {}: no rail rig", profile.path.display()),
            });
        };
        let servo_error = |e: super::servo::ServoError| RigError::Servo {
            name: "sim".to_string(),
            reason: e.to_string(),
        };
        let mut joints = Vec::new();
        for (i, spec) in pan_tilt.joints.iter().enumerate() {
            let name = spec.role.name();
            let (lo, hi) = (spec.limits_rad[0], spec.limits_rad[1]);
            let servo_spec = PositionServoSpec {
                common: ServoCommon::new(name, i as u8 + 1),
                time_constant_s: rail.servo_time_constant_s,
                profile_velocity_rad_s: profile.servo_max_speed_rad_s,
                no_load_speed_rad_s: profile.servo_max_speed_rad_s,
                joint_limits_rad: (lo, hi),
            };
            let start = initial_angles_rad[i];
            joints.push(PositionServo::new(servo_spec, start).map_err(servo_error)?);
        }
        let belt_spec = VelocityServoSpec {
            acceleration_limit_rad_s2: rail.belt.max_acceleration_rad_s2,
            speed_limit_rad_s: rail.belt.max_speed_rad_s,
            no_load_speed_rad_s: rail.belt.max_speed_rad_s,
            ..VelocityServoSpec::report("belt", 3)
        };
        let belt = VelocityServo::new(belt_spec).map_err(servo_error)?;
        let joints: [PositionServo; 2] = joints.try_into().expect("two joints");
        Ok(SimRig {
            t_ns: 0,
            pan: pan_tilt.joint(JointRole::Pan),
            tilt: pan_tilt.joint(JointRole::Tilt),
            joints,
            belt,
            pulley_radius_m: rail.belt.pulley_diameter_m / 2.0,
        })
    }

    /// The belt servo (for ground-truth checks).
    pub fn belt(&self) -> &VelocityServo {
        &self.belt
    }
}

impl Rig for SimRig {
    fn command(&mut self, goals_rad: &[f64; 2], pulley_rate_rad_s: f64) -> Result<(), RigError> {
        for (servo, goal) in self.joints.iter_mut().zip(goals_rad) {
            servo.set_goal_position_rad(*goal);
        }
        self.belt.set_goal_velocity_rad_s(pulley_rate_rad_s);
        Ok(())
    }

    fn advance_to(&mut self, t_ns: u64) -> Result<(), RigError> {
        while self.t_ns < t_ns {
            let step_ns = (t_ns - self.t_ns).min((SIM_STEP_S * 1e9) as u64);
            let dt = step_ns as f64 * 1e-9;
            for servo in &mut self.joints {
                servo.step(dt);
            }
            self.belt.step(dt);
            self.t_ns += step_ns;
        }
        Ok(())
    }

    fn status(&mut self) -> Result<[ServoStatus; 3], RigError> {
        Ok([
            self.joints[self.pan].status(self.t_ns),
            self.joints[self.tilt].status(self.t_ns),
            self.belt.status(self.t_ns),
        ])
    }

    fn pose(&self) -> RigPose {
        RigPose {
            q_rad: [self.joints[0].position_rad(), self.joints[1].position_rad()],
            base_m: self.belt.turned_rad() * self.pulley_radius_m,
        }
    }
}
