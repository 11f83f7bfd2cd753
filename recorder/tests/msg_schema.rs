//! The `.msg` files of `shared/asv_msgs/` and the recorder's codec cannot drift.
//!
//! This file holds a generic CDR decoder driven by ros2msg text alone (it knows nothing of the
//! codec in `recorder/src/format.rs`): it decodes what our encoder writes for every message type
//! by the schema, and every decoded field is compared by name with the struct it came from. A
//! field added, removed, reordered or retyped in a `.msg` file or in a codec table fails here.
//! The struct side is listed by exhaustive destructuring, so a field added to a struct fails to
//! compile here until it is listed.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;

use asv_recorder::format::{LogMessage, POSE_FRAME, PoseStamped};
use asv_shared::config::LawKind;
use asv_shared::messages::{
    Event, EventCode, LoopStats, OperatorAuditMsg, PlantMode, ReferenceMsg, RouteWire, SettingsMsg,
    Severity, Source, StatusMsg, ThrustCommand, VesselState, write_text,
};
use common::{Scratch, write_run};

// ---- ros2msg text ------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Prim {
    Bool,
    Byte,
    Char,
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Prim {
    fn parse(name: &str) -> Option<Self> {
        Some(match name {
            "bool" => Self::Bool,
            "byte" => Self::Byte,
            "char" => Self::Char,
            "int8" => Self::I8,
            "uint8" => Self::U8,
            "int16" => Self::I16,
            "uint16" => Self::U16,
            "int32" => Self::I32,
            "uint32" => Self::U32,
            "int64" => Self::I64,
            "uint64" => Self::U64,
            "float32" => Self::F32,
            "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::Bool | Self::Byte | Self::Char | Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::I64 | Self::U64 | Self::F64 => 8,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Base {
    Prim(Prim),
    /// `string` or `string<=N`.
    Str(Option<usize>),
    /// A nested message, by its full name `pkg/Type`.
    Msg(String),
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Arity {
    One,
    /// `T[N]`: N elements, no length.
    Fixed(usize),
    /// `T[]` or `T[<=N]`: a `uint32` count, then the elements.
    Seq(Option<usize>),
}

#[derive(Debug, Clone, PartialEq)]
struct Field {
    name: String,
    base: Base,
    arity: Arity,
}

/// A parsed schema: the definition of each message type, its constants, and the top type.
#[derive(Debug, Default)]
struct Schema {
    top: String,
    defs: BTreeMap<String, Vec<Field>>,
    /// `(type, NAME) -> value`.
    constants: BTreeMap<(String, String), String>,
}

const SEPARATOR_LEN: usize = 80;

/// `pkg/msg/Type` and `pkg/Type` are the same type.
fn full_name(name: &str, package: &str) -> String {
    let parts: Vec<&str> = name.split('/').collect();
    match parts.as_slice() {
        [ty] => format!("{package}/{ty}"),
        [pkg, ty] | [pkg, "msg", ty] => format!("{pkg}/{ty}"),
        _ => name.to_owned(),
    }
}

fn is_field_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_lowercase())
        && n.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !n.contains("__")
        && !n.ends_with('_')
}

fn is_constant_name(n: &str) -> bool {
    n.starts_with(|c: char| c.is_ascii_uppercase())
        && n.chars()
            .all(|c| c.is_ascii_uppercase() || c.is_ascii_digit() || c == '_')
}

fn parse_type(ty: &str, package: &str) -> Result<(Base, Arity), String> {
    let (base, arity) = match ty.split_once('[') {
        None => (ty, Arity::One),
        Some((base, rest)) => {
            let inner = rest
                .strip_suffix(']')
                .ok_or_else(|| format!("bad array type {ty}"))?;
            let arity = if inner.is_empty() {
                Arity::Seq(None)
            } else if let Some(max) = inner.strip_prefix("<=") {
                Arity::Seq(Some(max.parse().map_err(|_| format!("bad bound {ty}"))?))
            } else {
                Arity::Fixed(inner.parse().map_err(|_| format!("bad size {ty}"))?)
            };
            (base, arity)
        }
    };
    let base = if let Some(p) = Prim::parse(base) {
        Base::Prim(p)
    } else if base == "string" {
        Base::Str(None)
    } else if let Some(max) = base.strip_prefix("string<=") {
        Base::Str(Some(max.parse().map_err(|_| format!("bad bound {ty}"))?))
    } else if base.starts_with(|c: char| c.is_ascii_uppercase()) || base.contains('/') {
        Base::Msg(full_name(base, package))
    } else {
        return Err(format!("unknown type {base}"));
    };
    Ok((base, arity))
}

/// Parses ros2msg schema text: the definition of `top`, then each nested definition after a
/// line of 80 `=` and a line `MSG: pkg/Type`. `builtin_interfaces/Time` and `Duration` are
/// known without a definition.
fn parse_schema(top: &str, text: &str) -> Result<Schema, String> {
    let mut schema = Schema {
        top: full_name(top, ""),
        ..Schema::default()
    };
    let field = |name: &str, p| Field {
        name: name.to_owned(),
        base: Base::Prim(p),
        arity: Arity::One,
    };
    for ty in ["Time", "Duration"] {
        schema.defs.insert(
            format!("builtin_interfaces/{ty}"),
            vec![field("sec", Prim::I32), field("nanosec", Prim::U32)],
        );
    }
    let mut current = schema.top.clone();
    let mut fields = Vec::new();
    let mut expect_msg_line = false;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        if raw.trim().len() == SEPARATOR_LEN && raw.trim().chars().all(|c| c == '=') {
            schema
                .defs
                .insert(current.clone(), std::mem::take(&mut fields));
            expect_msg_line = true;
            continue;
        }
        if line.is_empty() {
            continue;
        }
        if expect_msg_line {
            let name = line
                .strip_prefix("MSG: ")
                .ok_or_else(|| format!("line {line_no}: expected `MSG: pkg/Type`"))?;
            current = full_name(name.trim(), "");
            expect_msg_line = false;
            continue;
        }
        let package = current.split('/').next().unwrap_or("").to_owned();
        let (ty, rest) = line
            .split_once(char::is_whitespace)
            .ok_or_else(|| format!("line {line_no}: `{line}` is not `type name`"))?;
        let (base, arity) = parse_type(ty, &package).map_err(|e| format!("line {line_no}: {e}"))?;
        if let Some((name, value)) = rest.split_once('=') {
            let name = name.trim();
            if !is_constant_name(name) || arity != Arity::One {
                return Err(format!("line {line_no}: bad constant {name}"));
            }
            schema
                .constants
                .insert((current.clone(), name.to_owned()), value.trim().to_owned());
            continue;
        }
        let name = rest.split_whitespace().next().unwrap_or("");
        if !is_field_name(name) {
            return Err(format!(
                "line {line_no}: `{name}` is not a ROS 2 field name"
            ));
        }
        if fields.iter().any(|f: &Field| f.name == name) {
            return Err(format!("line {line_no}: field {name} twice"));
        }
        fields.push(Field {
            name: name.to_owned(),
            base,
            arity,
        });
    }
    if expect_msg_line {
        return Err("a separator is not followed by `MSG: pkg/Type`".to_owned());
    }
    schema.defs.insert(current, fields);
    Ok(schema)
}

// ---- generic CDR ---------------------------------------------------------------------------------

/// A decoded value. Numbers keep their ROS type, floats their bits (so NaN compares).
#[derive(Debug, Clone, PartialEq)]
enum Value {
    Int(Prim, i128),
    Float(Prim, u64),
    Str(String),
    Array(Vec<Value>),
    Msg(Vec<(String, Value)>),
}

struct Cdr<'a> {
    /// The payload after its 4-byte encapsulation header (alignment counts from there).
    body: &'a [u8],
    pos: usize,
}

