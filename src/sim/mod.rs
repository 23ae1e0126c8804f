//! The telemetry simulator of algorithms.md §3 (dissertation ch. 4).
//!
//! A [`Simulation`] walks the gyro epochs of a scenario in mission-time order and yields, per
//! epoch, the truth, the gyro sample and the star frame (if one falls in the interval). All
//! randomness comes from ChaCha20 streams keyed by the scenario seed, one stream per noise
//! source, so the same seed gives the same bytes on every platform and another seed changes the
//! noise but not the truth.

pub mod blinding;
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

use crate::attitude::Quat;
use crate::sensors::gyro_geometry::{AxesSample, AxisSwitch, Mounting, SwitchLog};
use crate::sensors::gyro_model::{GyroCalibration, GyroNoise};
use crate::sensors::star_vectors::{SolveCounts, StarVectorFrame, solve};
use crate::telemetry::{GyroSample, StarFrame, StarlessInterval, TruthSample};
use crate::time::MissionTime;
use gyro::{AxesErrorGenerator, GyroErrorGenerator};
use star::StarFrameGenerator;
use star_tracker::{StarCatalog, StarTracker};
use truth::TruthModel;

/// Independent random streams of one seed.
#[derive(Debug, Clone, Copy)]
#[repr(u64)]
enum Stream {
    Gyro = 1,
    StarNoise = 2,
    Dropout = 3,
    StarVectors = 4,
    GyroAxes = 5,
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
    /// A package of single-axis gyros instead of the body triad (`calibration` unused).
    pub gyro_axes: Option<GyroAxesModel>,
    /// Star-tracker 1-sigma per body axis, rad (attitude frames; unused with `star_vectors`).
    pub star_sigma: Vector3<f64>,
    /// The star-vector form: the tracker reports catalog stars and QUEST solves each frame.
    pub star_vectors: Option<StarVectorModel>,
    /// Probability that a frame is not delivered at all.
    pub dropout_probability: f64,
    /// Intervals in which the tracker is blind.
    pub starless: Vec<StarlessInterval>,
    /// Dropout bursts `[start, end)`: no frame is delivered.
    pub dropout_bursts: Vec<(MissionTime, MissionTime)>,
}

/// A package of single-axis gyros on skewed axes.
#[derive(Debug, Clone, PartialEq)]
pub struct GyroAxesModel {
    /// The input axes.
    pub mounting: Mounting,
    /// Initial bias of each gyro, rad/s.
    pub bias: Vec<f64>,
    /// Scale factor error of each gyro.
    pub scale_factor: Vec<f64>,
    /// `(gyro index, start ns, end ns)`: the gyro is flagged invalid in `[start, end)`.
    pub exclusions: Vec<(usize, i64, i64)>,
}

impl GyroAxesModel {
    fn status_at(&self, t_ns: i64) -> Vec<GyroStatus> {
        (0..self.bias.len())
            .map(|i| {
                let out = self
                    .exclusions
                    .iter()
                    .any(|&(axis, a, b)| axis == i && a <= t_ns && t_ns < b);
                if out {
                    GyroStatus::Invalid
                } else {
                    GyroStatus::Valid
                }
            })
            .collect()
    }
}

/// The per-axis state of a gyro-package simulation.
#[derive(Debug, Clone)]
struct AxesSim {
    model: GyroAxesModel,
    generator: AxesErrorGenerator,
    switches: SwitchLog,
}

/// A star tracker that sees a catalog.
#[derive(Debug, Clone, PartialEq)]
pub struct StarVectorModel {
    /// The sky.
    pub catalog: StarCatalog,
    /// The tracker.
    pub tracker: StarTracker,
}

/// What the simulator produces for one gyro epoch `t_k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Epoch {
    /// The truth at `t_k`.
    pub truth: TruthSample,
    /// The gyro sample over `[t_k, t_k + Δt]`.
    pub gyro: GyroSample,
    /// The star frame stamped in `[t_k, t_k + Δt)`, if one was emitted.
    pub star: Option<StarFrame>,
    /// In the star-vector form, that frame's star vectors (`star` is their QUEST solution).
    pub star_vectors: Option<StarVectorFrame>,
    /// For a gyro package, the per-gyro sample `gyro` was combined from.
    pub gyro_axes: Option<AxesSample>,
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
    /// The star vectors `stars` were solved from (star-vector sources only).
    pub star_vectors: Vec<StarVectorFrame>,
    /// What QUEST made of the star vectors (star-vector sources only).
    pub quest: Option<SolveCounts>,
    /// The per-gyro samples `gyro` was combined from (gyro-package sources only).
    pub gyro_axes: Vec<AxesSample>,
    /// The package's input axes (gyro-package sources only).
    pub gyro_mounting: Option<Mounting>,
    /// Every change of the gyros in use (gyro-package sources only).
    pub gyro_switches: Vec<AxisSwitch>,
}

