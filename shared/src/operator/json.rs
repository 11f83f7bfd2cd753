//! The JSON form of statuses and acknowledgements, shared by `asv ctl --json` and the gateway's
//! HTTP API: `{accepted, reason, status}`, the status with `mode`, `law`, `reference`, `gains`,
//! `daemons`, `deadline_misses` and `uptime_s`.

use serde_json::{Value, json};

use super::ReferenceKind;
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
}
