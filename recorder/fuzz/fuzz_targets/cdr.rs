//! Any bytes as the CDR payload of every message type: decoded or an error; what decodes
//! encodes back to a payload that decodes to the same message.
#![no_main]

use asv_recorder::format::{LogMessage, PoseStamped};
use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, SettingsMsg, StatusMsg, ThrustCommand,
    VesselState,
};
use libfuzzer_sys::fuzz_target;

fn check<M: LogMessage + std::fmt::Debug>(data: &[u8]) {
    if let Ok(m) = M::decode(data) {
        let mut buf = Vec::new();
        m.encode(&mut buf);
        let again = M::decode(&buf).map(|m2| format!("{m2:?}"));
        assert_eq!(again, Ok(format!("{m:?}")));
    }
}

fuzz_target!(|data: &[u8]| {
    check::<VesselState>(data);
    check::<ThrustCommand>(data);
    check::<ReferenceMsg>(data);
    check::<Event>(data);
    check::<LoopStats>(data);
    check::<PoseStamped>(data);
    check::<StatusMsg>(data);
    check::<OperatorAuditMsg>(data);
    check::<SettingsMsg>(data);
});