impl<'a> Cdr<'a> {
    fn new(payload: &'a [u8]) -> Result<Self, String> {
        match payload {
            [0x00, 0x01, _, _, body @ ..] => Ok(Self { body, pos: 0 }),
            _ => Err(format!(
                "not little-endian plain CDR: {:02x?}",
                &payload[..payload.len().min(4)]
            )),
        }
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], String> {
        let start = self.pos.next_multiple_of(align);
        let end = start + n;
        if end > self.body.len() {
            return Err(format!(
                "ends at {} inside a field at {start}..{end}",
                self.body.len()
            ));
        }
        self.pos = end;
        Ok(&self.body[start..end])
    }

    fn prim(&mut self, p: Prim) -> Result<Value, String> {
        let n = p.size();
        let b = self.take(n, n)?;
        let mut le = [0u8; 16];
        le[..n].copy_from_slice(b);
        let unsigned = u128::from_le_bytes(le);
        let signed = |bits: u32| ((unsigned << (128 - bits)) as i128) >> (128 - bits);
        Ok(match p {
            Prim::F32 | Prim::F64 => Value::Float(p, unsigned as u64),
            Prim::I8 | Prim::I16 | Prim::I32 | Prim::I64 => Value::Int(p, signed(8 * n as u32)),
            _ => Value::Int(p, unsigned as i128),
        })
    }

    fn count(&mut self) -> Result<usize, String> {
        match self.prim(Prim::U32)? {
            Value::Int(_, n) => Ok(n as usize),
            v => Err(format!("count {v:?}")),
        }
    }

    fn string(&mut self, max: Option<usize>) -> Result<Value, String> {
        let len = self.count()?;
        let bytes = self.take(len, 1)?;
        let text = bytes
            .strip_suffix(&[0])
            .ok_or("string without its terminating NUL")?;
        if max.is_some_and(|m| text.len() > m) {
            return Err(format!("string of {} bytes over its bound", text.len()));
        }
        String::from_utf8(text.to_vec())
            .map(Value::Str)
            .map_err(|e| e.to_string())
    }

    fn base(&mut self, schema: &Schema, base: &Base) -> Result<Value, String> {
        match base {
            Base::Prim(p) => self.prim(*p),
            Base::Str(max) => self.string(*max),
            Base::Msg(name) => self.msg(schema, name),
        }
    }

    fn msg(&mut self, schema: &Schema, name: &str) -> Result<Value, String> {
        let fields = schema
            .defs
            .get(name)
            .ok_or_else(|| format!("no definition of {name}"))?;
        let mut out = Vec::new();
        for f in fields {
            let n = match f.arity {
                Arity::One => {
                    out.push((f.name.clone(), self.base(schema, &f.base)?));
                    continue;
                }
                Arity::Fixed(n) => n,
                Arity::Seq(max) => {
                    let n = self.count()?;
                    if max.is_some_and(|m| n > m) {
                        return Err(format!("{}: {n} elements over the bound", f.name));
                    }
                    n
                }
            };
            let items = (0..n)
                .map(|_| self.base(schema, &f.base))
                .collect::<Result<_, _>>()?;
            out.push((f.name.clone(), Value::Array(items)));
        }
        Ok(Value::Msg(out))
    }
}

