//! Logs written by older versions stay readable. `tests/data/pre-operator-2026-12-13.mcap` is a
//! real log of the 2026-12-13 software (before the operator control plane appended fields to
//! ThrustCommand and Reference), cut to its first 200 states by the official Python `mcap`
//! writer (records copied byte for byte). The current reader decodes it with the schemas the
//! file carries; a schema whose fields changed (rather than grew) is refused by name.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use asv_recorder::format::{LogMessage, MESSAGE_ENCODING, SCHEMA_ENCODING};
use asv_recorder::reader::{Payload, scan};
use asv_recorder::{LogError, read_log, read_log_bytes};
use asv_shared::messages::ThrustCommand;

const OLD_LOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../tests/data/pre-operator-2026-12-13.mcap"
);

#[test]
fn a_log_of_the_previous_schema_decodes_with_the_new_fields_at_their_defaults() {
    let path = Path::new(OLD_LOG);
    let log = read_log(path).expect("the old log reads");
    assert_eq!((log.states.len(), log.commands.len()), (200, 110));
    assert_eq!(log.references.len(), 110);
    assert_eq!((log.events.len(), log.loop_stats.len()), (6, 12));

    // Fields appended since: as a log of that time means them (no operator, no QP).
    assert!(log.commands.iter().all(|c| c.settings_seq == 0));
    assert!(
        log.commands
            .iter()
            .all(|c| c.qp_status == 0 && c.qp_iterations == 0)
    );
    assert!(
        log.references
            .iter()
            .all(|r| r.kind == 0 && r.route_legs == 0)
    );

    // The old fields are where they were: each command answers a state of the log with that
    // state's plant time, and its publish stamp (the payload's last old field) equals the MCAP
    // record's publish time, which the recorder wrote from the same value.
    let t_of: HashMap<u64, f64> = log.states.iter().map(|s| (s.seq, s.t)).collect();
    let answered = log
        .commands
        .iter()
        .filter(|c| t_of.get(&c.state_seq) == Some(&c.t))
        .count();
    assert!(answered >= 100, "{answered} of 110 commands match a state");
    let mut stamps = Vec::new();
    scan(std::fs::File::open(path).expect("open"), path, |m| {
        if let Payload::Command(c) = m.payload {
            stamps.push((c.publish_wall_ns, m.publish_time_ns));
        }
        Ok(())
    })
    .expect("scan");
    assert_eq!(stamps.len(), 110);
    assert!(
        stamps
            .iter()
            .all(|(payload, record)| payload == record && *payload > 0)
    );
    assert!(
        log.commands
            .iter()
            .all(|c| c.tau.iter().all(|x| x.is_finite()))
    );
}

/// A one-message log whose /asv/command channel carries `schema` as its schema text.
fn log_with_command_schema(schema: &str) -> Vec<u8> {
    let mut buf = std::io::Cursor::new(Vec::new());
    let mut w = mcap::Writer::new(&mut buf).expect("writer");
    let id = w
        .add_schema(
            ThrustCommand::SCHEMA_NAME,
            SCHEMA_ENCODING,
            schema.as_bytes(),
        )
        .expect("schema");
    let ch = w
        .add_channel(id, ThrustCommand::TOPIC, MESSAGE_ENCODING, &BTreeMap::new())
        .expect("channel");
    let mut payload = Vec::new();
    ThrustCommand::default().encode(&mut payload);
    let header = mcap::records::MessageHeader {
        channel_id: ch,
        sequence: 0,
        log_time: 1,
        publish_time: 1,
    };
    w.write_to_known_channel(&header, &payload)
        .expect("message");
    w.finish().expect("finish");
    drop(w);
    buf.into_inner()
}

#[test]
fn a_schema_whose_field_changed_is_refused_by_name() {
    let ours = ThrustCommand::SCHEMA;
    // Constants and comments may change: still read.
    let recommented = ours.replace("# seq of the VesselState this answers", "");
    let log = read_log_bytes(&log_with_command_schema(&recommented), "recommented").expect("ok");
    assert_eq!(log.commands.len(), 1);

    let changed = ours.replace("float64[3] tau ", "float64[6] tau ");
    assert_ne!(changed, ours);
    match read_log_bytes(&log_with_command_schema(&changed), "changed.mcap") {
        Err(e @ LogError::Decode { .. }) => {
            let text = e.to_string();
            assert!(
                text.contains("changed.mcap") && text.contains("/asv/command"),
                "{text}"
            );
            assert!(text.contains("float64[6] tau"), "{text}");
        }
        other => panic!("a changed field was accepted: {other:?}"),
    }
}
