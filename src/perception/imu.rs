//! The IMU: a model that turns true motion into noisy gyroscope and accelerometer samples,
//! an integrator that turns samples back into pose and velocity, and a helper that
//! differentiates a trajectory into the true motion the model needs.
//!
//! Noise follows the Kalibr / EuRoC continuous-time model, with ADIS16448 defaults: each
//! sample adds discrete white noise `σ_d = density / √dt` and a bias that walks by
//! `σ_b = random_walk · √dt` per sample. Randomness comes only from the RNG passed in, and
//! every sample draws the same 12 standard normals whatever the noise levels, so one seed
//! gives the same stream of draws for any noise setting.
//!
//! Frames and units: the world is z-up (REP-103), gravity `g = (0, 0, −9.81)` m/s² in it.
//! The gyroscope measures the angular velocity of `imu0` in `imu0` (rad/s); the
//! accelerometer the specific force `R_imuᵀ (a − g)` in `imu0` (m/s²), so a resting IMU
//! reads +9.81 along the world's up direction. Poses are `world_from_imu`.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, RngExt};
use rand_distr::StandardNormal;

/// Standard gravity as the project uses it, m/s².
pub(crate) const GRAVITY_M_S2: f64 = 9.81;

/// Gravity in the z-up world, m/s².
pub(crate) fn gravity_in_world() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, -GRAVITY_M_S2)
}

/// Continuous-time noise parameters (Kalibr's names, which the EuRoC `imu.yaml` uses).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuNoise {
    /// rad/s/√Hz.
    pub gyroscope_noise_density: f64,
    /// rad/s²/√Hz.
    pub gyroscope_random_walk: f64,
    /// m/s²/√Hz.
    pub accelerometer_noise_density: f64,
    /// m/s³/√Hz.
    pub accelerometer_random_walk: f64,
    /// The nominal sample rate, Hz (the model uses the `dt_s` it is given).
    pub rate_hz: f64,
}

impl ImuNoise {
    /// The ADIS16448 of the ETH VI-sensor, as in the EuRoC data set's `imu.yaml`.
    pub(crate) fn adis16448() -> ImuNoise {
        ImuNoise {
            gyroscope_noise_density: 1.6968e-4,
            gyroscope_random_walk: 1.9393e-5,
            accelerometer_noise_density: 2.0e-3,
            accelerometer_random_walk: 3.0e-3,
            rate_hz: 200.0,
        }
    }

    /// A perfect IMU at the same rate.
    pub fn none() -> ImuNoise {
        ImuNoise {
            gyroscope_noise_density: 0.0,
            gyroscope_random_walk: 0.0,
            accelerometer_noise_density: 0.0,
            accelerometer_random_walk: 0.0,
            ..ImuNoise::adis16448()
        }
    }

    /// The nominal sample interval, s.
    pub fn dt_s(&self) -> f64 {
        1.0 / self.rate_hz
    }
}

impl Default for ImuNoise {
    fn default() -> ImuNoise {
        ImuNoise::adis16448()
    }
}

/// The true motion of the IMU at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuTruth {
    pub world_from_imu: Isometry3<f64>,
    /// Not measured; carried so that an integrator can start from the truth.
    pub velocity_in_world: Vector3<f64>,
    /// The angular velocity of `imu0` relative to the world, in `imu0`, rad/s.
    pub angular_velocity_in_imu: Vector3<f64>,
    /// The acceleration of the IMU's origin, in the world, m/s².
    pub acceleration_in_world: Vector3<f64>,
}

