//! The messages the processes exchange: fixed-size `#[repr(C)]` payloads shared zero-copy over
//! iceoryx2. Field names are part of the log format (`docs/log-format.md`).
//!
//! Stamps ending in `_ns` are CLOCK_MONOTONIC nanoseconds unless named `_wall_ns`
//! (CLOCK_REALTIME, used for MCAP's `publish_time`). Fields are ordered so that no type has
//! implicit padding: two identical messages are identical bytes.

use iceoryx2::prelude::ZeroCopySend;

/// Plant operating modes (`VesselState::mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum PlantMode {
    /// Commands are applied: the operator's `mode auto`, and what status reports (named
    /// `running` before 2026-12-23; logs store the number, so older ones read the same).
    Auto = 0,
    /// No fresh command for the watchdog time: thrust is zero.
    Safe = 1,
    /// The state left its valid range; the plant holds it and stops integrating.
    Diverged = 2,
    /// Operator emergency stop: thrust is zero whatever the controller sends; latched until an
    /// explicit `auto` or `hold`.
    Estop = 3,
    /// Operator hold: commands are applied; the controller keeps the pose where hold began.
    Hold = 4,
}

/// `VesselState::mode` of [`PlantMode::Estop`].
pub const MODE_ESTOP: u32 = PlantMode::Estop as u32;
/// `VesselState::mode` of [`PlantMode::Hold`].
pub const MODE_HOLD: u32 = PlantMode::Hold as u32;

/// The name of a raw `VesselState::mode` value (`"unknown"` for none).
pub fn mode_name(mode: u32) -> &'static str {
    PlantMode::from_u32(mode).map_or("unknown", PlantMode::name)
}

impl PlantMode {
    pub const ALL: [Self; 5] = [
        Self::Auto,
        Self::Safe,
        Self::Diverged,
        Self::Estop,
        Self::Hold,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|m| *m as u32 == v)
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Safe => "safe",
            Self::Diverged => "diverged",
            Self::Estop => "estop",
            Self::Hold => "hold",
        }
    }
}

/// The plant's state at the end of a tick (`/asv/state`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::VesselState")]
#[repr(C)]
pub struct VesselState {
    /// Tick number; starts at 0 when the plant starts.
    pub seq: u64,
    /// Plant time (s).
    pub t: f64,
    /// Earth-fixed pose `[x m, y m, psi rad]`.
    pub eta: [f64; 3],
    /// Body velocity `[u m/s, v m/s, r rad/s]`.
    pub nu: [f64; 3],
    /// Body thrust in effect over the step that ended at `t` (after actuator saturation) `[N, N, N·m]`.
    pub tau_applied: [f64; 3],
    /// Simulator ground truth: body disturbance force `M Rᵀ Γ` at `t` `[N, N, N·m]`.
    pub tau_disturbance: [f64; 3],
    /// Sequence number of the command in effect (`u64::MAX` before the first).
    pub cmd_seq: u64,
    /// [`PlantMode`] as u32.
    pub mode: u32,
    /// Deadline misses so far (commands that had not arrived by the next tick).
    pub deadline_misses: u32,
    /// When the tick was due (monotonic ns).
    pub tick_target_ns: u64,
    /// When the plant woke for it (monotonic ns).
    pub tick_wake_ns: u64,
    /// When the state was published (monotonic ns).
    pub publish_ns: u64,
    /// When the state was published (wall clock ns).
    pub publish_wall_ns: u64,
    /// Measured pose `[x m, y m, psi rad]` (`[sensors]`: truth + bias + noise, each channel
    /// held between its samples; sensors off: `eta`).
    pub eta_meas: [f64; 3],
    /// Measured body velocity `[u m/s, v m/s, r rad/s]` (sensors off: `nu`).
    pub nu_meas: [f64; 3],
    /// The channels sampled at this tick: [`MEAS_POSITION`] | [`MEAS_HEADING`] |
    /// [`MEAS_VELOCITY`] (sensors off: all, [`MEAS_ALL`]).
    pub meas_fresh: u32,
    /// 1 when `[sensors]` is on (the measurements carry noise), 0 when they are the truth.
    pub sensors_enabled: u32,
}

