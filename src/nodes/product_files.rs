//! A run's product files, written as the rows are released: `product.csv` (padstream-attitude/1)
//! and `product.aem` (CCSDS AEM v2, KVN). The product node and the offline run write through
//! this one writer, so the two runs' files are the same. They are written as `*.partial` and
//! renamed into place only when the run completed ([`crate::nodes::run_outputs`]).

use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use crate::formats::aem::{AemHeader, AemWriter, creation_date};
use crate::formats::attitude_bin::AttitudeBinWriter;
use crate::formats::csv::{CsvWriter, FileMeta};
use crate::formats::telemetry_dir::WriteError;
use crate::launch::Launch;
use crate::nodes::run_outputs::{
    AEM_FILE, PRODUCT_BIN_FILE, PRODUCT_FILE, QUICKLOOK_AEM_FILE, QUICKLOOK_FILE,
    filter_quicklook_files, partial,
};
use crate::nodes::writeback::Writeback;
use crate::offline::ProductRow;
use crate::time::calendar::{TimeSystem, parse_iso};

/// The open product files of a run.
#[derive(Debug)]
pub struct ProductFiles {
    csv: CsvWriter<BufWriter<File>>,
    aem: AemWriter<BufWriter<File>>,
    csv_path: PathBuf,
    aem_path: PathBuf,
    /// `product.bin`, for a definitive product whose launch file asks for it.
    bin: Option<(AttitudeBinWriter<BufWriter<File>>, PathBuf)>,
    last_ns: Option<i64>,
    /// The files' data synced as they grow, so that the commit's sync is short.
    writeback: Writeback,
}

/// Creates `path` for writing; a second handle on it goes to `handles` (for the writeback).
fn create(path: &Path, handles: &mut Vec<(PathBuf, File)>) -> Result<BufWriter<File>, WriteError> {
    let file = File::create(path).map_err(io_at(path))?;
    handles.push((path.to_path_buf(), file.try_clone().map_err(io_at(path))?));
    Ok(BufWriter::with_capacity(1 << 20, file))
}

