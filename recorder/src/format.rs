//! The log format: one MCAP channel per topic, `ros2msg` schemas, `cdr` messages. The schemas
//! are the `.msg` files of the ROS 2 interface package `shared/asv_msgs/` (embedded verbatim);
//! they keep the Rust field names of [`asv_shared::messages`] and start with a
//! `builtin_interfaces/Time stamp` (the sender's wall clock) so that generic tools can place
//! them in time. Each message's codec is one field table ([`LogMessage::fields`]), and
//! `recorder/tests/msg_schema.rs` decodes what it writes by the `.msg` text alone, so the two
//! cannot drift. `docs/log-format.md` is the public description.

use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, SettingsMsg, StatusMsg, ThrustCommand,
    VesselState, topic,
};

use crate::cdr::{CdrCodec, CdrError, CdrReader, CdrWriter};

/// MCAP schema encoding of every channel.
pub const SCHEMA_ENCODING: &str = "ros2msg";
/// MCAP message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cdr";
/// MCAP profile of the file.
pub const PROFILE: &str = "ros2";
/// The pose channel for Foxglove's 3D panel.
pub const POSE_TOPIC: &str = "/asv/pose";
/// The frame of [`PoseStamped`].
pub const POSE_FRAME: &str = "world";
/// Name of the metadata record holding the run's configuration and the software version.
pub const METADATA_NAME: &str = "asv";
/// Name of the attachment holding the run's configuration.
pub const CONFIG_ATTACHMENT: &str = "config.toml";

/// A message type that has a channel in the log. Its codec is one table, [`LogMessage::fields`];
/// [`LogMessage::encode`] and [`LogMessage::decode`] both follow from it.
pub trait LogMessage: Copy + Default {
    /// The channel's topic.
    const TOPIC: &'static str;
    /// The ros2msg schema name.
    const SCHEMA_NAME: &'static str;
    /// The ros2msg schema text (for `asv_msgs`: its `.msg` file, embedded by `asv_msg!`).
    const SCHEMA: &'static str;
    /// The codec table: shows every field of the CDR payload to `c`, in the order of the
    /// schema. A `builtin_interfaces/Time stamp` is shown the `_wall_ns` field it copies; on
    /// decoding, that field's own (exact) value, read later, replaces it.
    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error>;
    /// The sender's sequence number.
    fn seq(&self) -> u64;
    /// The sender's wall-clock stamp (MCAP `publish_time`).
    fn publish_wall_ns(&self) -> u64;
    /// Who sent it, for topics with several senders (sequence numbers are per sender); 0 else.
    fn source(&self) -> u32 {
        0
    }

    /// Writes the CDR payload (with its header) into `buf`, replacing its contents.
    fn encode(&self, buf: &mut Vec<u8>) {
        let mut m = *self;
        let Ok(()) = m.fields(&mut CdrWriter::new(buf));
    }

    /// Decodes a CDR payload.
    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        Self::decode_fields(data, None)
    }

    /// Decodes a CDR payload written with a schema that has only the first `fields` of this
    /// message's fields, if given (an older log, [`crate::schema::layout`]); the rest keep
    /// their defaults.
    fn decode_fields(data: &[u8], fields: Option<usize>) -> Result<Self, CdrError> {
        let mut m = Self::default();
        let reader = CdrReader::new(data)?;
        m.fields(&mut match fields {
            Some(n) => reader.with_fields(n),
            None => reader,
        })?;
        Ok(m)
    }
}

/// The schema name `asv_msgs/msg/<name>` and, as the schema text, the file
/// `shared/asv_msgs/msg/<name>.msg` embedded at build time: the one definition of the message.
macro_rules! asv_msg {
    ($name:literal) => {
        const SCHEMA_NAME: &'static str = concat!("asv_msgs/msg/", $name);
        const SCHEMA: &'static str = include_str!(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/asv_msgs/msg/",
            $name,
            ".msg"
        ));
    };
}

// The codec tables (shared/asv_msgs/msg/*.msg, field for field).