impl ImuTruth {
    /// The IMU's true motion at the middle of three poses `h_s` apart (central
    /// differences): how the rail loop's simulated IMU measures the camera body.
    ///
    /// `h_s` is the IMU period, not the loop step: the acceleration is then the mean over
    /// the period, so integrating the samples telescopes to the poses' own velocity change.
    /// A rig whose pose moves in steps (the hardware rig corrects its extrapolation at every
    /// 20 Hz read) would otherwise show a step as a one-millisecond spike that a 5 ms sample
    /// blows up fivefold, or misses entirely.
    pub fn from_poses(poses: &[Isometry3<f64>; 3], h_s: f64) -> ImuTruth {
        let x = |i: usize| poses[i].translation.vector;
        let pose = poses[1];
        let phi = |p: &Isometry3<f64>| (pose.rotation.inverse() * p.rotation).scaled_axis();
        ImuTruth {
            world_from_imu: pose,
            velocity_in_world: (x(2) - x(0)) / (2.0 * h_s),
            angular_velocity_in_imu: (phi(&poses[2]) - phi(&poses[0])) / (2.0 * h_s),
            acceleration_in_world: (x(2) - 2.0 * x(1) + x(0)) / (h_s * h_s),
        }
    }

    /// What a perfect accelerometer reads: `R_imuᵀ (a − g)`, m/s².
    pub(crate) fn specific_force_in_imu(&self) -> Vector3<f64> {
        self.world_from_imu
            .rotation
            .inverse_transform_vector(&(self.acceleration_in_world - gravity_in_world()))
    }
}

/// One IMU sample, both vectors in `imu0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    pub angular_velocity_rad_s: Vector3<f64>,
    pub linear_acceleration_m_s2: Vector3<f64>,
}

/// A noisy IMU: the noise parameters and the current biases.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuModel {
    noise: ImuNoise,
    gyroscope_bias_rad_s: Vector3<f64>,
    accelerometer_bias_m_s2: Vector3<f64>,
}

fn normal3<R: Rng + ?Sized>(rng: &mut R) -> Vector3<f64> {
    Vector3::new(
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
        rng.sample(StandardNormal),
    )
}

impl ImuModel {
    /// An IMU whose biases start at zero.
    pub fn new(noise: ImuNoise) -> ImuModel {
        ImuModel::with_biases(noise, Vector3::zeros(), Vector3::zeros())
    }

    pub(crate) fn with_biases(
        noise: ImuNoise,
        gyroscope_bias_rad_s: Vector3<f64>,
        accelerometer_bias_m_s2: Vector3<f64>,
    ) -> ImuModel {
        ImuModel {
            noise,
            gyroscope_bias_rad_s,
            accelerometer_bias_m_s2,
        }
    }

    pub fn noise(&self) -> &ImuNoise {
        &self.noise
    }

    pub fn gyroscope_bias_rad_s(&self) -> Vector3<f64> {
        self.gyroscope_bias_rad_s
    }

    pub fn accelerometer_bias_m_s2(&self) -> Vector3<f64> {
        self.accelerometer_bias_m_s2
    }

    /// One sample of `truth`, `dt_s` after the previous one: the biases walk first, then
    /// the sample is truth + bias + white noise. Panics if `dt_s` is not positive and
    /// finite (the noise would be undefined).
    pub fn measure<R: Rng + ?Sized>(
        &mut self,
        truth: &ImuTruth,
        dt_s: f64,
        rng: &mut R,
    ) -> ImuSample {
        assert!(
            dt_s > 0.0 && dt_s.is_finite(),
            "imu sample interval {dt_s} s must be positive"
        );
        let n = &self.noise;
        let sqrt_dt = dt_s.sqrt();
        // Always the same draws in the same order (see the module doc).
        let gyro_white = normal3(rng) * (n.gyroscope_noise_density / sqrt_dt);
        let accel_white = normal3(rng) * (n.accelerometer_noise_density / sqrt_dt);
        self.gyroscope_bias_rad_s += normal3(rng) * (n.gyroscope_random_walk * sqrt_dt);
        self.accelerometer_bias_m_s2 += normal3(rng) * (n.accelerometer_random_walk * sqrt_dt);
        ImuSample {
            angular_velocity_rad_s: truth.angular_velocity_in_imu
                + self.gyroscope_bias_rad_s
                + gyro_white,
            linear_acceleration_m_s2: truth.specific_force_in_imu()
                + self.accelerometer_bias_m_s2
                + accel_white,
        }
    }
}

