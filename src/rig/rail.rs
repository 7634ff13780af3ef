//! The rail of the final experiment (report §5.2, fig. 5.1–5.2): a cart on a rail, pulled
//! by a timing belt whose pulley a servo turns in velocity mode. [`RailSpec`] holds the
//! hardware facts, [`Trapezoid`] the requested motion, and [`RailProfile`] the validated
//! reference: accelerate, cruise, decelerate to the end of the stroke, dwell, then the same
//! in reverse back to the start.
//!
//! Invariants of a [`RailProfile`]: the cruise speed is at most the belt's no-load speed
//! `v_max = ω_max · d_p / 2` (report eq. 5.1 writes `ω_max · π d_p` with ω in rev/s; ours is
//! in rad/s), the stroke lies inside the soft limits, and the stroke is long enough to reach
//! the cruise speed. Position is exact (the piecewise-quadratic integral of the velocity);
//! it starts and ends at 0.
//!
//! Direction: base positions are along world +x, which is the direction of the first
//! stroke, with 0 at the cart's start. A positive pulley rate and increasing encoder ticks
//! move the cart toward +x; a rig whose belt runs the other way must flip the servo (its
//! drive mode) rather than this convention. Units: m, s, rad; ticks are encoder ticks.

use std::f64::consts::PI;

/// Encoder ticks per pulley revolution of a Dynamixel X-series servo.
pub const DEFAULT_TICKS_PER_REV: u32 = 4096;

/// The rail's hardware: pulley, encoder, belt servo speed and the soft limits.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RailSpec {
    pub pulley_diameter_m: f64,
    pub ticks_per_rev: u32,
    /// The belt servo's no-load speed ω_max.
    pub belt_servo_max_speed_rad_s: f64,
    /// Allowed base positions (min, max) relative to the start; the start (0) lies inside.
    pub soft_limits_m: (f64, f64),
}

/// The requested motion of one out-and-back run.
#[derive(Clone, Copy, Debug, PartialEq)]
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
}

/// Why a rail or a trapezoid was refused.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RailError {
    #[error("{field} {value} is not finite")]
    NotFinite { field: &'static str, value: f64 },
    #[error("pulley diameter {0} m must be positive")]
    PulleyDiameter(f64),
    #[error("ticks per revolution must be positive, got {0}")]
    TicksPerRev(u32),
    #[error("belt servo max speed {0} rad/s must be positive")]
    MaxSpeed(f64),
    #[error("soft limits ({min_m}, {max_m}) m must satisfy min ≤ 0 < max (0 is the start)")]
    SoftLimits { min_m: f64, max_m: f64 },
    #[error("cruise speed {0} m/s must be positive")]
    CruiseSpeed(f64),
    #[error(
        "cruise speed {cruise_m_s} m/s exceeds the belt's maximum {v_max_m_s} m/s \
         (no-load speed {omega_max_rad_s} rad/s × pulley radius {radius_m} m)"
    )]
    AboveMaxSpeed {
        cruise_m_s: f64,
        v_max_m_s: f64,
        omega_max_rad_s: f64,
        radius_m: f64,
    },
    #[error("acceleration {0} m/s² must be positive")]
    Acceleration(f64),
    #[error("stroke {0} m must be positive (the first stroke defines +x)")]
    StrokeNotPositive(f64),
    #[error("stroke {stroke_m} m leaves the soft limits ({min_m}, {max_m}) m")]
    StrokeOutsideLimits {
        stroke_m: f64,
        min_m: f64,
        max_m: f64,
    },
    #[error(
        "stroke {stroke_m} m is too short to reach cruise speed {cruise_m_s} m/s at \
         {acceleration_m_s2} m/s²: it needs at least {needed_m} m"
    )]
    StrokeTooShort {
        stroke_m: f64,
        cruise_m_s: f64,
        acceleration_m_s2: f64,
        needed_m: f64,
    },
    #[error("dwell {0} s must not be negative")]
    Dwell(f64),
    #[error("start time {0} s must not be negative")]
    Start(f64),
}

fn finite(field: &'static str, value: f64) -> Result<f64, RailError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(RailError::NotFinite { field, value })
    }
}

