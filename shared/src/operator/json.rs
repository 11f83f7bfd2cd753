//! The JSON form of statuses and acknowledgements, shared by `asv ctl --json` and the gateway's
//! HTTP API: `{accepted, reason, status}`, the status with `mode`, `law`, `reference`, `gains`,
//! `daemons`, `deadline_misses` and `uptime_s`; and the JSON bodies of requests (the gateway's
//! POST routes, the shore bridge's operator queries) turned into [`Request`]s.

use std::collections::BTreeMap;

use serde::Deserialize;
use serde_json::{Value, json};

use super::{ReferenceKind, ReferenceRequest, Refusal, Request, Route, Waypoint};
use crate::config::LawKind;
use crate::messages::{OperatorAckMsg, PlantMode, StatusMsg};

fn law_name(id: u32) -> Value {
    LawKind::from_id(id).map_or(Value::Null, |l| json!(l.name()))
}

/// Nanoseconds as seconds; `u64::MAX` (never) as null.
fn seconds_or_null(ns: u64) -> Value {
    if ns == u64::MAX {
        Value::Null
    } else {
        json!(ns as f64 * 1e-9)
    }
}

/// The route progress of a status (`null` unless the controller flies a route).
fn route_json(st: &StatusMsg) -> Value {
    if st.route_legs == 0 {
        return Value::Null;
    }
    json!({
        "leg": st.route_leg,
        "legs": st.route_legs,
        "done": st.route_done == 1,
        "leg_fraction": st.route_fraction,
        "cross_track_m": st.route_cross_track_m,
    })
}

/// The status object. `law` is the law of the latest command (the settings' law before the
/// first command); `settings_law` the one asked for. `reference.kind` is the reference the
/// settings ask for, `reference.tracked` what the controller tracks (hold included; null
/// before its first reference), `reference.route` the route's progress.
pub fn status_json(st: &StatusMsg) -> Value {
    let mode = PlantMode::from_u32(st.mode).map_or("unknown", PlantMode::name);
    let reference = ReferenceKind::from_u32(st.reference_kind).map_or("unknown", |k| k.name());
    let law = match law_name(st.command_law) {
        Value::Null => law_name(st.settings_law),
        l => l,
    };
    json!({
        "mode": mode,
        "law": law,
        "settings_law": law_name(st.settings_law),
        "settings_seq": st.settings_seq,
        "reference": {
            "kind": reference,
            "tracked": match st.tracked_kind {
                0 => Value::Null,
                k => json!(ReferenceKind::from_u32(k).map_or("unknown", |k| k.name())),
            },
            "route": route_json(st),
        },
        "gains": {
            "lambda": st.lambda,
            "k1": st.k1,
            "k2": st.k2,
            "t_d": st.t_d_s,
            "lmpc": { "q": st.lmpc_q, "qd": st.lmpc_qd, "r_w": st.lmpc_r_w },
        },
        "daemons": {
            "plant": { "alive": true },
            "controller": { "last_command_age_s": seconds_or_null(st.controller_age_ns) },
            "recorder": { "alive": st.recorder_alive == 1 },
        },
        "last_fault": { "code": st.last_fault_code, "at_ns": st.last_fault_ns },
        "deadline_misses": st.deadline_misses,
        "uptime_s": st.uptime_ns as f64 * 1e-9,
    })
}

/// The acknowledgement object of an outcome: `reason` empty when accepted, `status` null when
/// there is none (refused before reaching the plant, or no plant).
pub fn outcome_json(accepted: bool, reason: &str, status: Option<&StatusMsg>) -> Value {
    json!({
        "accepted": accepted,
        "reason": reason,
        "status": status.map_or(Value::Null, status_json),
    })
}

/// The acknowledgement object of a plant's answer.
pub fn ack_json(ack: &OperatorAckMsg) -> Value {
    outcome_json(ack.accepted == 1, ack.reason(), Some(&ack.status))
}

/// `{"mode": "auto" | "hold" | "estop"}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeBody {
    mode: String,
}

/// `{"law": NAME}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LawBody {
    law: String,
}

/// `{"reference": "paper" | "station" | "waypoints", ...}`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceBody {
    reference: String,
    x: Option<f64>,
    y: Option<f64>,
    psi: Option<f64>,
    points: Option<Vec<Waypoint>>,
    arrival_radius_m: Option<f64>,
}

/// `{"gains": {KEY: VALUE, ...}}` (keys as `asv ctl gains`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GainsBody {
    gains: BTreeMap<String, f64>,
}

