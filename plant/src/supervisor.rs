//! The plant supervisor: everything between a received thrust command and the thrust the
//! physics holds. It owns the commands received but not yet in effect, their freshness, the
//! watchdog, deadline-miss counting and the mode machine.
//!
//! Pure and clock-injected: it never reads a clock (every time is an argument, CLOCK_MONOTONIC
//! nanoseconds in the daemon, plain numbers in tests), has no IPC and never allocates. What
//! happened (mode transitions, refused commands) comes back as values; the daemon turns them
//! into events.
//!
//! Modes: `running` (auto) and `hold` apply commands; `safe` (watchdog), `diverged` and `estop`
//! hold zero thrust. An operator's mode request ([`Supervisor::request_mode`]) takes effect at
//! the first substep starting at or after its receipt, as a command does. Estop is latched: the
//! watchdog and fresh commands never leave it, only an explicit `auto` or `hold`. Leaving the
//! safe state on a fresh command returns to the operator's mode (running or hold).
//!
//! Freshness is judged by the time the plant received a command, never by the sender's stamp:
//! a command received at `recv_ns` takes effect at the first physics substep starting at or
//! after `recv_ns`, and the watchdog measures the time since the last command taken.

use asv_shared::config::Config;
use asv_shared::messages::{PlantMode, ThrustCommand, VesselState};
use asv_shared::model::Vec3;
use asv_shared::operator::OperatorMode;

use crate::{Health, Plant, ThrustRejected};

/// Commands kept between two ticks; at a substep the newest due one wins, so a burst beyond this
/// loses only commands that would have been overridden anyway.
pub const PENDING_CAPACITY: usize = 16;

/// The timing the supervisor works with, from a validated configuration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SupervisorSettings {
    /// Control period (ns).
    pub period_ns: u64,
    /// Physics substeps per control period.
    pub substeps: u32,
    /// No command taken for this long (ns) sends the plant to the safe state.
    pub watchdog_ns: u64,
}

impl SupervisorSettings {
    pub fn from_config(cfg: &Config) -> Self {
        Self {
            period_ns: (1e9 / cfg.rates.control_hz).round() as u64,
            substeps: cfg.substeps().max(1),
            watchdog_ns: cfg.watchdog_ns(),
        }
    }

    fn substep_ns(&self) -> u64 {
        self.period_ns / u64::from(self.substeps)
    }
}

/// Why the mode changed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cause {
    /// No command was taken for the watchdog time.
    WatchdogExpired,
    /// A command was taken again after the safe state.
    FreshCommand,
    /// The physics left its valid range.
    Diverged,
    /// An operator asked for the mode (estop, hold, auto).
    Operator,
}

/// A change of mode, at the start of the substep where it took effect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Transition {
    pub from: PlantMode,
    pub to: PlantMode,
    pub cause: Cause,
    /// Start of the substep from which the new mode holds (monotonic ns).
    pub at_ns: u64,
}

/// What the thrust is in a mode: hold takes commands like running; estop is zero like safe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ThrustAuthority {
    Commands,
    Zero,
}

fn authority(mode: PlantMode) -> ThrustAuthority {
    match mode {
        PlantMode::Auto | PlantMode::Hold => ThrustAuthority::Commands,
        PlantMode::Safe | PlantMode::Diverged | PlantMode::Estop => ThrustAuthority::Zero,
    }
}

/// A command with the time the plant received it.
#[derive(Debug, Clone, Copy, Default)]
struct Received {
    cmd: ThrustCommand,
    recv_ns: u64,
}

/// Received commands not yet in effect, in arrival order (fixed capacity: no allocation).
#[derive(Debug)]
struct Pending {
    items: [Received; PENDING_CAPACITY],
    len: usize,
}

impl Pending {
    /// Appends, dropping the oldest when full.
    fn push(&mut self, r: Received) {
        if self.len == self.items.len() {
            self.items.copy_within(1.., 0);
            self.len -= 1;
        }
        self.items[self.len] = r;
        self.len += 1;
    }

