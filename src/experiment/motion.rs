//! The belt's motion plan (report §5.2, fig. 5.1–5.2): a cart on a rail, pulled by a timing
//! belt whose pulley a servo turns in velocity mode. [`Trapezoid`] is the requested motion;
//! [`MotionPlan`] the validated reference the loop commands: accelerate, cruise, decelerate
//! to the end of the stroke, dwell, then the same in reverse back to the start, and stand.
//!
//! Invariants of a [`MotionPlan`] (checked once, by [`MotionPlan::new`], when the experiment
//! is read): the cruise speed is at most the belt's no-load speed `v_max = ω_max · d_p / 2`
//! (report eq. 5.1 writes `ω_max · π d_p` with ω in rev/s; ours is in rad/s), the pulley's
//! acceleration within the belt servo's, the stroke inside the rail's soft limits and long
//! enough to reach the cruise speed. Position is exact (the piecewise-quadratic integral of
//! the velocity); it starts and ends at 0.
//!
//! Direction: base positions are along world +x, which is the direction of the first
//! stroke, with 0 at the cart's start. A positive pulley rate moves the cart toward +x.
//! Units: m, s, rad.

use serde::Serialize;

use crate::profile::BeltSpec;

/// The requested motion of one out-and-back run. Serialised into the recorded
/// configuration; read back as `crate::recorded::MotionConfig`, the file's layout.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Trapezoid {
    pub cruise_speed_m_s: f64,
    /// Used for both the acceleration and the deceleration.
    pub acceleration_m_s2: f64,
    /// Length of one leg, along +x from the start (> 0).
    pub stroke_m: f64,
    /// Pause at the far end before the return leg.
    pub dwell_s: f64,
    /// Time of the run's clock at which the cart starts to move.
    pub start_s: f64,
    /// Standing after the return, s.
    pub end_s: f64,
}

/// Why a trapezoid cannot be run on a belt.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MotionError {
    #[error("{field} {value} must be a finite, non-negative number (and positive unless a time)")]
    Value { field: &'static str, value: f64 },
    #[error(
        "cruise speed {cruise_m_s} m/s exceeds the belt's v_max = ω_max · d_p / 2 = {v_max_m_s:.4} m/s (eq. 5.1)"
    )]
    AboveMaxSpeed { cruise_m_s: f64, v_max_m_s: f64 },
    #[error(
        "acceleration {acceleration_m_s2} m/s² needs {pulley_rad_s2:.2} rad/s² at the pulley; the belt servo allows {max_rad_s2}"
    )]
    AboveMaxAcceleration {
        acceleration_m_s2: f64,
        pulley_rad_s2: f64,
        max_rad_s2: f64,
    },
    #[error(
        "stroke {stroke_m} m is too short to reach the cruise speed: accelerating and decelerating take {needed_m:.3} m"
    )]
    StrokeTooShort { stroke_m: f64, needed_m: f64 },
    #[error("stroke {stroke_m} m runs past the rail's soft limit at {limit_m} m")]
    StrokeOutsideLimits { stroke_m: f64, limit_m: f64 },
}

/// Where in the out-and-back run a time falls. Each interval is half-open `[from, to)`:
/// at a boundary the later phase holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Before `start_s`.
    Waiting,
    Accelerate,
    Cruise,
    Decelerate,
    /// At the far end, between the legs.
    Dwell,
    /// Back at the start, at rest.
    Done,
}

impl Phase {
    /// The snake_case name (the `phase` field of `/rail/command`).
    pub fn as_str(&self) -> &'static str {
        match self {
            Phase::Waiting => "waiting",
            Phase::Accelerate => "accelerate",
            Phase::Cruise => "cruise",
            Phase::Decelerate => "decelerate",
            Phase::Dwell => "dwell",
            Phase::Done => "done",
        }
    }
}

/// A validated out-and-back trapezoidal motion of the belt (module doc). It serialises
/// as its trapezoid (the experiment's `[rail]` section).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionPlan {
    trapezoid: Trapezoid,
    pulley_radius_m: f64,
    /// Time to reach cruise speed, `v / a`.
    ramp_s: f64,
    /// Time at cruise speed in one leg (≥ 0).
    cruise_s: f64,
}

/// Where one leg is at time `tau_s` after its start: phase, velocity and distance
/// travelled, all along the leg's own direction.
struct LegState {
    phase: Phase,
    speed_m_s: f64,
    distance_m: f64,
}

impl Serialize for MotionPlan {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.trapezoid.serialize(s)
    }
}

