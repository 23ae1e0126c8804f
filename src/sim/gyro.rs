//! Gyro measurement generation: the error model of algorithms.md §2, drawn exactly.

use nalgebra::Vector3;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::sensors::gyro_model::{GyroCalibration, GyroNoise};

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
        let mut bias_angle = Vector3::zeros();
        let mut arw = Vector3::zeros();
        let mut awn = Vector3::zeros();
        let mut bias_step = Vector3::zeros();
        for axis in 0..3 {
            let d = AxisDraw::new(&mut self.rng, &self.noise, self.bias[axis], dt_s);
            bias_angle[axis] = d.bias_angle;
            bias_step[axis] = d.bias_step;
            arw[axis] = d.arw;
            awn[axis] = d.awn;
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

/// One axis' random errors over one interval (algorithms.md §2, exact discrete form), drawn as
/// four standard normals z1…z4 in this order.
#[derive(Debug, Clone, Copy, PartialEq)]
struct AxisDraw {
    /// `b Δt + σ_u Δt^{3/2} (z1/2 + z2/(2√3))`, rad.
    bias_angle: f64,
    /// `σ_u √Δt z1`, rad/s.
    bias_step: f64,
    /// `σ_v √Δt z3`, rad.
    arw: f64,
    /// `Q z4`, rad: the closing readout's angle white noise.
    awn: f64,
}

impl AxisDraw {
    fn new(rng: &mut ChaCha20Rng, noise: &GyroNoise, bias: f64, dt_s: f64) -> AxisDraw {
        let GyroNoise {
            angle_white_noise: q,
            angle_random_walk: sigma_v,
            rate_random_walk: sigma_u,
        } = *noise;
        let sqrt_dt = dt_s.sqrt();
        let [z1, z2, z3, z4]: [f64; 4] = std::array::from_fn(|_| normal(rng));
        AxisDraw {
            bias_angle: bias * dt_s
                + sigma_u * dt_s * sqrt_dt * (0.5 * z1 + z2 / (2.0 * 3f64.sqrt())),
            bias_step: sigma_u * sqrt_dt * z1,
            arw: sigma_v * sqrt_dt * z3,
            awn: q * z4,
        }
    }
}

/// Per-axis measurements of a package of single-axis gyros on input axes `h_i` (body frame):
/// `m_i = (1 + k_i) h_iᵀ Δθ + b_i Δt + noise`, each axis with its own bias random walk, angle
/// random walk and angle white noise of the same [`GyroNoise`] (algorithms.md §2 per axis).
#[derive(Debug, Clone)]
pub struct AxesErrorGenerator {
    axes: Vec<Vector3<f64>>,
    scale_factor: Vec<f64>,
    noise: GyroNoise,
    rng: ChaCha20Rng,
    bias: Vec<f64>,
    previous_awn: Vec<f64>,
}

impl AxesErrorGenerator {
    /// Gyros on `axes` (unit, body frame) with initial biases `bias` (rad/s) and scale factor
    /// errors `scale_factor`, one per axis; the first readouts' angle white noise is drawn now.
    pub fn new(
        axes: Vec<Vector3<f64>>,
        bias: Vec<f64>,
        scale_factor: Vec<f64>,
        noise: GyroNoise,
        mut rng: ChaCha20Rng,
    ) -> Self {
        let previous_awn = axes
            .iter()
            .map(|_| normal(&mut rng) * noise.angle_white_noise)
            .collect();
        AxesErrorGenerator {
            axes,
            scale_factor,
            noise,
            rng,
            bias,
            previous_awn,
        }
    }

    /// The true bias of each axis at the start of the next interval, rad/s.
    pub fn bias(&self) -> &[f64] {
        &self.bias
    }

    /// Each axis' measured increment (rad) over `dt_s` seconds of true body increment
    /// `true_increment`; advances the bias random walks.
    pub fn measure(&mut self, true_increment: &Vector3<f64>, dt_s: f64) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.axes.len());
        for i in 0..self.axes.len() {
            let d = AxisDraw::new(&mut self.rng, &self.noise, self.bias[i], dt_s);
            let sensed = (1.0 + self.scale_factor[i]) * self.axes[i].dot(true_increment);
            out.push(sensed + d.bias_angle + d.arw + (d.awn - self.previous_awn[i]));
            self.bias[i] += d.bias_step;
            self.previous_awn[i] = d.awn;
        }
        out
    }
}

fn normal(rng: &mut ChaCha20Rng) -> f64 {
    StandardNormal.sample(rng)
}

/// Three independent standard normals.
pub(crate) fn draw3(rng: &mut ChaCha20Rng) -> Vector3<f64> {
    Vector3::new(normal(rng), normal(rng), normal(rng))
}
