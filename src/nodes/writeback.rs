//! Early writeback of a run's growing product files, on a thread of their own.
//!
//! The kernel keeps written pages in memory until a tenth of it is dirty or they are 30 s old,
//! so a day written at full speed (≈ 0.95 GB in ≈ 10 s) reached the disk only when the
//! commit synced it ([`crate::nodes::run_outputs::commit`]): a second or more at the end of
//! every run, with both cores idle. This thread syncs each file's data once it has grown by
//! [`WRITEBACK_BYTES`] since its last sync, while the run still computes, so the commit's
//! sync finds little left. A paced run grows its files by a few kB a second and is synced a
//! few times a day.
//!
//! A sync's error is kept and returned by [`Writeback::finish`]: the kernel reports a
//! writeback error once, so the commit's own sync on a newly opened file might not see it.

use std::fs::File;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{RecvTimeoutError, Sender, channel};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use crate::formats::telemetry_dir::WriteError;

/// Growth of a file, bytes, after which its data is synced.
pub const WRITEBACK_BYTES: u64 = 32 << 20;

/// How often the thread looks at the files' sizes.
pub const WRITEBACK_TICK: Duration = Duration::from_millis(250);

/// The first failed sync: the file and the error.
type Failure = Arc<Mutex<Option<(PathBuf, std::io::Error)>>>;

/// The writeback thread of a set of files; stopped by [`Writeback::finish`] or on drop.
#[derive(Debug)]
pub struct Writeback {
    stop: Option<Sender<()>>,
    thread: Option<JoinHandle<()>>,
    failed: Failure,
    syncs: Arc<AtomicU64>,
}

impl Writeback {
    /// Starts syncing `files` (handles on the files a writer appends to) as they grow.
    pub fn spawn(files: Vec<(PathBuf, File)>) -> std::io::Result<Writeback> {
        let (stop, stopped) = channel::<()>();
        let failed: Failure = Arc::default();
        let report = Arc::clone(&failed);
        let syncs = Arc::new(AtomicU64::new(0));
        let count = Arc::clone(&syncs);
        let thread = std::thread::Builder::new()
            .name("writeback".into())
            .spawn(move || {
                let mut synced = vec![0u64; files.len()];
                while let Err(RecvTimeoutError::Timeout) = stopped.recv_timeout(WRITEBACK_TICK) {
                    for ((path, file), done) in files.iter().zip(&mut synced) {
                        let size = file.metadata().map_or(*done, |m| m.len());
                        if size < *done + WRITEBACK_BYTES {
                            continue;
                        }
                        match file.sync_data() {
                            Ok(()) => {
                                *done = size;
                                count.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(e) => {
                                if let Ok(mut slot) = report.lock() {
                                    slot.get_or_insert((path.clone(), e));
                                }
                                return;
                            }
                        }
                    }
                }
            })?;
        Ok(Writeback {
            stop: Some(stop),
            thread: Some(thread),
            failed,
            syncs,
        })
    }

    fn stop(&mut self) {
        self.stop.take();
        if let Some(t) = self.thread.take() {
            // The thread only syncs; a panic there loses nothing the commit's sync won't redo.
            let _ = t.join();
        }
    }

    /// Stops the thread; returns the syncs it made, or the error of one that failed.
    pub fn finish(mut self) -> Result<u64, WriteError> {
        self.stop();
        let failure = self.failed.lock().ok().and_then(|mut f| f.take());
        match failure {
            Some((path, source)) => Err(WriteError::Io { path, source }),
            None => Ok(self.syncs.load(Ordering::Relaxed)),
        }
    }
}

impl Drop for Writeback {
    fn drop(&mut self) {
        self.stop();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A file that grows past the threshold is synced while it is written, one that does
    /// not is left to the commit, and the thread stops when asked. (A failing sync cannot be
    /// provoked on an ordinary file system; its path is the one line that keeps the error.)
    #[test]
    fn a_file_is_synced_once_it_has_grown_enough() {
        let dir = tempfile::tempdir().expect("temp dir");
        let open = |name: &str| {
            let path = dir.path().join(name);
            let writer = File::create(&path).expect("create");
            let handle = writer.try_clone().expect("clone");
            (path, writer, handle)
        };
        let (big, mut big_writer, big_handle) = open("big.partial");
        let (small, mut small_writer, small_handle) = open("small.partial");
        let wb = Writeback::spawn(vec![(big.clone(), big_handle)]).expect("spawn");
        let quiet = Writeback::spawn(vec![(small.clone(), small_handle)]).expect("spawn");
        let block = vec![7u8; 1 << 20];
        for _ in 0..(WRITEBACK_BYTES >> 20) + 4 {
            big_writer.write_all(&block).expect("write");
        }
        small_writer.write_all(&block).expect("write");
        // The thread looks every tick; give it a generous number of them.
        let deadline = std::time::Instant::now() + WRITEBACK_TICK * 40;
        while wb.syncs.load(Ordering::Relaxed) == 0 && std::time::Instant::now() < deadline {
            std::thread::sleep(WRITEBACK_TICK);
        }
        assert_eq!(wb.finish().expect("no sync failed"), 1);
        assert_eq!(quiet.finish().expect("no sync failed"), 0);
        assert_eq!(
            std::fs::metadata(&big).expect("metadata").len(),
            WRITEBACK_BYTES + (4 << 20)
        );
    }
}
