//! Telemetry file formats (documented in `docs/formats.md`).
//!
//! One CSV dialect for gyro, star, truth and starless files: `#` header lines carrying the
//! format name and `key = value` metadata, one column-name line whose names carry their units,
//! then one record per line. The same files are what real telemetry will be read from.

pub mod aem;
pub mod attitude_bin;
pub mod bounded_read;
pub mod csv;
pub mod float_text;
pub mod gyro_axes_file;
pub mod record_errors;
pub mod recording;
pub mod sensor_input;
pub mod star_vector_file;
pub mod telemetry_dir;
pub mod telemetry_export;
pub mod telemetry_header;
pub mod validation;