/// Dead reckoning from IMU samples on SO(3) × R³ × R³.
///
/// Between two samples `dt_s` apart the angular velocity and the world acceleration are
/// taken as linear (the midpoint scheme, with the second-order coning term for the
/// rotation): `Δθ = ω̄ dt + (ω₀ × ω₁) dt² / 12`, `R₁ = R₀ Exp(Δθ)`,
/// `v₁ = v₀ + (a₀ + a₁) dt / 2`, `p₁ = p₀ + v₀ dt + (a₀ / 3 + a₁ / 6) dt²` with
/// `aᵢ = Rᵢ (fᵢ − b_a) + g`. The global error is second order in dt.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuIntegrator {
    world_from_imu: Isometry3<f64>,
    velocity_in_world: Vector3<f64>,
    /// `imu_at_reset_from_imu`: the rotation since the last reset.
    relative_rotation: UnitQuaternion<f64>,
    gyroscope_bias_rad_s: Vector3<f64>,
    accelerometer_bias_m_s2: Vector3<f64>,
}

impl ImuIntegrator {
    /// Starts at a pose and velocity, with zero bias estimates.
    pub fn new(world_from_imu: Isometry3<f64>, velocity_in_world: Vector3<f64>) -> ImuIntegrator {
        ImuIntegrator {
            world_from_imu,
            velocity_in_world,
            relative_rotation: UnitQuaternion::identity(),
            gyroscope_bias_rad_s: Vector3::zeros(),
            accelerometer_bias_m_s2: Vector3::zeros(),
        }
    }

    /// Bias estimates subtracted from every sample.
    pub fn set_biases(
        &mut self,
        gyroscope_bias_rad_s: Vector3<f64>,
        accelerometer_bias_m_s2: Vector3<f64>,
    ) {
        self.gyroscope_bias_rad_s = gyroscope_bias_rad_s;
        self.accelerometer_bias_m_s2 = accelerometer_bias_m_s2;
    }

    /// Restarts from a new state (and resets the relative rotation).
    pub fn reset(&mut self, world_from_imu: Isometry3<f64>, velocity_in_world: Vector3<f64>) {
        self.world_from_imu = world_from_imu;
        self.velocity_in_world = velocity_in_world;
        self.reset_relative_rotation();
    }

    /// Starts a new relative rotation (for a gyro prior between two camera frames).
    pub(crate) fn reset_relative_rotation(&mut self) {
        self.relative_rotation = UnitQuaternion::identity();
    }

    /// Integrates over the interval from `previous` to `current`, `dt_s` apart.
    pub fn integrate(&mut self, previous: &ImuSample, current: &ImuSample, dt_s: f64) {
        let w0 = previous.angular_velocity_rad_s - self.gyroscope_bias_rad_s;
        let w1 = current.angular_velocity_rad_s - self.gyroscope_bias_rad_s;
        let dtheta = (w0 + w1) * (0.5 * dt_s) + w0.cross(&w1) * (dt_s * dt_s / 12.0);
        let delta = UnitQuaternion::from_scaled_axis(dtheta);
        let r0 = self.world_from_imu.rotation;
        let r1 = r0 * delta;
        let g = gravity_in_world();
        let a0 = r0 * (previous.linear_acceleration_m_s2 - self.accelerometer_bias_m_s2) + g;
        let a1 = r1 * (current.linear_acceleration_m_s2 - self.accelerometer_bias_m_s2) + g;
        let v0 = self.velocity_in_world;
        let p1 = self.world_from_imu.translation.vector
            + v0 * dt_s
            + (a0 / 3.0 + a1 / 6.0) * (dt_s * dt_s);
        self.velocity_in_world = v0 + (a0 + a1) * (0.5 * dt_s);
        // Renormalise: thousands of products would otherwise drift off the unit sphere.
        self.world_from_imu = Isometry3::from_parts(
            Translation3::from(p1),
            UnitQuaternion::new_normalize(*r1.quaternion()),
        );
        self.relative_rotation =
            UnitQuaternion::new_normalize(*(self.relative_rotation * delta).quaternion());
    }

