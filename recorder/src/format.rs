//! The log format: one MCAP channel per topic, `ros2msg` schemas, `cdr` messages. The schemas
//! keep the Rust field names of [`asv_shared::messages`] and start with a
//! `builtin_interfaces/Time stamp` (the sender's wall clock) so that generic tools can place
//! them in time. `docs/log-format.md` is the public description; keep the two in step.

use asv_shared::messages::{
    EVENT_TEXT_LEN, Event, LoopStats, ReferenceMsg, ThrustCommand, VesselState, topic,
};

use crate::cdr::{CdrError, CdrReader, CdrWriter};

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

/// A message type that has a channel in the log.
pub trait LogMessage: Sized {
    /// The channel's topic.
    const TOPIC: &'static str;
    /// The ros2msg schema name.
    const SCHEMA_NAME: &'static str;
    /// The ros2msg schema text.
    const SCHEMA: &'static str;
    /// Writes the CDR payload (with its header) into `buf`, replacing its contents.
    fn encode(&self, buf: &mut Vec<u8>);
    /// Decodes a CDR payload.
    fn decode(data: &[u8]) -> Result<Self, CdrError>;
    /// The sender's sequence number.
    fn seq(&self) -> u64;
    /// The sender's wall-clock stamp (MCAP `publish_time`).
    fn publish_wall_ns(&self) -> u64;
    /// Who sent it, for topics with several senders (sequence numbers are per sender); 0 else.
    fn source(&self) -> u32 {
        0
    }
}

