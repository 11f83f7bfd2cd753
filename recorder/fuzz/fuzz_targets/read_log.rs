//! Any bytes: `read_log` returns a log or an error (never a panic, never an unbounded
//! allocation), and the statistics of any log that reads compute.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(log) = asv_recorder::read_log_bytes(data, "fuzz.mcap") {
        let _ = asv::log::LogStats::compute(&log);
    }
});
