//! The virtual model's body and joints: the camera's inertia (solid cuboid plus
//! parallel-axis offsets, report §4.2), the tuning of damping and stiffness from it
//! (eq. 4.3–4.11), and the joint-space dynamics of the camera on the two-joint chain.
//!
//! The report models the camera as a free rigid body held to two rotational degrees of
//! freedom by stiff penalty springs (§3.2). Constraining body-z angular velocity that way is
//! non-holonomic and lets roll creep in; a pan-tilt unit has two revolute joints. We model it
//! in joint space instead, with the same inertia, springs and joint damping and exact
//! constraints:
//!
//! `M(q) q̈ = Jᵀ (τ − I J̇ q̇ − ω × I ω) − D q̇`, with `ω = J(q) q̇` the camera's body angular
//! velocity, `M = Jᵀ I J`, `I` the camera's inertia about the joint centre in its own
//! frame and `τ` the spring torque about the camera axes. As in the report's virtual model
//! (§3.1) the rotation is about a fixed point: link lengths enter the inertia (through the
//! parallel-axis offsets) but not the dynamics. Units: kg·m², N·m, rad, s.

use nalgebra::{Matrix3, Vector3};

use crate::geometry::TwoAxisChain;

/// What a joint does, named by the camera axis it turns about at zero configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum JointRole {
    /// About the camera's x axis (image right): the report's φ.
    Tilt,
    /// About the camera's y axis (image down): the report's θ.
    Pan,
}

impl JointRole {
    /// Index of the camera axis (0 = x, 1 = y) this joint turns about.
    pub fn camera_axis(self) -> usize {
        match self {
            JointRole::Tilt => 0,
            JointRole::Pan => 1,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            JointRole::Tilt => "tilt",
            JointRole::Pan => "pan",
        }
    }
}

/// One joint of the pan-tilt unit as the controller sees it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct JointSpec {
    pub role: JointRole,
    /// +1 when the joint axis is the camera axis, −1 when it is its opposite.
    pub sign: f64,
    pub limits_rad: [f64; 2],
}

/// The pan-tilt unit: the kinematic chain and what each of its joints is.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PanTilt {
    pub chain: TwoAxisChain,
    pub joints: [JointSpec; 2],
}

impl PanTilt {
    /// Index of the joint with this role.
    pub fn joint(&self, role: JointRole) -> usize {
        if self.joints[0].role == role { 0 } else { 1 }
    }
}

/// The camera body of report §4.2: a solid cuboid (`size_m` along the camera's x, y, z)
/// whose centre sits `pivot_offset_m[i]` from the rotation axis about camera axis `i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraBody {
    pub size_m: [f64; 3],
    pub mass_kg: f64,
    pub pivot_offset_m: [f64; 3],
}

impl CameraBody {
    /// Principal moments about the camera axes through the joint centre:
    /// `I_i = m (a_j² + a_k²) / 12 + m d_i²`.
    pub fn inertia_kg_m2(&self) -> [f64; 3] {
        let [w, h, d] = self.size_m;
        let m = self.mass_kg;
        let own = [
            m * (h * h + d * d) / 12.0,
            m * (w * w + d * d) / 12.0,
            m * (w * w + h * h) / 12.0,
        ];
        let mut out = [0.0; 3];
        for i in 0..3 {
            out[i] = own[i] + m * self.pivot_offset_m[i].powi(2);
        }
        out
    }
}

/// Damping and total stiffness per camera axis (x, y), before normalisation by n and before
/// damping compensation.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Tuning {
    pub damping_n_m_s_rad: [f64; 2],
    pub stiffness_n_m_rad: [f64; 2],
}

impl Tuning {
    /// Report eq. 4.10–4.11: critical damping whose peak speed, for an initial error of
    /// `max_displacement_rad`, equals `max_speed_rad_s`:
    /// `c_i = v_max · 2 I_i / (x₀ e⁻¹)`, `k_i = c_i² / (4 I_i)`.
    pub fn from_inertia(
        inertia_kg_m2: [f64; 3],
        max_speed_rad_s: f64,
        max_displacement_rad: f64,
    ) -> Tuning {
        let mut c = [0.0; 2];
        let mut k = [0.0; 2];
        for i in 0..2 {
            let inertia = inertia_kg_m2[i];
            c[i] = max_speed_rad_s * 2.0 * inertia / (max_displacement_rad * (-1.0f64).exp());
            k[i] = c[i] * c[i] / (4.0 * inertia);
        }
        Tuning {
            damping_n_m_s_rad: c,
            stiffness_n_m_rad: k,
        }
    }
}