/// Decodes a whole payload by its schema; every byte must belong to a field.
fn decode(schema: &Schema, payload: &[u8]) -> Result<Value, String> {
    let mut cdr = Cdr::new(payload)?;
    let v = cdr.msg(schema, &schema.top)?;
    if cdr.pos != cdr.body.len() {
        return Err(format!(
            "{} bytes left after the last field",
            cdr.body.len() - cdr.pos
        ));
    }
    Ok(v)
}

/// Nested messages as dotted paths: `header.stamp.sec`.
fn flatten(prefix: &str, v: Value, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Msg(fields) => {
            for (name, v) in fields {
                let path = if prefix.is_empty() {
                    name
                } else {
                    format!("{prefix}.{name}")
                };
                flatten(&path, v, out);
            }
        }
        v => {
            out.insert(prefix.to_owned(), v);
        }
    }
}

// ---- the struct side -----------------------------------------------------------------------------

fn u32v(v: u32) -> Value {
    Value::Int(Prim::U32, v.into())
}
fn u64v(v: u64) -> Value {
    Value::Int(Prim::U64, v.into())
}
fn f64v(v: f64) -> Value {
    Value::Float(Prim::F64, v.to_bits())
}
fn f64s<const N: usize>(v: [f64; N]) -> Value {
    Value::Array(v.map(f64v).to_vec())
}
/// A `builtin_interfaces/Time` of a wall-clock stamp (docs/log-format.md: sec saturates).
fn time(ns: u64) -> Value {
    let sec = i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX);
    Value::Msg(vec![
        ("sec".into(), Value::Int(Prim::I32, sec.into())),
        ("nanosec".into(), u32v((ns % 1_000_000_000) as u32)),
    ])
}
/// A NUL-padded byte array as the string it holds.
fn padded(bytes: [u8; asv_shared::messages::EVENT_TEXT_LEN]) -> Value {
    let n = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    Value::Str(String::from_utf8_lossy(&bytes[..n]).into_owned())
}

/// `(field, value)` of every field of a struct, by exhaustive destructuring (no `..`), each
/// through the conversion named beside it.
macro_rules! struct_fields {
    ($m:expr, $ty:ident { $($field:ident: $conv:ident),* $(,)? }) => {{
        let $ty { $($field),* } = $m;
        vec![$((stringify!($field).to_owned(), $conv($field))),*]
    }};
}

fn with_stamp(ns: u64, mut fields: Vec<(String, Value)>) -> Value {
    fields.insert(0, ("stamp".to_owned(), time(ns)));
    Value::Msg(fields)
}

fn expect_state(m: VesselState) -> Value {
    let f = struct_fields!(
        m,
        VesselState {
            seq: u64v,
            t: f64v,
            eta: f64s,
            nu: f64s,
            tau_applied: f64s,
            tau_disturbance: f64s,
            cmd_seq: u64v,
            mode: u32v,
            deadline_misses: u32v,
            tick_target_ns: u64v,
            tick_wake_ns: u64v,
            publish_ns: u64v,
            publish_wall_ns: u64v,
            eta_meas: f64s,
            nu_meas: f64s,
            meas_fresh: u32v,
            sensors_enabled: u32v,
        }
    );
    with_stamp(m.publish_wall_ns, f)
}

fn expect_command(m: ThrustCommand) -> Value {
    let f = struct_fields!(
        m,
        ThrustCommand {
            seq: u64v,
            state_seq: u64v,
            t: f64v,
            controller_id: u32v,
            saturated: u32v,
            tau: f64s,
            tau_unsaturated: f64s,
            error: f64s,
            sigma: f64s,
            z: f64s,
            recv_ns: u64v,
            publish_ns: u64v,
            compute_ns: u64v,
            publish_wall_ns: u64v,
            settings_seq: u64v,
            qp_status: u32v,
            qp_iterations: u32v,
            qp_solve_ns: u64v,
            qp_fallbacks: u64v,
            eta_est: f64s,
            nu_est: f64s,
        }
    );
    with_stamp(m.publish_wall_ns, f)
}

fn expect_reference(m: ReferenceMsg) -> Value {
    let f = struct_fields!(
        m,
        ReferenceMsg {
            seq: u64v,
            t: f64v,
            eta_d: f64s,
            eta_d_dot: f64s,
            eta_d_ddot: f64s,
            publish_ns: u64v,
            publish_wall_ns: u64v,
            kind: u32v,
            route_leg: u32v,
            route_legs: u32v,
            route_done: u32v,
            route_fraction: f64v,
            route_cross_track_m: f64v,
        }
    );
    with_stamp(m.publish_wall_ns, f)
}

fn expect_event(m: Event) -> Value {
    let f = struct_fields!(
        m,
        Event {
            seq: u64v,
            stamp_ns: u64v,
            stamp_wall_ns: u64v,
            source: u32v,
            severity: u32v,
            code: u32v,
            text_len: u32v,
            text: padded,
        }
    );
    with_stamp(m.stamp_wall_ns, f)
}

