//! Any text as a launch file: refused with a reason naming the key, or read, never a panic.
//! Nothing is read from disk (`Launch::from_text`), so the fuzzer runs at parser speed.

#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use padstream::launch::Launch;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Launch::from_text(text, Path::new("fuzz/launch.toml"));
    }
});