/// Joint positions and velocities.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct JointState {
    pub q: [f64; 2],
    pub qd: [f64; 2],
}

/// The joint-space dynamics of the virtual camera.
#[derive(Clone, Debug)]
pub struct Dynamics {
    pub pan_tilt: PanTilt,
    /// Camera inertia about the joint centre, camera frame.
    pub inertia: Matrix3<f64>,
    /// Viscous damping per joint (N·m·s/rad), compensation included.
    pub joint_damping: [f64; 2],
}

impl Dynamics {
    /// Joint accelerations for the spring torque `torque_in_camera` (about the camera axes).
    pub fn acceleration(&self, s: &JointState, torque_in_camera: &Vector3<f64>) -> [f64; 2] {
        let chain = &self.pan_tilt.chain;
        let [j1, j2] = chain.camera_angular_jacobian(&s.q);
        let omega = j1 * s.qd[0] + j2 * s.qd[1];
        let i_omega = self.inertia * omega;
        let rhs = torque_in_camera
            - self.inertia * chain.camera_angular_jacobian_dot_qd(&s.q, &s.qd)
            - omega.cross(&i_omega);
        let ij1 = self.inertia * j1;
        let ij2 = self.inertia * j2;
        let (m11, m12, m22) = (j1.dot(&ij1), j1.dot(&ij2), j2.dot(&ij2));
        let b1 = j1.dot(&rhs) - self.joint_damping[0] * s.qd[0];
        let b2 = j2.dot(&rhs) - self.joint_damping[1] * s.qd[1];
        let det = m11 * m22 - m12 * m12;
        [(m22 * b1 - m12 * b2) / det, (m11 * b2 - m12 * b1) / det]
    }

    /// One classical RK4 step of length `dt` with the torque held over the step, then the
    /// joint limits as inelastic stops. Returns the acceleration at the step's start.
    pub(crate) fn rk4_step(
        &self,
        s: &mut JointState,
        torque_in_camera: &Vector3<f64>,
        dt: f64,
    ) -> [f64; 2] {
        let f = |x: &JointState| (x.qd, self.acceleration(x, torque_in_camera));
        let add = |x: &JointState, k: &([f64; 2], [f64; 2]), h: f64| JointState {
            q: [x.q[0] + h * k.0[0], x.q[1] + h * k.0[1]],
            qd: [x.qd[0] + h * k.1[0], x.qd[1] + h * k.1[1]],
        };
        let k1 = f(s);
        let k2 = f(&add(s, &k1, dt / 2.0));
        let k3 = f(&add(s, &k2, dt / 2.0));
        let k4 = f(&add(s, &k3, dt));
        for j in 0..2 {
            s.q[j] += dt / 6.0 * (k1.0[j] + 2.0 * k2.0[j] + 2.0 * k3.0[j] + k4.0[j]);
            s.qd[j] += dt / 6.0 * (k1.1[j] + 2.0 * k2.1[j] + 2.0 * k3.1[j] + k4.1[j]);
            let [lo, hi] = self.pan_tilt.joints[j].limits_rad;
            if s.q[j] < lo {
                s.q[j] = lo;
                s.qd[j] = s.qd[j].max(0.0);
            } else if s.q[j] > hi {
                s.q[j] = hi;
                s.qd[j] = s.qd[j].min(0.0);
            }
        }
        k1.1
    }

