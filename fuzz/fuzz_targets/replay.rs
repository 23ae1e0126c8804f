//! What `padstream replay` reads before it starts a node: the recording, its entries framed
//! with valid checksums so that the decoder behind them sees the fuzzer's bytes (a random
//! checksum would stop nearly every input at the first frame), then the launch file the
//! header carries. Refused with a sentence or read, never a panic or an unbounded allocation.

#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use padstream::formats::recording::{MAGIC, RECORDING_VERSION, Recording};
use padstream::launch::Launch;

fuzz_target!(|data: &[u8]| {
    // The input is a sequence of (u16 length, payload) pairs, each made one framed entry.
    let mut file = MAGIC.to_vec();
    file.extend_from_slice(&RECORDING_VERSION.to_le_bytes());
    let mut rest = data;
    while rest.len() >= 2 {
        let len = (u16::from_le_bytes([rest[0], rest[1]]) as usize).min(rest.len() - 2);
        let payload = &rest[2..2 + len];
        file.extend_from_slice(&(len as u32).to_le_bytes());
        file.extend_from_slice(&crc32fast::hash(payload).to_le_bytes());
        file.extend_from_slice(payload);
        rest = &rest[2 + len..];
    }
    if let Ok(r) = Recording::from_reader(&file[..], Path::new("fuzz.padrec")) {
        let _ = Launch::from_text(&r.header.launch_text, Path::new("fuzz/replay.toml"));
    }
    let _ = Recording::read_header_from(&file[..], Path::new("fuzz.padrec"));
});