/// The motion a recording's configuration holds (`crate::recorded`, the same fields).
impl From<crate::recorded::MotionConfig> for Trapezoid {
    fn from(m: crate::recorded::MotionConfig) -> Trapezoid {
        Trapezoid {
            cruise_speed_m_s: m.cruise_speed_m_s,
            acceleration_m_s2: m.acceleration_m_s2,
            stroke_m: m.stroke_m,
            dwell_s: m.dwell_s,
            start_s: m.start_s,
            end_s: m.end_s,
        }
    }
}

impl Trapezoid {
    /// Time to reach the cruise speed, `v / a`, s.
    fn ramp_s(&self) -> f64 {
        self.cruise_speed_m_s / self.acceleration_m_s2
    }

    /// Time at the cruise speed in one leg (≥ 0), s.
    fn cruise_s(&self) -> f64 {
        let v = self.cruise_speed_m_s;
        ((self.stroke_m - v * v / self.acceleration_m_s2) / v).max(0.0)
    }

    /// The whole run of this motion, from 0 to standing again after `end_s`, s: what a
    /// reader of a recording bounds the run's clock by (the loop ends there).
    pub fn run_s(&self) -> f64 {
        let leg_s = 2.0 * self.ramp_s() + self.cruise_s();
        // In the order MotionPlan always summed it (start, then the motion, then standing):
        // the same bits, so the schedule's duration does not move.
        self.start_s + (2.0 * leg_s + self.dwell_s) + self.end_s
    }
}