impl LogMessage for VesselState {
    const TOPIC: &'static str = topic::STATE;
    asv_msg!("VesselState");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.publish_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.float64(&mut self.t)?;
        c.float64_array(&mut self.eta)?;
        c.float64_array(&mut self.nu)?;
        c.float64_array(&mut self.tau_applied)?;
        c.float64_array(&mut self.tau_disturbance)?;
        c.uint64(&mut self.cmd_seq)?;
        c.uint32(&mut self.mode)?;
        c.uint32(&mut self.deadline_misses)?;
        c.uint64(&mut self.tick_target_ns)?;
        c.uint64(&mut self.tick_wake_ns)?;
        c.uint64(&mut self.publish_ns)?;
        c.uint64(&mut self.publish_wall_ns)?;
        c.float64_array(&mut self.eta_meas)?;
        c.float64_array(&mut self.nu_meas)?;
        c.uint32(&mut self.meas_fresh)?;
        c.uint32(&mut self.sensors_enabled)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.publish_wall_ns
    }
}

impl LogMessage for ThrustCommand {
    const TOPIC: &'static str = topic::COMMAND;
    asv_msg!("ThrustCommand");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.publish_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.state_seq)?;
        c.float64(&mut self.t)?;
        c.uint32(&mut self.controller_id)?;
        c.uint32(&mut self.saturated)?;
        c.float64_array(&mut self.tau)?;
        c.float64_array(&mut self.tau_unsaturated)?;
        c.float64_array(&mut self.error)?;
        c.float64_array(&mut self.sigma)?;
        c.float64_array(&mut self.z)?;
        c.uint64(&mut self.recv_ns)?;
        c.uint64(&mut self.publish_ns)?;
        c.uint64(&mut self.compute_ns)?;
        c.uint64(&mut self.publish_wall_ns)?;
        c.uint64(&mut self.settings_seq)?;
        c.uint32(&mut self.qp_status)?;
        c.uint32(&mut self.qp_iterations)?;
        c.uint64(&mut self.qp_solve_ns)?;
        c.uint64(&mut self.qp_fallbacks)?;
        c.float64_array(&mut self.eta_est)?;
        c.float64_array(&mut self.nu_est)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.publish_wall_ns
    }
}

impl LogMessage for ReferenceMsg {
    const TOPIC: &'static str = topic::REFERENCE;
    asv_msg!("Reference");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.publish_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.float64(&mut self.t)?;
        c.float64_array(&mut self.eta_d)?;
        c.float64_array(&mut self.eta_d_dot)?;
        c.float64_array(&mut self.eta_d_ddot)?;
        c.uint64(&mut self.publish_ns)?;
        c.uint64(&mut self.publish_wall_ns)?;
        c.uint32(&mut self.kind)?;
        c.uint32(&mut self.route_leg)?;
        c.uint32(&mut self.route_legs)?;
        c.uint32(&mut self.route_done)?;
        c.float64(&mut self.route_fraction)?;
        c.float64(&mut self.route_cross_track_m)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.publish_wall_ns
    }
}

impl LogMessage for Event {
    const TOPIC: &'static str = topic::EVENTS;
    asv_msg!("Event");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        // The wire carries the text as `Event::text` reads it, and its length (on decoding the
        // event starts empty and this changes nothing).
        let shown = *self;
        let text = shown.text();
        self.text[..text.len()].copy_from_slice(text.as_bytes());
        self.text_len = text.len() as u32;

        c.builtin_time(&mut self.stamp_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.stamp_ns)?;
        c.uint64(&mut self.stamp_wall_ns)?;
        c.uint32(&mut self.source)?;
        c.uint32(&mut self.severity)?;
        c.uint32(&mut self.code)?;
        c.counted_string("text_len", &mut self.text_len, &mut self.text)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.stamp_wall_ns
    }
    fn source(&self) -> u32 {
        self.source
    }
}

