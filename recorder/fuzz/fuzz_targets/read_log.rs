//! Any bytes: `read_log` returns a log or an error (never a panic, never an unbounded
//! allocation: `-rss_limit_mb` in `scripts/fuzz.sh` catches one), and a log that reads has decoded every
//! message of the known topics it counts.
#![no_main]

use asv_recorder::format::LogMessage;
use asv_shared::messages::{Event, LoopStats, ReferenceMsg, ThrustCommand, VesselState};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(log) = asv_recorder::read_log_bytes(data, "fuzz.mcap") {
        let counted = |topic: &str| log.topic_counts.get(topic).copied().unwrap_or(0);
        assert_eq!(log.states.len() as u64, counted(VesselState::TOPIC));
        assert_eq!(log.commands.len() as u64, counted(ThrustCommand::TOPIC));
        assert_eq!(log.references.len() as u64, counted(ReferenceMsg::TOPIC));
        assert_eq!(log.events.len() as u64, counted(Event::TOPIC));
        assert_eq!(log.loop_stats.len() as u64, counted(LoopStats::TOPIC));
    }
});
