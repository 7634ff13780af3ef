//! Simulated Dynamixel-like servos: `PositionServo` for the pan and tilt joints and
//! [`VelocityServo`] for the belt. Pure: the caller passes the time step and reads a
//! [`ServoStatus`] (the fields of `dynamixel_msgs/JointState` plus hardware error status
//! and input voltage) whose `stamp_ns` it supplies.
//!
//! What is modelled, and why it is enough: a position servo follows its goal with a
//! first-order response (time constant τ) whose speed is capped by the profile velocity;
//! a velocity servo ramps toward its goal velocity at an acceleration limit. Both read
//! positions through a 4096-tick encoder (0 rad = tick 2048, as on Dynamixel X) and report
//! velocities in the Dynamixel unit of 0.229 rpm; goals are quantised the same way because
//! the Goal Position and Goal Velocity registers are integers. Load (a fraction −1 … 1 of
//! the maximum torque) is a linear acceleration-plus-velocity model, temperature a slow
//! first-order rise with |load| from the ambient, the input voltage a constant 12.0 V, and
//! the hardware error status always 0. These are plausible values for recordings and
//! tests, not identified motor parameters.
//!
//! Units: rad, rad/s, rad/s², s, °C, V; ticks are encoder ticks (i64, multi-turn, never
//! wrapped). Positive velocity is increasing ticks.

use std::f64::consts::{PI, TAU};

use crate::record::messages::ServoStatus;

/// Encoder ticks per revolution (Dynamixel X series).
pub(crate) const TICKS_PER_REV: i64 = 4096;
/// The tick that reads 0 rad.
pub(crate) const CENTRE_TICK: i64 = 2048;
/// One encoder tick in radians.
pub(crate) const RAD_PER_TICK: f64 = TAU / TICKS_PER_REV as f64;
/// The Dynamixel velocity unit, 0.229 rpm, in rad/s.
pub(crate) const VELOCITY_UNIT_RAD_S: f64 = 0.229 * TAU / 60.0;
/// The report's servo: 59 rpm no-load (report §4.2 rounds it to 6.18 rad/s).
pub const REPORT_NO_LOAD_SPEED_RAD_S: f64 = 59.0 * TAU / 60.0;
/// Dynamixel's default Moving Threshold: 10 velocity units.
pub(crate) const DEFAULT_MOVING_THRESHOLD_RAD_S: f64 = 10.0 * VELOCITY_UNIT_RAD_S;

/// The encoder reading of a joint angle (nearest tick; 0 rad is [`CENTRE_TICK`]).
pub(crate) fn ticks_from_rad(angle_rad: f64) -> i64 {
    CENTRE_TICK + (angle_rad / RAD_PER_TICK).round() as i64
}

/// Whether joint limits `[min_rad, max_rad]` are ordered and every angle in them has its own
/// tick in 0 … 4095: a single-turn servo cannot be told a goal outside one turn. The profile
/// reader checks this too, so that a profile the servo model would refuse is bad input.
pub fn inside_one_turn(min_rad: f64, max_rad: f64) -> bool {
    min_rad < max_rad && min_rad >= -PI && ticks_from_rad(max_rad) < TICKS_PER_REV
}

/// The joint angle of an encoder reading.
pub(crate) fn rad_from_ticks(ticks: i64) -> f64 {
    (ticks - CENTRE_TICK) as f64 * RAD_PER_TICK
}

/// A velocity as the servo reports it: the nearest multiple of 0.229 rpm.
pub(crate) fn quantise_velocity_rad_s(velocity_rad_s: f64) -> f64 {
    (velocity_rad_s / VELOCITY_UNIT_RAD_S).round() * VELOCITY_UNIT_RAD_S
}