impl RailSpec {
    /// A rail with the X-series encoder (4096 ticks per revolution).
    pub fn new(
        pulley_diameter_m: f64,
        belt_servo_max_speed_rad_s: f64,
        soft_limits_m: (f64, f64),
    ) -> RailSpec {
        RailSpec {
            pulley_diameter_m,
            ticks_per_rev: DEFAULT_TICKS_PER_REV,
            belt_servo_max_speed_rad_s,
            soft_limits_m,
        }
    }

    pub fn validate(&self) -> Result<(), RailError> {
        let d = finite("pulley_diameter_m", self.pulley_diameter_m)?;
        if d <= 0.0 {
            return Err(RailError::PulleyDiameter(d));
        }
        if self.ticks_per_rev == 0 {
            return Err(RailError::TicksPerRev(self.ticks_per_rev));
        }
        let w = finite(
            "belt_servo_max_speed_rad_s",
            self.belt_servo_max_speed_rad_s,
        )?;
        if w <= 0.0 {
            return Err(RailError::MaxSpeed(w));
        }
        let (min_m, max_m) = self.soft_limits_m;
        finite("soft_limits_m.min", min_m)?;
        finite("soft_limits_m.max", max_m)?;
        if !(min_m <= 0.0 && max_m > 0.0) {
            return Err(RailError::SoftLimits { min_m, max_m });
        }
        Ok(())
    }

    pub fn pulley_radius_m(&self) -> f64 {
        self.pulley_diameter_m / 2.0
    }

    /// `v_max = ω_max · d_p / 2`: report eq. 5.1 with ω in rad/s.
    pub fn max_speed_m_s(&self) -> f64 {
        self.belt_servo_max_speed_rad_s * self.pulley_radius_m()
    }

    /// Belt travel per encoder tick: one revolution moves the belt by `π d_p`.
    pub fn metres_per_tick(&self) -> f64 {
        PI * self.pulley_diameter_m / f64::from(self.ticks_per_rev)
    }

    /// The base position (along +x from the start) for a multi-turn encoder reading, given
    /// the reading at the start. Increasing ticks move the cart toward +x.
    pub fn base_position_m_from_ticks(&self, ticks: i64, ticks_at_start: i64) -> f64 {
        // Subtract as integers first: the counts can be large, their difference is exact.
        (ticks - ticks_at_start) as f64 * self.metres_per_tick()
    }

    /// The encoder reading nearest to base position `position_m`: the inverse of
    /// [`RailSpec::base_position_m_from_ticks`] up to half a tick.
    pub fn ticks_from_base_position_m(&self, position_m: f64, ticks_at_start: i64) -> i64 {
        ticks_at_start + (position_m / self.metres_per_tick()).round() as i64
    }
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

/// A validated out-and-back trapezoidal profile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RailProfile {
    spec: RailSpec,
    trapezoid: Trapezoid,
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

impl RailProfile {
    /// Validates the rail and the trapezoid. A stroke too short to reach the cruise speed
    /// is an error rather than a silent triangular profile: the experiment is about a
    /// constant-speed segment, and a lower peak speed would change it without saying so.
    /// A stroke of exactly `v² / a` (no cruise) is accepted.
    pub fn new(spec: RailSpec, trapezoid: Trapezoid) -> Result<RailProfile, RailError> {
        spec.validate()?;
        let v = finite("cruise_speed_m_s", trapezoid.cruise_speed_m_s)?;
        let a = finite("acceleration_m_s2", trapezoid.acceleration_m_s2)?;
        let stroke_m = finite("stroke_m", trapezoid.stroke_m)?;
        let dwell_s = finite("dwell_s", trapezoid.dwell_s)?;
        let start_s = finite("start_s", trapezoid.start_s)?;
        if v <= 0.0 {
            return Err(RailError::CruiseSpeed(v));
        }
        if v > spec.max_speed_m_s() {
            return Err(RailError::AboveMaxSpeed {
                cruise_m_s: v,
                v_max_m_s: spec.max_speed_m_s(),
                omega_max_rad_s: spec.belt_servo_max_speed_rad_s,
                radius_m: spec.pulley_radius_m(),
            });
        }
        if a <= 0.0 {
            return Err(RailError::Acceleration(a));
        }
        if stroke_m <= 0.0 {
            return Err(RailError::StrokeNotPositive(stroke_m));
        }
        let (min_m, max_m) = spec.soft_limits_m;
        if stroke_m > max_m {
            return Err(RailError::StrokeOutsideLimits {
                stroke_m,
                min_m,
                max_m,
            });
        }
        // Accelerating and decelerating each cover v² / 2a.
        let needed_m = v * v / a;
        // A few ulps of slack so that a stroke written as exactly v² / a is accepted
        // whatever the rounding of v² / a; the cruise time is then clamped to 0.
        if stroke_m < needed_m * (1.0 - 1e-12) {
            return Err(RailError::StrokeTooShort {
                stroke_m,
                cruise_m_s: v,
                acceleration_m_s2: a,
                needed_m,
            });
        }
        if dwell_s < 0.0 {
            return Err(RailError::Dwell(dwell_s));
        }
        if start_s < 0.0 {
            return Err(RailError::Start(start_s));
        }
        Ok(RailProfile {
            spec,
            trapezoid,
            ramp_s: v / a,
            cruise_s: ((stroke_m - needed_m) / v).max(0.0),
        })
    }

