//! The Foxglove live view: one channel per recorded topic (status, the operator audit trail and
//! the settings included) with the log's ros2msg schema and CDR payload (the recorder's codecs) and the pose
//! for the 3D panel, each decimated to at most `gateway.max_rate_hz`. The SDK keeps a bounded backlog per client
//! (oldest dropped); no client publishing and no services are offered (no capabilities).

use std::sync::Arc;

use asv_recorder::format::{LogMessage, MESSAGE_ENCODING, PoseStamped, SCHEMA_ENCODING};
use asv_shared::messages::{
    Event, LoopStats, OperatorAuditMsg, ReferenceMsg, SettingsMsg, StatusMsg, ThrustCommand,
    VesselState,
};
use foxglove::{Context, PartialMetadata, RawChannel, Schema};

use crate::GatewayError;

/// Messages queued per client before the oldest are dropped.
pub const CLIENT_BACKLOG: usize = 256;

/// One channel and its decimation.
struct Feed {
    channel: Arc<RawChannel>,
    min_interval_ns: u64,
    last_ns: Option<u64>,
    buf: Vec<u8>,
}

impl Feed {
    fn new(channel: Arc<RawChannel>, min_interval_ns: u64) -> Self {
        Self {
            channel,
            min_interval_ns,
            last_ns: None,
            buf: Vec::with_capacity(512),
        }
    }

    /// Whether a message at `now_ns` is due (and marks it sent).
    fn due(&mut self, now_ns: u64) -> bool {
        if !self.channel.has_sinks() {
            return false;
        }
        match self.last_ns {
            Some(last) if now_ns.saturating_sub(last) < self.min_interval_ns => false,
            _ => {
                self.last_ns = Some(now_ns);
                true
            }
        }
    }

    fn send<M: LogMessage>(&mut self, m: &M, now_ns: u64) {
        if self.due(now_ns) {
            m.encode(&mut self.buf);
            self.channel.log_with_meta(
                &self.buf,
                PartialMetadata::with_log_time(m.publish_wall_ns()),
            );
        }
    }
}

fn cdr_channel<M: LogMessage>(ctx: &Arc<Context>) -> Result<Arc<RawChannel>, GatewayError> {
    Ok(ctx
        .channel_builder(M::TOPIC)
        .message_encoding(MESSAGE_ENCODING)
        .schema(Schema::new(
            M::SCHEMA_NAME,
            SCHEMA_ENCODING,
            M::SCHEMA.as_bytes(),
        ))
        .build_raw()?)
}

/// The live view's channels.
pub struct LiveView {
    state: Feed,
    pose: Feed,
    command: Feed,
    reference: Feed,
    events: Feed,
    loop_stats: Feed,
    status: Feed,
    audit: Feed,
    settings: Feed,
}

impl LiveView {
    /// The channels in `ctx`, each at most `max_rate_hz`.
    pub fn new(ctx: &Arc<Context>, max_rate_hz: f64) -> Result<Self, GatewayError> {
        let min = (1e9 / max_rate_hz) as u64;
        Ok(Self {
            state: Feed::new(cdr_channel::<VesselState>(ctx)?, min),
            pose: Feed::new(cdr_channel::<PoseStamped>(ctx)?, min),
            command: Feed::new(cdr_channel::<ThrustCommand>(ctx)?, min),
            reference: Feed::new(cdr_channel::<ReferenceMsg>(ctx)?, min),
            events: Feed::new(cdr_channel::<Event>(ctx)?, min),
            loop_stats: Feed::new(cdr_channel::<LoopStats>(ctx)?, min),
            status: Feed::new(cdr_channel::<StatusMsg>(ctx)?, min),
            audit: Feed::new(cdr_channel::<OperatorAuditMsg>(ctx)?, min),
            settings: Feed::new(cdr_channel::<SettingsMsg>(ctx)?, min),
        })
    }

    pub fn state(&mut self, s: &VesselState, now_ns: u64) {
        self.state.send(s, now_ns);
        self.pose.send(&PoseStamped::of_state(s), now_ns);
    }
    pub fn command(&mut self, c: &ThrustCommand, now_ns: u64) {
        self.command.send(c, now_ns);
    }
    pub fn reference(&mut self, r: &ReferenceMsg, now_ns: u64) {
        self.reference.send(r, now_ns);
    }
    pub fn event(&mut self, e: &Event, now_ns: u64) {
        self.events.send(e, now_ns);
    }
    pub fn loop_stats(&mut self, l: &LoopStats, now_ns: u64) {
        self.loop_stats.send(l, now_ns);
    }
    pub fn status(&mut self, s: &StatusMsg, now_ns: u64) {
        self.status.send(s, now_ns);
    }
    pub fn audit(&mut self, a: &OperatorAuditMsg, now_ns: u64) {
        self.audit.send(a, now_ns);
    }
    pub fn settings(&mut self, s: &SettingsMsg, now_ns: u64) {
        self.settings.send(s, now_ns);
    }
}