/// Why a servo model was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ServoError {
    #[error("servo {servo}: {field} {value} is not finite")]
    NotFinite {
        servo: String,
        field: &'static str,
        value: f64,
    },
    #[error("servo {servo}: {field} {value} must be positive")]
    NotPositive {
        servo: String,
        field: &'static str,
        value: f64,
    },
    #[error("servo {servo}: {field} {value} must not be negative")]
    Negative {
        servo: String,
        field: &'static str,
        value: f64,
    },
    #[error(
        "servo {servo}: profile velocity {profile_rad_s} rad/s exceeds the no-load speed \
         {no_load_rad_s} rad/s"
    )]
    AboveNoLoad {
        servo: String,
        profile_rad_s: f64,
        no_load_rad_s: f64,
    },
    #[error(
        "servo {servo}: joint limits ({min_rad}, {max_rad}) rad must be ordered and inside \
         one encoder turn [-π, π)"
    )]
    JointLimits {
        servo: String,
        min_rad: f64,
        max_rad: f64,
    },
    #[error("servo {servo}: initial position {position_rad} rad is outside the joint limits")]
    InitialPosition { servo: String, position_rad: f64 },
}

/// What every servo model shares: identity, the moving threshold, load and temperature.
#[derive(Clone, Debug, PartialEq)]
pub struct ServoCommon {
    pub name: String,
    pub motor_id: u8,
    /// `moving` is set while |present velocity| exceeds this.
    pub moving_threshold_rad_s: f64,
    /// Load per unit acceleration (inertia over the maximum torque), 1/(rad/s²).
    pub load_per_rad_s2: f64,
    /// Load per unit velocity (viscous friction over the maximum torque), 1/(rad/s).
    pub load_per_rad_s: f64,
    pub ambient_temperature_c: f64,
    /// Steady-state temperature rise at |load| = 1.
    pub temperature_rise_at_full_load_c: f64,
    pub thermal_time_constant_s: f64,
    pub input_voltage_v: f64,
}

impl ServoCommon {
    /// Plausible values for a small X-series servo: 30 % load from friction at 6 rad/s,
    /// full load at 500 rad/s², 30 °C ambient rising by up to 40 °C over ten minutes.
    pub fn new(name: &str, motor_id: u8) -> ServoCommon {
        ServoCommon {
            name: name.to_string(),
            motor_id,
            moving_threshold_rad_s: DEFAULT_MOVING_THRESHOLD_RAD_S,
            load_per_rad_s2: 1.0 / 500.0,
            load_per_rad_s: 0.05,
            ambient_temperature_c: 30.0,
            temperature_rise_at_full_load_c: 40.0,
            thermal_time_constant_s: 600.0,
            input_voltage_v: 12.0,
        }
    }

    fn error(&self, field: &'static str, value: f64, kind: Check) -> Option<ServoError> {
        let servo = self.name.clone();
        if !value.is_finite() {
            return Some(ServoError::NotFinite {
                servo,
                field,
                value,
            });
        }
        match kind {
            Check::Positive if value <= 0.0 => Some(ServoError::NotPositive {
                servo,
                field,
                value,
            }),
            Check::NonNegative if value < 0.0 => Some(ServoError::Negative {
                servo,
                field,
                value,
            }),
            _ => None,
        }
    }