impl LogMessage for LoopStats {
    const TOPIC: &'static str = topic::LOOP_STATS;
    asv_msg!("LoopStats");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.stamp_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.stamp_ns)?;
        c.uint64(&mut self.stamp_wall_ns)?;
        c.uint32(&mut self.source)?;
        c.uint32(&mut self.iterations)?;
        c.uint64(&mut self.period_min_ns)?;
        c.uint64(&mut self.period_mean_ns)?;
        c.uint64(&mut self.period_max_ns)?;
        c.uint64(&mut self.period_p99_ns)?;
        c.uint64(&mut self.exec_min_ns)?;
        c.uint64(&mut self.exec_mean_ns)?;
        c.uint64(&mut self.exec_max_ns)?;
        c.uint64(&mut self.exec_p99_ns)?;
        c.uint64(&mut self.wake_mean_ns)?;
        c.uint64(&mut self.wake_max_ns)?;
        c.uint64(&mut self.wake_p99_ns)?;
        c.uint64(&mut self.deadline_misses)?;
        c.uint64(&mut self.overruns)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.stamp_wall_ns
    }
    fn source(&self) -> u32 {
        self.source
    }
}

impl LogMessage for StatusMsg {
    const TOPIC: &'static str = topic::STATUS;
    asv_msg!("Status");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.stamp_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.stamp_ns)?;
        c.uint64(&mut self.stamp_wall_ns)?;
        c.uint64(&mut self.uptime_ns)?;
        c.uint32(&mut self.mode)?;
        c.uint32(&mut self.command_law)?;
        c.uint32(&mut self.settings_law)?;
        c.uint32(&mut self.reference_kind)?;
        c.uint64(&mut self.settings_seq)?;
        c.float64_array(&mut self.lambda)?;
        c.float64_array(&mut self.k1)?;
        c.float64_array(&mut self.k2)?;
        c.float64(&mut self.t_d_s)?;
        c.float64(&mut self.lmpc_q)?;
        c.float64(&mut self.lmpc_qd)?;
        c.float64(&mut self.lmpc_r_w)?;
        c.uint64(&mut self.controller_age_ns)?;
        c.uint32(&mut self.recorder_alive)?;
        c.uint32(&mut self.last_fault_code)?;
        c.uint64(&mut self.last_fault_ns)?;
        c.uint64(&mut self.deadline_misses)?;
        c.uint32(&mut self.tracked_kind)?;
        c.uint32(&mut self.route_leg)?;
        c.uint32(&mut self.route_legs)?;
        c.uint32(&mut self.route_done)?;
        c.float64(&mut self.route_fraction)?;
        c.float64(&mut self.route_cross_track_m)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.stamp_wall_ns
    }
}

impl LogMessage for OperatorAuditMsg {
    const TOPIC: &'static str = topic::OPERATOR;
    asv_msg!("OperatorAudit");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.ack_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.recv_ns)?;
        c.uint64(&mut self.ack_ns)?;
        c.uint64(&mut self.ack_wall_ns)?;
        c.uint64(&mut self.request_id)?;
        c.uint64(&mut self.settings_seq)?;
        c.uint32(&mut self.kind)?;
        c.uint32(&mut self.accepted)?;
        c.uint32(&mut self.mode)?;
        c.counted_string("request_len", &mut self.request_len, &mut self.request)?;
        c.counted_string("reason_len", &mut self.reason_len, &mut self.reason)?;
        c.uint32(&mut self.source)?;
        c.float64(&mut self.t)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.ack_wall_ns
    }
}

impl LogMessage for SettingsMsg {
    const TOPIC: &'static str = topic::SETTINGS;
    asv_msg!("Settings");

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.publish_wall_ns)?;
        c.uint64(&mut self.seq)?;
        c.uint64(&mut self.publish_ns)?;
        c.uint64(&mut self.publish_wall_ns)?;
        c.uint32(&mut self.law)?;
        c.uint32(&mut self.reference_kind)?;
        c.float64_array(&mut self.lambda)?;
        c.float64(&mut self.t_d_s)?;
        c.float64_array(&mut self.stsmc_k1)?;
        c.float64_array(&mut self.stsmc_k2)?;
        c.float64_array(&mut self.mp_stsmc_k1)?;
        c.float64_array(&mut self.mp_stsmc_k2)?;
        c.float64(&mut self.lmpc_q)?;
        c.float64(&mut self.lmpc_qd)?;
        c.float64(&mut self.lmpc_r_w)?;
        c.float64_array(&mut self.eta_d)?;
        c.uint32(&mut self.route.len)?;
        c.float64(&mut self.route.arrival_radius_m)?;
        // float64[256]: the points row by row (a CDR array has no length and no gaps).
        for point in &mut self.route.points {
            c.float64_array(point)?;
        }
        Ok(())
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.publish_wall_ns
    }
}

