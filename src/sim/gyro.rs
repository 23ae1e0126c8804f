//! Gyro measurement generation: the error model of algorithms.md §2, drawn exactly.

use nalgebra::Vector3;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::gyro_model::{GyroCalibration, GyroNoise};

/// Turns true angle increments into measured ones, carrying the bias random walk and the
/// angle white noise of the previous readout from one interval to the next.
#[derive(Debug, Clone)]
pub struct GyroErrorGenerator {
    calibration: GyroCalibration,
    noise: GyroNoise,
    rng: ChaCha20Rng,
    bias: Vector3<f64>,
    previous_awn: Vector3<f64>,
}

impl GyroErrorGenerator {
    /// Starts at the calibration's bias; the first readout's angle white noise is drawn now.
    pub fn new(calibration: GyroCalibration, noise: GyroNoise, mut rng: ChaCha20Rng) -> Self {
        let previous_awn = draw3(&mut rng) * noise.angle_white_noise;
        GyroErrorGenerator {
            bias: calibration.bias,
            calibration,
            noise,
            rng,
            previous_awn,
        }
    }

    /// The true bias at the start of the next interval, rad/s.
    pub fn bias(&self) -> Vector3<f64> {
        self.bias
    }

    /// The measured increment (rad) over an interval of `dt_s` seconds whose true increment is
    /// `true_increment`; advances the bias random walk.
    ///
    /// Per axis, with independent standard normals z1…z4 (algorithms.md §2, exact discrete
    /// form): `Δb = σ_u √Δt z1`; bias angle `b Δt + σ_u Δt^{3/2} (z1/2 + z2/(2√3))`; ARW angle
    /// `σ_v √Δt z3`; AWN `Q z4` on the closing readout, minus the opening readout's.
    pub fn measure(&mut self, true_increment: &Vector3<f64>, dt_s: f64) -> Vector3<f64> {
        let GyroNoise {
            angle_white_noise: q,
            angle_random_walk: sigma_v,
            rate_random_walk: sigma_u,
        } = self.noise;
        let sqrt_dt = dt_s.sqrt();
        let mut bias_angle = Vector3::zeros();
        let mut arw = Vector3::zeros();
        let mut awn = Vector3::zeros();
        let mut bias_step = Vector3::zeros();
        for axis in 0..3 {
            let [z1, z2, z3, z4]: [f64; 4] = std::array::from_fn(|_| normal(&mut self.rng));
            bias_angle[axis] = self.bias[axis] * dt_s
                + sigma_u * dt_s * sqrt_dt * (0.5 * z1 + z2 / (2.0 * 3f64.sqrt()));
            bias_step[axis] = sigma_u * sqrt_dt * z1;
            arw[axis] = sigma_v * sqrt_dt * z3;
            awn[axis] = q * z4;
        }
        let measured = self
            .calibration
            .measure_increment(true_increment, &Vector3::zeros(), dt_s)
            + bias_angle
            + arw
            + (awn - self.previous_awn);
        self.bias += bias_step;
        self.previous_awn = awn;
        measured
    }
}

fn normal(rng: &mut ChaCha20Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// Three independent standard normals.
pub(crate) fn draw3(rng: &mut ChaCha20Rng) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng))
}
