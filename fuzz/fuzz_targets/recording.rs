//! Any bytes as a recording, and any bytes after a valid magic and version: refused with a
//! reason or read, never a panic or an unbounded allocation.

#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use padstream::formats::recording::{MAGIC, RECORDING_VERSION, Recording};

fuzz_target!(|data: &[u8]| {
    let _ = Recording::from_reader(data, Path::new("fuzz.padrec"));
    let mut framed = MAGIC.to_vec();
    framed.extend_from_slice(&RECORDING_VERSION.to_le_bytes());
    framed.extend_from_slice(data);
    let _ = Recording::from_reader(&framed[..], Path::new("fuzz.padrec"));
});