/// `geometry_msgs/msg/PoseStamped` of a state, for Foxglove's 3D panel (`/asv/pose`): the
/// position `(x, y, 0)` and the heading as a rotation by psi about z, in frame [`POSE_FRAME`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PoseStamped {
    pub stamp_wall_ns: u64,
    pub position: [f64; 3],
    /// `[x, y, z, w]`.
    pub orientation: [f64; 4],
    /// The state's seq (MCAP `sequence`; not in the payload).
    pub seq: u64,
}

impl PoseStamped {
    /// The pose of `s`.
    pub fn of_state(s: &VesselState) -> Self {
        let half = 0.5 * s.eta[2];
        Self {
            stamp_wall_ns: s.publish_wall_ns,
            position: [s.eta[0], s.eta[1], 0.0],
            orientation: [0.0, 0.0, half.sin(), half.cos()],
            seq: s.seq,
        }
    }
}

impl LogMessage for PoseStamped {
    const TOPIC: &'static str = POSE_TOPIC;
    const SCHEMA_NAME: &'static str = "geometry_msgs/msg/PoseStamped";
    const SCHEMA: &'static str = "\
std_msgs/Header header
geometry_msgs/Pose pose
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
";

    fn fields<C: CdrCodec>(&mut self, c: &mut C) -> Result<(), C::Error> {
        c.builtin_time(&mut self.stamp_wall_ns)?;
        c.constant_string(POSE_FRAME, 64)?;
        c.float64_array(&mut self.position)?;
        c.float64_array(&mut self.orientation)
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.stamp_wall_ns
    }
}

/// The channels of a log, in the order the recorder creates them.
pub const TOPICS: [&str; 9] = [
    topic::STATE,
    POSE_TOPIC,
    topic::COMMAND,
    topic::REFERENCE,
    topic::EVENTS,
    topic::LOOP_STATS,
    topic::STATUS,
    topic::OPERATOR,
    topic::SETTINGS,
];

#[cfg(test)]
mod tests {
    use super::*;
    use asv_shared::messages::{EventCode, Severity, Source};

    fn put(buf: &mut [u8], at: usize, bytes: &[u8]) {
        // `at` counts from the end of the 4-byte encapsulation header.
        buf[4 + at..4 + at + bytes.len()].copy_from_slice(bytes);
    }

    #[test]
    fn vessel_state_cdr_layout() {
        let s = VesselState {
            seq: 0x0102_0304_0506_0708,
            t: 1.5,
            eta: [1.0, 2.0, 3.0],
            nu: [4.0, 5.0, 6.0],
            tau_applied: [7.0, 8.0, 9.0],
            tau_disturbance: [10.0, 11.0, 12.0],
            cmd_seq: u64::MAX,
            mode: 2,
            deadline_misses: 77,
            tick_target_ns: 1000,
            tick_wake_ns: 1001,
            publish_ns: 1002,
            publish_wall_ns: 1_700_000_000_250_000_000,
            eta_meas: [13.0, 14.0, 15.0],
            nu_meas: [16.0, 17.0, 18.0],
            meas_fresh: 5,
            sensors_enabled: 1,
        };
        let mut expect = vec![0u8; 4 + 224];
        expect[..4].copy_from_slice(&[0, 1, 0, 0]);
        put(&mut expect, 0, &1_700_000_000i32.to_le_bytes()); // stamp.sec
        put(&mut expect, 4, &250_000_000u32.to_le_bytes()); // stamp.nanosec
        put(&mut expect, 8, &s.seq.to_le_bytes());
        put(&mut expect, 16, &1.5f64.to_le_bytes());
        for (i, v) in (1..=12).enumerate() {
            put(&mut expect, 24 + 8 * i, &f64::from(v).to_le_bytes());
        }
        put(&mut expect, 120, &u64::MAX.to_le_bytes());
        put(&mut expect, 128, &2u32.to_le_bytes());
        put(&mut expect, 132, &77u32.to_le_bytes());
        put(&mut expect, 136, &1000u64.to_le_bytes());
        put(&mut expect, 144, &1001u64.to_le_bytes());
        put(&mut expect, 152, &1002u64.to_le_bytes());
        put(&mut expect, 160, &s.publish_wall_ns.to_le_bytes());
        for (i, v) in (13..=18).enumerate() {
            put(&mut expect, 168 + 8 * i, &f64::from(v).to_le_bytes());
        }
        put(&mut expect, 216, &5u32.to_le_bytes());
        put(&mut expect, 220, &1u32.to_le_bytes());
        let mut buf = Vec::new();
        s.encode(&mut buf);
        assert_eq!(buf, expect);
        assert_eq!(VesselState::decode(&buf), Ok(s));
        // Every prefix is an error, not a panic.
        for n in 0..buf.len() {
            assert!(VesselState::decode(&buf[..n]).is_err(), "prefix {n}");
        }
    }