    fn check(&self, checks: &[(&'static str, f64, Check)]) -> Result<(), ServoError> {
        let own = [
            (
                "moving_threshold_rad_s",
                self.moving_threshold_rad_s,
                Check::NonNegative,
            ),
            ("load_per_rad_s2", self.load_per_rad_s2, Check::NonNegative),
            ("load_per_rad_s", self.load_per_rad_s, Check::NonNegative),
            (
                "ambient_temperature_c",
                self.ambient_temperature_c,
                Check::Finite,
            ),
            (
                "temperature_rise_at_full_load_c",
                self.temperature_rise_at_full_load_c,
                Check::NonNegative,
            ),
            (
                "thermal_time_constant_s",
                self.thermal_time_constant_s,
                Check::Positive,
            ),
            ("input_voltage_v", self.input_voltage_v, Check::Positive),
        ];
        match own
            .iter()
            .chain(checks)
            .find_map(|&(field, value, kind)| self.error(field, value, kind))
        {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}

#[derive(Clone, Copy)]
enum Check {
    Finite,
    Positive,
    NonNegative,
}

/// Load and temperature, advanced together each step.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Thermal {
    load: f64,
    temperature_c: f64,
}

impl Thermal {
    fn new(common: &ServoCommon) -> Thermal {
        Thermal {
            load: 0.0,
            temperature_c: common.ambient_temperature_c,
        }
    }

    fn step(
        &mut self,
        common: &ServoCommon,
        acceleration_rad_s2: f64,
        velocity_rad_s: f64,
        dt_s: f64,
    ) {
        self.load = (common.load_per_rad_s2 * acceleration_rad_s2
            + common.load_per_rad_s * velocity_rad_s)
            .clamp(-1.0, 1.0);
        let target_c =
            common.ambient_temperature_c + common.temperature_rise_at_full_load_c * self.load.abs();
        // Exact first-order step: stable for any dt.
        let decay = (-dt_s / common.thermal_time_constant_s).exp();
        self.temperature_c = target_c + (self.temperature_c - target_c) * decay;
    }

    /// Present Temperature is in whole °C, Present Load in 0.1 %.
    fn reported(&self) -> (f64, f64) {
        (
            self.temperature_c.round(),
            (self.load * 1000.0).round() / 1000.0,
        )
    }
}

/// What a servo is told: a position (position mode) or a velocity (velocity mode).
enum Goal {
    Position(f64),
    Velocity(f64),
}

/// The status a servo reports (the fields of `dynamixel_msgs/JointState` plus hardware
/// error and voltage), from its encoder reading and the goal of its operating mode; the
/// error is the goal minus the present value in that mode.
fn report(
    c: &ServoCommon,
    thermal: &Thermal,
    stamp_ns: u64,
    present_position_ticks: i64,
    velocity_rad_s: f64,
    goal: Goal,
) -> ServoStatus {
    let (temperature_c, load) = thermal.reported();
    let present_position_rad = rad_from_ticks(present_position_ticks);
    let (goal_position_rad, goal_velocity_rad_s, error) = match goal {
        Goal::Position(g) => (Some(g), None, g - present_position_rad),
        Goal::Velocity(g) => (None, Some(g), g - velocity_rad_s),
    };
    ServoStatus {
        stamp_ns,
        name: c.name.clone(),
        motor_id: c.motor_id,
        temperature_c,
        goal_position_rad,
        goal_velocity_rad_s,
        present_position_rad,
        present_position_ticks,
        error,
        velocity_rad_s,
        load,
        moving: velocity_rad_s.abs() > c.moving_threshold_rad_s,
        hardware_error_status: 0,
        input_voltage_v: c.input_voltage_v,
    }
}

/// A position-mode servo (pan or tilt).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PositionServoSpec {
    pub common: ServoCommon,
    /// τ of the first-order response to the goal.
    pub time_constant_s: f64,
    /// The speed cap while following the goal (Profile Velocity), ≤ the no-load speed.
    pub profile_velocity_rad_s: f64,
    pub no_load_speed_rad_s: f64,
    /// (min, max) joint angle; goals are clamped into it.
    pub joint_limits_rad: (f64, f64),
}

impl PositionServoSpec {
    /// The report's 59 rpm servo at full speed, τ = 0.05 s, limits ±π/2.
    #[cfg(test)]
    pub fn report(name: &str, motor_id: u8) -> PositionServoSpec {
        PositionServoSpec {
            common: ServoCommon::new(name, motor_id),
            time_constant_s: 0.05,
            profile_velocity_rad_s: REPORT_NO_LOAD_SPEED_RAD_S,
            no_load_speed_rad_s: REPORT_NO_LOAD_SPEED_RAD_S,
            joint_limits_rad: (-PI / 2.0, PI / 2.0),
        }
    }
}

/// A simulated position-mode servo.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PositionServo {
    spec: PositionServoSpec,
    goal_ticks: i64,
    /// The true shaft angle (the encoder reads it to the nearest tick).
    position_rad: f64,
    /// The mean velocity over the last step.
    velocity_rad_s: f64,
    thermal: Thermal,
}

impl PositionServo {
    /// A servo at rest at `position_rad`, its goal there too.
    pub fn new(spec: PositionServoSpec, position_rad: f64) -> Result<PositionServo, ServoError> {
        let c = &spec.common;
        let (min_rad, max_rad) = spec.joint_limits_rad;
        c.check(&[
            ("time_constant_s", spec.time_constant_s, Check::Positive),
            (
                "profile_velocity_rad_s",
                spec.profile_velocity_rad_s,
                Check::Positive,
            ),
            (
                "no_load_speed_rad_s",
                spec.no_load_speed_rad_s,
                Check::Positive,
            ),
            ("joint_limits_rad.min", min_rad, Check::Finite),
            ("joint_limits_rad.max", max_rad, Check::Finite),
            ("position_rad", position_rad, Check::Finite),
        ])?;
        if spec.profile_velocity_rad_s > spec.no_load_speed_rad_s {
            return Err(ServoError::AboveNoLoad {
                servo: c.name.clone(),
                profile_rad_s: spec.profile_velocity_rad_s,
                no_load_rad_s: spec.no_load_speed_rad_s,
            });
        }
        // Single-turn: every angle in the limits must have its own tick in 0 … 4095.
        if !inside_one_turn(min_rad, max_rad) {
            return Err(ServoError::JointLimits {
                servo: c.name.clone(),
                min_rad,
                max_rad,
            });
        }
        if !(min_rad..=max_rad).contains(&position_rad) {
            return Err(ServoError::InitialPosition {
                servo: c.name.clone(),
                position_rad,
            });
        }
        let thermal = Thermal::new(c);
        let mut servo = PositionServo {
            spec,
            goal_ticks: 0,
            position_rad,
            velocity_rad_s: 0.0,
            thermal,
        };
        servo.set_goal_position_rad(position_rad);
        Ok(servo)
    }

