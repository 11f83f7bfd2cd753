//! The plant's operator server: the `<instance>/asv/operator` request-response service, the
//! `/asv/status` (10 Hz), `/asv/settings` (history 1) and `/asv/operator` (audit) topics.
//!
//! It runs on its own thread, never in the real-time loop: it decodes and checks requests
//! ([`Settings::apply`], which may allocate), publishes settings changes itself, and hands mode
//! requests to the loop through [`LoopLink`], a lock-free single-writer slot the loop polls once
//! per tick (atomics only: no lock, no allocation on the loop's side). A mode request is answered
//! only after the loop took it (bounded wait), with the status that resulted.
//!
//! The config's `[[operator]]` script is played here too, through the same checks, effects and
//! audit as a client's request (audited with source "script"): each entry when the plant time
//! the loop publishes reaches its `at_s`. A lockstep loop waits at such a tick until the server
//! has played the entry (and hands it any mode it asked for), so the settings are published
//! before the state the controller adopts them at — as `asv sim` plays them.

use asv_shared::operator::{RequestWire, SettingsWire};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering, fence};
use std::time::Duration;

use asv_shared::DaemonError;
use asv_shared::config::Config;
use asv_shared::ipc::{Events, Incoming, Ipc, Pub, Sub, TopicSettings, live_node_pid};
use asv_shared::messages::{
    EventCode, OperatorAckMsg, OperatorAuditMsg, OperatorRequestMsg, PlantMode, ReferenceMsg,
    SettingsMsg, Severity, Source, StatusMsg, topic, write_text,
};
use asv_shared::operator::{
    OperatorMode, Request, RequestKind, RequestSource, ScriptedRequest, Settings, is_due,
};
use asv_shared::timing::{mono_ns, wall_ns};
use tracing::{info, warn};

/// How often the status is published.
pub const STATUS_PERIOD: Duration = Duration::from_millis(100);
/// How long the server waits for the loop to take a mode request.
pub const TAKE_TIMEOUT: Duration = Duration::from_secs(1);
/// How often a lockstep plant's server looks for scripted requests the loop waits for.
const LOCKSTEP_POLL: Duration = Duration::from_millis(1);
/// The longest a lockstep plant's server leaves the references unread: lockstep topics are
/// lossless, so a full queue would hold up the controller (4096 samples in 10 ms: 400 kHz).
const LOCKSTEP_DRAIN: Duration = Duration::from_millis(10);

/// What the loop and the server share: mode requests one way, the loop's status the other.
/// Every field is an atomic; the loop only loads and stores.
#[derive(Debug)]
pub struct LoopLink {
    /// Seqlock version of the request fields: odd while the server writes them.
    version: AtomicU64,
    request_mode: AtomicU32,
    request_recv_ns: AtomicU64,
    /// The request number (version / 2) the loop took last.
    taken: AtomicU64,
    mode: AtomicU32,
    deadline_misses: AtomicU64,
    /// Receive time of the latest command (0: none yet) and its law.
    last_command_ns: AtomicU64,
    command_law: AtomicU32,
    last_fault_code: AtomicU32,
    last_fault_ns: AtomicU64,
    /// Set when the loop ended: the server stops.
    finished: AtomicBool,
    /// Whether the loop takes mode requests (real time); lockstep refuses them.
    serves_modes: AtomicBool,
    /// Plant time of the latest tick (f64 bits) and that tick's deadline (monotonic ns; 0:
    /// no tick yet).
    plant_t_bits: AtomicU64,
    tick_ns: AtomicU64,
    /// `at_s` (f64 bits) of the next scripted request the server has not played; +∞: none.
    script_due_bits: AtomicU64,
}

/// A mode request handed to the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModeRequest {
    pub mode: OperatorMode,
    pub recv_ns: u64,
    /// The request's number, for [`LoopLink::took`].
    pub number: u64,
}