    pub fn world_from_imu(&self) -> Isometry3<f64> {
        self.world_from_imu
    }

    pub fn velocity_in_world(&self) -> Vector3<f64> {
        self.velocity_in_world
    }

    /// `imu_at_reset_from_imu`: the rotation since the last reset, from the gyroscope
    /// alone (gravity and accelerometer play no part).
    pub fn relative_rotation(&self) -> UnitQuaternion<f64> {
        self.relative_rotation
    }
}

/// The rotation a gyro saw: stamped angular velocities (rad/s, in the IMU frame; stamps in
/// ns of the sensor's clock) integrated by the trapezoid rule between consecutive stamps.
/// For checks that compare a joint's commanded turn with what the IMU felt (`check-rig`);
/// a sample not newer than the previous one only replaces it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GyroIntegrator {
    last: Option<(u64, Vector3<f64>)>,
    rotation: UnitQuaternion<f64>,
    samples: usize,
}

impl Default for GyroIntegrator {
    fn default() -> Self {
        GyroIntegrator {
            last: None,
            rotation: UnitQuaternion::identity(),
            samples: 0,
        }
    }
}

impl GyroIntegrator {
    pub fn push(&mut self, stamp_ns: u64, angular_velocity_rad_s: Vector3<f64>) {
        if let Some((t0, w0)) = self.last
            && stamp_ns > t0
        {
            let dt_s = (stamp_ns - t0) as f64 * 1e-9;
            self.rotation *=
                UnitQuaternion::from_scaled_axis((w0 + angular_velocity_rad_s) * (0.5 * dt_s));
        }
        self.last = Some((stamp_ns, angular_velocity_rad_s));
        self.samples += 1;
    }

    /// The rotation since the first sample, as a rotation vector in the IMU frame, rad.
    pub fn rotation_rad(&self) -> Vector3<f64> {
        self.rotation.scaled_axis()
    }