impl LogMessage for VesselState {
    const TOPIC: &'static str = topic::STATE;
    const SCHEMA_NAME: &'static str = "asv_msgs/msg/VesselState";
    const SCHEMA: &'static str = "\
# The plant's state at the end of a tick (/asv/state).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 MODE_RUNNING=0
uint32 MODE_SAFE=1
uint32 MODE_DIVERGED=2
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # tick number, from 0 at plant start
float64 t                       # plant time (s)
float64[3] eta                  # earth-fixed pose [x m, y m, psi rad]
float64[3] nu                   # body velocity [u m/s, v m/s, r rad/s]
float64[3] tau_applied          # body thrust over the step that ended at t [N, N, N m]
float64[3] tau_disturbance      # simulated body disturbance force at t [N, N, N m]
uint64 cmd_seq                  # seq of the command in effect (2^64-1 before the first)
uint32 mode                     # MODE_*
uint32 deadline_misses          # commands that had not arrived by the next tick, so far
uint64 tick_target_ns           # when the tick was due (monotonic)
uint64 tick_wake_ns             # when the plant woke for it (monotonic)
uint64 publish_ns               # when the state was published (monotonic)
uint64 publish_wall_ns          # when the state was published (wall clock)
";

    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.time(self.publish_wall_ns).u64(self.seq).f64(self.t);
        w.f64s(&self.eta)
            .f64s(&self.nu)
            .f64s(&self.tau_applied)
            .f64s(&self.tau_disturbance);
        w.u64(self.cmd_seq).u32(self.mode).u32(self.deadline_misses);
        w.u64(self.tick_target_ns)
            .u64(self.tick_wake_ns)
            .u64(self.publish_ns)
            .u64(self.publish_wall_ns);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        r.time()?;
        Ok(Self {
            seq: r.u64()?,
            t: r.f64()?,
            eta: r.f64x3()?,
            nu: r.f64x3()?,
            tau_applied: r.f64x3()?,
            tau_disturbance: r.f64x3()?,
            cmd_seq: r.u64()?,
            mode: r.u32()?,
            deadline_misses: r.u32()?,
            tick_target_ns: r.u64()?,
            tick_wake_ns: r.u64()?,
            publish_ns: r.u64()?,
            publish_wall_ns: r.u64()?,
        })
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
    const SCHEMA_NAME: &'static str = "asv_msgs/msg/ThrustCommand";
    const SCHEMA: &'static str = "\
# A thrust command answering one state (/asv/command).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
uint32 CONTROLLER_SM_MPC=1
uint32 CONTROLLER_STSMC=2
uint32 CONTROLLER_MP_STSMC=3
uint32 CONTROLLER_LMPC=4
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # command number, from 0 at controller start
uint64 state_seq                # seq of the VesselState this answers
float64 t                       # plant time of that state (s)
uint32 controller_id            # CONTROLLER_*: the law that computed it
uint32 saturated                # 1 when a component was clipped to the thrust limits
float64[3] tau                  # body thrust after saturation [N, N, N m]
float64[3] tau_unsaturated      # body thrust before saturation [N, N, N m]
float64[3] error                # tracking error e = eta - eta_d [m, m, rad]
float64[3] sigma                # sliding variable sigma = de/dt + lambda e [m/s, m/s, rad/s]
float64[3] z                    # super-twisting integrator (earth-frame acceleration)
uint64 recv_ns                  # when the state arrived at the controller (monotonic)
uint64 publish_ns               # when the command was published (monotonic)
uint64 compute_ns               # time spent in the control law (ns)
uint64 publish_wall_ns          # when the command was published (wall clock)
";

    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.time(self.publish_wall_ns)
            .u64(self.seq)
            .u64(self.state_seq)
            .f64(self.t);
        w.u32(self.controller_id).u32(self.saturated);
        w.f64s(&self.tau)
            .f64s(&self.tau_unsaturated)
            .f64s(&self.error)
            .f64s(&self.sigma)
            .f64s(&self.z);
        w.u64(self.recv_ns)
            .u64(self.publish_ns)
            .u64(self.compute_ns)
            .u64(self.publish_wall_ns);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        r.time()?;
        Ok(Self {
            seq: r.u64()?,
            state_seq: r.u64()?,
            t: r.f64()?,
            controller_id: r.u32()?,
            saturated: r.u32()?,
            tau: r.f64x3()?,
            tau_unsaturated: r.f64x3()?,
            error: r.f64x3()?,
            sigma: r.f64x3()?,
            z: r.f64x3()?,
            recv_ns: r.u64()?,
            publish_ns: r.u64()?,
            compute_ns: r.u64()?,
            publish_wall_ns: r.u64()?,
        })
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
    const SCHEMA_NAME: &'static str = "asv_msgs/msg/Reference";
    const SCHEMA: &'static str = "\
# The reference the controller tracked for one state (/asv/reference).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
builtin_interfaces/Time stamp   # publish_wall_ns
uint64 seq                      # seq of the VesselState it was computed for
float64 t                       # plant time (s)
float64[3] eta_d                # desired pose [x m, y m, psi rad]
float64[3] eta_d_dot            # its time derivative [m/s, m/s, rad/s]
float64[3] eta_d_ddot           # its second derivative [m/s^2, m/s^2, rad/s^2]
uint64 publish_ns               # when it was published (monotonic)
uint64 publish_wall_ns          # when it was published (wall clock)
";

    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.time(self.publish_wall_ns).u64(self.seq).f64(self.t);
        w.f64s(&self.eta_d)
            .f64s(&self.eta_d_dot)
            .f64s(&self.eta_d_ddot);
        w.u64(self.publish_ns).u64(self.publish_wall_ns);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        r.time()?;
        Ok(Self {
            seq: r.u64()?,
            t: r.f64()?,
            eta_d: r.f64x3()?,
            eta_d_dot: r.f64x3()?,
            eta_d_ddot: r.f64x3()?,
            publish_ns: r.u64()?,
            publish_wall_ns: r.u64()?,
        })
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
    const SCHEMA_NAME: &'static str = "asv_msgs/msg/Event";
    const SCHEMA: &'static str = concat!(
        "\
# Something worth knowing happened (/asv/events).
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
",
        "\
uint32 SOURCE_PLANT=1
uint32 SOURCE_CONTROLLER=2
uint32 SOURCE_RECORDER=3
uint32 SOURCE_LAUNCHER=4
uint32 SOURCE_REPLAY=5
",
        "\
uint32 SEVERITY_INFO=0
uint32 SEVERITY_WARNING=1
uint32 SEVERITY_ERROR=2
uint32 CODE_STARTED=1
uint32 CODE_STOPPED=2
uint32 CODE_SAFE_STATE_ENTERED=10
uint32 CODE_SAFE_STATE_LEFT=11
uint32 CODE_COMMAND_REJECTED=12
uint32 CODE_DIVERGED=13
uint32 CODE_PLANT_SILENT=20
uint32 CODE_PLANT_RESUMED=21
uint32 CODE_PLANT_RESTARTED=22
uint32 CODE_MESSAGE_LOSS=30
uint32 CODE_REALTIME_SETUP=40
builtin_interfaces/Time stamp   # stamp_wall_ns
uint64 seq                      # event number of this source
uint64 stamp_ns                 # when it happened (monotonic)
uint64 stamp_wall_ns            # when it happened (wall clock)
uint32 source                   # SOURCE_*
uint32 severity                 # SEVERITY_*
uint32 code                     # CODE_*
uint32 text_len                 # bytes of text
string text                     # UTF-8, at most 120 bytes
"
    );

    fn encode(&self, buf: &mut Vec<u8>) {
        let text = self.text();
        let mut w = CdrWriter::new(buf);
        w.time(self.stamp_wall_ns)
            .u64(self.seq)
            .u64(self.stamp_ns)
            .u64(self.stamp_wall_ns);
        w.u32(self.source)
            .u32(self.severity)
            .u32(self.code)
            .u32(text.len() as u32)
            .string(text);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        r.time()?;
        let mut e = Self {
            seq: r.u64()?,
            stamp_ns: r.u64()?,
            stamp_wall_ns: r.u64()?,
            source: r.u32()?,
            severity: r.u32()?,
            code: r.u32()?,
            text_len: r.u32()?,
            ..Self::default()
        };
        let text = r.string(EVENT_TEXT_LEN)?;
        if e.text_len as usize != text.len() {
            return Err(CdrError::BadValue {
                field: "text_len",
                reason: format!("{} but the text has {} bytes", e.text_len, text.len()),
            });
        }
        e.text[..text.len()].copy_from_slice(text.as_bytes());
        Ok(e)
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
    const SCHEMA_NAME: &'static str = "asv_msgs/msg/LoopStats";
    const SCHEMA: &'static str = concat!(
        "\
# Timing of one daemon's loop since its previous report (/asv/loop_stats). All durations in ns.
# Stamps *_ns: CLOCK_MONOTONIC ns of the sending host; *_wall_ns: CLOCK_REALTIME ns since the Unix epoch.
",
        "\
uint32 SOURCE_PLANT=1
uint32 SOURCE_CONTROLLER=2
uint32 SOURCE_RECORDER=3
uint32 SOURCE_LAUNCHER=4
uint32 SOURCE_REPLAY=5
",
        "\
builtin_interfaces/Time stamp   # stamp_wall_ns
uint64 seq                      # report number of this source
uint64 stamp_ns                 # end of the window (monotonic)
uint64 stamp_wall_ns            # end of the window (wall clock)
uint32 source                   # SOURCE_*
uint32 iterations               # loop iterations in the window
uint64 period_min_ns            # period between iterations
uint64 period_mean_ns
uint64 period_max_ns
uint64 period_p99_ns
uint64 exec_min_ns              # execution time of one iteration
uint64 exec_mean_ns
uint64 exec_max_ns
uint64 exec_p99_ns
uint64 wake_mean_ns             # wake latency behind the deadline (plant only)
uint64 wake_max_ns
uint64 wake_p99_ns
uint64 deadline_misses          # totals since the daemon started
uint64 overruns
"
    );

    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.time(self.stamp_wall_ns)
            .u64(self.seq)
            .u64(self.stamp_ns)
            .u64(self.stamp_wall_ns);
        w.u32(self.source).u32(self.iterations);
        w.u64(self.period_min_ns)
            .u64(self.period_mean_ns)
            .u64(self.period_max_ns)
            .u64(self.period_p99_ns);
        w.u64(self.exec_min_ns)
            .u64(self.exec_mean_ns)
            .u64(self.exec_max_ns)
            .u64(self.exec_p99_ns);
        w.u64(self.wake_mean_ns)
            .u64(self.wake_max_ns)
            .u64(self.wake_p99_ns);
        w.u64(self.deadline_misses).u64(self.overruns);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        r.time()?;
        Ok(Self {
            seq: r.u64()?,
            stamp_ns: r.u64()?,
            stamp_wall_ns: r.u64()?,
            source: r.u32()?,
            iterations: r.u32()?,
            period_min_ns: r.u64()?,
            period_mean_ns: r.u64()?,
            period_max_ns: r.u64()?,
            period_p99_ns: r.u64()?,
            exec_min_ns: r.u64()?,
            exec_mean_ns: r.u64()?,
            exec_max_ns: r.u64()?,
            exec_p99_ns: r.u64()?,
            wake_mean_ns: r.u64()?,
            wake_max_ns: r.u64()?,
            wake_p99_ns: r.u64()?,
            deadline_misses: r.u64()?,
            overruns: r.u64()?,
        })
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

    fn encode(&self, buf: &mut Vec<u8>) {
        let mut w = CdrWriter::new(buf);
        w.time(self.stamp_wall_ns)
            .string(POSE_FRAME)
            .f64s(&self.position)
            .f64s(&self.orientation);
    }

    fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        let stamp_wall_ns = r.time()?;
        r.string(64)?;
        Ok(Self {
            stamp_wall_ns,
            position: r.f64x3()?,
            orientation: [r.f64()?, r.f64()?, r.f64()?, r.f64()?],
            seq: 0,
        })
    }

    fn seq(&self) -> u64 {
        self.seq
    }
    fn publish_wall_ns(&self) -> u64 {
        self.stamp_wall_ns
    }
}

/// The channels of a log, in the order the recorder creates them.
pub const TOPICS: [&str; 6] = [
    topic::STATE,
    POSE_TOPIC,
    topic::COMMAND,
    topic::REFERENCE,
    topic::EVENTS,
    topic::LOOP_STATS,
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
        };
        let mut expect = vec![0u8; 4 + 168];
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