fn io_at(path: &Path) -> impl Fn(std::io::Error) -> WriteError + '_ {
    move |source| WriteError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl ProductFiles {
    /// Creates `product.csv.partial` and `product.aem.partial` in `out` (created if missing);
    /// `epoch` is the source's TAI epoch label.
    pub fn create(out: &Path, launch: &Launch, epoch: &str) -> Result<ProductFiles, WriteError> {
        Self::create_as(out, launch, epoch, false)
    }

    /// Creates `quicklook.csv.partial` and `quicklook.aem.partial` in `out`: the filter's rows.
    pub fn create_quicklook(
        out: &Path,
        launch: &Launch,
        epoch: &str,
    ) -> Result<ProductFiles, WriteError> {
        Self::create_as(out, launch, epoch, true)
    }

    /// Creates `quicklook-<filter>.csv.partial` and `.aem.partial` in `out`: the rows of a
    /// filter that runs beside the primary one.
    pub fn create_filter_quicklook(
        out: &Path,
        launch: &Launch,
        epoch: &str,
        filter: &str,
    ) -> Result<ProductFiles, WriteError> {
        let (csv, aem) = filter_quicklook_files(filter);
        let meta = filter_quicklook_meta(launch, epoch, filter);
        Self::create_named(out, launch, epoch, meta, (&csv, &aem), false)
    }

    fn create_as(
        out: &Path,
        launch: &Launch,
        epoch: &str,
        quicklook: bool,
    ) -> Result<ProductFiles, WriteError> {
        let names = if quicklook {
            (QUICKLOOK_FILE, QUICKLOOK_AEM_FILE)
        } else {
            (PRODUCT_FILE, AEM_FILE)
        };
        let meta = if quicklook {
            quicklook_meta(launch, epoch)
        } else {
            product_meta(launch, epoch)
        };
        let binary = !quicklook && launch.product.binary;
        Self::create_named(out, launch, epoch, meta, names, binary)
    }

    fn create_named(
        out: &Path,
        launch: &Launch,
        epoch: &str,
        meta: FileMeta,
        (csv_name, aem_name): (&str, &str),
        binary: bool,
    ) -> Result<ProductFiles, WriteError> {
        std::fs::create_dir_all(out).map_err(io_at(out))?;
        let csv_path = partial(out, csv_name);
        let aem_path = partial(out, aem_name);
        let mut handles = Vec::new();
        let csv = CsvWriter::new::<ProductRow>(create(&csv_path, &mut handles)?, &meta)
            .map_err(io_at(&csv_path))?;
        let epoch_tai = parse_iso(epoch, TimeSystem::Tai).map_err(|e| WriteError::Io {
            path: aem_path.clone(),
            source: std::io::Error::new(std::io::ErrorKind::InvalidInput, e.to_string()),
        })?;
        let header = AemHeader {
            creation_date: creation_date(),
            originator: "padstream".to_string(),
            object_name: launch.product.object_name.clone(),
            object_id: launch.product.object_id.clone(),
            epoch: epoch_tai,
            comment: meta.source.clone(),
        };
        let aem =
            AemWriter::new(create(&aem_path, &mut handles)?, header).map_err(io_at(&aem_path))?;
        let bin = if binary {
            let path = partial(out, PRODUCT_BIN_FILE);
            let w = AttitudeBinWriter::new(create(&path, &mut handles)?, &meta)
                .map_err(io_at(&path))?;
            Some((w, path))
        } else {
            None
        };
        let writeback = Writeback::spawn(handles).map_err(io_at(&csv_path))?;
        Ok(ProductFiles {
            csv,
            aem,
            csv_path,
            aem_path,
            bin,
            last_ns: None,
            writeback,
        })
    }

    /// Writes rows (in time order, each epoch once).
    pub fn push(&mut self, rows: &[ProductRow]) -> Result<(), WriteError> {
        for r in rows {
            debug_assert!(self.last_ns.is_none_or(|t| r.estimate.time.ns() > t));
            self.last_ns = Some(r.estimate.time.ns());
            self.csv.write(r).map_err(io_at(&self.csv_path))?;
            self.aem.push(r).map_err(io_at(&self.aem_path))?;
            if let Some((w, path)) = &mut self.bin {
                w.write(r).map_err(io_at(path))?;
            }
        }
        Ok(())
    }

    /// Hands what is written so far to the operating system, so that a reader of the growing
    /// files sees it (the last line may still be cut).
    pub fn flush(&mut self) -> Result<(), WriteError> {
        self.csv.flush().map_err(io_at(&self.csv_path))?;
        if let Some((w, path)) = &mut self.bin {
            w.flush().map_err(io_at(path))?;
        }
        self.aem.flush().map_err(io_at(&self.aem_path))
    }

    /// Closes both files (still `*.partial`: the run commits them); returns the rows written.
    pub fn finish(self) -> Result<usize, WriteError> {
        let rows = self.csv.rows() as usize;
        self.csv.finish().map_err(io_at(&self.csv_path))?;
        self.aem.finish().map_err(io_at(&self.aem_path))?;
        if let Some((w, path)) = self.bin {
            w.finish().map_err(io_at(&path))?;
        }
        self.writeback.finish()?;
        Ok(rows)
    }
}

/// The header of a run's (definitive) product file: the same for the offline and the
/// streamed run.
pub fn product_meta(launch: &Launch, epoch: &str) -> FileMeta {
    let splice = if launch.splices() {
        format!(", gaps spliced by {}", launch.splice.splice.method)
    } else {
        String::new()
    };
    let source = match launch.primary_filter() {
        Some((name, _)) if !launch.smoothes() => format!(
            "padstream run, launch `{}`, {} rows{splice}",
            launch.name,
            launch.filter_label(name.as_str())
        ),
        _ => format!(
            "padstream run, launch `{}`, ekf{} smoothed by windowed rts{} (lag {} s, step {} s){splice}",
            launch.name, launch.states, launch.states, launch.product.lag, launch.product.step
        ),
    };
    FileMeta {
        epoch: epoch.to_string(),
        time_system: "TAI".into(),
        source,
        extra: Vec::new(),
    }
}

/// The header of a run's quicklook file: the primary filter's.
pub fn quicklook_meta(launch: &Launch, epoch: &str) -> FileMeta {
    let primary = launch
        .primary_filter()
        .map(|(f, _)| f.to_string())
        .unwrap_or_default();
    filter_quicklook_meta(launch, epoch, &primary)
}

/// The header of the quicklook file of the filter `name`.
pub fn filter_quicklook_meta(launch: &Launch, epoch: &str, name: &str) -> FileMeta {
    FileMeta {
        epoch: epoch.to_string(),
        time_system: "TAI".into(),
        source: format!(
            "padstream run, launch `{}`, {} quicklook (rows as filtered; starless past {} s \
             without a star update)",
            launch.name,
            launch.filter_label(name),
            launch.splice.gaps.threshold_ns as f64 * 1e-9
        ),
        extra: Vec::new(),
    }
}