    pub fn samples(&self) -> usize {
        self.samples
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The difference step [`imu_truth_at`] is meant for: with its fourth-order stencils the
    /// truncation error is ~h⁴ and rounding ~ε/h², both below 1e-9 for motions of a few metres
    /// and radians per second.
    const DEFAULT_DIFFERENCE_STEP_S: f64 = 1e-2;

    /// The true IMU motion, for the tests, at `t_s` of a smooth trajectory `world_from_imu(t)`, by fourth-order
    /// central differences with step `h_s` (evaluates the trajectory at t, t ± h, t ± 2h).
    /// The angular velocity is the derivative of `log(R(t)ᵀ R(t + s))` at s = 0, i.e. in the
    /// IMU frame. The trajectory must be smooth over [t − 2h, t + 2h]; across a jump in
    /// acceleration (the rail's trapezoid) the result is smeared over that window, and an
    /// analytic `ImuTruth` is better there.
    fn imu_truth_at(
        world_from_imu: impl Fn(f64) -> Isometry3<f64>,
        t_s: f64,
        h_s: f64,
    ) -> ImuTruth {
        let pose = world_from_imu(t_s);
        let (p_m1, p_p1) = (world_from_imu(t_s - h_s), world_from_imu(t_s + h_s));
        let (p_m2, p_p2) = (
            world_from_imu(t_s - 2.0 * h_s),
            world_from_imu(t_s + 2.0 * h_s),
        );
        let x = |p: &Isometry3<f64>| p.translation.vector;
        let velocity_in_world =
            (8.0 * (x(&p_p1) - x(&p_m1)) - (x(&p_p2) - x(&p_m2))) / (12.0 * h_s);
        let acceleration_in_world =
            (16.0 * (x(&p_p1) + x(&p_m1)) - (x(&p_p2) + x(&p_m2)) - 30.0 * x(&pose))
                / (12.0 * h_s * h_s);
        let phi = |p: &Isometry3<f64>| (pose.rotation.inverse() * p.rotation).scaled_axis();
        let angular_velocity_in_imu =
            (8.0 * (phi(&p_p1) - phi(&p_m1)) - (phi(&p_p2) - phi(&p_m2))) / (12.0 * h_s);
        ImuTruth {
            world_from_imu: pose,
            velocity_in_world,
            angular_velocity_in_imu,
            acceleration_in_world,
        }
    }

    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The cart moves along the rail (x = 0.4 sin 0.8t) while the camera pans
    /// (yaw 0.5 sin t) and tilts (pitch 0.2 sin 2t); the IMU sits 5 cm forward and 10 cm
    /// up from the joint axes, so it also sees the lever-arm accelerations.
    fn cart_and_camera(t: f64) -> Isometry3<f64> {
        let base = Isometry3::translation(0.4 * (0.8 * t).sin(), 0.0, 0.0);
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.5 * t.sin());
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.2 * (2.0 * t).sin());
        let joints = Isometry3::from_parts(Translation3::identity(), yaw * pitch);
        base * joints * Isometry3::translation(0.05, 0.0, 0.1)
    }

    /// The analytic angular velocity of [`cart_and_camera`] in the IMU frame:
    /// R = Rz(ψ) Ry(θ) gives ω_imu = Ry(θ)ᵀ (0, 0, ψ̇) + (0, θ̇, 0).
    fn cart_and_camera_omega(t: f64) -> Vector3<f64> {
        let (theta, psi_dot, theta_dot) =
            (0.2 * (2.0 * t).sin(), 0.5 * t.cos(), 0.4 * (2.0 * t).cos());
        let ry = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), theta);
        ry.inverse_transform_vector(&Vector3::new(0.0, 0.0, psi_dot))
            + Vector3::new(0.0, theta_dot, 0.0)
    }

    #[test]
    fn truth_matches_the_analytic_derivatives() {
        for t in [0.0, 0.7, 3.0, 9.5] {
            let truth = imu_truth_at(cart_and_camera, t, DEFAULT_DIFFERENCE_STEP_S);
            let omega = cart_and_camera_omega(t);
            let err = (truth.angular_velocity_in_imu - omega).norm();
            assert!(err < 1e-8, "ω error {err} at {t}");
            // A pure translation: x = 0.4 sin 0.8t.
            let still = |s: f64| Isometry3::translation(0.4 * (0.8 * s).sin(), 0.0, 0.0);
            let truth = imu_truth_at(still, t, DEFAULT_DIFFERENCE_STEP_S);
            let a = -0.4 * 0.64 * (0.8 * t).sin();
            assert!((truth.acceleration_in_world - Vector3::new(a, 0.0, 0.0)).norm() < 1e-9);
            assert!((truth.velocity_in_world.x - 0.32 * (0.8 * t).cos()).abs() < 1e-9);
            // At rest the accelerometer reads +g up.
            assert!((truth.specific_force_in_imu() - Vector3::new(a, 0.0, 9.81)).norm() < 1e-9);
        }
    }

    /// Measures the trajectory without noise at `rate_hz` for 10 s and integrates back;
    /// returns the largest position and rotation errors and the final relative rotation
    /// error.
    fn dead_reckoning_errors(rate_hz: f64) -> (f64, f64, f64) {
        let dt_s = 1.0 / rate_hz;
        let n = (10.0 * rate_hz).round() as usize;
        let mut model = ImuModel::new(ImuNoise::none());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let truth0 = imu_truth_at(cart_and_camera, 0.0, DEFAULT_DIFFERENCE_STEP_S);
        let mut integrator = ImuIntegrator::new(truth0.world_from_imu, truth0.velocity_in_world);
        let mut previous = model.measure(&truth0, dt_s, &mut rng);
        let (mut max_pos_m, mut max_rot_rad): (f64, f64) = (0.0, 0.0);
        for k in 1..=n {
            let truth = imu_truth_at(cart_and_camera, k as f64 * dt_s, DEFAULT_DIFFERENCE_STEP_S);
            let sample = model.measure(&truth, dt_s, &mut rng);
            integrator.integrate(&previous, &sample, dt_s);
            previous = sample;
            let est = integrator.world_from_imu();
            max_pos_m = max_pos_m
                .max((est.translation.vector - truth.world_from_imu.translation.vector).norm());
            max_rot_rad = max_rot_rad.max(est.rotation.angle_to(&truth.world_from_imu.rotation));
        }
        let truth_end = cart_and_camera(10.0);
        let relative_true = truth0.world_from_imu.rotation.inverse() * truth_end.rotation;
        let relative_err = integrator.relative_rotation().angle_to(&relative_true);
        (max_pos_m, max_rot_rad, relative_err)
    }

    #[test]
    fn noiseless_samples_integrate_back_to_the_trajectory() {
        let (pos_200, rot_200, rel_200) = dead_reckoning_errors(200.0);
        let (pos_400, rot_400, _) = dead_reckoning_errors(400.0);
        // Leading-order rotation bound: linear interpolation of ω costs dt³/12 · |ω̈| per
        // step (the trapezoid rule), so at most T · dt² / 12 · max|ω̈| over T.
        let h = 1e-3;
        let max_omega_ddot = (0..=10_000)
            .map(|i| {
                let t = i as f64 * 1e-3;
                ((cart_and_camera_omega(t + h) - 2.0 * cart_and_camera_omega(t)
                    + cart_and_camera_omega(t - h))
                    / (h * h))
                    .norm()
            })
            .fold(0.0, f64::max);
        let dt_s = 1.0 / 200.0;
        let rot_bound_rad = 10.0 * dt_s * dt_s / 12.0 * max_omega_ddot;
        println!(
            "10 s dead reckoning: 200 Hz max position error {pos_200:.3e} m, rotation \
             {rot_200:.3e} rad (bound {rot_bound_rad:.3e}), relative rotation at the end \
             {rel_200:.3e} rad; 400 Hz {pos_400:.3e} m, {rot_400:.3e} rad; ratios {:.2} \
             (position), {:.2} (rotation)",
            pos_200 / pos_400,
            rot_200 / rot_400
        );
        // Stated bound: 1 mm over 10 s at 200 Hz.
        assert!(pos_200 < 1e-3, "{pos_200}");
        assert!(rot_200 < rot_bound_rad, "{rot_200}");
        assert!(rel_200 < rot_bound_rad, "{rel_200}");
        // Second order: halving dt quarters the errors.
        for ratio in [pos_200 / pos_400, rot_200 / rot_400] {
            assert!((3.0..5.0).contains(&ratio), "convergence ratio {ratio}");
        }
    }

    #[test]
    fn same_seed_gives_the_same_samples() {
        let truth = imu_truth_at(cart_and_camera, 1.0, DEFAULT_DIFFERENCE_STEP_S);
        let run = |seed: u64| {
            let mut model = ImuModel::new(ImuNoise::adis16448());
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            (0..50)
                .map(|_| model.measure(&truth, 0.005, &mut rng))
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn noise_statistics_match_the_densities_and_random_walks() {
        let noise = ImuNoise::adis16448();
        let dt_s = noise.dt_s();
        let steps = 2000; // 10 s
        let seeds = 300;
        let truth = imu_truth_at(cart_and_camera, 2.0, DEFAULT_DIFFERENCE_STEP_S);
        let (w, f) = (truth.angular_velocity_in_imu, truth.specific_force_in_imu());
        let mut gyro_bias_sq = 0.0;
        let mut accel_bias_sq = 0.0;
        let mut gyro_white_sq = 0.0;
        let mut accel_white_sq = 0.0;
        for seed in 0..seeds {
            let mut model = ImuModel::new(noise);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..steps {
                let s = model.measure(&truth, dt_s, &mut rng);
                gyro_white_sq +=
                    (s.angular_velocity_rad_s - w - model.gyroscope_bias_rad_s()).norm_squared();
                accel_white_sq +=
                    (s.linear_acceleration_m_s2 - f - model.accelerometer_bias_m_s2())
                        .norm_squared();
            }
            gyro_bias_sq += model.gyroscope_bias_rad_s().norm_squared();
            accel_bias_sq += model.accelerometer_bias_m_s2().norm_squared();
        }
        let axes = 3.0 * seeds as f64;
        let t_s = steps as f64 * dt_s;
        // After T the bias of each axis has variance rw² T.
        let gyro_rw_ratio =
            (gyro_bias_sq / axes).sqrt() / (noise.gyroscope_random_walk * t_s.sqrt());
        let accel_rw_ratio =
            (accel_bias_sq / axes).sqrt() / (noise.accelerometer_random_walk * t_s.sqrt());
        // White noise per axis and sample: density / √dt.
        let samples = axes * steps as f64;
        let gyro_white_ratio =
            (gyro_white_sq / samples).sqrt() / (noise.gyroscope_noise_density / dt_s.sqrt());
        let accel_white_ratio =
            (accel_white_sq / samples).sqrt() / (noise.accelerometer_noise_density / dt_s.sqrt());
        println!(
            "measured/expected σ: gyro bias {gyro_rw_ratio:.3}, accel bias {accel_rw_ratio:.3}, \
             gyro white {gyro_white_ratio:.4}, accel white {accel_white_ratio:.4}"
        );
        // 900 bias values: the σ estimate has a relative spread of 1/√1800 ≈ 2.4 %, so
        // ±10 % is four standard deviations.
        assert!((0.9..1.1).contains(&gyro_rw_ratio), "{gyro_rw_ratio}");
        assert!((0.9..1.1).contains(&accel_rw_ratio), "{accel_rw_ratio}");
        // 1.8 million white samples: spread 0.05 %.
        assert!(
            (0.995..1.005).contains(&gyro_white_ratio),
            "{gyro_white_ratio}"
        );
        assert!(
            (0.995..1.005).contains(&accel_white_ratio),
            "{accel_white_ratio}"
        );
    }

    #[test]
    fn no_noise_measures_the_truth_exactly() {
        let truth = imu_truth_at(cart_and_camera, 4.2, DEFAULT_DIFFERENCE_STEP_S);
        let mut model = ImuModel::new(ImuNoise::none());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let s = model.measure(&truth, 0.005, &mut rng);
        assert_eq!(s.angular_velocity_rad_s, truth.angular_velocity_in_imu);
        assert_eq!(s.linear_acceleration_m_s2, truth.specific_force_in_imu());
    }

    #[test]
    fn three_poses_give_the_motion_over_the_period() {
        // x = ½ a t² and yaw = w t: central differences are exact for both (up to rounding).
        let (a, w, h) = (0.3, 0.7, 5e-3);
        let pose = |t: f64| {
            Isometry3::from_parts(
                Translation3::new(0.5 * a * t * t, 0.0, 1.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, w * t),
            )
        };
        let t = 1.3;
        let truth = ImuTruth::from_poses(&[pose(t - h), pose(t), pose(t + h)], h);
        assert!(
            (truth.acceleration_in_world.x - a).abs() < 1e-9,
            "{truth:?}"
        );
        assert!(
            (truth.velocity_in_world.x - a * t).abs() < 1e-12,
            "{truth:?}"
        );
        assert!(
            (truth.angular_velocity_in_imu.z - w).abs() < 1e-12,
            "{truth:?}"
        );
        assert_eq!(truth.world_from_imu, pose(t));
    }

    #[test]
    fn a_steady_gyro_integrates_to_its_rate_times_the_time() {
        let mut gyro = GyroIntegrator::default();
        let w = Vector3::new(0.0, 0.5, 0.0);
        for k in 0..=200u64 {
            gyro.push(k * 5_000_000, w);
        }
        // A stale sample does not add time.
        gyro.push(500_000_000, w);
        assert_eq!(gyro.samples(), 202);
        assert!(
            (gyro.rotation_rad() - w * 1.0).norm() < 1e-12,
            "{}",
            gyro.rotation_rad()
        );
    }
}