fn expect_status(m: StatusMsg) -> Value {
    let f = struct_fields!(
        m,
        StatusMsg {
            seq: u64v,
            stamp_ns: u64v,
            stamp_wall_ns: u64v,
            uptime_ns: u64v,
            mode: u32v,
            command_law: u32v,
            settings_law: u32v,
            reference_kind: u32v,
            settings_seq: u64v,
            lambda: f64s,
            k1: f64s,
            k2: f64s,
            t_d_s: f64v,
            lmpc_q: f64v,
            lmpc_qd: f64v,
            lmpc_r_w: f64v,
            controller_age_ns: u64v,
            recorder_alive: u32v,
            last_fault_code: u32v,
            last_fault_ns: u64v,
            deadline_misses: u64v,
            tracked_kind: u32v,
            route_leg: u32v,
            route_legs: u32v,
            route_done: u32v,
            route_fraction: f64v,
            route_cross_track_m: f64v,
        }
    );
    with_stamp(m.stamp_wall_ns, f)
}

fn expect_settings(m: SettingsMsg) -> Value {
    let SettingsMsg {
        seq,
        publish_ns,
        publish_wall_ns,
        law,
        reference_kind,
        lambda,
        t_d_s,
        stsmc_k1,
        stsmc_k2,
        mp_stsmc_k1,
        mp_stsmc_k2,
        lmpc_q,
        lmpc_qd,
        lmpc_r_w,
        eta_d,
        route,
    } = m;
    // The route's alignment word is not on the wire; its points are one flat array.
    let RouteWire {
        len,
        _reserved: _,
        arrival_radius_m,
        points,
    } = route;
    let flat: Vec<Value> = points.iter().flatten().map(|&v| f64v(v)).collect();
    let f = vec![
        ("seq".to_owned(), u64v(seq)),
        ("publish_ns".to_owned(), u64v(publish_ns)),
        ("publish_wall_ns".to_owned(), u64v(publish_wall_ns)),
        ("law".to_owned(), u32v(law)),
        ("reference_kind".to_owned(), u32v(reference_kind)),
        ("lambda".to_owned(), f64s(lambda)),
        ("t_d_s".to_owned(), f64v(t_d_s)),
        ("stsmc_k1".to_owned(), f64s(stsmc_k1)),
        ("stsmc_k2".to_owned(), f64s(stsmc_k2)),
        ("mp_stsmc_k1".to_owned(), f64s(mp_stsmc_k1)),
        ("mp_stsmc_k2".to_owned(), f64s(mp_stsmc_k2)),
        ("lmpc_q".to_owned(), f64v(lmpc_q)),
        ("lmpc_qd".to_owned(), f64v(lmpc_qd)),
        ("lmpc_r_w".to_owned(), f64v(lmpc_r_w)),
        ("eta_d".to_owned(), f64s(eta_d)),
        ("route_len".to_owned(), u32v(len)),
        ("route_arrival_radius_m".to_owned(), f64v(arrival_radius_m)),
        ("route_points".to_owned(), Value::Array(flat)),
    ];
    with_stamp(publish_wall_ns, f)
}

fn expect_audit(m: OperatorAuditMsg) -> Value {
    let OperatorAuditMsg {
        seq,
        recv_ns,
        ack_ns,
        ack_wall_ns,
        request_id,
        settings_seq,
        kind,
        accepted,
        mode,
        request_len,
        request,
        reason_len,
        reason,
        source,
        t,
    } = m;
    let f = vec![
        ("seq".to_owned(), u64v(seq)),
        ("recv_ns".to_owned(), u64v(recv_ns)),
        ("ack_ns".to_owned(), u64v(ack_ns)),
        ("ack_wall_ns".to_owned(), u64v(ack_wall_ns)),
        ("request_id".to_owned(), u64v(request_id)),
        ("settings_seq".to_owned(), u64v(settings_seq)),
        ("kind".to_owned(), u32v(kind)),
        ("accepted".to_owned(), u32v(accepted)),
        ("mode".to_owned(), u32v(mode)),
        ("request_len".to_owned(), u32v(request_len)),
        ("request".to_owned(), padded(request)),
        ("reason_len".to_owned(), u32v(reason_len)),
        ("reason".to_owned(), padded(reason)),
        ("source".to_owned(), u32v(source)),
        ("t".to_owned(), f64v(t)),
    ];
    with_stamp(ack_wall_ns, f)
}

fn expect_loop_stats(m: LoopStats) -> Value {
    let f = struct_fields!(
        m,
        LoopStats {
            seq: u64v,
            stamp_ns: u64v,
            stamp_wall_ns: u64v,
            source: u32v,
            iterations: u32v,
            period_min_ns: u64v,
            period_mean_ns: u64v,
            period_max_ns: u64v,
            period_p99_ns: u64v,
            exec_min_ns: u64v,
            exec_mean_ns: u64v,
            exec_max_ns: u64v,
            exec_p99_ns: u64v,
            wake_mean_ns: u64v,
            wake_max_ns: u64v,
            wake_p99_ns: u64v,
            deadline_misses: u64v,
            overruns: u64v,
        }
    );
    with_stamp(m.stamp_wall_ns, f)
}

fn expect_pose(m: PoseStamped) -> Value {
    // `seq` is the MCAP sequence, not in the payload.
    let PoseStamped {
        stamp_wall_ns,
        position: [px, py, pz],
        orientation: [qx, qy, qz, qw],
        seq: _,
    } = m;
    let msg = |fields: Vec<(&str, Value)>| {
        Value::Msg(fields.into_iter().map(|(n, v)| (n.to_owned(), v)).collect())
    };
    msg(vec![
        (
            "header",
            msg(vec![
                ("stamp", time(stamp_wall_ns)),
                ("frame_id", Value::Str(POSE_FRAME.to_owned())),
            ]),
        ),
        (
            "pose",
            msg(vec![
                (
                    "position",
                    msg(vec![("x", f64v(px)), ("y", f64v(py)), ("z", f64v(pz))]),
                ),
                (
                    "orientation",
                    msg(vec![
                        ("x", f64v(qx)),
                        ("y", f64v(qy)),
                        ("z", f64v(qz)),
                        ("w", f64v(qw)),
                    ]),
                ),
            ]),
        ),
    ])
}