/// `VesselState::meas_fresh`: `eta_meas[0..2]` (x, y) was sampled at this tick.
pub const MEAS_POSITION: u32 = 1;
/// `VesselState::meas_fresh`: `eta_meas[2]` (psi) was sampled at this tick.
pub const MEAS_HEADING: u32 = 2;
/// `VesselState::meas_fresh`: `nu_meas` (u, v, r) was sampled at this tick.
pub const MEAS_VELOCITY: u32 = 4;
/// `VesselState::meas_fresh`: every channel.
pub const MEAS_ALL: u32 = MEAS_POSITION | MEAS_HEADING | MEAS_VELOCITY;
/// The `VesselState::meas_fresh` bit of each measured component `[x, y, psi, u, v, r]`.
pub const MEAS_BIT_OF: [u32; 6] = [
    MEAS_POSITION,
    MEAS_POSITION,
    MEAS_HEADING,
    MEAS_VELOCITY,
    MEAS_VELOCITY,
    MEAS_VELOCITY,
];

/// A thrust command answering one state (`/asv/command`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::ThrustCommand")]
#[repr(C)]
pub struct ThrustCommand {
    pub seq: u64,
    /// The `VesselState::seq` this answers.
    pub state_seq: u64,
    /// Plant time of that state (s).
    pub t: f64,
    /// [`crate::config::LawKind::id`] of the law that computed it.
    pub controller_id: u32,
    /// 1 when a component was clipped to the thrust limits.
    pub saturated: u32,
    /// Body thrust after saturation `[N, N, N·m]`.
    pub tau: [f64; 3],
    /// Body thrust before saturation.
    pub tau_unsaturated: [f64; 3],
    /// Tracking error e = η - η_d `[m, m, rad]`.
    pub error: [f64; 3],
    /// Sliding variable σ = ė + λ e.
    pub sigma: [f64; 3],
    /// Super-twisting integrator z (earth-frame acceleration; estimates -Γ).
    pub z: [f64; 3],
    /// When the state arrived at the controller (monotonic ns).
    pub recv_ns: u64,
    /// When the command was published (monotonic ns).
    pub publish_ns: u64,
    /// Time spent in the control law (ns).
    pub compute_ns: u64,
    pub publish_wall_ns: u64,
    /// `Settings::seq` of the operator settings the controller ran with (0: as configured).
    pub settings_seq: u64,
    /// QP laws: how this step's solve ended (`asv_controller::qp::QpStatus`; 0 = no QP).
    pub qp_status: u32,
    /// QP laws: solver iterations of this step.
    pub qp_iterations: u32,
    /// QP laws: solver wall time of this step (ns).
    pub qp_solve_ns: u64,
    /// QP laws: steps so far that fell back to the clipped unconstrained law.
    pub qp_fallbacks: u64,
    /// The pose the law acted on `[x m, y m, psi rad]`: the estimator's estimate when
    /// `[estimator]` is on, else the measurement (the truth with `[sensors]` off).
    pub eta_est: [f64; 3],
    /// The body velocity the law acted on `[u m/s, v m/s, r rad/s]` (as `eta_est`).
    pub nu_est: [f64; 3],
}

/// The reference the controller tracked for one state (`/asv/reference`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::Reference")]
#[repr(C)]
pub struct ReferenceMsg {
    pub seq: u64,
    pub t: f64,
    pub eta_d: [f64; 3],
    pub eta_d_dot: [f64; 3],
    pub eta_d_ddot: [f64; 3],
    pub publish_ns: u64,
    pub publish_wall_ns: u64,
    /// What is tracked: [`ReferenceKind`] as u32.
    pub kind: u32,
    /// Route progress (zero unless `kind` is a route): the leg flown (0-based, `route_legs`
    /// when done), the number of legs, 1 when every waypoint was reached, the fraction of the
    /// current leg's path covered, and the vessel's signed distance from the leg's line (m,
    /// positive to the left).
    pub route_leg: u32,
    pub route_legs: u32,
    pub route_done: u32,
    pub route_fraction: f64,
    pub route_cross_track_m: f64,
}

pub use asv_core::operator::ReferenceKind;

/// Who sent an event or loop statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Source {
    Plant = 1,
    Controller = 2,
    Recorder = 3,
    Launcher = 4,
    Replay = 5,
    /// The plant's operator server (its own thread: its own event numbering).
    Operator = 6,
}

