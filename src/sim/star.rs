//! Star-tracker frame generation: noisy attitude frames, starless intervals, dropouts.
//!
//! A frame is `p = rotq(v) ⊗ q_true` with `v ~ N(0, diag(σ²))` in body axes (algorithms.md §3).
//! Noise and dropout numbers are drawn for every frame instant whether or not the frame is
//! blind or dropped, so two scenarios that differ only in their gaps see the same noise
//! everywhere else (common random numbers make gap sweeps comparable).

use nalgebra::Vector3;
use rand::RngExt;
use rand_chacha::ChaCha20Rng;

use super::gyro::draw3;
use crate::attitude::{Quat, compose, rotq};
use crate::telemetry::{StarFrame, StarMeasurement, StarReading, StarlessInterval};
use crate::time::MissionTime;

/// Produces the frame (or the dropout) at each star-tracker instant.
#[derive(Debug, Clone)]
pub struct StarFrameGenerator {
    sigma: Vector3<f64>,
    starless: Vec<StarlessInterval>,
    dropout_probability: f64,
    bursts: Vec<(MissionTime, MissionTime)>,
    noise_rng: ChaCha20Rng,
    dropout_rng: ChaCha20Rng,
    seq: u64,
}

impl StarFrameGenerator {
    /// `sigma` per body axis in rad; `starless` intervals flag frames blind with their cause;
    /// each frame is independently dropped with `dropout_probability`, and every frame inside
    /// a dropout burst `[start, end)` is.
    pub fn new(
        sigma: Vector3<f64>,
        starless: Vec<StarlessInterval>,
        dropout_probability: f64,
        bursts: Vec<(MissionTime, MissionTime)>,
        noise_rng: ChaCha20Rng,
        dropout_rng: ChaCha20Rng,
    ) -> Self {
        StarFrameGenerator {
            sigma,
            starless,
            dropout_probability,
            bursts,
            noise_rng,
            dropout_rng,
            seq: 0,
        }
    }

    /// The frame at `time` for the true attitude `q_true`, or `None` for a dropout.
    pub fn frame(&mut self, time: MissionTime, q_true: &Quat) -> Option<StarFrame> {
        let v = draw3(&mut self.noise_rng).component_mul(&self.sigma);
        let u: f64 = self.dropout_rng.random();
        let seq = self.seq;
        self.seq += 1;
        let in_burst = self.bursts.iter().any(|&(a, b)| a <= time && time < b);
        if u < self.dropout_probability || in_burst {
            return None;
        }
        let reading = match self.starless.iter().find(|g| g.contains(time)) {
            Some(gap) => StarReading::Blind(gap.cause),
            None => StarReading::Valid(StarMeasurement {
                attitude: compose(&rotq(&v), q_true),
                sigma_rad: self.sigma,
                stars: 0,
            }),
        };
        Some(StarFrame { time, seq, reading })
    }
}