/// Distinct, non-zero values: no two fields of a message hold the same bits, so a field read
/// from another's place never matches.
struct Distinct(u64);

impl Distinct {
    fn u64(&mut self) -> u64 {
        self.0 += 1;
        0x0102_0304_0000_0000 + self.0 * 0x0001_0001_0001
    }
    fn u32(&mut self) -> u32 {
        self.0 += 1;
        0x0A00_0000 + self.0 as u32 * 0x0101
    }
    fn f64(&mut self) -> f64 {
        self.0 += 1;
        -1.0e3 - self.0 as f64 * 0.3125
    }
    fn f64s<const N: usize>(&mut self) -> [f64; N] {
        std::array::from_fn(|_| self.f64())
    }
    /// A wall-clock stamp (fits `builtin_interfaces/Time`).
    fn wall(&mut self) -> u64 {
        self.0 += 1;
        1_700_000_000_123_456_789 + self.0 * 1_000_003
    }
}

fn state(d: &mut Distinct) -> VesselState {
    VesselState {
        seq: d.u64(),
        t: d.f64(),
        eta: d.f64s(),
        nu: d.f64s(),
        tau_applied: d.f64s(),
        tau_disturbance: d.f64s(),
        cmd_seq: d.u64(),
        mode: d.u32(),
        deadline_misses: d.u32(),
        tick_target_ns: d.u64(),
        tick_wake_ns: d.u64(),
        publish_ns: d.u64(),
        publish_wall_ns: d.wall(),
        eta_meas: d.f64s(),
        nu_meas: d.f64s(),
        meas_fresh: d.u32(),
        sensors_enabled: d.u32(),
    }
}

fn command(d: &mut Distinct) -> ThrustCommand {
    ThrustCommand {
        seq: d.u64(),
        state_seq: d.u64(),
        t: d.f64(),
        controller_id: d.u32(),
        saturated: d.u32(),
        tau: d.f64s(),
        tau_unsaturated: d.f64s(),
        error: d.f64s(),
        sigma: d.f64s(),
        z: d.f64s(),
        recv_ns: d.u64(),
        publish_ns: d.u64(),
        compute_ns: d.u64(),
        publish_wall_ns: d.wall(),
        settings_seq: d.u64(),
        qp_status: d.u32(),
        qp_iterations: d.u32(),
        qp_solve_ns: d.u64(),
        qp_fallbacks: d.u64(),
        eta_est: d.f64s(),
        nu_est: d.f64s(),
    }
}

fn reference(d: &mut Distinct) -> ReferenceMsg {
    ReferenceMsg {
        seq: d.u64(),
        t: d.f64(),
        eta_d: d.f64s(),
        eta_d_dot: d.f64s(),
        eta_d_ddot: d.f64s(),
        publish_ns: d.u64(),
        publish_wall_ns: d.wall(),
        kind: d.u32(),
        route_leg: d.u32(),
        route_legs: d.u32(),
        route_done: d.u32(),
        route_fraction: d.f64(),
        route_cross_track_m: d.f64(),
    }
}

fn event(d: &mut Distinct) -> Event {
    let mut e = Event::new(
        Source::Controller,
        Severity::Error,
        EventCode::CommandRejected,
        "rejected: thrust ✗ non-finite",
    );
    e.seq = d.u64();
    e.stamp_ns = d.u64();
    e.stamp_wall_ns = d.wall();
    (e.source, e.severity, e.code) = (d.u32(), d.u32(), d.u32());
    e
}

fn status(d: &mut Distinct) -> StatusMsg {
    StatusMsg {
        seq: d.u64(),
        stamp_ns: d.u64(),
        stamp_wall_ns: d.wall(),
        uptime_ns: d.u64(),
        mode: d.u32(),
        command_law: d.u32(),
        settings_law: d.u32(),
        reference_kind: d.u32(),
        settings_seq: d.u64(),
        lambda: d.f64s(),
        k1: d.f64s(),
        k2: d.f64s(),
        t_d_s: d.f64(),
        lmpc_q: d.f64(),
        lmpc_qd: d.f64(),
        lmpc_r_w: d.f64(),
        controller_age_ns: d.u64(),
        recorder_alive: d.u32(),
        last_fault_code: d.u32(),
        last_fault_ns: d.u64(),
        deadline_misses: d.u64(),
        tracked_kind: d.u32(),
        route_leg: d.u32(),
        route_legs: d.u32(),
        route_done: d.u32(),
        route_fraction: d.f64(),
        route_cross_track_m: d.f64(),
    }
}

fn settings(d: &mut Distinct) -> SettingsMsg {
    let mut route = RouteWire {
        len: d.u32(),
        arrival_radius_m: d.f64(),
        ..RouteWire::default()
    };
    for p in &mut route.points {
        *p = d.f64s();
    }
    SettingsMsg {
        seq: d.u64(),
        publish_ns: d.u64(),
        publish_wall_ns: d.wall(),
        law: d.u32(),
        reference_kind: d.u32(),
        lambda: d.f64s(),
        t_d_s: d.f64(),
        stsmc_k1: d.f64s(),
        stsmc_k2: d.f64s(),
        mp_stsmc_k1: d.f64s(),
        mp_stsmc_k2: d.f64s(),
        lmpc_q: d.f64(),
        lmpc_qd: d.f64(),
        lmpc_r_w: d.f64(),
        eta_d: d.f64s(),
        route,
    }
}