impl Source {
    pub fn from_u32(v: u32) -> Option<Self> {
        [
            Self::Plant,
            Self::Controller,
            Self::Recorder,
            Self::Launcher,
            Self::Replay,
            Self::Operator,
        ]
        .into_iter()
        .find(|s| *s as u32 == v)
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Controller => "controller",
            Self::Recorder => "recorder",
            Self::Launcher => "launcher",
            Self::Replay => "replay",
            Self::Operator => "operator",
        }
    }
}

/// Event severities.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
#[repr(u32)]
pub enum Severity {
    Info = 0,
    Warning = 1,
    Error = 2,
}

/// What an event reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventCode {
    Started = 1,
    Stopped = 2,
    SafeStateEntered = 10,
    SafeStateLeft = 11,
    CommandRejected = 12,
    Diverged = 13,
    /// The controller refused a state (non-finite or outside the envelope) and sent nothing.
    StateRejected = 14,
    PlantSilent = 20,
    PlantResumed = 21,
    PlantRestarted = 22,
    MessageLoss = 30,
    RealtimeSetup = 40,
    /// An operator request was accepted (the text names it).
    OperatorAccepted = 50,
    /// An operator request was refused (the text names it and why).
    OperatorRefused = 51,
    /// The plant's mode changed at an operator's request (estop, hold, auto).
    OperatorMode = 52,
    /// A QP law's solve failed or ran out of budget; the clipped unconstrained law answered.
    QpFallback = 60,
    /// The recorder's disk has less free space than `recorder.min_free_mb` (or none): it
    /// finished its file and records nothing until space returns.
    LowDisk = 70,
    /// Writing the log failed (full disk, file-size limit, I/O error): what was written up to
    /// the last complete chunk is kept; the recorder retries at a bounded back-off.
    WriteFailed = 71,
    /// The recorder writes again (a new file) after a low disk or a failed write; the text
    /// says how many messages it could not record meanwhile.
    WriteResumed = 72,
}

/// Maximum text length of an event (bytes, UTF-8, truncated at a character boundary).
pub const EVENT_TEXT_LEN: usize = 120;

/// Something worth knowing happened (`/asv/events`).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("asv_msgs::Event")]
#[repr(C)]
pub struct Event {
    pub seq: u64,
    pub stamp_ns: u64,
    pub stamp_wall_ns: u64,
    pub source: u32,
    pub severity: u32,
    pub code: u32,
    pub text_len: u32,
    pub text: [u8; EVENT_TEXT_LEN],
}

impl Default for Event {
    fn default() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            stamp_wall_ns: 0,
            source: 0,
            severity: 0,
            code: 0,
            text_len: 0,
            text: [0; EVENT_TEXT_LEN],
        }
    }
}

impl Event {
    /// An event with `text` truncated to [`EVENT_TEXT_LEN`] bytes (no allocation).
    pub fn new(source: Source, severity: Severity, code: EventCode, text: &str) -> Self {
        let mut e = Self {
            source: source as u32,
            severity: severity as u32,
            code: code as u32,
            ..Self::default()
        };
        let mut n = text.len().min(EVENT_TEXT_LEN);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        e.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        e.text_len = n as u32;
        e
    }

    /// Appends to the text, truncated at [`EVENT_TEXT_LEN`] bytes on a character boundary (no
    /// allocation: `write!(event, ...)` formats in place).
    fn push_text(&mut self, s: &str) {
        let at = (self.text_len as usize).min(EVENT_TEXT_LEN);
        let mut n = s.len().min(EVENT_TEXT_LEN - at);
        while !s.is_char_boundary(n) {
            n -= 1;
        }
        self.text[at..at + n].copy_from_slice(&s.as_bytes()[..n]);
        self.text_len = (at + n) as u32;
    }

    /// The text.
    pub fn text(&self) -> &str {
        let n = (self.text_len as usize).min(EVENT_TEXT_LEN);
        std::str::from_utf8(&self.text[..n]).unwrap_or("<invalid utf-8>")
    }
}

impl std::fmt::Write for Event {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.push_text(s);
        Ok(())
    }
}