    /// Sets the goal, clamped into the joint limits and rounded to a tick (Goal Position
    /// is an integer register). Returns the goal the servo will follow.
    pub(crate) fn set_goal_position_rad(&mut self, goal_rad: f64) -> f64 {
        let (min_rad, max_rad) = self.spec.joint_limits_rad;
        // A NaN goal keeps the old one: the register would never hold it.
        if goal_rad.is_nan() {
            return self.goal_position_rad();
        }
        let min_ticks = (min_rad / RAD_PER_TICK).ceil() as i64 + CENTRE_TICK;
        let max_ticks = (max_rad / RAD_PER_TICK).floor() as i64 + CENTRE_TICK;
        self.goal_ticks =
            ticks_from_rad(goal_rad.clamp(min_rad, max_rad)).clamp(min_ticks, max_ticks);
        self.goal_position_rad()
    }

    pub fn goal_position_rad(&self) -> f64 {
        rad_from_ticks(self.goal_ticks)
    }

    /// Advances the model by `dt_s` (a non-positive step does nothing).
    pub fn step(&mut self, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let goal_rad = self.goal_position_rad();
        let x0 = self.position_rad;
        // The exact first-order step, then the speed cap: the response never overshoots
        // and is stable for any dt.
        let first_order = goal_rad + (x0 - goal_rad) * (-dt_s / self.spec.time_constant_s).exp();
        let max_step_rad = self.spec.profile_velocity_rad_s * dt_s;
        let x1 = x0 + (first_order - x0).clamp(-max_step_rad, max_step_rad);
        let v1 = (x1 - x0) / dt_s;
        let acceleration = (v1 - self.velocity_rad_s) / dt_s;
        self.position_rad = x1;
        self.velocity_rad_s = v1;
        self.thermal.step(&self.spec.common, acceleration, v1, dt_s);
    }

    /// The true shaft angle (for ground truth; the servo reports it quantised).
    pub(crate) fn position_rad(&self) -> f64 {
        self.position_rad
    }

    /// The true mean velocity over the last step.
    #[cfg(test)]
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity_rad_s
    }

    pub fn present_position_ticks(&self) -> i64 {
        ticks_from_rad(self.position_rad)
    }

    #[cfg(test)]
    pub fn present_position_rad(&self) -> f64 {
        rad_from_ticks(self.present_position_ticks())
    }

    pub(crate) fn present_velocity_rad_s(&self) -> f64 {
        quantise_velocity_rad_s(self.velocity_rad_s)
    }

    /// What the servo reports, as the `/servo/*` message at `stamp_ns`.
    pub fn status(&self, stamp_ns: u64) -> ServoStatus {
        report(
            &self.spec.common,
            &self.thermal,
            stamp_ns,
            self.present_position_ticks(),
            self.present_velocity_rad_s(),
            Goal::Position(self.goal_position_rad()),
        )
    }
}