    #[test]
    fn event_cdr_layout() {
        let mut e = Event::new(
            Source::Recorder,
            Severity::Warning,
            EventCode::MessageLoss,
            "lost 3",
        );
        e.seq = 9;
        e.stamp_ns = 5;
        e.stamp_wall_ns = 3_000_000_007;
        let mut expect = vec![0u8; 4 + 52 + 7];
        expect[..4].copy_from_slice(&[0, 1, 0, 0]);
        put(&mut expect, 0, &3i32.to_le_bytes());
        put(&mut expect, 4, &7u32.to_le_bytes());
        put(&mut expect, 8, &9u64.to_le_bytes());
        put(&mut expect, 16, &5u64.to_le_bytes());
        put(&mut expect, 24, &3_000_000_007u64.to_le_bytes());
        put(&mut expect, 32, &3u32.to_le_bytes());
        put(&mut expect, 36, &1u32.to_le_bytes());
        put(&mut expect, 40, &30u32.to_le_bytes());
        put(&mut expect, 44, &6u32.to_le_bytes());
        put(&mut expect, 48, &7u32.to_le_bytes());
        put(&mut expect, 52, b"lost 3\0");
        let mut buf = Vec::new();
        e.encode(&mut buf);
        assert_eq!(buf, expect);
        assert_eq!(Event::decode(&buf), Ok(e));
    }

    #[test]
    fn pose_cdr_layout() {
        let s = VesselState {
            seq: 4,
            eta: [1.0, -2.0, std::f64::consts::PI],
            publish_wall_ns: 2_000_000_001,
            ..Default::default()
        };
        let p = PoseStamped::of_state(&s);
        assert!((p.orientation[2] - 1.0).abs() < 1e-15 && p.orientation[3].abs() < 1e-15);
        let mut buf = Vec::new();
        p.encode(&mut buf);
        assert_eq!(buf.len(), 4 + 80);
        let mut expect = vec![0u8; 84];
        expect[..4].copy_from_slice(&[0, 1, 0, 0]);
        put(&mut expect, 0, &2i32.to_le_bytes());
        put(&mut expect, 4, &1u32.to_le_bytes());
        put(&mut expect, 8, &6u32.to_le_bytes());
        put(&mut expect, 12, b"world\0");
        for (i, v) in [1.0, -2.0, 0.0].iter().chain(&p.orientation).enumerate() {
            put(&mut expect, 24 + 8 * i, &v.to_le_bytes());
        }
        assert_eq!(buf, expect);
        assert_eq!(
            PoseStamped::decode(&buf).map(|d| d.position),
            Ok([1.0, -2.0, 0.0])
        );
    }

    #[test]
    fn sizes_of_the_fixed_messages() {
        let mut buf = Vec::new();
        ThrustCommand::default().encode(&mut buf);
        assert_eq!(buf.len(), 4 + 8 + std::mem::size_of::<ThrustCommand>());
        ReferenceMsg::default().encode(&mut buf);
        assert_eq!(buf.len(), 4 + 8 + std::mem::size_of::<ReferenceMsg>());
        LoopStats::default().encode(&mut buf);
        assert_eq!(buf.len(), 4 + 8 + std::mem::size_of::<LoopStats>());
    }
}
