//! A telemetry directory: `gyro.csv`, `star.csv`, `truth.csv`, `starless.csv`, and the run's
//! telemetry files wherever they are.
//!
//! `padstream simulate` writes one; the estimators and replays read one. Truth and starless
//! files exist only for simulated data.

use std::fs::File;
use std::io::{self, BufWriter};
use std::path::{Path, PathBuf};

use crate::formats::csv::{CsvWriter, FileMeta, read_csv};
use crate::formats::gyro_axes_file::GyroAxesWriter;
pub use crate::formats::record_errors::ReadError;
use crate::formats::sensor_input::{gyro_epoch, read_gyro_input, read_star_input};
use crate::formats::star_vector_file::StarVectorWriter;
use crate::formats::telemetry_export::{ExportLayout, export_gyro, export_star};
use crate::formats::telemetry_header::{TELEMETRY_GYRO_FORMAT, TELEMETRY_STAR_FORMAT};
use crate::formats::validation::{InputOptions, InputReport};
use crate::offline::ProductRow;
use crate::scenario::{Scenario, ScenarioError};
use crate::sensors::gyro_geometry::AxisSwitch;
use crate::sensors::star_vectors::SolveCounts;
use crate::sim::Simulation;
use crate::telemetry::{GyroSample, StarFrame, StarlessInterval, TruthSample};
use crate::time::calendar::epoch_label;

/// Gyro samples.
pub const GYRO_FILE: &str = "gyro.csv";
/// Star-tracker frames.
pub const STAR_FILE: &str = "star.csv";
/// Truth at every gyro epoch (simulated data only).
pub const TRUTH_FILE: &str = "truth.csv";
/// The starless intervals the simulator imposed (simulated data only).
pub const STARLESS_FILE: &str = "starless.csv";

/// Why a simulation could not be written.
#[derive(Debug, thiserror::Error)]
pub enum WriteError {
    /// A file could not be created or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: io::Error,
    },
    /// The scenario is not usable.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
}

/// What a simulation wrote.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct SimulationSummary {
    /// Gyro samples (= truth rows).
    pub gyro_samples: u64,
    /// Star frames with an attitude.
    pub star_valid: u64,
    /// Star frames sent flagged blind (starless intervals).
    pub star_blind: u64,
    /// Star frames that were due but not sent (dropouts).
    pub star_dropouts: u64,
    /// The files written, in the order above.
    pub files: Vec<PathBuf>,
}

fn create(dir: &Path, name: &str) -> Result<(PathBuf, BufWriter<File>), WriteError> {
    let path = dir.join(name);
    let file = File::create(&path).map_err(|source| WriteError::Io {
        path: path.clone(),
        source,
    })?;
    Ok((path, BufWriter::with_capacity(1 << 20, file)))
}

