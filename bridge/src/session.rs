//! Opening a Zenoh session: peer mode, multicast scouting off (vessels and shores meet only
//! through the endpoints configured, so test runs and neighbours never mix), the listen and
//! connect endpoints given.

use zenoh::{Session, Wait};

use crate::BridgeError;

/// Whether `e` is an endpoint this build can use: `tcp/HOST:PORT` or `udp/HOST:PORT`.
pub fn is_endpoint(e: &str) -> bool {
    e.split_once('/').is_some_and(|(proto, addr)| {
        matches!(proto, "tcp" | "udp")
            && addr
                .rsplit_once(':')
                .is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok())
    })
}

/// Checks every endpoint of `option`.
pub fn check_endpoints(option: &'static str, endpoints: &[String]) -> Result<(), BridgeError> {
    match endpoints.iter().find(|e| !is_endpoint(e)) {
        Some(bad) => Err(BridgeError::Endpoint {
            option,
            value: bad.clone(),
        }),
        None => Ok(()),
    }
}

/// A peer session listening on `listen` and dialling `connect` (retrying for ever in the
/// background when a dialled peer is away).
pub fn open(listen: &[String], connect: &[String]) -> Result<Session, BridgeError> {
    let mut config = zenoh::Config::default();
    let json = |v: &[String]| serde_json::to_string(v).unwrap_or_else(|_| "[]".into());
    let settings = [
        ("mode", "\"peer\"".to_owned()),
        ("scouting/multicast/enabled", "false".to_owned()),
        ("listen/endpoints", json(listen)),
        ("connect/endpoints", json(connect)),
        // Keep dialling a peer that is away (a partition), and do not fail start-up for it.
        ("connect/timeout_ms", "-1".to_owned()),
        ("connect/exit_on_failure", "false".to_owned()),
        (
            "connect/retry",
            r#"{"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2}"#
                .to_owned(),
        ),
        // Listening on a port already taken is an error, not a retry.
        ("listen/exit_on_failure", "true".to_owned()),
    ];
    for (key, value) in settings {
        config
            .insert_json5(key, &value)
            .map_err(BridgeError::zenoh(format!("setting {key} = {value}")))?;
    }
    zenoh::open(config)
        .wait()
        .map_err(BridgeError::zenoh("opening the session"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints() {
        assert!(is_endpoint("tcp/127.0.0.1:7447"));
        assert!(is_endpoint("udp/[::1]:7447"));
        assert!(is_endpoint("tcp/vessel.local:7447"));
        for bad in [
            "127.0.0.1:7447",
            "quic/1.2.3.4:1",
            "tcp/1.2.3.4",
            "tcp/:1",
            "tcp/h:99999",
        ] {
            assert!(!is_endpoint(bad), "{bad}");
        }
        let e = check_endpoints("--connect", &["tcp/h:1".into(), "x".into()]);
        assert!(
            matches!(e, Err(BridgeError::Endpoint { option: "--connect", value }) if value == "x")
        );
    }
}
