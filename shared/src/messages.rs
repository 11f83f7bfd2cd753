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
    /// Commands are applied.
    Running = 0,
    /// No fresh command for the watchdog time: thrust is zero.
    Safe = 1,
    /// The state left its valid range; the plant holds it and stops integrating.
    Diverged = 2,
}

impl PlantMode {
    pub fn from_u32(v: u32) -> Option<Self> {
        [Self::Running, Self::Safe, Self::Diverged]
            .into_iter()
            .find(|m| *m as u32 == v)
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Running => "running",
            Self::Safe => "safe",
            Self::Diverged => "diverged",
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
}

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
    /// QP laws: how this step's solve ended (`asv_controller::qp::QpStatus`; 0 = no QP).
    pub qp_status: u32,
    /// QP laws: solver iterations of this step.
    pub qp_iterations: u32,
    /// QP laws: solver wall time of this step (ns).
    pub qp_solve_ns: u64,
    /// QP laws: steps so far that fell back to the clipped unconstrained law.
    pub qp_fallbacks: u64,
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
}

/// Who sent an event or loop statistics.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Source {
    Plant = 1,
    Controller = 2,
    Recorder = 3,
    Launcher = 4,
    Replay = 5,
}

impl Source {
    pub fn from_u32(v: u32) -> Option<Self> {
        [
            Self::Plant,
            Self::Controller,
            Self::Recorder,
            Self::Launcher,
            Self::Replay,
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
    /// A QP law's solve failed or ran out of budget; the clipped unconstrained law answered.
    QpFallback = 50,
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

/// Topic names (the MCAP channel names; IPC service names are `<instance>/<topic>`).
pub mod topic {
    pub const STATE: &str = "/asv/state";
    pub const COMMAND: &str = "/asv/command";
    pub const REFERENCE: &str = "/asv/reference";
    pub const EVENTS: &str = "/asv/events";
    pub const LOOP_STATS: &str = "/asv/loop_stats";
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_implicit_padding() {
        assert_eq!(std::mem::size_of::<VesselState>(), 8 * (2 + 12 + 1 + 1 + 4));
        // ... + the QP tail: two u32 in one word, two u64.
        assert_eq!(
            std::mem::size_of::<ThrustCommand>(),
            8 * (3 + 1 + 15 + 4 + 3)
        );
        assert_eq!(std::mem::size_of::<ReferenceMsg>(), 8 * (2 + 9 + 2));
        assert_eq!(std::mem::size_of::<Event>(), 8 * 3 + 16 + EVENT_TEXT_LEN);
        assert_eq!(std::mem::size_of::<LoopStats>(), 8 * (3 + 1 + 11 + 2));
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