/// Why a body does not make a request.
#[derive(Debug)]
pub enum BodyError {
    /// Malformed (HTTP 400): the message, and the field where known.
    Malformed(String, Option<String>),
    /// Well-formed but refused (HTTP 422).
    Refused(Refusal),
}

impl From<Refusal> for BodyError {
    fn from(r: Refusal) -> Self {
        Self::Refused(r)
    }
}

fn missing(field: &str) -> BodyError {
    BodyError::Malformed(format!("missing field `{field}`"), Some(field.to_owned()))
}

/// The request of a mode body.
pub fn mode_request(b: ModeBody) -> Result<Request, BodyError> {
    Ok(Request::parse_words(&["mode", &b.mode])?)
}

/// The request of a law body.
pub fn law_request(b: LawBody) -> Result<Request, BodyError> {
    Ok(Request::parse_words(&["law", &b.law])?)
}

/// The request of a reference body, checked.
pub fn reference_request(b: ReferenceBody) -> Result<Request, BodyError> {
    let r = match b.reference.as_str() {
        "paper" => ReferenceRequest::Paper,
        "station" => ReferenceRequest::Station {
            eta_d: [
                b.x.ok_or_else(|| missing("x"))?,
                b.y.ok_or_else(|| missing("y"))?,
                b.psi.ok_or_else(|| missing("psi"))?,
            ],
        },
        "waypoints" => {
            let points = b.points.ok_or_else(|| missing("points"))?;
            let radius = b
                .arrival_radius_m
                .ok_or_else(|| missing("arrival_radius_m"))?;
            ReferenceRequest::Route(Route::new(&points, radius)?)
        }
        _ => return Err(Refusal::Syntax.into()),
    };
    let request = Request::Reference(r);
    request.check()?;
    Ok(request)
}

/// The request of a gains body.
pub fn gains_request(b: GainsBody) -> Result<Request, BodyError> {
    let pairs: Vec<String> = b.gains.iter().map(|(k, v)| format!("{k}={v}")).collect();
    let mut words = vec!["gains"];
    words.extend(pairs.iter().map(String::as_str));
    if pairs.is_empty() {
        return Err(Refusal::GainCount { count: 0 }.into());
    }
    Ok(Request::parse_words(&words)?)
}

/// The field a serde_json error names (`unknown field `x``, `missing field `x``).
pub fn field_of(e: &serde_json::Error) -> Option<String> {
    let text = e.to_string();
    let start = text.find('`')? + 1;
    let len = text[start..].find('`')?;
    Some(text[start..start + len].to_owned())
}

/// Parses `bytes` as the body `B` and builds its request; invalid JSON is
/// [`BodyError::Malformed`] naming the field serde names.
pub fn parse_body<B: serde::de::DeserializeOwned>(
    bytes: &[u8],
    build: fn(B) -> Result<Request, BodyError>,
) -> Result<Request, BodyError> {
    match serde_json::from_slice(bytes) {
        Ok(b) => build(b),
        Err(e) => {
            let field = field_of(&e);
            Err(BodyError::Malformed(format!("invalid JSON: {e}"), field))
        }
    }
}

