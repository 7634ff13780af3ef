//! The spring-torque penalties of report §3.3.2 and §4.5.3, each a pure function returning
//! a weight in `[0, 1]`: α of the feature distance (eq. 3.13, scaled variant eq. 4.15), β of
//! the compound joint angle (eq. 3.14–3.15), γ of the feature age (eq. 3.16) and δ of the
//! distance as a stand-in for the viewing-angle limit (eq. 4.17).
//!
//! Units: metres, radians, seconds. A disabled penalty is `None` and weighs 1.

/// α(d): `d / near` below `near`, 1 up to `far_start`, then linear down to `floor` at
/// `far_end`, `floor` beyond (report eq. 3.13 with 1/20/40 m; its "20 ≤ d ≥ 40" means
/// 20 ≤ d ≤ 40, and the slope 0.045 = (1 − 0.1)/20 makes the pieces meet).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Alpha {
    pub near_m: f64,
    pub far_start_m: f64,
    pub far_end_m: f64,
    pub floor: f64,
}

impl Alpha {
    /// Report eq. 3.13.
    pub const REPORT: Alpha = Alpha {
        near_m: 1.0,
        far_start_m: 20.0,
        far_end_m: 40.0,
        floor: 0.1,
    };
    /// Report eq. 4.15, scaled down for the distance study.
    pub const SCALED: Alpha = Alpha {
        near_m: 1.0,
        far_start_m: 4.0,
        far_end_m: 5.0,
        floor: 0.1,
    };

    pub fn weight(&self, distance_m: f64) -> f64 {
        let d = distance_m;
        if d < self.near_m {
            d.max(0.0) / self.near_m
        } else if d < self.far_start_m {
            1.0
        } else if d <= self.far_end_m {
            1.0 - (1.0 - self.floor) * (d - self.far_start_m) / (self.far_end_m - self.far_start_m)
        } else {
            self.floor
        }
    }
}

/// β(η) = 1 − (η / limit)⁶ for |η| < limit, else 0 (report eq. 3.15, limit π/2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Beta {
    pub limit_rad: f64,
}

impl Beta {
    pub fn weight(&self, compound_angle_rad: f64) -> f64 {
        let r = compound_angle_rad / self.limit_rad;
        if r.abs() < 1.0 { 1.0 - r.powi(6) } else { 0.0 }
    }
}

/// γ(t_f) = t_f / t_m until the feature's age reaches the maturation age t_m (eq. 3.16).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Gamma {
    pub maturation_s: f64,
}

impl Gamma {
    pub fn weight(&self, age_s: f64) -> f64 {
        (age_s / self.maturation_s).clamp(0.0, 1.0)
    }
}

/// δ(d) = 1 for d ≤ d_max, else 0 (eq. 4.17).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Delta {
    pub max_distance_m: f64,
}

impl Delta {
    pub fn weight(&self, distance_m: f64) -> f64 {
        if distance_m > 0.0 && distance_m <= self.max_distance_m {
            1.0
        } else {
            0.0
        }
    }
}

/// Which penalties act on the spring torque, with their parameters.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Penalties {
    pub alpha: Option<Alpha>,
    pub beta: Option<Beta>,
    pub gamma: Option<Gamma>,
    pub delta: Option<Delta>,
}

impl Penalties {
    pub const NONE: Penalties = Penalties {
        alpha: None,
        beta: None,
        gamma: None,
        delta: None,
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn alpha_follows_eq_3_13() {
        let a = Alpha::REPORT;
        assert_eq!(a.weight(0.5), 0.5);
        assert_eq!(a.weight(1.0), 1.0);
        assert_eq!(a.weight(19.9), 1.0);
        assert!((a.weight(30.0) - (1.0 - 0.045 * 10.0)).abs() < 1e-12);
        assert!((a.weight(40.0) - 0.1).abs() < 1e-12);
        assert_eq!(a.weight(60.0), 0.1);
    }

    #[test]
    fn scaled_alpha_follows_eq_4_15() {
        let a = Alpha::SCALED;
        assert!((a.weight(4.5) - (1.0 - 0.9 * 0.5)).abs() < 1e-12);
        assert_eq!(a.weight(8.0), 0.1);
    }

    #[test]
    fn beta_vanishes_at_the_limit() {
        let b = Beta {
            limit_rad: FRAC_PI_2,
        };
        assert_eq!(b.weight(0.0), 1.0);
        assert!((b.weight(FRAC_PI_2 / 2.0) - (1.0 - 0.5f64.powi(6))).abs() < 1e-12);
        assert_eq!(b.weight(FRAC_PI_2), 0.0);
        assert_eq!(b.weight(-2.0), 0.0);
    }

    #[test]
    fn gamma_ramps_then_saturates() {
        let g = Gamma { maturation_s: 1.0 };
        assert_eq!(g.weight(0.0), 0.0);
        assert_eq!(g.weight(0.25), 0.25);
        assert_eq!(g.weight(3.0), 1.0);
    }

    #[test]
    fn delta_is_binary() {
        let d = Delta {
            max_distance_m: 2.0,
        };
        assert_eq!(d.weight(2.0), 1.0);
        assert_eq!(d.weight(2.0001), 0.0);
    }
}