    pub fn spec(&self) -> &RailSpec {
        &self.spec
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
        self.velocity_m_s(t_s) / self.spec.pulley_radius_m()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> RailSpec {
        // A 40 mm pulley on the report's 59 rpm servo: v_max = 6.18 · 0.02 ≈ 0.124 m/s.
        RailSpec::new(0.04, 6.18, (-0.02, 1.6))
    }

    fn trapezoid() -> Trapezoid {
        Trapezoid {
            cruise_speed_m_s: 0.1,
            acceleration_m_s2: 0.2,
            stroke_m: 1.5,
            dwell_s: 2.0,
            start_s: 1.0,
        }
    }

    fn profile() -> RailProfile {
        RailProfile::new(spec(), trapezoid()).unwrap()
    }

    #[test]
    fn profile_ends_at_the_start_and_reaches_the_stroke() {
        let p = profile();
        // Legs of 0.5 + 14.5 + 0.5 s, a dwell of 2 s, starting at 1 s.
        assert!((p.leg_s() - 15.5).abs() < 1e-12);
        assert!((p.end_s() - 34.0).abs() < 1e-12);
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
        let err = RailProfile::new(spec(), too_fast).unwrap_err();
        let text = err.to_string();
        assert!(
            matches!(err, RailError::AboveMaxSpeed { v_max_m_s, .. } if (v_max_m_s - 0.1236).abs() < 1e-12),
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
        let text = RailProfile::new(spec(), short).unwrap_err().to_string();
        assert!(
            text.contains("0.04 m") && text.contains("needs at least 0.05"),
            "{text}"
        );

        let long = Trapezoid {
            stroke_m: 1.7,
            ..trapezoid()
        };
        let text = RailProfile::new(spec(), long).unwrap_err().to_string();
        assert!(text.contains("1.7 m") && text.contains("1.6"), "{text}");

        let still = Trapezoid {
            acceleration_m_s2: 0.0,
            ..trapezoid()
        };
        assert_eq!(
            RailProfile::new(spec(), still).unwrap_err(),
            RailError::Acceleration(0.0)
        );
        let exact = Trapezoid {
            stroke_m: 0.05,
            ..trapezoid()
        };
        let p = RailProfile::new(spec(), exact).unwrap();
        assert!((p.leg_s() - 1.0).abs() < 1e-12);
        assert!(p.position_m(p.end_s()).abs() <= 1e-12);
    }

    #[test]
    fn ticks_convert_both_ways() {
        let s = spec();
        let start = -3_000_000_000;
        // One revolution is π · 0.04 m of belt.
        let x = s.base_position_m_from_ticks(start + 4096, start);
        assert!((x - PI * 0.04).abs() < 1e-15);
        assert!(s.base_position_m_from_ticks(start - 2048, start) < 0.0);
        for x in [0.0, 0.1234, 1.5, -0.01] {
            let ticks = s.ticks_from_base_position_m(x, start);
            let back = s.base_position_m_from_ticks(ticks, start);
            assert!((back - x).abs() <= s.metres_per_tick() / 2.0 + 1e-15);
        }
    }
}