/// A velocity-mode servo (the belt).
#[derive(Clone, Debug, PartialEq)]
pub struct VelocityServoSpec {
    pub common: ServoCommon,
    /// How fast the velocity may change toward the goal (Profile Acceleration).
    pub acceleration_limit_rad_s2: f64,
    /// |goal velocity| is capped here (Velocity Limit), ≤ the no-load speed.
    pub speed_limit_rad_s: f64,
    pub no_load_speed_rad_s: f64,
    /// The multi-turn encoder reading at power-on (where the simulated shaft starts).
    pub ticks_at_power_on: i64,
}

impl VelocityServoSpec {
    /// The report's 59 rpm servo, 200 rad/s² acceleration limit, starting at tick 2048.
    pub fn report(name: &str, motor_id: u8) -> VelocityServoSpec {
        VelocityServoSpec {
            common: ServoCommon::new(name, motor_id),
            acceleration_limit_rad_s2: 200.0,
            speed_limit_rad_s: REPORT_NO_LOAD_SPEED_RAD_S,
            no_load_speed_rad_s: REPORT_NO_LOAD_SPEED_RAD_S,
            ticks_at_power_on: CENTRE_TICK,
        }
    }
}

/// A simulated velocity-mode servo with a multi-turn encoder.
#[derive(Clone, Debug, PartialEq)]
pub struct VelocityServo {
    spec: VelocityServoSpec,
    /// Goal Velocity in 0.229 rpm units.
    goal_units: i64,
    /// The largest |goal| in units that stays within the speed limit.
    max_units: i64,
    /// The true shaft angle turned since power-on.
    turned_rad: f64,
    velocity_rad_s: f64,
    thermal: Thermal,
}

impl VelocityServo {
    /// A servo at rest at `ticks_at_power_on`.
    pub fn new(spec: VelocityServoSpec) -> Result<VelocityServo, ServoError> {
        let c = &spec.common;
        c.check(&[
            (
                "acceleration_limit_rad_s2",
                spec.acceleration_limit_rad_s2,
                Check::Positive,
            ),
            ("speed_limit_rad_s", spec.speed_limit_rad_s, Check::Positive),
            (
                "no_load_speed_rad_s",
                spec.no_load_speed_rad_s,
                Check::Positive,
            ),
        ])?;
        if spec.speed_limit_rad_s > spec.no_load_speed_rad_s {
            return Err(ServoError::AboveNoLoad {
                servo: c.name.clone(),
                profile_rad_s: spec.speed_limit_rad_s,
                no_load_rad_s: spec.no_load_speed_rad_s,
            });
        }
        let max_units = (spec.speed_limit_rad_s / VELOCITY_UNIT_RAD_S).floor() as i64;
        let thermal = Thermal::new(c);
        Ok(VelocityServo {
            spec,
            goal_units: 0,
            max_units,
            turned_rad: 0.0,
            velocity_rad_s: 0.0,
            thermal,
        })
    }

    pub fn spec(&self) -> &VelocityServoSpec {
        &self.spec
    }

    /// Sets the goal velocity, rounded to 0.229 rpm (Goal Velocity is an integer register)
    /// and capped at the speed limit. Returns the goal the servo will follow.
    pub fn set_goal_velocity_rad_s(&mut self, goal_rad_s: f64) -> f64 {
        if goal_rad_s.is_nan() {
            return self.goal_velocity_rad_s();
        }
        let units = (goal_rad_s / VELOCITY_UNIT_RAD_S).round();
        self.goal_units = (units.clamp(i64::MIN as f64, i64::MAX as f64) as i64)
            .clamp(-self.max_units, self.max_units);
        self.goal_velocity_rad_s()
    }

    pub fn goal_velocity_rad_s(&self) -> f64 {
        self.goal_units as f64 * VELOCITY_UNIT_RAD_S
    }

    /// Advances the model by `dt_s` (a non-positive step does nothing). The velocity moves
    /// toward the goal by at most the acceleration limit; the angle integrates it exactly
    /// (the velocity is linear within the step).
    pub fn step(&mut self, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let v0 = self.velocity_rad_s;
        let max_change = self.spec.acceleration_limit_rad_s2 * dt_s;
        let v1 = v0 + (self.goal_velocity_rad_s() - v0).clamp(-max_change, max_change);
        self.turned_rad += 0.5 * (v0 + v1) * dt_s;
        self.velocity_rad_s = v1;
        self.thermal
            .step(&self.spec.common, (v1 - v0) / dt_s, v1, dt_s);
    }