/// Any of the four bodies, told apart by the one key each requires (`mode`, `law`,
/// `reference`, `gains`): the single entry point of a transport without routes.
pub fn any_request(bytes: &[u8]) -> Result<Request, BodyError> {
    let v: Value = serde_json::from_slice(bytes)
        .map_err(|e| BodyError::Malformed(format!("invalid JSON: {e}"), None))?;
    let Some(obj) = v.as_object() else {
        return Err(BodyError::Malformed(
            "the body must be a JSON object".into(),
            None,
        ));
    };
    let kinds: Vec<&str> = ["mode", "law", "reference", "gains"]
        .into_iter()
        .filter(|k| obj.contains_key(*k))
        .collect();
    match kinds.as_slice() {
        ["mode"] => parse_body(bytes, mode_request),
        ["law"] => parse_body(bytes, law_request),
        ["reference"] => parse_body(bytes, reference_request),
        ["gains"] => parse_body(bytes, gains_request),
        _ => Err(BodyError::Malformed(
            "the body needs exactly one of the keys mode, law, reference, gains".into(),
            None,
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::write_text;

    #[test]
    fn status_fields() {
        let st = StatusMsg {
            mode: PlantMode::ALL[0] as u32,
            command_law: LawKind::Stsmc.id(),
            settings_law: LawKind::Lmpc.id(),
            reference_kind: ReferenceKind::Station as u32,
            uptime_ns: 2_500_000_000,
            controller_age_ns: u64::MAX,
            recorder_alive: 1,
            deadline_misses: 7,
            k1: [1.0, 2.0, 3.0],
            ..StatusMsg::default()
        };
        let j = status_json(&st);
        assert_eq!(j["mode"], PlantMode::ALL[0].name());
        assert_eq!(j["law"], "stsmc");
        assert_eq!(j["settings_law"], "lmpc");
        assert_eq!(j["reference"]["kind"], "station");
        assert_eq!(j["gains"]["k1"], json!([1.0, 2.0, 3.0]));
        assert_eq!(
            j["daemons"]["controller"]["last_command_age_s"],
            Value::Null
        );
        assert_eq!(j["daemons"]["recorder"]["alive"], true);
        assert_eq!(j["deadline_misses"], 7);
        assert_eq!(j["uptime_s"], 2.5);
        // Before the first command the law is the settings' law.
        let j = status_json(&StatusMsg {
            command_law: 0,
            ..st
        });
        assert_eq!(j["law"], "lmpc");
        assert_eq!(j["reference"]["tracked"], Value::Null);
        assert_eq!(j["reference"]["route"], Value::Null);
    }

    #[test]
    fn route_progress() {
        let st = StatusMsg {
            reference_kind: ReferenceKind::Route as u32,
            tracked_kind: ReferenceKind::Hold as u32,
            route_leg: 2,
            route_legs: 4,
            route_fraction: 0.25,
            route_cross_track_m: -0.5,
            ..StatusMsg::default()
        };
        let j = status_json(&st);
        assert_eq!(j["reference"]["kind"], "route");
        assert_eq!(j["reference"]["tracked"], "hold");
        let route = &j["reference"]["route"];
        assert_eq!(
            (&route["leg"], &route["legs"], &route["done"]),
            (&json!(2), &json!(4), &json!(false))
        );
        assert_eq!(route["leg_fraction"], 0.25);
        assert_eq!(route["cross_track_m"], -0.5);
    }

    #[test]
    fn ack_fields() {
        let mut ack = OperatorAckMsg {
            accepted: 0,
            ..OperatorAckMsg::default()
        };
        ack.reason_len = write_text(&mut ack.reason, "unknown law");
        let j = ack_json(&ack);
        assert_eq!(j["accepted"], false);
        assert_eq!(j["reason"], "unknown law");
        assert!(j["status"].is_object());
        assert_eq!(outcome_json(true, "", None)["status"], Value::Null);
    }
    #[test]
    fn bodies_to_requests() {
        let body = |s: &str| parse_body(s.as_bytes(), reference_request);
        assert!(matches!(
            body(r#"{"reference":"station","x":1,"y":2,"psi":0.5}"#),
            Ok(Request::Reference(ReferenceRequest::Station { eta_d })) if eta_d == [1.0, 2.0, 0.5]
        ));
        assert!(matches!(
            body(r#"{"reference":"station","z":1}"#),
            Err(BodyError::Malformed(_, Some(f))) if f == "z"
        ));
        assert!(matches!(
            body(r#"{"reference":"station","x":1,"y":2}"#),
            Err(BodyError::Malformed(_, Some(f))) if f == "psi"
        ));
        assert!(matches!(
            parse_body(br#"{"gains":{"k1.surge":2}}"#, gains_request),
            Ok(Request::Gains(_))
        ));
        assert!(matches!(
            parse_body(br#"{"gains":{"bogus":2}}"#, gains_request),
            Err(BodyError::Refused(Refusal::UnknownGain))
        ));
        assert!(matches!(
            parse_body(br#"{"mode":"sideways"}"#, mode_request),
            Err(BodyError::Refused(Refusal::UnknownMode))
        ));
    }

    #[test]
    fn any_body_by_its_key() {
        use crate::operator::OperatorMode;
        assert!(matches!(
            any_request(br#"{"mode":"estop"}"#),
            Ok(Request::Mode(OperatorMode::Estop))
        ));
        assert!(matches!(
            any_request(br#"{"law":"stsmc"}"#),
            Ok(Request::Law(LawKind::Stsmc))
        ));
        assert!(matches!(
            any_request(br#"{"reference":"paper"}"#),
            Ok(Request::Reference(ReferenceRequest::Paper))
        ));
        for bad in [
            &br#"{"mode":"estop","law":"stsmc"}"#[..],
            br#"{}"#,
            br#"[1]"#,
            b"not json",
            br#"{"mode":"estop","extra":1}"#,
        ] {
            assert!(
                matches!(any_request(bad), Err(BodyError::Malformed(..))),
                "{}",
                String::from_utf8_lossy(bad)
            );
        }
    }
}
