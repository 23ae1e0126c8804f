//! The telemetry simulator of algorithms.md §3 (dissertation ch. 4).
//!
//! A [`Simulation`] walks the gyro epochs of a scenario in mission-time order and yields, per
//! epoch, the truth, the gyro sample and the star frame (if one falls in the interval). All
//! randomness comes from ChaCha20 streams keyed by the scenario seed, one stream per noise
//! source, so the same seed gives the same bytes on every platform and another seed changes the
//! noise but not the truth.

pub mod body_motion;
pub mod gyro;
pub mod orbit;
pub mod quadrature;
pub mod star;
pub mod star_tracker;
pub mod truth;

use nalgebra::Vector3;
use padstream_messages::GyroStatus;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;

use crate::gyro_model::{GyroCalibration, GyroNoise};
use crate::telemetry::{GyroSample, StarFrame, StarlessInterval, TruthSample};
use crate::time::MissionTime;
use gyro::GyroErrorGenerator;
use star::StarFrameGenerator;
use truth::TruthModel;

/// Independent random streams of one seed.
#[derive(Debug, Clone, Copy)]
#[repr(u64)]
enum Stream {
    Gyro = 1,
    StarNoise = 2,
    Dropout = 3,
}

fn rng(seed: u64, stream: Stream) -> ChaCha20Rng {
    let mut r = ChaCha20Rng::seed_from_u64(seed);
    r.set_stream(stream as u64);
    r
}

/// Everything a simulation needs, in SI units and integer nanoseconds (built and validated by
/// [`crate::scenario::Scenario::sim_config`]).
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// Seed of all random streams.
    pub seed: u64,
    /// Length of the simulated span from mission time 0, ns.
    pub duration_ns: i64,
    /// Gyro sample interval, ns.
    pub gyro_period_ns: i64,
    /// Star-tracker frame interval, ns (≥ the gyro interval).
    pub star_period_ns: i64,
    /// The true motion.
    pub truth: TruthModel,
    /// The gyro's systematic errors.
    pub calibration: GyroCalibration,
    /// The gyro's random noise.
    pub noise: GyroNoise,
    /// Star-tracker 1-sigma per body axis, rad.
    pub star_sigma: Vector3<f64>,
    /// Probability that a frame is not delivered at all.
    pub dropout_probability: f64,
    /// Intervals in which the tracker is blind.
    pub starless: Vec<StarlessInterval>,
}

/// What the simulator produces for one gyro epoch `t_k`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Epoch {
    /// The truth at `t_k`.
    pub truth: TruthSample,
    /// The gyro sample over `[t_k, t_k + Δt]`.
    pub gyro: GyroSample,
    /// The star frame stamped in `[t_k, t_k + Δt)`, if one was emitted.
    pub star: Option<StarFrame>,
    /// The time stamp of a frame that was due in the interval but dropped out.
    pub dropped_star: Option<MissionTime>,
}

/// A whole simulated run in memory.
#[derive(Debug, Clone, Default)]
pub struct SimData {
    /// Gyro samples, one per epoch.
    pub gyro: Vec<GyroSample>,
    /// Star frames that were sent (valid and blind).
    pub stars: Vec<StarFrame>,
    /// Truth at every gyro epoch.
    pub truth: Vec<TruthSample>,
    /// The imposed starless intervals.
    pub starless: Vec<StarlessInterval>,
}

/// An iterator over the epochs of a scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    starless: Vec<StarlessInterval>,
    truth: TruthModel,
    gyro: GyroErrorGenerator,
    star: StarFrameGenerator,
    gyro_period_ns: i64,
    star_period_ns: i64,
    epochs: u64,
    k: u64,
    next_star_ns: i64,
    duration_ns: i64,
}

impl Simulation {
    /// A simulation of `config` from mission time 0.
    pub fn new(config: SimConfig) -> Simulation {
        let gyro = GyroErrorGenerator::new(
            config.calibration,
            config.noise,
            rng(config.seed, Stream::Gyro),
        );
        let starless = config.starless.clone();
        let star = StarFrameGenerator::new(
            config.star_sigma,
            config.starless,
            config.dropout_probability,
            rng(config.seed, Stream::StarNoise),
            rng(config.seed, Stream::Dropout),
        );
        Simulation {
            starless,
            truth: config.truth,
            gyro,
            star,
            gyro_period_ns: config.gyro_period_ns,
            star_period_ns: config.star_period_ns,
            epochs: (config.duration_ns / config.gyro_period_ns) as u64,
            k: 0,
            next_star_ns: 0,
            duration_ns: config.duration_ns,
        }
    }

    /// Number of gyro epochs (samples) in the whole run.
    pub fn epochs(&self) -> u64 {
        self.epochs
    }

    /// The true motion being simulated.
    pub fn truth_model(&self) -> &TruthModel {
        &self.truth
    }

    /// Runs the whole simulation into memory.
    pub fn collect_all(self) -> SimData {
        let n = self.epochs as usize;
        let mut data = SimData {
            gyro: Vec::with_capacity(n),
            stars: Vec::new(),
            truth: Vec::with_capacity(n),
            starless: self.starless.clone(),
        };
        for epoch in self {
            data.gyro.push(epoch.gyro);
            data.truth.push(epoch.truth);
            data.stars.extend(epoch.star);
        }
        data
    }
}

impl Iterator for Simulation {
    type Item = Epoch;

    fn next(&mut self) -> Option<Epoch> {
        if self.k >= self.epochs {
            return None;
        }
        let t = MissionTime(self.k as i64 * self.gyro_period_ns);
        let t_next = t.plus_ns(self.gyro_period_ns);
        let (t0, t1) = (t.as_secs_f64(), t_next.as_secs_f64());
        let dt = self.gyro_period_ns as f64 * 1e-9;

        let truth = TruthSample {
            time: t,
            attitude: self.truth.attitude(t0),
            body_rate_rad_s: self.truth.body_rate(t0),
            bias_rad_s: self.gyro.bias(),
        };
        let increment = self.truth.sensed_increment(t0, t1);
        let gyro = GyroSample {
            time: t,
            seq: self.k,
            interval_ns: self.gyro_period_ns,
            angle_increment_rad: self.gyro.measure(&increment, dt),
            status: GyroStatus::Valid,
        };
        let (mut star, mut dropped_star) = (None, None);
        if self.next_star_ns < t_next.ns() && self.next_star_ns < self.duration_ns {
            let ts = MissionTime(self.next_star_ns);
            star = self.star.frame(ts, &self.truth.attitude(ts.as_secs_f64()));
            if star.is_none() {
                dropped_star = Some(ts);
            }
            self.next_star_ns += self.star_period_ns;
        }
        self.k += 1;
        Some(Epoch {
            truth,
            gyro,
            star,
            dropped_star,
        })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = (self.epochs - self.k) as usize;
        (left, Some(left))
    }
}