    /// Removes every command received at or before `t_ns` and returns the newest of them.
    fn take_due(&mut self, t_ns: u64) -> Option<Received> {
        let due = self.items[..self.len]
            .iter()
            .take_while(|r| r.recv_ns <= t_ns)
            .count();
        let newest = self.items[..due].last().copied();
        self.items.copy_within(due..self.len, 0);
        self.len -= due;
        newest
    }
}

/// The plant supervisor (see the module documentation).
#[derive(Debug)]
pub struct Supervisor {
    settings: SupervisorSettings,
    start_ns: u64,
    mode: PlantMode,
    pending: Pending,
    /// Receive time of the newest command received (arrival stamps never go backwards).
    latest_recv_ns: u64,
    /// The newest state answered so far and when its first answer arrived.
    answer: Option<(u64, u64)>,
    /// Receive time of the last command taken at a substep.
    last_taken_ns: Option<u64>,
    /// The tick before the one being integrated: (state seq, target ns).
    previous: Option<(u64, u64)>,
    cmd_seq: u64,
    misses: u64,
    /// The operator's mode request not yet in effect, with its receive time.
    operator: Option<(OperatorMode, u64)>,
    /// The commanding mode the operator chose (running or hold): where a fresh command leads
    /// back from the safe state.
    commanding: PlantMode,
}

impl Supervisor {
    /// A supervisor in the running mode whose first tick is due at `start_ns`; the watchdog
    /// counts from there until the first command is taken.
    pub fn new(settings: SupervisorSettings, start_ns: u64) -> Self {
        Self {
            settings,
            start_ns,
            mode: PlantMode::Auto,
            pending: Pending {
                items: [Received::default(); PENDING_CAPACITY],
                len: 0,
            },
            latest_recv_ns: 0,
            answer: None,
            last_taken_ns: None,
            previous: None,
            cmd_seq: u64::MAX,
            misses: 0,
            operator: None,
            commanding: PlantMode::Auto,
        }
    }

    /// Takes an operator's mode request received at `recv_ns`: it takes effect at the first
    /// substep starting at or after `recv_ns` (a newer request replaces one not yet in effect).
    pub fn request_mode(&mut self, mode: OperatorMode, recv_ns: u64) {
        self.operator = Some((mode, recv_ns));
    }

    /// Whether a mode request is still waiting for its substep.
    pub fn mode_request_pending(&self) -> bool {
        self.operator.is_some()
    }

    pub fn mode(&self) -> PlantMode {
        self.mode
    }

    /// Sequence number of the command in effect (`u64::MAX` before the first).
    pub fn cmd_seq(&self) -> u64 {
        self.cmd_seq
    }

    /// Ticks whose answering command had not arrived by the next tick's deadline.
    pub fn deadline_misses(&self) -> u64 {
        self.misses
    }

    /// Takes a command the plant received at `recv_ns`. A non-finite one is refused (the last
    /// good command stays in effect) and does not answer its state. Stamps earlier than a
    /// previous one are raised to it, so arrival order and time order agree.
    pub fn receive(&mut self, cmd: &ThrustCommand, recv_ns: u64) -> Result<(), ThrustRejected> {
        if !cmd.tau.iter().all(|x| x.is_finite()) {
            return Err(ThrustRejected(cmd.tau));
        }
        let recv_ns = recv_ns.max(self.latest_recv_ns);
        self.latest_recv_ns = recv_ns;
        if self.answer.is_none_or(|(seq, _)| cmd.state_seq > seq) {
            self.answer = Some((cmd.state_seq, recv_ns));
        }
        self.pending.push(Received { cmd: *cmd, recv_ns });
        Ok(())
    }

    /// Whether a command answering state `state_seq` (or a newer one) has been received.
    pub fn answered(&self, state_seq: u64) -> bool {
        self.answer.is_some_and(|(seq, _)| seq >= state_seq)
    }

