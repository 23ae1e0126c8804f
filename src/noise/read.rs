//! Reading any input of the noise analysis: padstream gyro files by their header, everything
//! else as a column file.

use std::path::Path;

use super::columns::read_columns;
use super::input::{DataKind, GyroSeries, ReadSpec, check_channels, from_samples};
use crate::formats::record_errors::ReadError;
use crate::formats::sensor_input::parse_gyro_input;
use crate::formats::validation::InputOptions;

/// Reads data for the noise analysis from `path`: a padstream gyro file (validated record by
/// record under `options`, increments in rad), or a plain column file read by `spec`.
pub fn read_input(
    path: &Path,
    spec: &ReadSpec,
    options: &InputOptions,
) -> Result<GyroSeries, ReadError> {
    let file = path.display().to_string();
    let limit = options.max_record_bytes;
    let bytes = crate::formats::bounded_read::read_bounded(path, limit)?;
    if bytes.starts_with(b"# padstream-gyro/") || bytes.starts_with(b"# padstream-telemetry-gyro/")
    {
        let input = parse_gyro_input(&bytes, &file, options)?;
        let data = from_samples(&input.records, &file);
        check_channels(&data, &file, input.records.len())?;
        return Ok(data);
    }
    read_columns(&bytes, &file, spec, limit)
}

/// Reads gyro data from `path` (any layout); `kind` overrides the column interpretation of
/// a plain CSV (the `--gyro` form of `padstream noise`).
pub fn read_gyro(
    path: &Path,
    kind: Option<DataKind>,
    options: &InputOptions,
) -> Result<GyroSeries, ReadError> {
    let spec = ReadSpec {
        kind,
        ..ReadSpec::default()
    };
    read_input(path, &spec, options)
}