impl LoopLink {
    pub fn new(serves_modes: bool) -> Self {
        Self {
            version: AtomicU64::new(0),
            request_mode: AtomicU32::new(0),
            request_recv_ns: AtomicU64::new(0),
            taken: AtomicU64::new(0),
            mode: AtomicU32::new(PlantMode::Auto as u32),
            deadline_misses: AtomicU64::new(0),
            last_command_ns: AtomicU64::new(0),
            command_law: AtomicU32::new(0),
            last_fault_code: AtomicU32::new(0),
            last_fault_ns: AtomicU64::new(0),
            finished: AtomicBool::new(false),
            serves_modes: AtomicBool::new(serves_modes),
            plant_t_bits: AtomicU64::new(0),
            tick_ns: AtomicU64::new(0),
            script_due_bits: AtomicU64::new(f64::INFINITY.to_bits()),
        }
    }

    /// Loop side: the plant time of the tick due at `tick_ns`.
    pub fn publish_time(&self, t_s: f64, tick_ns: u64) {
        self.plant_t_bits.store(t_s.to_bits(), Ordering::Relaxed);
        self.tick_ns.store(tick_ns, Ordering::Release);
    }

    fn plant_time(&self) -> (f64, u64) {
        let tick_ns = self.tick_ns.load(Ordering::Acquire);
        (
            f64::from_bits(self.plant_t_bits.load(Ordering::Relaxed)),
            tick_ns,
        )
    }

    /// Loop side: whether a scripted request is due at plant time `t_s` and not yet played.
    pub fn script_pending(&self, t_s: f64) -> bool {
        is_due(
            f64::from_bits(self.script_due_bits.load(Ordering::Acquire)),
            t_s,
        )
    }

    fn set_script_due(&self, at_s: f64) {
        self.script_due_bits
            .store(at_s.to_bits(), Ordering::Release);
    }