/// Timing of one daemon's loop since its previous report (`/asv/loop_stats`).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::LoopStats")]
#[repr(C)]
pub struct LoopStats {
    pub seq: u64,
    pub stamp_ns: u64,
    pub stamp_wall_ns: u64,
    pub source: u32,
    /// Loop iterations in this window.
    pub iterations: u32,
    /// Period between iterations (ns): min, mean, max, p99.
    pub period_min_ns: u64,
    pub period_mean_ns: u64,
    pub period_max_ns: u64,
    pub period_p99_ns: u64,
    /// Execution time of one iteration (ns).
    pub exec_min_ns: u64,
    pub exec_mean_ns: u64,
    pub exec_max_ns: u64,
    pub exec_p99_ns: u64,
    /// Wake latency behind the deadline (plant only; ns): mean, max, p99.
    pub wake_mean_ns: u64,
    pub wake_max_ns: u64,
    pub wake_p99_ns: u64,
    /// Totals since the daemon started.
    pub deadline_misses: u64,
    pub overruns: u64,
}

/// Maximum length of an operator text (a refusal's reason, a request's summary; bytes, UTF-8).
pub const OPERATOR_TEXT_LEN: usize = 120;

/// Copies `text` into `buf` truncated on a character boundary; returns the length used.
pub fn write_text(buf: &mut [u8], text: &str) -> u32 {
    let mut n = text.len().min(buf.len());
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    buf[..n].copy_from_slice(&text.as_bytes()[..n]);
    buf[n..].fill(0);
    n as u32
}

/// The text `write_text` stored (invalid UTF-8 from a crafted message shows as a marker).
pub fn read_text(buf: &[u8], len: u32) -> &str {
    let n = (len as usize).min(buf.len());
    std::str::from_utf8(&buf[..n]).unwrap_or("<invalid utf-8>")
}

/// A waypoint route on the wire: `len` points `[x, y, psi, speed]` (the rest zero).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
pub struct RouteWire {
    pub len: u32,
    pub _reserved: u32,
    pub arrival_radius_m: f64,
    pub points: [[f64; 4]; crate::operator::MAX_WAYPOINTS],
}

impl Default for RouteWire {
    fn default() -> Self {
        Self {
            len: 0,
            _reserved: 0,
            arrival_radius_m: 0.0,
            points: [[0.0; 4]; crate::operator::MAX_WAYPOINTS],
        }
    }
}

/// Gain changes on the wire: `len` entries of key ([`crate::operator::GainKey`] index), axis
/// (0..3, or [`GainsWire::ALL_AXES`]) and value.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
pub struct GainsWire {
    pub len: u32,
    pub _reserved: u32,
    pub key: [u32; crate::operator::MAX_GAIN_CHANGES],
    pub axis: [u32; crate::operator::MAX_GAIN_CHANGES],
    pub value: [f64; crate::operator::MAX_GAIN_CHANGES],
}

impl GainsWire {
    /// The axis value meaning "every axis".
    pub const ALL_AXES: u32 = 3;
}

/// An operator request (`<instance>/asv/operator` request-response service, client to plant).
/// Encoded and decoded by [`crate::operator`]; decoding a crafted one yields a refusal.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::OperatorRequest")]
#[repr(C)]
pub struct OperatorRequestMsg {
    /// The client's number for the request (echoed in the ack).
    pub id: u64,
    /// [`crate::operator::RequestKind`] as u32.
    pub kind: u32,
    /// Mode (`OperatorMode` index) or law ([`crate::config::LawKind::id`]).
    pub arg: u32,
    /// Station pose `[x m, y m, psi rad]`.
    pub eta_d: [f64; 3],
    pub gains: GainsWire,
    pub route: RouteWire,
}

