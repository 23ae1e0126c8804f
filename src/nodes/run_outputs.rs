//! How a run's output directory changes: never into a plausible wrong state.
//!
//! A run writes its product files under temporary names (`product.csv.partial`,
//! `product.aem.partial`, `gaps.json.partial`) and only a completed run renames them into
//! place, then writes `summary.json` (`"complete": true`) last, by an atomic rename: the
//! summary is the commit record. A failed or interrupted run leaves the previous good product
//! and summary untouched, its `*.partial` files as they were when it stopped, and
//! `summary.json.partial` with `"complete": false`, the mission time the product reached and
//! the cause. A later completed run removes that stale failure summary.
//!
//! Renames within one directory are atomic, so each file is either the old or the new one.
//! A crash between the renames of one commit can leave some product files new and the summary
//! old; the summary's `product_rows` then disagrees with `product.csv`, which is how a reader
//! tells (docs/formats.md).

use std::path::{Path, PathBuf};

/// The product file of a run, in its output directory.
pub const PRODUCT_FILE: &str = "product.csv";
/// The AEM product of a run, in its output directory.
pub const AEM_FILE: &str = "product.aem";
/// The definitive product as little-endian records, when the launch file asks for it.
pub const PRODUCT_BIN_FILE: &str = "product.bin";
/// The quicklook CSV of a run (the filter's rows as they came), in its output directory.
pub const QUICKLOOK_FILE: &str = "quicklook.csv";
/// The quicklook AEM of a run.
pub const QUICKLOOK_AEM_FILE: &str = "quicklook.aem";
/// The start of the quicklook files of a filter run beside the primary one
/// (`quicklook-<name>.csv`, `.aem`: [`filter_quicklook_files`]).
pub const FILTER_QUICKLOOK_PREFIX: &str = "quicklook-";

/// The CSV and AEM names of the quicklook of the filter `name` that runs beside the primary.
pub fn filter_quicklook_files(name: &str) -> (String, String) {
    (
        format!("{FILTER_QUICKLOOK_PREFIX}{name}.csv"),
        format!("{FILTER_QUICKLOOK_PREFIX}{name}.aem"),
    )
}

/// The product node's gap summaries, beside the product.
pub const GAPS_FILE: &str = "gaps.json";
/// The run summary, in its output directory: written last, the commit record.
pub const SUMMARY_FILE: &str = "summary.json";

/// The suffix of a file being written by a run that has not completed.
pub const PARTIAL_SUFFIX: &str = ".partial";

/// The files a completed run renames into place, in the order it renames them (the CSV, which
/// the summary counts, last before the summary).
pub const COMMITTED_FILES: [&str; 6] = [
    QUICKLOOK_AEM_FILE,
    QUICKLOOK_FILE,
    AEM_FILE,
    PRODUCT_BIN_FILE,
    GAPS_FILE,
    PRODUCT_FILE,
];

/// Why the output directory could not be changed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// A file could not be written, synced or renamed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
}