fn audit(d: &mut Distinct) -> OperatorAuditMsg {
    let mut a = OperatorAuditMsg {
        seq: d.u64(),
        recv_ns: d.u64(),
        ack_ns: d.u64(),
        ack_wall_ns: d.wall(),
        request_id: d.u64(),
        settings_seq: d.u64(),
        kind: d.u32(),
        accepted: d.u32(),
        mode: d.u32(),
        source: d.u32(),
        t: d.f64(),
        ..OperatorAuditMsg::default()
    };
    a.request_len = write_text(&mut a.request, "gains k2.yaw=0.07 λ=1");
    a.reason_len = write_text(&mut a.reason, "gain ✗ must be positive");
    a
}

fn loop_stats(d: &mut Distinct) -> LoopStats {
    LoopStats {
        seq: d.u64(),
        stamp_ns: d.u64(),
        stamp_wall_ns: d.wall(),
        source: d.u32(),
        iterations: d.u32(),
        period_min_ns: d.u64(),
        period_mean_ns: d.u64(),
        period_max_ns: d.u64(),
        period_p99_ns: d.u64(),
        exec_min_ns: d.u64(),
        exec_mean_ns: d.u64(),
        exec_max_ns: d.u64(),
        exec_p99_ns: d.u64(),
        wake_mean_ns: d.u64(),
        wake_max_ns: d.u64(),
        wake_p99_ns: d.u64(),
        deadline_misses: d.u64(),
        overruns: d.u64(),
    }
}

fn pose(d: &mut Distinct) -> PoseStamped {
    PoseStamped {
        stamp_wall_ns: d.wall(),
        position: d.f64s(),
        orientation: d.f64s(),
        seq: 0,
    }
}

// ---- the checks ----------------------------------------------------------------------------------

fn msg_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/asv_msgs/msg")
}

