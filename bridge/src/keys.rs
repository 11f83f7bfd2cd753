//! The key space and the encodings: every vessel publishes under `asv/<instance>/`:
//!
//! | key | what | QoS |
//! |---|---|---|
//! | `asv/<i>/state` | `asv_msgs/msg/VesselState` CDR, `shore.state_hz` | best effort, dropped on congestion |
//! | `asv/<i>/status` | `asv_msgs/msg/Status` CDR, `shore.status_hz` | idem |
//! | `asv/<i>/stats` | `asv_msgs/msg/LoopStats` CDR, `shore.stats_hz` per sender | idem |
//! | `asv/<i>/events` | `asv_msgs/msg/Event` CDR, every event, attachment = its bridge number | reliable, blocking (off the IPC thread) |
//! | `asv/<i>/bridge` | JSON: the bridge's rates and event counters, 1 Hz | best effort |
//! | `asv/<i>/operator` | queryable: a request body (JSON), attachment = token; reply = ack JSON | |
//! | `asv/<i>/events/history` | queryable: `?since=N` replies every kept event numbered above N, in order | |
//! | `asv/<i>/schema/<Name>` | queryable: the ros2msg text of `asv_msgs/msg/<Name>` | |
//!
//! The encoding of a CDR sample is `application/cdr;asv_msgs/msg/<Name>`: Zenoh's CDR encoding
//! with the ros2msg type name as its schema, the type name the MCAP log gives its channel.

use asv_recorder::format::LogMessage;
use asv_shared::messages::{Event, LoopStats, StatusMsg, VesselState};
use zenoh::bytes::Encoding;

/// The first chunk of every key.
pub const ROOT: &str = "asv";
/// The package of every schema name.
pub const SCHEMA_PREFIX: &str = "asv_msgs/msg/";

/// The keys of one vessel.
#[derive(Debug, Clone)]
pub struct Keys {
    pub state: String,
    pub status: String,
    pub stats: String,
    pub events: String,
    pub bridge: String,
    pub operator: String,
    pub history: String,
    pub schema: String,
}

impl Keys {
    /// The keys of vessel `instance` (a checked key chunk).
    pub fn new(instance: &str) -> Self {
        let k = |s: &str| format!("{ROOT}/{instance}/{s}");
        Self {
            state: k("state"),
            status: k("status"),
            stats: k("stats"),
            events: k("events"),
            bridge: k("bridge"),
            operator: k("operator"),
            history: k("events/history"),
            schema: k("schema/*"),
        }
    }
}

/// The vessel and the topic of a key `asv/<instance>/<topic...>`.
pub fn split(key: &str) -> Option<(&str, &str)> {
    let rest = key.strip_prefix(ROOT)?.strip_prefix('/')?;
    rest.split_once('/')
}

/// The Zenoh encoding of `M`'s CDR samples.
pub fn encoding<M: LogMessage>() -> Encoding {
    Encoding::APPLICATION_CDR.with_schema(M::SCHEMA_NAME)
}

/// The ros2msg text of a type published here, by its short name (`VesselState`).
pub fn schema_text(name: &str) -> Option<&'static str> {
    let full = |n: &str| format!("{SCHEMA_PREFIX}{n}");
    [
        (VesselState::SCHEMA_NAME, VesselState::SCHEMA),
        (StatusMsg::SCHEMA_NAME, StatusMsg::SCHEMA),
        (LoopStats::SCHEMA_NAME, LoopStats::SCHEMA),
        (Event::SCHEMA_NAME, Event::SCHEMA),
    ]
    .into_iter()
    .find(|(n, _)| *n == full(name))
    .map(|(_, text)| text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn key_layout() {
        let k = Keys::new("vessel1");
        assert_eq!(k.state, "asv/vessel1/state");
        assert_eq!(k.history, "asv/vessel1/events/history");
        assert_eq!(split(&k.state), Some(("vessel1", "state")));
        assert_eq!(split(&k.history), Some(("vessel1", "events/history")));
        assert_eq!(split("other/vessel1/state"), None);
        assert_eq!(
            encoding::<VesselState>().to_string(),
            "application/cdr;asv_msgs/msg/VesselState"
        );
        assert!(
            schema_text("VesselState").is_some_and(|t| t.contains("float64[3] eta")),
            "{:?}",
            schema_text("VesselState")
        );
        assert_eq!(schema_text("Nope"), None);
    }
}
