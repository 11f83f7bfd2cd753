//! Any bytes: `recover` returns an error or a repaired file, and a repaired file is always a
//! valid MCAP (its messages may still not decode as asv messages if the input's did not).
#![no_main]

use asv_recorder::LogError;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok((report, out)) = asv_recorder::recover_bytes(data, "fuzz.mcap") {
        match asv_recorder::read_log_bytes(&out, "recovered.mcap") {
            Ok(_) | Err(LogError::Decode { .. }) => {}
            Err(e) => panic!("recovered output is not a valid MCAP: {e} ({report:?})"),
        }
    }
});