/// The `.msg` file of an `asv_msgs/msg/X` schema name, read from disk.
fn msg_file(schema_name: &str) -> String {
    let ty = schema_name
        .strip_prefix("asv_msgs/msg/")
        .unwrap_or_else(|| panic!("{schema_name} is not an asv_msgs type"));
    let path = msg_dir().join(format!("{ty}.msg"));
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Decodes `m` as our encoder writes it, by `M::SCHEMA` alone, and compares every field.
fn check<M: LogMessage>(m: M, expect: fn(M) -> Value) {
    let schema = parse_schema(M::SCHEMA_NAME, M::SCHEMA)
        .unwrap_or_else(|e| panic!("{}: {e}", M::SCHEMA_NAME));
    let mut payload = Vec::new();
    m.encode(&mut payload);
    let decoded = decode(&schema, &payload)
        .unwrap_or_else(|e| panic!("{}: our payload does not decode: {e}", M::SCHEMA_NAME));
    let (mut got, mut want) = (BTreeMap::new(), BTreeMap::new());
    flatten("", decoded, &mut got);
    flatten("", expect(m), &mut want);
    let names = got
        .keys()
        .chain(want.keys())
        .collect::<std::collections::BTreeSet<_>>();
    let wrong: Vec<String> = names
        .into_iter()
        .filter(|n| got.get(*n) != want.get(*n))
        .map(|n| {
            format!(
                "  {n}: schema decodes {:?}, struct has {:?}",
                got.get(n),
                want.get(n)
            )
        })
        .collect();
    assert!(
        wrong.is_empty(),
        "{}: the .msg and the codec disagree:\n{}",
        M::SCHEMA_NAME,
        wrong.join("\n")
    );
}

#[test]
fn every_message_decodes_by_its_msg_text_field_for_field() {
    let mut d = Distinct(0);
    check(state(&mut d), expect_state);
    check(command(&mut d), expect_command);
    check(reference(&mut d), expect_reference);
    check(event(&mut d), expect_event);
    check(loop_stats(&mut d), expect_loop_stats);
    check(pose(&mut d), expect_pose);
    check(status(&mut d), expect_status);
    check(audit(&mut d), expect_audit);
    check(settings(&mut d), expect_settings);
}

#[test]
fn the_schemas_are_the_msg_files() {
    for (name, schema) in [
        (VesselState::SCHEMA_NAME, VesselState::SCHEMA),
        (ThrustCommand::SCHEMA_NAME, ThrustCommand::SCHEMA),
        (ReferenceMsg::SCHEMA_NAME, ReferenceMsg::SCHEMA),
        (Event::SCHEMA_NAME, Event::SCHEMA),
        (LoopStats::SCHEMA_NAME, LoopStats::SCHEMA),
        (StatusMsg::SCHEMA_NAME, StatusMsg::SCHEMA),
        (OperatorAuditMsg::SCHEMA_NAME, OperatorAuditMsg::SCHEMA),
        (SettingsMsg::SCHEMA_NAME, SettingsMsg::SCHEMA),
    ] {
        assert_eq!(schema, msg_file(name), "{name}");
        // Ours need no nested definition (builtin_interfaces/Time is known to every reader).
        let parsed = parse_schema(name, schema).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(parsed.defs.len(), 3, "{name}: {:?}", parsed.defs.keys());
    }
}

#[test]
fn a_recorded_log_carries_each_msg_file_as_its_schema() {
    let dir = Scratch::new("msg-schema");
    let path = dir.path("run.mcap");
    // A run as write_run makes it, plus the operator topics (status, audit and settings).
    let operator_path = dir.path("operator.mcap");
    let mut w =
        asv_recorder::LogWriter::create(&operator_path, &common::info(), 1.0).expect("create");
    let operator_ticks = 3;
    for k in 0..operator_ticks {
        let st = StatusMsg {
            seq: k,
            ..StatusMsg::default()
        };
        let audit = OperatorAuditMsg {
            seq: k,
            ..OperatorAuditMsg::default()
        };
        w.write_status(&st, 1 + k, k).expect("status");
        w.write_operator(&audit, 2 + k, k).expect("audit");
        let settings = SettingsMsg {
            seq: k,
            ..SettingsMsg::default()
        };
        w.write_settings(&settings, 3 + k, k).expect("settings");
    }
    w.finish().expect("finish");
    let operator_bytes = std::fs::read(&operator_path).expect("read");
    write_run(&path, 120, 40, &[]);
    let run_bytes = std::fs::read(&path).expect("read");

    // The data section (channels as the messages reference them) ...
    let mut schemas = BTreeMap::new();
    let mut decoded = 0;
    let messages = mcap::MessageStream::new(&run_bytes)
        .expect("stream")
        .chain(mcap::MessageStream::new(&operator_bytes).expect("stream"));
    for m in messages {
        let m = m.expect("message");
        let s = m.channel.schema.as_ref().expect("schema");
        assert_eq!(s.encoding, "ros2msg");
        let text = std::str::from_utf8(&s.data).expect("utf-8 schema");
        schemas.insert(s.name.clone(), text.to_owned());
        // ... every message of which a reader that knows only the schema text decodes.
        let schema = parse_schema(&s.name, text).expect("schema parses");
        decode(&schema, &m.data).unwrap_or_else(|e| panic!("{}: {e}", m.channel.topic));
        decoded += 1;
    }
    assert_eq!(decoded, 120 * 4 + 2 + 3 + 3 * operator_ticks);
    // ... and the summary sections.
    let summaries = [&run_bytes, &operator_bytes].map(|b| {
        mcap::read::Summary::read(b)
            .expect("summary")
            .expect("has one")
    });
    for s in summaries.iter().flat_map(|s| s.schemas.values()) {
        assert_eq!(
            schemas.get(&s.name).map(String::as_bytes),
            Some(s.data.as_ref()),
            "{}",
            s.name
        );
    }

    let ours: BTreeMap<_, _> = schemas
        .iter()
        .filter(|(name, _)| name.starts_with("asv_msgs/"))
        .collect();
    for (name, text) in &ours {
        assert_eq!(text.as_bytes(), msg_file(name).as_bytes(), "{name}");
    }
    // Every .msg file is a channel of the log, and every one is built by the package.
    let mut files: Vec<String> = std::fs::read_dir(msg_dir())
        .expect("msg dir")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut channels: Vec<String> = ours
        .keys()
        .map(|n| format!("{}.msg", n.trim_start_matches("asv_msgs/msg/")))
        .collect();
    channels.sort();
    assert_eq!(files, channels);
    let cmake = std::fs::read_to_string(msg_dir().join("../CMakeLists.txt")).expect("cmake");
    for f in &files {
        assert!(
            cmake.contains(&format!("\"msg/{f}\"")),
            "CMakeLists.txt lacks {f}"
        );
    }
}

#[test]
fn msg_constants_are_the_rust_values() {
    let constants = |name: &str, schema: &str| {
        parse_schema(name, schema)
            .expect("parses")
            .constants
            .into_iter()
            .map(|((_, k), v)| (k, v.parse::<u32>().expect("a uint32 value")))
            .collect::<BTreeMap<_, _>>()
    };
    let upper =
        |prefix: &str, name: &str| format!("{prefix}_{}", name.to_uppercase().replace('-', "_"));

    let state = constants(VesselState::SCHEMA_NAME, VesselState::SCHEMA);
    let want: BTreeMap<_, _> = PlantMode::ALL
        .map(|m| (upper("MODE", m.name()), m as u32))
        .into();
    let mut want_state = want.clone();
    use asv_shared::messages::{MEAS_HEADING, MEAS_POSITION, MEAS_VELOCITY};
    for (k, v) in [
        ("MEAS_POSITION", MEAS_POSITION),
        ("MEAS_HEADING", MEAS_HEADING),
        ("MEAS_VELOCITY", MEAS_VELOCITY),
    ] {
        want_state.insert(k.to_owned(), v);
    }
    assert_eq!(state, want_state);
    let status = constants(StatusMsg::SCHEMA_NAME, StatusMsg::SCHEMA);
    let modes: BTreeMap<_, _> = status
        .iter()
        .filter(|(k, _)| k.starts_with("MODE_"))
        .map(|(k, v)| (k.clone(), *v))
        .collect();
    assert_eq!(modes, want);
    for kind in asv_shared::operator::ReferenceKind::ALL.into_iter().skip(1) {
        assert_eq!(
            status.get(&upper("REFERENCE", kind.name())),
            Some(&(kind as u32))
        );
    }
    let audit = constants(OperatorAuditMsg::SCHEMA_NAME, OperatorAuditMsg::SCHEMA);
    let kinds = [
        "STATUS",
        "MODE",
        "LAW",
        "REFERENCE_PAPER",
        "REFERENCE_STATION",
        "REFERENCE_ROUTE",
        "GAINS",
    ];
    let mut want: BTreeMap<_, _> = asv_shared::operator::RequestKind::ALL
        .into_iter()
        .zip(kinds)
        .map(|(k, name)| (format!("KIND_{name}"), k as u32))
        .collect();
    for source in asv_shared::operator::RequestSource::ALL {
        want.insert(upper("SOURCE", source.name()), source as u32);
    }
    assert_eq!(audit, want);

    let command = constants(ThrustCommand::SCHEMA_NAME, ThrustCommand::SCHEMA);
    let want: BTreeMap<_, _> = LawKind::ALL
        .map(|k| (upper("CONTROLLER", k.name()), k.id()))
        .into();
    assert_eq!(command, want);

    let sources: BTreeMap<_, _> = (0..16)
        .filter_map(Source::from_u32)
        .map(|s| (upper("SOURCE", s.name()), s as u32))
        .collect();
    assert_eq!(sources.len(), 6);
    let stats = constants(LoopStats::SCHEMA_NAME, LoopStats::SCHEMA);
    assert_eq!(stats, sources);

    let mut want = sources;
    for (name, v) in [
        ("SEVERITY_INFO", Severity::Info as u32),
        ("SEVERITY_WARNING", Severity::Warning as u32),
        ("SEVERITY_ERROR", Severity::Error as u32),
        ("CODE_STARTED", EventCode::Started as u32),
        ("CODE_STOPPED", EventCode::Stopped as u32),
        (
            "CODE_SAFE_STATE_ENTERED",
            EventCode::SafeStateEntered as u32,
        ),
        ("CODE_SAFE_STATE_LEFT", EventCode::SafeStateLeft as u32),
        ("CODE_COMMAND_REJECTED", EventCode::CommandRejected as u32),
        ("CODE_DIVERGED", EventCode::Diverged as u32),
        ("CODE_STATE_REJECTED", EventCode::StateRejected as u32),
        ("CODE_PLANT_SILENT", EventCode::PlantSilent as u32),
        ("CODE_PLANT_RESUMED", EventCode::PlantResumed as u32),
        ("CODE_PLANT_RESTARTED", EventCode::PlantRestarted as u32),
        ("CODE_MESSAGE_LOSS", EventCode::MessageLoss as u32),
        ("CODE_REALTIME_SETUP", EventCode::RealtimeSetup as u32),
        ("CODE_OPERATOR_ACCEPTED", EventCode::OperatorAccepted as u32),
        ("CODE_OPERATOR_REFUSED", EventCode::OperatorRefused as u32),
        ("CODE_OPERATOR_MODE", EventCode::OperatorMode as u32),
        ("CODE_QP_FALLBACK", EventCode::QpFallback as u32),
        ("CODE_LOW_DISK", EventCode::LowDisk as u32),
        ("CODE_WRITE_FAILED", EventCode::WriteFailed as u32),
        ("CODE_WRITE_RESUMED", EventCode::WriteResumed as u32),
    ] {
        want.insert(name.to_owned(), v);
    }
    assert_eq!(constants(Event::SCHEMA_NAME, Event::SCHEMA), want);
}

/// The generic decoder itself, on a payload assembled by hand: a sequence, a bounded string,
/// a nested type of the same package, signed and narrow integers, alignment after a string.
#[test]
fn the_generic_decoder_reads_hand_made_cdr() {
    let text = "\
# a comment
int16 A=-3
int16 small   # -2
uint8[] bytes
string<=8 name
Inner[2] inner
================================================================================
MSG: test_msgs/Inner
float64 x
";
    let schema = parse_schema("test_msgs/msg/Outer", text).expect("parses");
    let mut p = vec![0, 1, 0, 0];
    p.extend((-2i16).to_le_bytes());
    p.extend([0, 0]); // align the count to 4
    p.extend(3u32.to_le_bytes());
    p.extend([7, 8, 9, 0]); // 3 bytes, pad to 4
    p.extend(3u32.to_le_bytes());
    p.extend(b"ab\0");
    p.extend([0; 5]); // pad 19 -> 24 for the float64
    p.extend(1.5f64.to_le_bytes());
    p.extend((-0.0f64).to_le_bytes());
    let mut got = BTreeMap::new();
    flatten("", decode(&schema, &p).expect("decodes"), &mut got);
    let u8v = |v| Value::Int(Prim::U8, v);
    let inner = |x: f64| Value::Msg(vec![("x".into(), f64v(x))]);
    let want = BTreeMap::from([
        ("small".to_owned(), Value::Int(Prim::I16, -2)),
        (
            "bytes".to_owned(),
            Value::Array(vec![u8v(7), u8v(8), u8v(9)]),
        ),
        ("name".to_owned(), Value::Str("ab".into())),
        (
            "inner".to_owned(),
            Value::Array(vec![inner(1.5), inner(-0.0)]),
        ),
    ]);
    assert_eq!(got, want);
    assert_eq!(schema.constants.len(), 1);
    // One byte short, or one too many, is an error.
    assert!(decode(&schema, &p[..p.len() - 1]).is_err());
    p.push(0);
    assert!(decode(&schema, &p).is_err());
    // Names ROS 2 would refuse.
    assert!(parse_schema("t/Bad", "uint8 Bad\n").is_err());
    assert!(parse_schema("t/Bad", "uint8 a__b\n").is_err());
    assert!(parse_schema("t/Bad", "uint8 x\nuint16 x\n").is_err());
    assert!(parse_schema("t/Bad", "=".repeat(80).as_str()).is_err());
}