impl MotionPlan {
    /// Validates the trapezoid on `belt` within the rail's soft limits `rail_limits_m`. A
    /// stroke too short to reach the cruise speed is an error rather than a silent
    /// triangular profile: the experiment is about a constant-speed segment, and a lower
    /// peak speed would change it without saying so. A stroke of exactly `v² / a` (no
    /// cruise) is accepted.
    pub fn new(
        trapezoid: Trapezoid,
        belt: &BeltSpec,
        rail_limits_m: [f64; 2],
    ) -> Result<MotionPlan, MotionError> {
        let Trapezoid {
            cruise_speed_m_s: v,
            acceleration_m_s2: a,
            stroke_m,
            ..
        } = trapezoid;
        let positive = [
            ("cruise_speed_m_s", v),
            ("acceleration_m_s2", a),
            ("stroke_m", stroke_m),
        ];
        let times = [
            ("dwell_s", trapezoid.dwell_s),
            ("start_s", trapezoid.start_s),
            ("end_s", trapezoid.end_s),
        ];
        for (field, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(MotionError::Value { field, value });
            }
        }
        for (field, value) in times {
            if !(value.is_finite() && value >= 0.0) {
                return Err(MotionError::Value { field, value });
            }
        }
        let v_max_m_s = belt.max_speed_m_s();
        if v > v_max_m_s {
            return Err(MotionError::AboveMaxSpeed {
                cruise_m_s: v,
                v_max_m_s,
            });
        }
        let pulley_rad_s2 = a / belt.pulley_radius_m();
        if pulley_rad_s2 > belt.max_acceleration_rad_s2 {
            return Err(MotionError::AboveMaxAcceleration {
                acceleration_m_s2: a,
                pulley_rad_s2,
                max_rad_s2: belt.max_acceleration_rad_s2,
            });
        }
        // Accelerating and decelerating each cover v² / 2a. A few ulps of slack so that a
        // stroke written as exactly v² / a is accepted whatever the rounding of v² / a; the
        // cruise time is then clamped to 0.
        let needed_m = v * v / a;
        if stroke_m < needed_m * (1.0 - 1e-12) {
            return Err(MotionError::StrokeTooShort { stroke_m, needed_m });
        }
        if stroke_m > rail_limits_m[1] {
            return Err(MotionError::StrokeOutsideLimits {
                stroke_m,
                limit_m: rail_limits_m[1],
            });
        }
        Ok(MotionPlan {
            trapezoid,
            pulley_radius_m: belt.pulley_radius_m(),
            ramp_s: trapezoid.ramp_s(),
            cruise_s: trapezoid.cruise_s(),
        })
    }

    pub fn trapezoid(&self) -> &Trapezoid {
        &self.trapezoid
    }

    /// Duration of one leg (accelerate, cruise, decelerate).
    pub fn leg_s(&self) -> f64 {
        2.0 * self.ramp_s + self.cruise_s
    }

    /// Duration of the motion from `start_s`: both legs and the dwell.
    pub fn duration_s(&self) -> f64 {
        2.0 * self.leg_s() + self.trapezoid.dwell_s
    }

    /// The run-clock time at which the cart is back at the start (`start_s + duration_s`).
    pub fn end_s(&self) -> f64 {
        self.trapezoid.start_s + self.duration_s()
    }

    /// The whole run: back at the start, then standing for `end_s`, s.
    pub fn run_s(&self) -> f64 {
        self.trapezoid.run_s()
    }

    /// One leg at `tau_s ∈ [0, leg_s)` after its start.
    fn leg(&self, tau_s: f64) -> LegState {
        let Trapezoid {
            cruise_speed_m_s: v,
            acceleration_m_s2: a,
            stroke_m,
            ..
        } = self.trapezoid;
        let leg_s = self.leg_s();
        if tau_s < self.ramp_s {
            LegState {
                phase: Phase::Accelerate,
                speed_m_s: a * tau_s,
                distance_m: 0.5 * a * tau_s * tau_s,
            }
        } else if tau_s < self.ramp_s + self.cruise_s {
            LegState {
                phase: Phase::Cruise,
                speed_m_s: v,
                distance_m: 0.5 * v * self.ramp_s + v * (tau_s - self.ramp_s),
            }
        } else {
            // Measured back from the end of the leg, so that the leg ends exactly at the
            // stroke (and the run exactly at 0) whatever the rounding of the times.
            let left_s = leg_s - tau_s;
            LegState {
                phase: Phase::Decelerate,
                speed_m_s: a * left_s,
                distance_m: stroke_m - 0.5 * a * left_s * left_s,
            }
        }
    }

    /// Phase, velocity (+x positive) and position at `t_s`.
    fn state(&self, t_s: f64) -> (Phase, f64, f64) {
        let stroke_m = self.trapezoid.stroke_m;
        let tau_s = t_s - self.trapezoid.start_s;
        let leg_s = self.leg_s();
        let back_from_s = leg_s + self.trapezoid.dwell_s;
        if tau_s < 0.0 {
            (Phase::Waiting, 0.0, 0.0)
        } else if tau_s < leg_s {
            let l = self.leg(tau_s);
            (l.phase, l.speed_m_s, l.distance_m)
        } else if tau_s < back_from_s {
            (Phase::Dwell, 0.0, stroke_m)
        } else if tau_s < back_from_s + leg_s {
            let l = self.leg(tau_s - back_from_s);
            (l.phase, -l.speed_m_s, stroke_m - l.distance_m)
        } else {
            (Phase::Done, 0.0, 0.0)
        }
    }

    pub fn phase(&self, t_s: f64) -> Phase {
        self.state(t_s).0
    }

    /// The cart's velocity along +x.
    pub fn velocity_m_s(&self, t_s: f64) -> f64 {
        self.state(t_s).1
    }

    /// The base position along +x from the start: the exact integral of the velocity.
    pub fn position_m(&self, t_s: f64) -> f64 {
        self.state(t_s).2
    }

    /// The belt servo's commanded angular velocity, `v / (d_p / 2)`; positive moves the
    /// cart toward +x.
    pub fn pulley_rate_rad_s(&self, t_s: f64) -> f64 {
        self.velocity_m_s(t_s) / self.pulley_radius_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rig::servo::{REPORT_NO_LOAD_SPEED_RAD_S, VelocityServo, VelocityServoSpec};

    const LIMITS_M: [f64; 2] = [-0.02, 1.6];

    fn belt() -> BeltSpec {
        // A 40 mm pulley on the report's 59 rpm servo: v_max = 6.18 · 0.02 ≈ 0.124 m/s.
        BeltSpec {
            pulley_diameter_m: 0.04,
            max_speed_rad_s: 6.18,
            max_acceleration_rad_s2: 100.0,
            ticks_per_rev: 4096,
        }
    }

    fn trapezoid() -> Trapezoid {
        Trapezoid {
            cruise_speed_m_s: 0.1,
            acceleration_m_s2: 0.2,
            stroke_m: 1.5,
            dwell_s: 2.0,
            start_s: 1.0,
            end_s: 0.5,
        }
    }

    fn profile() -> MotionPlan {
        plan(trapezoid()).unwrap()
    }

    fn plan(trapezoid: Trapezoid) -> Result<MotionPlan, MotionError> {
        MotionPlan::new(trapezoid, &belt(), LIMITS_M)
    }

    #[test]
    fn profile_ends_at_the_start_and_reaches_the_stroke() {
        let p = profile();
        // Legs of 0.5 + 14.5 + 0.5 s, a dwell of 2 s, starting at 1 s.
        assert!((p.leg_s() - 15.5).abs() < 1e-12);
        assert!((p.end_s() - 34.0).abs() < 1e-12);
        assert!((p.run_s() - 34.5).abs() < 1e-12);
        assert!(p.position_m(p.end_s()).abs() <= 1e-12);
        assert!(p.position_m(p.end_s() - 1e-9).abs() <= 1e-12);
        assert_eq!(p.phase(p.end_s()), Phase::Done);
        let n = 340_000;
        let max_m = (0..=n)
            .map(|i| p.position_m(p.end_s() * i as f64 / n as f64))
            .fold(f64::NEG_INFINITY, f64::max);
        assert!((max_m - 1.5).abs() < 1e-12, "max {max_m}");
        assert_eq!(p.position_m(p.trapezoid().start_s + p.leg_s()), 1.5);
    }

    #[test]
    fn phases_follow_figure_5_2() {
        let p = profile();
        let expect = [
            (0.5, Phase::Waiting, 0.0),
            (1.25, Phase::Accelerate, 0.05),
            (8.0, Phase::Cruise, 0.1),
            (16.25, Phase::Decelerate, 0.05),
            (17.5, Phase::Dwell, 0.0),
            (18.75, Phase::Accelerate, -0.05),
            (25.0, Phase::Cruise, -0.1),
            (33.75, Phase::Decelerate, -0.05),
            (40.0, Phase::Done, 0.0),
        ];
        for (t, phase, v) in expect {
            assert_eq!(p.phase(t), phase, "t = {t}");
            assert!((p.velocity_m_s(t) - v).abs() < 1e-12, "t = {t}");
            assert!((p.pulley_rate_rad_s(t) - v / 0.02).abs() < 1e-9, "t = {t}");
        }
        assert_eq!(Phase::Decelerate.as_str(), "decelerate");
        assert_eq!(Phase::Waiting.as_str(), "waiting");
    }

    #[test]
    fn velocity_and_position_are_continuous() {
        let p = profile();
        let a = p.trapezoid().acceleration_m_s2;
        let h = 1e-5;
        let mut t = 0.0;
        while t < 36.0 {
            let dv = (p.velocity_m_s(t + h) - p.velocity_m_s(t)).abs();
            assert!(dv <= a * h + 1e-12, "velocity jumps by {dv} at {t}");
            let dx = (p.position_m(t + h) - p.position_m(t)).abs();
            assert!(dx <= 0.1 * h + 1e-12, "position jumps by {dx} at {t}");
            t += 1e-3;
        }
    }

    #[test]
    fn position_is_the_integral_of_velocity() {
        let p = profile();
        // Simpson's rule on 1 µs steps: exact on each quadratic piece; the kinks cost
        // O(a h²) each.
        let h = 1e-6;
        let n = (p.end_s() / h).round() as usize;
        let mut integral_m = 0.0;
        let mut max_err_m: f64 = 0.0;
        for i in 0..n {
            let t = i as f64 * h;
            integral_m += h / 6.0
                * (p.velocity_m_s(t) + 4.0 * p.velocity_m_s(t + h / 2.0) + p.velocity_m_s(t + h));
            if i % 1000 == 999 {
                max_err_m = max_err_m.max((integral_m - p.position_m(t + h)).abs());
            }
        }
        println!("max |∫v dt − position| = {max_err_m:.3e} m over {n} steps");
        assert!(max_err_m < 1e-9, "{max_err_m}");
    }

    #[test]
    fn refusals_name_the_value() {
        let too_fast = Trapezoid {
            cruise_speed_m_s: 0.13,
            ..trapezoid()
        };
        let err = plan(too_fast).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, MotionError::AboveMaxSpeed { v_max_m_s, .. } if (v_max_m_s - 0.1236).abs() < 1e-12),
            "{err:?}"
        );
        assert!(
            text.contains("0.13 m/s") && text.contains("0.1236"),
            "{text}"
        );

        let short = Trapezoid {
            stroke_m: 0.04,
            ..trapezoid()
        };
        let text = plan(short).unwrap_err().to_string();
        assert!(
            text.contains("0.04 m") && text.contains("take 0.050 m"),
            "{text}"
        );

        let long = Trapezoid {
            stroke_m: 1.7,
            ..trapezoid()
        };
        let text = plan(long).unwrap_err().to_string();
        assert!(text.contains("1.7 m") && text.contains("1.6"), "{text}");

        let still = Trapezoid {
            acceleration_m_s2: 0.0,
            ..trapezoid()
        };
        assert_eq!(
            plan(still).unwrap_err(),
            MotionError::Value {
                field: "acceleration_m_s2",
                value: 0.0
            }
        );
        let exact = Trapezoid {
            stroke_m: 0.05,
            ..trapezoid()
        };
        let p = plan(exact).unwrap();
        assert!((p.leg_s() - 1.0).abs() < 1e-12);
        assert!(p.position_m(p.end_s()).abs() <= 1e-12);
    }

    #[test]
    fn belt_ticks_integrate_the_motion_plan() {
        let rail = BeltSpec {
            max_speed_rad_s: REPORT_NO_LOAD_SPEED_RAD_S,
            ..belt()
        };
        let profile = MotionPlan::new(
            Trapezoid {
                start_s: 0.5,
                ..trapezoid()
            },
            &rail,
            LIMITS_M,
        )
        .unwrap();
        let spec = VelocityServoSpec {
            ticks_at_power_on: 1_234_567,
            ..VelocityServoSpec::report("belt", 3)
        };
        let accel_limit = spec.acceleration_limit_rad_s2;
        let mut belt = VelocityServo::new(spec).unwrap();
        let ticks_at_start = belt.present_position_ticks();
        let r_m = rail.pulley_radius_m();
        let dt_s = 1e-3;
        let n = ((profile.end_s() + 1.0) / dt_s).round() as usize;
        // The derived bound, accumulated as we go (see below).
        let mut goal_error_integral_rad = 0.0;
        let mut previous_goal = 0.0;
        let mut max_goal_jump: f64 = 0.0;
        let mut max_err_m: f64 = 0.0;
        let mut max_excess_m = f64::NEG_INFINITY;
        let profile_accel_rad_s2 = profile.trapezoid().acceleration_m_s2 / r_m;
        let peak_rate_rad_s = profile.trapezoid().cruise_speed_m_s / r_m;
        for k in 0..n {
            let t_s = k as f64 * dt_s;
            let wanted = profile.pulley_rate_rad_s(t_s);
            let goal = belt.set_goal_velocity_rad_s(wanted);
            max_goal_jump = max_goal_jump.max((goal - previous_goal).abs());
            previous_goal = goal;
            goal_error_integral_rad += (goal - wanted).abs() * dt_s;
            belt.step(dt_s);
            let t1_s = t_s + dt_s;
            let x_m =
                (belt.present_position_ticks() - ticks_at_start) as f64 * rail.metres_per_tick();
            let err_m = (x_m - profile.position_m(t1_s)).abs();
            // While the acceleration limit lets the belt reach each goal within one step,
            // its velocity is the sampled goal delayed by one step and linear within it:
            //   |θ_belt − θ_profile| ≤ ω_peak·dt                (one step of delay)
            //                        + 8 · α·dt²/8              (trapezoid rule at the
            //                                                    8 kinks of the profile)
            //                        + ∫|goal_quantised − ω| dt (0.229 rpm goal steps)
            // and the encoder adds half a tick.
            let bound_m = r_m
                * (peak_rate_rad_s * dt_s
                    + profile_accel_rad_s2 * dt_s * dt_s
                    + goal_error_integral_rad)
                + rail.metres_per_tick() / 2.0;
            max_err_m = max_err_m.max(err_m);
            max_excess_m = max_excess_m.max(err_m - bound_m);
        }
        println!(
            "belt ground truth: max |x_ticks − x_profile| = {:.3e} m; goal quantisation \
             drift bound {:.3e} m; half a tick {:.3e} m; max error − bound {:.3e} m",
            max_err_m,
            r_m * goal_error_integral_rad,
            rail.metres_per_tick() / 2.0,
            max_excess_m
        );
        // The bound's premise: every goal change fits in one step of the acceleration limit.
        assert!(max_goal_jump <= accel_limit * dt_s, "{max_goal_jump}");
        assert!(
            max_excess_m <= 1e-12,
            "error exceeds the derived bound by {max_excess_m}"
        );
        // Back at the start, at rest.
        let end_m =
            (belt.present_position_ticks() - ticks_at_start) as f64 * rail.metres_per_tick();
        println!("end position from ticks {end_m:.3e} m");
        assert!(end_m.abs() <= r_m * goal_error_integral_rad + rail.metres_per_tick());
        assert_eq!(belt.velocity_rad_s(), 0.0);
    }
}