fn io_at(path: &Path) -> impl Fn(io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn join(values: impl IntoIterator<Item = f64>) -> String {
    values
        .into_iter()
        .map(|v| format!("{v:e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Where the gyro samples go: the simulator's body file or the package form.
enum GyroOut {
    Body(CsvWriter<BufWriter<File>>),
    Axes(GyroAxesWriter<BufWriter<File>>),
}

/// Where the star frames go: the simulator's attitude file or the vector form.
enum StarOut {
    Frames(CsvWriter<BufWriter<File>>),
    Vectors(StarVectorWriter<BufWriter<File>>),
}

/// Simulates `scenario` into `dir` (created if missing). `progress(done, total)` is called
/// every few thousand gyro samples.
pub fn write_simulation(
    scenario: &Scenario,
    dir: &Path,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<SimulationSummary, WriteError> {
    let config = scenario.sim_config()?;
    std::fs::create_dir_all(dir).map_err(io_at(dir))?;
    let meta = FileMeta {
        epoch: scenario.epoch.clone(),
        time_system: "TAI".to_string(),
        source: format!(
            "padstream simulate, scenario `{}`, seed {}",
            scenario.name, scenario.seed
        ),
        extra: Vec::new(),
    };
    let calibration = config.calibration;
    let truth_meta = FileMeta {
        extra: vec![
            (
                "scale_factor".to_string(),
                join(calibration.scale_factor.iter().copied()),
            ),
            (
                "misalignment".to_string(),
                join(calibration.misalignment.iter().copied()),
            ),
        ],
        ..meta.clone()
    };
    // Listed and geometry-driven alike.
    let starless = config.starless.clone();

    let (gyro_path, gyro_out) = create(dir, GYRO_FILE)?;
    let (star_path, star_out) = create(dir, STAR_FILE)?;
    let (truth_path, truth_out) = create(dir, TRUTH_FILE)?;
    let (gaps_path, gaps_out) = create(dir, STARLESS_FILE)?;
    // A gyro package's samples are written per gyro in the telemetry dialect's package form.
    let mut gyro_file = match &config.gyro_axes {
        Some(model) => GyroOut::Axes(
            GyroAxesWriter::new(
                gyro_out,
                &scenario.epoch,
                &model.mounting,
                config.gyro_period_ns,
                &meta.source,
            )
            .map_err(io_at(&gyro_path))?,
        ),
        None => {
            GyroOut::Body(CsvWriter::new::<GyroSample>(gyro_out, &meta).map_err(io_at(&gyro_path))?)
        }
    };
    // Star vectors are written in the telemetry dialect's vector form: the simulator dialect
    // has attitude frames only.
    let mut star_file = match &config.star_vectors {
        Some(model) => StarOut::Vectors(
            StarVectorWriter::new(
                star_out,
                &scenario.epoch,
                model.tracker.max_stars,
                &meta.source,
            )
            .map_err(io_at(&star_path))?,
        ),
        None => StarOut::Frames(
            CsvWriter::new::<StarFrame>(star_out, &meta).map_err(io_at(&star_path))?,
        ),
    };
    let mut truth_csv =
        CsvWriter::new::<TruthSample>(truth_out, &truth_meta).map_err(io_at(&truth_path))?;
    let mut gaps_csv =
        CsvWriter::new::<StarlessInterval>(gaps_out, &meta).map_err(io_at(&gaps_path))?;
    for gap in &starless {
        gaps_csv.write(gap).map_err(io_at(&gaps_path))?;
    }

    let sim = Simulation::new(config);
    let total = sim.epochs();
    let mut summary = SimulationSummary::default();
    for epoch in sim {
        truth_csv.write(&epoch.truth).map_err(io_at(&truth_path))?;
        match (&mut gyro_file, &epoch.gyro_axes) {
            (GyroOut::Axes(w), Some(a)) => w.write(a),
            (GyroOut::Body(w), _) => w.write(&epoch.gyro),
            (GyroOut::Axes(_), None) => Ok(()),
        }
        .map_err(io_at(&gyro_path))?;
        if let Some(frame) = &epoch.star {
            match (&mut star_file, &epoch.star_vectors) {
                (StarOut::Vectors(w), Some(v)) => w.write(v),
                (StarOut::Frames(w), _) => w.write(frame),
                (StarOut::Vectors(_), None) => Ok(()),
            }
            .map_err(io_at(&star_path))?;
            if frame.status().is_valid() {
                summary.star_valid += 1;
            } else {
                summary.star_blind += 1;
            }
        }
        summary.star_dropouts += u64::from(epoch.dropped_star.is_some());
        summary.gyro_samples += 1;
        if summary.gyro_samples % 8192 == 0 {
            progress(summary.gyro_samples, total);
        }
    }
    progress(summary.gyro_samples, total);
    match gyro_file {
        GyroOut::Axes(w) => w.finish().map(drop),
        GyroOut::Body(w) => w.finish().map(drop),
    }
    .map_err(io_at(&gyro_path))?;
    match star_file {
        StarOut::Vectors(w) => w.finish().map(drop),
        StarOut::Frames(w) => w.finish().map(drop),
    }
    .map_err(io_at(&star_path))?;
    truth_csv.finish().map_err(io_at(&truth_path))?;
    gaps_csv.finish().map_err(io_at(&gaps_path))?;
    summary.files = vec![gyro_path, star_path, truth_path, gaps_path];
    Ok(summary)
}

/// Telemetry read back: gyro and star streams, and truth where present.
#[derive(Debug, Clone)]
pub struct TelemetryData {
    /// Gyro samples in file order.
    pub gyro: Vec<GyroSample>,
    /// Star frames in file order.
    pub stars: Vec<StarFrame>,
    /// Truth per gyro epoch (`truth.csv`, simulated data only).
    pub truth: Option<Vec<TruthSample>>,
    /// Imposed starless intervals (`starless.csv`, simulated data only).
    pub starless: Option<Vec<StarlessInterval>>,
    /// Mission time 0 as a TAI calendar label (the gyro file's epoch).
    pub epoch: Option<String>,
    /// The true scale factors and misalignments (`truth.csv` header), `[k(3), m(6)]`.
    pub true_calibration: Option<[f64; 9]>,
    /// What reading the gyro and the star file found (records, rejections).
    pub inputs: Vec<InputReport>,
    /// What QUEST made of a star-vector file's frames.
    pub quest: Option<SolveCounts>,
    /// A gyro-package file's changes of the gyros in use.
    pub gyro_switches: Vec<AxisSwitch>,
}

/// The files of a run's telemetry.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryPaths {
    /// The gyro file (either dialect of `formats::sensor_input`).
    pub gyro: PathBuf,
    /// The star file (either dialect).
    pub star: PathBuf,
    /// Truth, for simulated data.
    pub truth: Option<PathBuf>,
    /// The imposed starless intervals, for simulated data.
    pub starless: Option<PathBuf>,
}

impl TelemetryPaths {
    /// The files of a telemetry directory: `gyro.csv`, `star.csv`, and `truth.csv`,
    /// `starless.csv` where they exist.
    pub fn of_dir(dir: &Path) -> TelemetryPaths {
        let optional = |name: &str| dir.join(name).exists().then(|| dir.join(name));
        TelemetryPaths {
            gyro: dir.join(GYRO_FILE),
            star: dir.join(STAR_FILE),
            truth: optional(TRUTH_FILE),
            starless: optional(STARLESS_FILE),
        }
    }
}

/// `a b c ...` of a header value as exactly `N` numbers.
fn numbers<const N: usize>(text: &str) -> Option<[f64; N]> {
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .ok()?;
    v.try_into().ok()
}

/// Reads `gyro.csv` and `star.csv` from `dir`, and `truth.csv`/`starless.csv` if they exist.
pub fn read_telemetry(dir: &Path, options: &InputOptions) -> Result<TelemetryData, ReadError> {
    read_telemetry_files(&TelemetryPaths::of_dir(dir), options)
}

/// Reads the files of `paths`; bad gyro and star records are handled by `options`.
pub fn read_telemetry_files(
    paths: &TelemetryPaths,
    options: &InputOptions,
) -> Result<TelemetryData, ReadError> {
    let gyro = read_gyro_input(&paths.gyro, options)?;
    let stars = read_star_input(&paths.star, options, gyro.epoch)?;
    let (truth, true_calibration) = match &paths.truth {
        Some(p) => {
            let file = read_csv::<TruthSample>(p, options.max_record_bytes)?;
            let k = file.meta("scale_factor").and_then(numbers::<3>);
            let m = file.meta("misalignment").and_then(numbers::<6>);
            let calibration = k.zip(m).map(|(k, m)| {
                let mut all = [0.0; 9];
                all[..3].copy_from_slice(&k);
                all[3..].copy_from_slice(&m);
                all
            });
            (Some(file.records), calibration)
        }
        None => (None, None),
    };
    let starless = match &paths.starless {
        Some(p) => Some(read_csv::<StarlessInterval>(p, options.max_record_bytes)?.records),
        None => None,
    };
    Ok(TelemetryData {
        epoch: Some(epoch_label(gyro.epoch)),
        gyro: gyro.records,
        stars: stars.records,
        truth,
        starless,
        true_calibration,
        quest: stars.report.quest,
        gyro_switches: gyro.report.gyro_switches.clone(),
        inputs: vec![gyro.report, stars.report],
    })
}

/// Rewrites the simulator's `gyro.csv` and `star.csv` in `dir` in the mission-telemetry dialect
/// with `layout`'s declarations (truth and starless files stay as they are: their times are
/// mission time from the same epoch). A file the simulator already wrote in the dialect (the
/// star-vector and gyro-package forms) is left as it is: rewriting it as attitude frames or
/// body increments would lose what it is there to show.
pub fn export_telemetry_dir(dir: &Path, layout: &ExportLayout) -> Result<(), WriteError> {
    let read_err = |e: ReadError| WriteError::Io {
        path: dir.to_path_buf(),
        source: io::Error::new(io::ErrorKind::InvalidData, e.to_string()),
    };
    let data = read_telemetry(dir, &InputOptions::default()).map_err(read_err)?;
    let gyro_path = dir.join(GYRO_FILE);
    let star_path = dir.join(STAR_FILE);
    let already = |path: &Path, format: &str| -> Result<bool, WriteError> {
        let text = std::fs::read(path).map_err(io_at(path))?;
        Ok(text.starts_with(format.as_bytes()))
    };
    let epoch = gyro_epoch(&gyro_path, &InputOptions::default()).map_err(read_err)?;
    let period = data.gyro.first().map_or(100_000_000, |g| g.interval_ns);
    let source = "padstream simulate --telemetry";
    if !already(&gyro_path, TELEMETRY_GYRO_FORMAT)? {
        let gyro = export_gyro(&data.gyro, epoch, period, layout, source);
        std::fs::write(&gyro_path, gyro).map_err(io_at(&gyro_path))?;
    }
    if !already(&star_path, TELEMETRY_STAR_FORMAT)? {
        let star = export_star(&data.stars, epoch, layout, source);
        std::fs::write(&star_path, star).map_err(io_at(&star_path))?;
    }
    Ok(())
}

/// Writes an attitude product file (`padstream-attitude/1`).
pub fn write_product(path: &Path, rows: &[ProductRow], meta: &FileMeta) -> Result<(), WriteError> {
    let file = File::create(path).map_err(io_at(path))?;
    let mut csv = CsvWriter::new::<ProductRow>(BufWriter::with_capacity(1 << 20, file), meta)
        .map_err(io_at(path))?;
    for row in rows {
        csv.write(row).map_err(io_at(path))?;
    }
    csv.finish().map_err(io_at(path))?;
    Ok(())
}