    /// Tick `seq`, due at `target_ns`: integrates `plant` over the period since the previous
    /// tick (nothing on the first), a command taking effect at the first substep starting at or
    /// after its arrival, and counts a deadline miss if the state of the previous tick was not
    /// answered by `target_ns`. Mode transitions are passed to `emit`.
    pub fn tick(
        &mut self,
        seq: u64,
        target_ns: u64,
        plant: &mut Plant,
        mut emit: impl FnMut(Transition),
    ) {
        let Some((prev_seq, prev_target_ns)) = self.previous.replace((seq, target_ns)) else {
            return;
        };
        let answered = self
            .answer
            .is_some_and(|(s, recv_ns)| s == prev_seq && recv_ns <= target_ns);
        if !answered {
            self.misses += 1;
        }
        let sub_ns = self.settings.substep_ns();
        for j in 0..u64::from(self.settings.substeps) {
            let start_ns = prev_target_ns + j * sub_ns;
            if let Some(tau) = self.substep(start_ns, &mut emit) {
                // Commands were checked on receipt; zero is finite.
                let _ = plant.set_thrust(tau);
            }
            if plant.step() == Health::Diverged && self.mode != PlantMode::Diverged {
                self.enter(PlantMode::Diverged, Cause::Diverged, start_ns, &mut emit);
                let _ = plant.set_thrust(Vec3::zeros());
            }
        }
    }

    /// The thrust to hold from the substep starting at `start_ns`, if it changes there: the
    /// newest command due, or zero on entering a mode without thrust.
    fn substep(&mut self, start_ns: u64, emit: &mut impl FnMut(Transition)) -> Option<Vec3> {
        let mut thrust = None;
        if let Some((mode, recv_ns)) = self.operator
            && recv_ns <= start_ns
        {
            self.operator = None;
            thrust = self.operate(mode, start_ns, emit);
        }
        if let Some(r) = self.pending.take_due(start_ns) {
            self.last_taken_ns = Some(r.recv_ns);
            if self.mode == PlantMode::Safe {
                self.enter(self.commanding, Cause::FreshCommand, start_ns, emit);
            }
            if authority(self.mode) == ThrustAuthority::Commands {
                self.cmd_seq = r.cmd.seq;
                thrust = Some(Vec3::from(r.cmd.tau));
            }
        }
        let fresh_since = self.last_taken_ns.unwrap_or(0).max(self.start_ns);
        let stale = start_ns.saturating_sub(fresh_since) >= self.settings.watchdog_ns;
        if authority(self.mode) == ThrustAuthority::Commands && stale {
            self.enter(PlantMode::Safe, Cause::WatchdogExpired, start_ns, emit);
            thrust = Some(Vec3::zeros());
        }
        thrust
    }

    /// Applies an operator's mode at the substep starting at `start_ns`; zero thrust on estop.
    fn operate(
        &mut self,
        mode: OperatorMode,
        start_ns: u64,
        emit: &mut impl FnMut(Transition),
    ) -> Option<Vec3> {
        let to = match mode {
            OperatorMode::Estop => PlantMode::Estop,
            OperatorMode::Hold => PlantMode::Hold,
            OperatorMode::Auto => PlantMode::Auto,
        };
        if to != PlantMode::Estop {
            self.commanding = to;
        }
        // Divergence is final; the watchdog's safe state is left by a fresh command only (into
        // the operator's commanding mode).
        if matches!(self.mode, PlantMode::Diverged | PlantMode::Safe) && to != PlantMode::Estop {
            return None;
        }
        if self.mode == PlantMode::Diverged || self.mode == to {
            return None;
        }
        self.enter(to, Cause::Operator, start_ns, emit);
        (to == PlantMode::Estop).then(Vec3::zeros)
    }

    fn enter(
        &mut self,
        to: PlantMode,
        cause: Cause,
        at_ns: u64,
        emit: &mut impl FnMut(Transition),
    ) {
        let from = std::mem::replace(&mut self.mode, to);
        emit(Transition {
            from,
            to,
            cause,
            at_ns,
        });
    }

    /// Writes the supervisor's part of a state message: command in effect, mode, misses.
    pub fn annotate(&self, state: &mut VesselState) {
        state.cmd_seq = self.cmd_seq;
        state.mode = self.mode as u32;
        state.deadline_misses = self.misses.min(u64::from(u32::MAX)) as u32;
    }
}

#[cfg(test)]
mod tests;