/// The plant's status (`/asv/status` at 10 Hz; also in every ack).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::Status")]
#[repr(C)]
pub struct StatusMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    pub stamp_wall_ns: u64,
    /// Since the plant started (ns).
    pub uptime_ns: u64,
    /// [`PlantMode`] as u32.
    pub mode: u32,
    /// Law of the latest command ([`crate::config::LawKind::id`]; 0 before the first).
    pub command_law: u32,
    /// Law the settings ask for.
    pub settings_law: u32,
    /// [`crate::operator::ReferenceKind`] as u32 of the active reference.
    pub reference_kind: u32,
    /// Seq of the current settings (0: as configured).
    pub settings_seq: u64,
    /// Gains in the settings: λ, then k1 and k2 of the settings' law (zero for laws without).
    pub lambda: [f64; 3],
    pub k1: [f64; 3],
    pub k2: [f64; 3],
    pub t_d_s: f64,
    pub lmpc_q: f64,
    pub lmpc_qd: f64,
    pub lmpc_r_w: f64,
    /// Since the plant last received a command (ns; `u64::MAX`: never).
    pub controller_age_ns: u64,
    /// 1 while a recorder node of the instance is alive.
    pub recorder_alive: u32,
    /// [`EventCode`] of the last fault (safe state, divergence, refused command; 0: none).
    pub last_fault_code: u32,
    /// When it happened (monotonic ns).
    pub last_fault_ns: u64,
    pub deadline_misses: u64,
    /// What the controller tracks, from its latest `/asv/reference` ([`ReferenceKind`] as u32;
    /// 0: no reference seen yet): unlike `reference_kind`, this shows hold.
    pub tracked_kind: u32,
    /// Route progress from that reference (zero unless a route is flown): the leg flown
    /// (0-based; `route_legs` when done), the number of legs, 1 when every waypoint was reached.
    pub route_leg: u32,
    pub route_legs: u32,
    pub route_done: u32,
    /// Fraction of the current leg's path covered (0 to 1).
    pub route_fraction: f64,
    /// The vessel's signed distance from the leg's line (m, positive to the left).
    pub route_cross_track_m: f64,
}

/// The answer to an [`OperatorRequestMsg`].
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("asv_msgs::OperatorAck")]
#[repr(C)]
pub struct OperatorAckMsg {
    /// The request's `id`.
    pub id: u64,
    /// 1 accepted, 0 refused.
    pub accepted: u32,
    pub reason_len: u32,
    /// Why it was refused (empty when accepted).
    pub reason: [u8; OPERATOR_TEXT_LEN],
    /// The status after the request.
    pub status: StatusMsg,
}

impl Default for OperatorAckMsg {
    fn default() -> Self {
        Self {
            id: 0,
            accepted: 0,
            reason_len: 0,
            reason: [0; OPERATOR_TEXT_LEN],
            status: StatusMsg::default(),
        }
    }
}

impl OperatorAckMsg {
    pub fn reason(&self) -> &str {
        read_text(&self.reason, self.reason_len)
    }
}

/// One operator request and its outcome (`/asv/operator`, recorded: the audit trail).
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("asv_msgs::OperatorAudit")]
#[repr(C)]
pub struct OperatorAuditMsg {
    pub seq: u64,
    /// When the plant received the request (monotonic ns).
    pub recv_ns: u64,
    /// When the plant answered it (monotonic ns).
    pub ack_ns: u64,
    pub ack_wall_ns: u64,
    /// The client's request id.
    pub request_id: u64,
    /// Settings seq after the request.
    pub settings_seq: u64,
    /// [`crate::operator::RequestKind`] as u32.
    pub kind: u32,
    /// 1 accepted, 0 refused.
    pub accepted: u32,
    /// [`PlantMode`] as u32 after the request.
    pub mode: u32,
    pub request_len: u32,
    /// The request, in the text grammar (routes summarised).
    pub request: [u8; OPERATOR_TEXT_LEN],
    pub reason_len: u32,
    /// Why it was refused (empty when accepted).
    pub reason: [u8; OPERATOR_TEXT_LEN],
    /// Who sent it: [`crate::operator::RequestSource`] as u32 (0 client, 1 script).
    pub source: u32,
    /// Plant time of the latest tick when the request was decided (s).
    pub t: f64,
}

impl Default for OperatorAuditMsg {
    fn default() -> Self {
        Self {
            seq: 0,
            recv_ns: 0,
            ack_ns: 0,
            ack_wall_ns: 0,
            request_id: 0,
            settings_seq: 0,
            kind: 0,
            accepted: 0,
            mode: 0,
            request_len: 0,
            request: [0; OPERATOR_TEXT_LEN],
            reason_len: 0,
            reason: [0; OPERATOR_TEXT_LEN],
            source: 0,
            t: 0.0,
        }
    }
}

impl OperatorAuditMsg {
    pub fn request(&self) -> &str {
        read_text(&self.request, self.request_len)
    }
    pub fn reason(&self) -> &str {
        read_text(&self.reason, self.reason_len)
    }
}