/// A simulated run without its gyro measurements: what a node needs that sends or checks only
/// the star frames and the truth attitude (the star replay, the product's summary). Without
/// the gyros it costs a fraction of [`SimData`]: the quadrature of the true rate into each
/// sample's increment is most of an epoch's work. The same run's [`SimData`] holds the same
/// values ([`SimFacts::of`]), bit for bit.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SimFacts {
    /// The gyro epochs (the start of each sample's interval), in order.
    pub gyro_epochs: Vec<MissionTime>,
    /// The first gyro sample's interval, ns (none without samples).
    pub first_interval_ns: Option<i64>,
    /// Truth attitude (inertial → body) at each gyro epoch; empty for a source without truth.
    pub truth_attitude: Vec<(MissionTime, Quat)>,
    /// Star frames that were sent (valid and blind).
    pub stars: Vec<StarFrame>,
    /// The imposed starless intervals.
    pub starless: Vec<StarlessInterval>,
    /// What QUEST made of the star vectors (star-vector sources only).
    pub quest: Option<SolveCounts>,
    /// Every change of the gyros in use (gyro-package sources only).
    pub gyro_switches: Vec<AxisSwitch>,
}

impl SimFacts {
    /// The facts of a whole run (simulated or read from files).
    pub fn of(data: &SimData) -> SimFacts {
        SimFacts {
            gyro_epochs: data.gyro.iter().map(|g| g.time).collect(),
            first_interval_ns: data.gyro.first().map(|g| g.interval_ns),
            truth_attitude: data.truth.iter().map(|t| (t.time, t.attitude)).collect(),
            stars: data.stars.clone(),
            starless: data.starless.clone(),
            quest: data.quest,
            gyro_switches: data.gyro_switches.clone(),
        }
    }
}

/// An iterator over the epochs of a scenario.
#[derive(Debug, Clone)]
pub struct Simulation {
    starless: Vec<StarlessInterval>,
    truth: TruthModel,
    gyro: GyroErrorGenerator,
    star: StarFrameGenerator,
    star_vectors: Option<(StarVectorModel, ChaCha20Rng, SolveCounts)>,
    axes: Option<AxesSim>,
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
            config.dropout_bursts,
            rng(config.seed, Stream::StarNoise),
            rng(config.seed, Stream::Dropout),
        );
        let star_vectors = config.star_vectors.map(|m| {
            (
                m,
                rng(config.seed, Stream::StarVectors),
                SolveCounts::default(),
            )
        });
        let axes = config.gyro_axes.map(|model| AxesSim {
            generator: AxesErrorGenerator::new(
                model.mounting.axes().to_vec(),
                model.bias.clone(),
                model.scale_factor.clone(),
                config.noise,
                rng(config.seed, Stream::GyroAxes),
            ),
            model,
            switches: SwitchLog::default(),
        });
        Simulation {
            starless,
            truth: config.truth,
            gyro,
            star,
            star_vectors,
            axes,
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

    /// What QUEST has made of the frames so far (star-vector form only).
    pub fn quest_counts(&self) -> Option<SolveCounts> {
        self.star_vectors.as_ref().map(|v| v.2)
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
            ..SimData::default()
        };
        let mut sim = self;
        for epoch in sim.by_ref() {
            data.gyro.push(epoch.gyro);
            data.truth.push(epoch.truth);
            data.stars.extend(epoch.star);
            data.star_vectors.extend(epoch.star_vectors);
            data.gyro_axes.extend(epoch.gyro_axes);
        }
        data.quest = sim.star_vectors.map(|v| v.2);
        if let Some(a) = sim.axes {
            data.gyro_mounting = Some(a.model.mounting);
            data.gyro_switches = a.switches.switches;
        }
        data
    }
}

impl Simulation {
    /// Runs the simulation into memory without its gyro measurements ([`SimFacts`]). A gyro
    /// package's switches come from its measurements, so such a run is simulated whole.
    pub fn collect_facts(self) -> SimFacts {
        if self.axes.is_some() {
            return SimFacts::of(&self.collect_all());
        }
        let n = self.epochs as usize;
        let mut facts = SimFacts {
            gyro_epochs: Vec::with_capacity(n),
            first_interval_ns: (n > 0).then_some(self.gyro_period_ns),
            truth_attitude: Vec::with_capacity(n),
            starless: self.starless.clone(),
            ..SimFacts::default()
        };
        let mut sim = self;
        while sim.k < sim.epochs {
            let (t, t_next) = sim.epoch_bounds();
            facts.gyro_epochs.push(t);
            facts
                .truth_attitude
                .push((t, sim.truth.attitude(t.as_secs_f64())));
            // The star generators draw from their own random streams, so leaving the gyro's
            // draws out changes none of theirs.
            let (star, _, _) = sim.star_epoch(t_next);
            facts.stars.extend(star);
            sim.k += 1;
        }
        facts.quest = sim.star_vectors.map(|v| v.2);
        facts
    }