    /// Server side: posts a mode request; returns its number.
    pub fn post(&self, mode: OperatorMode, recv_ns: u64) -> u64 {
        let v = self.version.load(Ordering::Relaxed);
        self.version.store(v + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        let index = OperatorMode::ALL
            .iter()
            .position(|m| *m == mode)
            .unwrap_or(0);
        self.request_mode.store(index as u32, Ordering::Relaxed);
        self.request_recv_ns.store(recv_ns, Ordering::Relaxed);
        self.version.store(v + 2, Ordering::Release);
        (v + 2) / 2
    }

    /// Loop side: the newest mode request if it is newer than `seen` (updated). Never blocks;
    /// a request being written is picked up at the next poll.
    pub fn poll(&self, seen: &mut u64) -> Option<ModeRequest> {
        let v1 = self.version.load(Ordering::Acquire);
        if v1 % 2 == 1 || v1 / 2 == *seen {
            return None;
        }
        let index = self.request_mode.load(Ordering::Relaxed);
        let recv_ns = self.request_recv_ns.load(Ordering::Relaxed);
        fence(Ordering::Acquire);
        if self.version.load(Ordering::Relaxed) != v1 {
            return None;
        }
        *seen = v1 / 2;
        let mode = *OperatorMode::ALL.get(index as usize)?;
        Some(ModeRequest {
            mode,
            recv_ns,
            number: v1 / 2,
        })
    }

    /// Loop side: request `number` is in the supervisor (and the status below reflects it).
    pub fn took(&self, number: u64) {
        self.taken.store(number, Ordering::Release);
    }

    /// Loop side: the supervisor's mode and misses after a tick.
    pub fn publish_tick(&self, mode: PlantMode, deadline_misses: u64) {
        self.mode.store(mode as u32, Ordering::Relaxed);
        self.deadline_misses
            .store(deadline_misses, Ordering::Relaxed);
    }

    /// Loop side: a command from law `controller_id` arrived at `recv_ns`.
    pub fn command_received(&self, controller_id: u32, recv_ns: u64) {
        self.command_law.store(controller_id, Ordering::Relaxed);
        self.last_command_ns.store(recv_ns, Ordering::Relaxed);
    }

    /// Loop side: a fault (safe state, divergence, refused command) at `at_ns`.
    pub fn fault(&self, code: EventCode, at_ns: u64) {
        self.last_fault_code.store(code as u32, Ordering::Relaxed);
        self.last_fault_ns.store(at_ns, Ordering::Relaxed);
    }

    /// Loop side: the run is over.
    pub fn finish(&self) {
        self.finished.store(true, Ordering::Release);
    }

    fn is_finished(&self) -> bool {
        self.finished.load(Ordering::Acquire)
    }

    /// Server side: waits until the loop took request `number` (or the run ended), at most
    /// `timeout`.
    fn wait_taken(&self, number: u64, timeout: Duration) -> bool {
        let deadline = std::time::Instant::now() + timeout;
        loop {
            if self.taken.load(Ordering::Acquire) >= number {
                return true;
            }
            if self.is_finished() || std::time::Instant::now() >= deadline {
                return false;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
    }

    fn mode(&self) -> Option<PlantMode> {
        PlantMode::from_u32(self.mode.load(Ordering::Relaxed))
    }

    /// The loop's part of a status at `now_ns`.
    fn fill_status(&self, now_ns: u64, st: &mut StatusMsg) {
        st.mode = self.mode.load(Ordering::Relaxed);
        st.deadline_misses = self.deadline_misses.load(Ordering::Relaxed);
        st.command_law = self.command_law.load(Ordering::Relaxed);
        st.controller_age_ns = match self.last_command_ns.load(Ordering::Relaxed) {
            0 => u64::MAX,
            t => now_ns.saturating_sub(t),
        };
        st.last_fault_code = self.last_fault_code.load(Ordering::Relaxed);
        st.last_fault_ns = self.last_fault_ns.load(Ordering::Relaxed);
    }
}

/// The running server thread.
pub struct OperatorServer {
    link: Arc<LoopLink>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl OperatorServer {
    /// Starts the server thread for `cfg`; returns once its services are open (or failed to).
    pub fn start(cfg: &Config, link: Arc<LoopLink>, start_ns: u64) -> Result<Self, DaemonError> {
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let cfg = cfg.clone();
        let thread_link = link.clone();
        let thread = std::thread::Builder::new()
            .name("operator".into())
            .spawn(move || match Server::open(&cfg, thread_link, start_ns) {
                Ok(mut server) => {
                    let _ = ready_tx.send(Ok(()));
                    if let Err(e) = server.run() {
                        warn!("operator server stopped: {e}");
                    }
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                }
            })
            .map_err(|source| DaemonError::Io {
                what: "starting the operator server thread".into(),
                source,
            })?;
        let ready = ready_rx.recv().unwrap_or_else(|_| {
            Err(DaemonError::Io {
                what: "operator server thread".into(),
                source: std::io::Error::other("ended during start-up"),
            })
        });
        let server = Self {
            link,
            thread: Some(thread),
        };
        ready.map(|()| server)
    }
}

impl Drop for OperatorServer {
    fn drop(&mut self) {
        self.link.finish();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The server thread's state.
struct Server {
    _ipc: Ipc,
    cfg: Config,
    link: Arc<LoopLink>,
    start_ns: u64,
    period_s: f64,
    settings: Settings,
    rpc: asv_shared::ipc::RpcServer<OperatorRequestMsg, OperatorAckMsg>,
    status: Pub<StatusMsg>,
    status_seq: u64,
    audit: Pub<OperatorAuditMsg>,
    audit_seq: u64,
    settings_pub: Pub<SettingsMsg>,
    events: Events,
    recorder_node: String,
    /// The controller's references, for the route progress in the status; the newest kept.
    references: Sub<ReferenceMsg>,
    reference: ReferenceMsg,
    /// The config's `[[operator]]` entries and the index of the next one to play.
    script: Vec<ScriptedRequest>,
    script_next: usize,
    lockstep: bool,
}

impl Server {
    fn open(cfg: &Config, link: Arc<LoopLink>, start_ns: u64) -> Result<Self, DaemonError> {
        let instance = &cfg.runtime.instance;
        let ipc = Ipc::open(
            instance,
            "plant-operator",
            TopicSettings::for_runtime(&cfg.runtime),
        )?;
        let server = Self {
            rpc: ipc.server(topic::OPERATOR_SERVICE)?,
            status: ipc.publisher(topic::STATUS)?,
            status_seq: 0,
            audit: ipc.publisher(topic::OPERATOR)?,
            audit_seq: 0,
            settings_pub: ipc.publisher(topic::SETTINGS)?,
            events: Events::open(&ipc, Source::Operator)?,
            recorder_node: format!("{instance}-recorder"),
            references: ipc.subscriber(topic::REFERENCE, 4096)?,
            reference: ReferenceMsg::default(),
            cfg: cfg.clone(),
            link,
            start_ns,
            period_s: cfg.control_period_s(),
            settings: Settings::from_config(cfg),
            // A loaded config's script was checked at load.
            script: cfg.operator_requests().unwrap_or_default(),
            script_next: 0,
            lockstep: cfg.runtime.lockstep,
            _ipc: ipc,
        };
        server.publish_settings()?;
        server.link.set_script_due(server.next_script_at_s());
        Ok(server)
    }

    fn run(&mut self) -> Result<(), DaemonError> {
        let mut next_status = mono_ns();
        while !self.link.is_finished() {
            while let Some(incoming) = self.rpc.try_receive()? {
                self.serve(incoming)?;
            }
            self.play_script()?;
            while let Some(r) = self.references.try_recv()? {
                self.reference = r;
            }
            let now = mono_ns();
            if now >= next_status {
                let st = self.status_now();
                self.status.send(st)?;
                // Counted per published status (acks carry one too, without a number).
                self.status_seq += 1;
                // Hands the current settings to a controller that joined since (history 1).
                self.settings_pub.update_connections()?;
                next_status = now + STATUS_PERIOD.as_nanos() as u64;
            }
            let wake = next_status.min(self.script_wake_ns());
            let mut left = Duration::from_nanos(wake.saturating_sub(mono_ns()));
            if self.lockstep {
                left = left.min(if self.script_next < self.script.len() {
                    LOCKSTEP_POLL
                } else {
                    LOCKSTEP_DRAIN
                });
            }
            self.rpc.wait(left.max(Duration::from_millis(1)))?;
        }
        Ok(())
    }

    fn publish_settings(&self) -> Result<(), DaemonError> {
        let mut m = self.settings.encode();
        m.publish_ns = mono_ns();
        m.publish_wall_ns = wall_ns();
        self.settings_pub.send(m)?;
        Ok(())
    }

    fn status_now(&self) -> StatusMsg {
        let now = mono_ns();
        let mut st = StatusMsg {
            seq: self.status_seq,
            stamp_ns: now,
            stamp_wall_ns: wall_ns(),
            uptime_ns: now.saturating_sub(self.start_ns),
            recorder_alive: u32::from(live_node_pid(&self.recorder_node).is_some()),
            ..StatusMsg::default()
        };
        self.link.fill_status(now, &mut st);
        self.settings.fill_status(&self.cfg.reference, &mut st);
        let r = &self.reference;
        st.tracked_kind = r.kind;
        st.route_leg = r.route_leg;
        st.route_legs = r.route_legs;
        st.route_done = r.route_done;
        st.route_fraction = r.route_fraction;
        st.route_cross_track_m = r.route_cross_track_m;
        st
    }

    fn next_script_at_s(&self) -> f64 {
        self.script
            .get(self.script_next)
            .map_or(f64::INFINITY, |e| e.at_s)
    }

    /// When the next scripted request falls due (monotonic ns, from the latest tick's plant
    /// time and deadline); `u64::MAX` when none is left or no tick ran yet.
    fn script_wake_ns(&self) -> u64 {
        let (t_s, tick_ns) = self.link.plant_time();
        let at_s = self.next_script_at_s();
        if tick_ns == 0 || !at_s.is_finite() {
            return u64::MAX;
        }
        let ahead_ns = ((at_s - t_s).max(0.0) * 1e9).min(u64::MAX as f64 / 2.0) as u64;
        tick_ns.saturating_add(ahead_ns)
    }

    /// Plays every scripted request due at the loop's plant time, each through [`Self::decide`]
    /// and audited with source "script"; then tells the loop which is next.
    fn play_script(&mut self) -> Result<(), DaemonError> {
        let (t_s, _) = self.link.plant_time();
        while let Some(entry) = self
            .script
            .get(self.script_next)
            .copied()
            .filter(|e| is_due(e.at_s, t_s))
        {
            let index = self.script_next as u64;
            self.script_next += 1;
            let recv_ns = mono_ns();
            let outcome = self.decide(&entry.request, recv_ns, RequestSource::Script);
            let status = self.status_now();
            let decoded = Ok(entry.request);
            let origin = Origin {
                source: RequestSource::Script,
                request_id: index,
                kind: RequestKind::of(&entry.request) as u32,
                recv_ns,
            };
            self.record(&origin, &decoded, &outcome, &status)?;
            self.link.set_script_due(self.next_script_at_s());
        }
        Ok(())
    }

    /// Decides one request: `Ok` accepted, `Err(reason)` refused (nothing changed).
    fn decide(
        &mut self,
        request: &Request,
        recv_ns: u64,
        source: RequestSource,
    ) -> Result<(), String> {
        if let Request::Mode(mode) = *request {
            // A lockstep loop takes the script's modes while it waits for the script.
            let lockstep_client =
                source == RequestSource::Client && !self.link.serves_modes.load(Ordering::Relaxed);
            if lockstep_client {
                return Err("mode changes are not served by a lockstep plant \
                            (script them with [[operator]] entries)"
                    .into());
            }
            if self.link.mode() == Some(PlantMode::Diverged) {
                return Err("the plant diverged; its mode can no longer change".into());
            }
            let number = self.link.post(mode, recv_ns);
            if !self.link.wait_taken(number, TAKE_TIMEOUT) {
                return Err(format!(
                    "the plant loop did not take the request within {TAKE_TIMEOUT:?}"
                ));
            }
            return Ok(());
        }
        if let Some(next) = self
            .settings
            .apply(request, self.period_s)
            .map_err(|r| r.to_string())?
        {
            self.settings = next;
            self.publish_settings().map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn serve(
        &mut self,
        incoming: Incoming<OperatorRequestMsg, OperatorAckMsg>,
    ) -> Result<(), DaemonError> {
        let recv_ns = mono_ns();
        let msg = incoming.request();
        let decoded = Request::decode(&msg);
        let outcome = match &decoded {
            Ok(request) => self.decide(request, recv_ns, RequestSource::Client),
            Err(refusal) => Err(refusal.to_string()),
        };
        let mut ack = OperatorAckMsg {
            id: msg.id,
            accepted: u32::from(outcome.is_ok()),
            status: self.status_now(),
            ..OperatorAckMsg::default()
        };
        let reason = outcome.as_ref().err().map_or("", String::as_str);
        ack.reason_len = write_text(&mut ack.reason, reason);
        incoming.respond(ack)?;
        let origin = Origin {
            source: RequestSource::Client,
            request_id: msg.id,
            kind: RequestKind::from_u32(msg.kind).map_or(u32::MAX, |k| k as u32),
            recv_ns,
        };
        let decoded = decoded.map_err(|_| msg.kind);
        self.record(&origin, &decoded, &outcome, &ack.status)
    }

    /// The audit record and the event of one decided request (`decoded`: the request, or the
    /// raw kind of one that could not be decoded).
    fn record(
        &mut self,
        origin: &Origin,
        decoded: &Result<Request, u32>,
        outcome: &Result<(), String>,
        status: &StatusMsg,
    ) -> Result<(), DaemonError> {
        let summary = match decoded {
            Ok(r) => r.summary(),
            Err(kind) => format!("undecodable request (kind {kind})"),
        };
        let reason = outcome.as_ref().err().map_or("", String::as_str);
        let ack_ns = mono_ns();
        let mut audit = OperatorAuditMsg {
            seq: self.audit_seq,
            recv_ns: origin.recv_ns,
            ack_ns,
            ack_wall_ns: wall_ns(),
            request_id: origin.request_id,
            settings_seq: self.settings.seq,
            kind: origin.kind,
            accepted: u32::from(outcome.is_ok()),
            mode: status.mode,
            source: origin.source as u32,
            t: self.link.plant_time().0,
            ..OperatorAuditMsg::default()
        };
        self.audit_seq += 1;
        audit.request_len = write_text(&mut audit.request, &summary);
        audit.reason_len = write_text(&mut audit.reason, reason);
        self.audit.send(audit)?;
        let source = origin.source.name();
        match outcome {
            Ok(()) => {
                info!(request = %summary, source, "operator request accepted");
                self.events.send(
                    Severity::Info,
                    EventCode::OperatorAccepted,
                    &format!("accepted ({source}): {summary}"),
                );
            }
            Err(why) => {
                warn!(request = %summary, source, "operator request refused: {why}");
                self.events.send(
                    Severity::Warning,
                    EventCode::OperatorRefused,
                    &format!("refused ({source}): {summary}: {why}"),
                );
            }
        }
        Ok(())
    }
}

/// Where a request came from, for its audit record.
struct Origin {
    source: RequestSource,
    /// The client's id, or the script entry's index.
    request_id: u64,
    /// [`RequestKind`] as u32 (`u32::MAX`: not decodable).
    kind: u32,
    recv_ns: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_sees_each_request_once_with_its_fields() {
        let link = LoopLink::new(true);
        let mut seen = 0;
        assert_eq!(link.poll(&mut seen), None);
        let n = link.post(OperatorMode::Estop, 42);
        let got = link.poll(&mut seen).expect("a request");
        assert_eq!(
            got,
            ModeRequest {
                mode: OperatorMode::Estop,
                recv_ns: 42,
                number: n
            }
        );
        assert_eq!(link.poll(&mut seen), None, "taken once");
        // Two posts before a poll: the newest wins.
        link.post(OperatorMode::Hold, 50);
        let n2 = link.post(OperatorMode::Auto, 60);
        let got = link.poll(&mut seen).expect("a request");
        assert_eq!(
            (got.mode, got.recv_ns, got.number),
            (OperatorMode::Auto, 60, n2)
        );
    }

    #[test]
    fn a_request_being_written_is_not_read() {
        let link = LoopLink::new(true);
        let mut seen = 0;
        link.version.store(1, Ordering::Relaxed); // the writer is mid-way
        assert_eq!(link.poll(&mut seen), None);
        assert_eq!(seen, 0);
    }

    #[test]
    fn the_server_waits_for_the_loop_and_gives_up_in_bounded_time() {
        let link = Arc::new(LoopLink::new(true));
        let n = link.post(OperatorMode::Estop, 1);
        let loop_side = link.clone();
        let t = std::thread::spawn(move || {
            let mut seen = 0;
            // The loop's once-per-tick poll, until the request shows up.
            let r = loop {
                if let Some(r) = loop_side.poll(&mut seen) {
                    break r;
                }
                std::thread::yield_now();
            };
            loop_side.took(r.number);
        });
        assert!(link.wait_taken(n, Duration::from_secs(10)));
        t.join().expect("loop thread");
        let n2 = link.post(OperatorMode::Auto, 2);
        let started = std::time::Instant::now();
        assert!(!link.wait_taken(n2, Duration::from_millis(20)));
        assert!(started.elapsed() < Duration::from_secs(5));
    }
}
