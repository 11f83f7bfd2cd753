//! The recorded topics: one subscriber each, opened together, for every process that reads
//! what the recorder records — the recorder itself and the gateway's live view — so a topic
//! added to the log reaches both.

use asv_shared::ipc::{Ipc, IpcError, Sub};
use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, SettingsMsg, StatusMsg, ThrustCommand,
    VesselState, topic,
};

/// A subscriber on every recorded topic.
pub struct RecordedSubs {
    pub state: Sub<VesselState>,
    pub command: Sub<ThrustCommand>,
    pub reference: Sub<ReferenceMsg>,
    pub events: Sub<Event>,
    pub loop_stats: Sub<LoopStats>,
    pub status: Sub<StatusMsg>,
    pub operator: Sub<OperatorAuditMsg>,
    pub settings: Sub<SettingsMsg>,
}

impl RecordedSubs {
    /// Subscribes to every recorded topic with `buffer` samples each.
    pub fn open(ipc: &Ipc, buffer: usize) -> Result<Self, IpcError> {
        Ok(Self {
            state: ipc.subscriber(topic::STATE, buffer)?,
            command: ipc.subscriber(topic::COMMAND, buffer)?,
            reference: ipc.subscriber(topic::REFERENCE, buffer)?,
            events: ipc.subscriber(topic::EVENTS, buffer)?,
            loop_stats: ipc.subscriber(topic::LOOP_STATS, buffer)?,
            status: ipc.subscriber(topic::STATUS, buffer)?,
            operator: ipc.subscriber(topic::OPERATOR, buffer)?,
            settings: ipc.subscriber(topic::SETTINGS, buffer)?,
        })
    }

    /// Consumes the pending wake-ups of every topic (a reader waits on one and drains the
    /// others' data afterwards, so theirs must not pile up).
    pub fn drain_wakeups(&self) -> Result<(), IpcError> {
        self.state.drain_wakeups()?;
        self.command.drain_wakeups()?;
        self.reference.drain_wakeups()?;
        self.events.drain_wakeups()?;
        self.loop_stats.drain_wakeups()?;
        self.status.drain_wakeups()?;
        self.operator.drain_wakeups()?;
        self.settings.drain_wakeups()
    }
}