    /// The gyro epoch `k` and the end of its interval.
    fn epoch_bounds(&self) -> (MissionTime, MissionTime) {
        let t = MissionTime(self.k as i64 * self.gyro_period_ns);
        (t, t.plus_ns(self.gyro_period_ns))
    }

    /// The star frame due before `t_next`, if any: the frame, the time of one that dropped
    /// out, the star vectors it was solved from.
    fn star_epoch(
        &mut self,
        t_next: MissionTime,
    ) -> (
        Option<StarFrame>,
        Option<MissionTime>,
        Option<StarVectorFrame>,
    ) {
        let (mut star, mut dropped_star, mut star_vectors) = (None, None, None);
        if self.next_star_ns < t_next.ns() && self.next_star_ns < self.duration_ns {
            let ts = MissionTime(self.next_star_ns);
            let q = self.truth.attitude(ts.as_secs_f64());
            star = self.star.frame(ts, &q);
            if star.is_none() {
                dropped_star = Some(ts);
            }
            // The attitude generator still decides dropouts and blindness (and draws its
            // noise: common random numbers); the tracker replaces the attitude by QUEST's.
            if let (Some(frame), Some((model, rng, counts))) = (&mut star, &mut self.star_vectors) {
                let status = frame.status();
                let v = StarVectorFrame {
                    time: ts,
                    seq: frame.seq,
                    status,
                    stars: if status.is_valid() {
                        model.tracker.observe(&model.catalog, &q, rng)
                    } else {
                        Vec::new()
                    },
                };
                let (solved, how) = solve(&v);
                counts.add(how);
                *frame = solved;
                star_vectors = Some(v);
            }
            self.next_star_ns += self.star_period_ns;
        }
        (star, dropped_star, star_vectors)
    }
}

impl Iterator for Simulation {
    type Item = Epoch;

    fn next(&mut self) -> Option<Epoch> {
        if self.k >= self.epochs {
            return None;
        }
        let (t, t_next) = self.epoch_bounds();
        let (t0, t1) = (t.as_secs_f64(), t_next.as_secs_f64());
        let dt = self.gyro_period_ns as f64 * 1e-9;

        let increment = self.truth.sensed_increment(t0, t1);
        let (truth_bias, gyro, gyro_axes) = match &mut self.axes {
            None => {
                let bias = self.gyro.bias();
                let gyro = GyroSample {
                    time: t,
                    seq: self.k,
                    interval_ns: self.gyro_period_ns,
                    angle_increment_rad: self.gyro.measure(&increment, dt),
                    status: GyroStatus::Valid,
                };
                (bias, gyro, None)
            }
            Some(a) => {
                let status = a.model.status_at(t.ns());
                // The body bias the filter sees: the used gyros' biases combined as their
                // measurements are (it jumps when the set changes).
                let used_bias: Vec<Option<f64>> = a
                    .generator
                    .bias()
                    .iter()
                    .zip(&status)
                    .map(|(b, s)| (*s == GyroStatus::Valid).then_some(*b))
                    .collect();
                let bias = a
                    .model
                    .mounting
                    .combine(&used_bias)
                    .map_or_else(|_| Vector3::zeros(), |c| c.dtheta);
                let sample = AxesSample {
                    time: t,
                    seq: self.k,
                    interval_ns: self.gyro_period_ns,
                    increments_rad: a.generator.measure(&increment, dt),
                    status,
                };
                let (gyro, used) = a.model.mounting.body_sample(&sample);
                a.switches.note(t.ns(), used);
                (bias, gyro, Some(sample))
            }
        };
        let truth = TruthSample {
            time: t,
            attitude: self.truth.attitude(t0),
            body_rate_rad_s: self.truth.body_rate(t0),
            bias_rad_s: truth_bias,
        };
        let (star, dropped_star, star_vectors) = self.star_epoch(t_next);
        self.k += 1;
        Some(Epoch {
            truth,
            gyro,
            star,
            star_vectors,
            gyro_axes,
            dropped_star,
        })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let left = (self.epochs - self.k) as usize;
        (left, Some(left))
    }
}