    /// The true shaft angle turned since power-on.
    pub(crate) fn turned_rad(&self) -> f64 {
        self.turned_rad
    }

    /// The true velocity at the end of the last step.
    pub fn velocity_rad_s(&self) -> f64 {
        self.velocity_rad_s
    }

    /// The multi-turn encoder reading (never wraps).
    pub fn present_position_ticks(&self) -> i64 {
        self.spec.ticks_at_power_on + (self.turned_rad / RAD_PER_TICK).round() as i64
    }

    /// The multi-turn pulley angle, on the same scale as the position servos (tick 2048
    /// is 0 rad).
    pub fn present_position_rad(&self) -> f64 {
        rad_from_ticks(self.present_position_ticks())
    }

    pub(crate) fn present_velocity_rad_s(&self) -> f64 {
        quantise_velocity_rad_s(self.velocity_rad_s)
    }

    /// What the servo reports, as the `/servo/*` message at `stamp_ns`.
    pub fn status(&self, stamp_ns: u64) -> ServoStatus {
        report(
            &self.spec.common,
            &self.thermal,
            stamp_ns,
            self.present_position_ticks(),
            self.present_velocity_rad_s(),
            Goal::Velocity(self.goal_velocity_rad_s()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_response_has_the_time_constant() {
        let spec = PositionServoSpec::report("pan", 1);
        let tau_s = spec.time_constant_s;
        let mut servo = PositionServo::new(spec, 0.0).unwrap();
        // 0.2 rad < v_max · τ = 0.31 rad: the speed cap never acts, the response is
        // purely first order.
        let goal = servo.set_goal_position_rad(0.2);
        assert!((goal - 0.2).abs() <= RAD_PER_TICK / 2.0);
        let dt_s = 1e-3;
        let mut crossed_s = None;
        for k in 1..=500 {
            servo.step(dt_s);
            let t_s = k as f64 * dt_s;
            let expected = goal * (1.0 - (-t_s / tau_s).exp());
            assert!((servo.position_rad() - expected).abs() < 1e-12, "t = {t_s}");
            if crossed_s.is_none() && servo.position_rad() >= goal * (1.0 - (-1.0f64).exp()) {
                crossed_s = Some(t_s);
            }
        }
        let crossed_s = crossed_s.unwrap();
        println!("63.2 % of the step reached at {crossed_s:.3} s (τ = {tau_s} s)");
        assert!((crossed_s - tau_s).abs() <= dt_s, "{crossed_s}");
        // After 10 τ the encoder reads the goal.
        let status = servo.status(7);
        assert_eq!(status.present_position_ticks, ticks_from_rad(goal));
        assert_eq!(status.error, 0.0);
        assert!(!status.moving);
        assert_eq!(status.stamp_ns, 7);
    }

    #[test]
    fn large_steps_are_speed_limited_and_settle() {
        let spec = PositionServoSpec {
            profile_velocity_rad_s: 2.0,
            ..PositionServoSpec::report("tilt", 2)
        };
        let mut servo = PositionServo::new(spec, -1.0).unwrap();
        let goal = servo.set_goal_position_rad(1.0);
        let dt_s = 1e-3;
        let mut max_speed: f64 = 0.0;
        let mut max_reported: f64 = 0.0;
        let mut moving_seen = false;
        let mut overshoot = false;
        for _ in 0..2000 {
            servo.step(dt_s);
            max_speed = max_speed.max(servo.velocity_rad_s().abs());
            let status = servo.status(0);
            max_reported = max_reported.max(status.velocity_rad_s.abs());
            moving_seen |= status.moving;
            overshoot |= servo.position_rad() > goal + 1e-12;
        }
        println!("max speed {max_speed} rad/s, max reported {max_reported} rad/s (cap 2)");
        assert!(max_speed <= 2.0 + 1e-9, "{max_speed}");
        assert!(max_speed > 2.0 - 1e-9, "the cap should be reached");
        assert!(max_reported <= 2.0 + VELOCITY_UNIT_RAD_S / 2.0);
        assert!(moving_seen && !overshoot);
        // Ramp of (2 − 0.1) / 2 s, then 1.05 s ≈ 21 τ of exponential tail.
        assert_eq!(servo.present_position_ticks(), ticks_from_rad(goal));
        let status = servo.status(0);
        assert!(!status.moving && status.velocity_rad_s == 0.0);
        assert!(status.temperature_c >= 30.0 && status.load.abs() <= 1.0);
    }

    #[test]
    fn goals_are_clamped_to_the_joint_limits() {
        let mut servo = PositionServo::new(PositionServoSpec::report("pan", 1), 0.0).unwrap();
        let goal = servo.set_goal_position_rad(3.0);
        assert!(goal <= PI / 2.0 && goal > PI / 2.0 - RAD_PER_TICK, "{goal}");
        for _ in 0..3000 {
            servo.step(1e-3);
        }
        assert!(servo.position_rad() <= PI / 2.0);
        let bad = PositionServoSpec {
            joint_limits_rad: (-4.0, 1.0),
            ..PositionServoSpec::report("pan", 1)
        };
        let text = PositionServo::new(bad, 0.0).unwrap_err().to_string();
        assert!(text.contains("pan") && text.contains("-4"), "{text}");
        let fast = PositionServoSpec {
            profile_velocity_rad_s: 7.0,
            ..PositionServoSpec::report("tilt", 2)
        };
        let text = PositionServo::new(fast, 0.0).unwrap_err().to_string();
        assert!(text.contains("tilt") && text.contains("7 rad/s"), "{text}");
    }

    #[test]
    fn quantisation_error_is_at_most_half_a_tick() {
        assert_eq!(ticks_from_rad(0.0), 2048);
        assert_eq!(ticks_from_rad(-PI), 0);
        assert_eq!(rad_from_ticks(3072), PI / 2.0);
        let mut worst: f64 = 0.0;
        let mut servo = PositionServo::new(PositionServoSpec::report("pan", 1), -1.5).unwrap();
        servo.set_goal_position_rad(1.5);
        for _ in 0..2000 {
            servo.step(1e-3);
            let err = (servo.present_position_rad() - servo.position_rad()).abs();
            worst = worst.max(err);
        }
        println!(
            "worst quantisation error {worst:.3e} rad, half a tick {:.3e}",
            RAD_PER_TICK / 2.0
        );
        assert!(worst <= RAD_PER_TICK / 2.0 * (1.0 + 1e-9));
        // The worst case is close to half a tick, not far inside it.
        assert!(worst > RAD_PER_TICK / 2.0 * 0.9);
        for v in [0.0, 0.01, -0.3, 5.0] {
            let q = quantise_velocity_rad_s(v);
            assert!((q - v).abs() <= VELOCITY_UNIT_RAD_S / 2.0);
        }
    }

    #[test]
    fn belt_respects_the_acceleration_and_speed_limits() {
        let mut belt = VelocityServo::new(VelocityServoSpec::report("belt", 3)).unwrap();
        let goal = belt.set_goal_velocity_rad_s(100.0);
        assert!(
            goal <= REPORT_NO_LOAD_SPEED_RAD_S
                && goal > REPORT_NO_LOAD_SPEED_RAD_S - VELOCITY_UNIT_RAD_S
        );
        let dt_s = 1e-3;
        let mut previous = 0.0;
        for _ in 0..100 {
            belt.step(dt_s);
            assert!((belt.velocity_rad_s() - previous).abs() <= 200.0 * dt_s + 1e-12);
            previous = belt.velocity_rad_s();
        }
        assert_eq!(belt.velocity_rad_s(), goal);
        let status = belt.status(0);
        assert!(status.moving && status.goal_position_rad.is_none());
        assert_eq!(status.goal_velocity_rad_s, Some(goal));
        // Reported in whole 0.229 rpm units.
        let units = status.velocity_rad_s / VELOCITY_UNIT_RAD_S;
        assert!((units - units.round()).abs() < 1e-9);
        // A long run never wraps the tick count.
        for _ in 0..600_000 {
            belt.step(dt_s);
        }
        let ticks = belt.present_position_ticks();
        assert!(ticks > 2048 + 600 * 4096 * 6 / 7, "{ticks}");
    }
}