/// The controller's current settings (`/asv/settings`, history 1: a (re)started controller gets
/// them at once). Encoded and decoded by [`crate::operator`].
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("asv_msgs::Settings")]
#[repr(C)]
pub struct SettingsMsg {
    /// [`crate::operator::Settings::seq`].
    pub seq: u64,
    pub publish_ns: u64,
    pub publish_wall_ns: u64,
    /// [`crate::config::LawKind::id`].
    pub law: u32,
    /// [`crate::operator::ReferenceKind`] as u32 (0: the configured reference).
    pub reference_kind: u32,
    pub lambda: [f64; 3],
    pub t_d_s: f64,
    pub stsmc_k1: [f64; 3],
    pub stsmc_k2: [f64; 3],
    pub mp_stsmc_k1: [f64; 3],
    pub mp_stsmc_k2: [f64; 3],
    pub lmpc_q: f64,
    pub lmpc_qd: f64,
    pub lmpc_r_w: f64,
    /// Station pose (station reference).
    pub eta_d: [f64; 3],
    pub route: RouteWire,
}

/// Topic names (the MCAP channel names; IPC service names are `<instance>/<topic>`).
pub mod topic {
    pub const STATE: &str = "/asv/state";
    pub const COMMAND: &str = "/asv/command";
    pub const REFERENCE: &str = "/asv/reference";
    pub const EVENTS: &str = "/asv/events";
    pub const LOOP_STATS: &str = "/asv/loop_stats";
    /// Plant status at 10 Hz ([`super::StatusMsg`]).
    pub const STATUS: &str = "/asv/status";
    /// The audit trail of operator requests ([`super::OperatorAuditMsg`]).
    pub const OPERATOR: &str = "/asv/operator";
    /// The controller's settings ([`super::SettingsMsg`], history 1).
    pub const SETTINGS: &str = "/asv/settings";
    /// The operator request-response service (requests to the plant, acks back); its audit
    /// topic is [`OPERATOR`] (a different service kind, so the names do not clash).
    pub const OPERATOR_SERVICE: &str = "/asv/operator";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_implicit_padding() {
        // ... + the measurements: six f64, two u32 in one word.
        assert_eq!(
            std::mem::size_of::<VesselState>(),
            8 * (2 + 12 + 1 + 1 + 4 + 6 + 1)
        );
        // ... + the QP tail: two u32 in one word, two u64.
        assert_eq!(
            std::mem::size_of::<ThrustCommand>(),
            8 * (3 + 1 + 15 + 5 + 3 + 6)
        );
        assert_eq!(std::mem::size_of::<ReferenceMsg>(), 8 * (2 + 9 + 2 + 2 + 2));
        assert_eq!(std::mem::size_of::<Event>(), 8 * 3 + 16 + EVENT_TEXT_LEN);
        assert_eq!(std::mem::size_of::<LoopStats>(), 8 * (3 + 1 + 11 + 2));
        let route = 16 + 32 * crate::operator::MAX_WAYPOINTS;
        assert_eq!(std::mem::size_of::<RouteWire>(), route);
        let gains = 8 + 16 * crate::operator::MAX_GAIN_CHANGES;
        assert_eq!(std::mem::size_of::<GainsWire>(), gains);
        let request = 8 + 8 + 24 + gains + route;
        assert_eq!(std::mem::size_of::<OperatorRequestMsg>(), request);
        let status = 8 * 5 + 16 + 8 * 13 + 8 + 8 + 8 + 8 + 16 + 16;
        assert_eq!(std::mem::size_of::<StatusMsg>(), status);
        let ack = 16 + OPERATOR_TEXT_LEN + status;
        assert_eq!(std::mem::size_of::<OperatorAckMsg>(), ack);
        let audit = 8 * 6 + 16 + 2 * OPERATOR_TEXT_LEN + 8 + 8;
        assert_eq!(std::mem::size_of::<OperatorAuditMsg>(), audit);
        let settings = 8 * 3 + 8 + 8 * 22 + route;
        assert_eq!(std::mem::size_of::<SettingsMsg>(), settings);
    }

    #[test]
    fn event_text_truncates_on_char_boundary() {
        let long = "é".repeat(100);
        let e = Event::new(Source::Plant, Severity::Info, EventCode::Started, &long);
        assert_eq!(e.text().len(), EVENT_TEXT_LEN);
        assert!(e.text().chars().all(|c| c == 'é'));
        assert_eq!(
            Event::new(Source::Plant, Severity::Info, EventCode::Started, "hi").text(),
            "hi"
        );
    }
}