fn io(path: &Path) -> impl Fn(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The temporary name of `out/name` while a run writes it.
pub fn partial(out: &Path, name: &str) -> PathBuf {
    out.join(format!("{name}{PARTIAL_SUFFIX}"))
}

/// Writes `text` to `path` through a temporary file in the same directory, synced and renamed:
/// `path` is the old file or the whole new one, never a part.
pub fn write_atomically(path: &Path, text: &str) -> Result<(), OutputError> {
    use std::io::Write as _;
    let tmp = path.with_extension("tmp");
    let mut file = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    file.write_all(text.as_bytes()).map_err(io(&tmp))?;
    file.sync_all().map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Commits a completed run in `out`: every committed file's `.partial` is synced and renamed
/// into place (one the run did not write is removed: it was a previous run's), then `summary` is written as `summary.json` and any stale
/// `summary.json.partial` of a failed attempt is removed. Returns the summary's path.
pub fn commit(out: &Path, summary: &serde_json::Value) -> Result<PathBuf, OutputError> {
    // The side-by-side filters' quicklooks first: this run's are those of the filters its
    // summary names beside the primary. Any other `quicklook-*` file is a previous run's —
    // a completed one's filter this run lacks, or a failed one's partial — and goes: renamed
    // into place it would pass for this run's.
    let ours: Vec<String> = summary["filters"]
        .as_object()
        .into_iter()
        .flatten()
        .filter(|(_, f)| f["primary"] != true)
        .flat_map(|(name, _)| {
            let (csv, aem) = filter_quicklook_files(name);
            [csv, aem]
        })
        .collect();
    let listed = std::fs::read_dir(out).map_err(io(out))?;
    let mut found = Vec::new();
    for entry in listed {
        let name = entry.map_err(io(out))?.file_name();
        let name = name.to_string_lossy();
        if name.starts_with(FILTER_QUICKLOOK_PREFIX) {
            found.push(name.into_owned());
        }
    }
    found.sort();
    for name in &found {
        let path = out.join(name);
        match name.strip_suffix(PARTIAL_SUFFIX) {
            Some(done) if ours.iter().any(|o| o == done) => {
                std::fs::File::open(&path)
                    .and_then(|f| f.sync_all())
                    .map_err(io(&path))?;
                std::fs::rename(&path, out.join(done)).map_err(io(&path))?;
            }
            // This run's, about to be replaced by its partial.
            None if ours.iter().any(|o| o == name) => {}
            _ => std::fs::remove_file(&path).map_err(io(&path))?,
        }
    }
    for name in COMMITTED_FILES {
        let from = partial(out, name);
        if !from.exists() {
            // This run did not write it (no splicing, no gaps.json): a previous run's copy
            // would sit beside this run's product as if it were its own.
            let old = out.join(name);
            if old.exists() {
                std::fs::remove_file(&old).map_err(io(&old))?;
            }
            continue;
        }
        std::fs::File::open(&from)
            .and_then(|f| f.sync_all())
            .map_err(io(&from))?;
        std::fs::rename(&from, out.join(name)).map_err(io(&from))?;
    }
    let path = out.join(SUMMARY_FILE);
    let text = serde_json::to_string_pretty(summary).unwrap_or_default() + "\n";
    write_atomically(&path, &text)?;
    let stale = partial(out, SUMMARY_FILE);
    if stale.exists() {
        std::fs::remove_file(&stale).map_err(io(&stale))?;
    }
    Ok(path)
}

/// Records a run that did not complete: `summary.json.partial` with `"complete": false`, the
/// cause and what `details` adds (the mission time reached, the nodes' exits). The previous
/// `summary.json` and product stay as they were. Returns the file's path.
pub fn record_failure(
    out: &Path,
    cause: &str,
    details: serde_json::Value,
) -> Result<PathBuf, OutputError> {
    std::fs::create_dir_all(out).map_err(io(out))?;
    let mut summary = serde_json::json!({ "complete": false, "cause": cause });
    if let (Some(s), serde_json::Value::Object(extra)) = (summary.as_object_mut(), details) {
        s.extend(extra);
    }
    let path = partial(out, SUMMARY_FILE);
    let text = serde_json::to_string_pretty(&summary).unwrap_or_default() + "\n";
    write_atomically(&path, &text)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_commit_replaces_the_old_run_and_a_failure_leaves_it() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path();
        std::fs::write(out.join(PRODUCT_FILE), "old product").unwrap();
        std::fs::write(out.join(SUMMARY_FILE), "old summary").unwrap();
        // A failed attempt: its partial product and a failure summary, the old files kept.
        std::fs::write(partial(out, PRODUCT_FILE), "half a produ").unwrap();
        let failed = record_failure(out, "node `ekf` failed", serde_json::json!({"a": 1})).unwrap();
        let text = std::fs::read_to_string(&failed).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["complete"], false);
        assert_eq!(v["cause"], "node `ekf` failed");
        assert_eq!(v["a"], 1);
        assert_eq!(
            std::fs::read_to_string(out.join(PRODUCT_FILE)).unwrap(),
            "old product"
        );
        assert_eq!(
            std::fs::read_to_string(out.join(SUMMARY_FILE)).unwrap(),
            "old summary"
        );
        // A completed run: the partial files move into place, the summary last, the stale
        // failure summary goes.
        std::fs::write(partial(out, PRODUCT_FILE), "new product").unwrap();
        std::fs::write(partial(out, AEM_FILE), "new aem").unwrap();
        // The old run spliced, this one does not: its gaps are not this run's.
        std::fs::write(out.join(GAPS_FILE), "old gaps").unwrap();
        // Side-by-side filters: `a` ran before and now, `b` only before, `c` in a failed run
        // (its partial left behind), `p` is this run's primary (its quicklook.csv).
        let (a, _) = filter_quicklook_files("a");
        let (b, _) = filter_quicklook_files("b");
        let (c, _) = filter_quicklook_files("c");
        std::fs::write(out.join(&a), "old a").unwrap();
        std::fs::write(out.join(&b), "old b").unwrap();
        std::fs::write(partial(out, &c), "half of c").unwrap();
        std::fs::write(partial(out, &a), "new a").unwrap();
        let summary = serde_json::json!({
            "complete": true,
            "filters": {"p": {"primary": true}, "a": {"primary": false}},
        });
        commit(out, &summary).unwrap();
        assert_eq!(std::fs::read_to_string(out.join(&a)).unwrap(), "new a");
        assert!(!out.join(&b).exists() && !partial(out, &a).exists());
        assert!(!out.join(&c).exists() && !partial(out, &c).exists());
        assert!(!out.join(GAPS_FILE).exists());
        assert_eq!(
            std::fs::read_to_string(out.join(PRODUCT_FILE)).unwrap(),
            "new product"
        );
        assert_eq!(
            std::fs::read_to_string(out.join(AEM_FILE)).unwrap(),
            "new aem"
        );
        assert!(!partial(out, PRODUCT_FILE).exists());
        assert!(!partial(out, SUMMARY_FILE).exists());
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(SUMMARY_FILE)).unwrap())
                .unwrap();
        assert_eq!(v["complete"], true);
        // No temporary file is left beside them.
        let names: Vec<String> = std::fs::read_dir(out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    }
}