    /// Kinetic energy `½ ωᵀ I ω` (for tests of the dynamics).
    pub fn kinetic_energy(&self, s: &JointState) -> f64 {
        let [j1, j2] = self.pan_tilt.chain.camera_angular_jacobian(&s.q);
        let omega = j1 * s.qd[0] + j2 * s.qd[1];
        0.5 * omega.dot(&(self.inertia * omega))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::geometry::Joint;
    use nalgebra::{Isometry3, Unit};

    pub(crate) fn report_body() -> CameraBody {
        CameraBody {
            size_m: [0.145, 0.065, 0.06],
            mass_kg: 0.253,
            pivot_offset_m: [0.1165, 0.052, 0.0],
        }
    }

    pub(crate) fn tilt_first_pan_tilt(limit: f64) -> PanTilt {
        PanTilt {
            chain: TwoAxisChain {
                joints: [
                    Joint {
                        name: "tilt".into(),
                        axis: Unit::new_normalize(Vector3::x()),
                        point: Vector3::zeros(),
                    },
                    Joint {
                        name: "pan".into(),
                        axis: Unit::new_normalize(Vector3::y()),
                        point: Vector3::zeros(),
                    },
                ],
                base_from_camera_zero: Isometry3::identity(),
            },
            joints: [
                JointSpec {
                    role: JointRole::Tilt,
                    sign: 1.0,
                    limits_rad: [-limit, limit],
                },
                JointSpec {
                    role: JointRole::Pan,
                    sign: 1.0,
                    limits_rad: [-limit, limit],
                },
            ],
        }
    }

    /// Report §4.2, eq. 4.10–4.11, by hand:
    /// - cuboid 0.145 × 0.065 × 0.06 m, 0.253 kg: m/12 = 0.021083̅ kg;
    ///   I_xx = 0.021083̅ · (0.065² + 0.06²) = 0.021083̅ · 0.007825 = 1.649771e-4 kg·m²,
    ///   I_yy = 0.021083̅ · (0.145² + 0.06²) = 0.021083̅ · 0.024625 = 5.191771e-4 kg·m²;
    /// - parallel axes: I_1 = I_xx + 0.253 · 0.1165² = 1.649771e-4 + 3.433779e-3 = 3.598756e-3,
    ///   I_2 = I_yy + 0.253 · 0.052² = 5.191771e-4 + 6.84112e-4 = 1.203289e-3 kg·m²;
    /// - x₀ e⁻¹ = (π/2) · 0.3678794 = 0.5778637 rad; v_max = 6.18 rad/s;
    ///   c_1 = 6.18 · 2 · 3.598756e-3 / 0.5778637 = 7.697426e-2 N·m·s/rad,
    ///   c_2 = 6.18 · 2 · 1.203289e-3 / 0.5778637 = 2.573730e-2 N·m·s/rad;
    /// - k_1 = c_1² / (4 I_1) = 5.925037e-3 / 1.439503e-2 = 0.4116031 N·m/rad,
    ///   k_2 = c_2² / (4 I_2) = 6.624088e-4 / 4.813156e-3 = 0.1376246 N·m/rad.
    #[test]
    fn tuning_from_default_profile_matches_eq_4_10_and_4_11() {
        let inertia = report_body().inertia_kg_m2();
        assert!((inertia[0] - 3.598756e-3).abs() < 1e-9);
        assert!((inertia[1] - 1.203289e-3).abs() < 1e-9);
        let t = Tuning::from_inertia(inertia, 6.18, std::f64::consts::FRAC_PI_2);
        assert!((t.damping_n_m_s_rad[0] - 7.697426e-2).abs() < 1e-7, "{t:?}");
        assert!((t.damping_n_m_s_rad[1] - 2.573730e-2).abs() < 1e-7, "{t:?}");
        assert!((t.stiffness_n_m_rad[0] - 0.4116031).abs() < 1e-6, "{t:?}");
        assert!((t.stiffness_n_m_rad[1] - 0.1376246).abs() < 1e-6, "{t:?}");
        // The decay rate c/(2I) = v_max e / x₀ = 10.695 1/s is the same for both axes.
        for (c, i) in t.damping_n_m_s_rad.iter().zip(inertia) {
            let rate = c / (2.0 * i);
            assert!((rate - 6.18 * std::f64::consts::E / std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        }
    }

    #[test]
    fn energy_is_conserved_without_damping_or_torque() {
        // Coupled motion (large pan makes M₁₁ vary with q₂): the Coriolis terms must be right
        // for the kinetic energy to stay constant.
        let inertia = report_body().inertia_kg_m2();
        let dynamics = Dynamics {
            pan_tilt: tilt_first_pan_tilt(10.0),
            inertia: Matrix3::from_diagonal(&Vector3::from(inertia)),
            joint_damping: [0.0, 0.0],
        };
        let mut s = JointState {
            q: [0.1, 0.3],
            qd: [2.0, -1.5],
        };
        let e0 = dynamics.kinetic_energy(&s);
        for _ in 0..2000 {
            dynamics.rk4_step(&mut s, &Vector3::zeros(), 1e-3);
        }
        let e1 = dynamics.kinetic_energy(&s);
        assert!((e1 - e0).abs() / e0 < 1e-8, "energy drift {e0} -> {e1}");
    }

    #[test]
    fn joint_limits_are_inelastic_stops() {
        let dynamics = Dynamics {
            pan_tilt: tilt_first_pan_tilt(0.5),
            inertia: Matrix3::from_diagonal(&Vector3::from(report_body().inertia_kg_m2())),
            joint_damping: [0.0, 0.0],
        };
        let mut s = JointState {
            q: [0.49, 0.0],
            qd: [5.0, 0.0],
        };
        for _ in 0..10 {
            dynamics.rk4_step(&mut s, &Vector3::zeros(), 1e-3);
        }
        assert_eq!(s.q[0], 0.5);
        assert_eq!(s.qd[0], 0.0);
    }
}
