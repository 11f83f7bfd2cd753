//! The vessel daemon `asv-bridge`. The main thread reads the iceoryx2 topics as a plain
//! subscriber (lossy, never holding a publisher back) and publishes decimated telemetry with
//! congestion control `Drop` (a slow link loses telemetry, nothing queues); each event goes
//! into the bounded [`EventQueue`], which a second thread publishes reliably with `Block` (so a
//! stalled link blocks that thread, never the IPC one). A third thread owns the request-response
//! client and answers the operator queryable. Signals stop all three; sd_notify READY and
//! WATCHDOG come from the IPC loop.

use asv_shared::operator::RequestWire;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use asv_recorder::format::LogMessage;
use asv_recorder::topics::RecordedSubs;
use asv_shared::auth::Token;
use asv_shared::config::is_key_chunk;
use asv_shared::ipc::{Ipc, Message, Sub, TopicSettings, live_node_pid};
use asv_shared::messages::{
    Event, LoopStats, OperatorAckMsg, OperatorRequestMsg, StatusMsg, VesselState, topic,
};
use asv_shared::notify::Heartbeat;
use asv_shared::operator::json::{BodyError, ack_json, any_request, outcome_json};
use asv_shared::timing::{install_stop_handler, mono_ns, stop_requested};
use serde_json::{Value, json};
use tracing::{debug, info, warn};
use zenoh::bytes::Encoding;
use zenoh::handlers::FifoChannelHandler;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub::Publisher;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use crate::args::BridgeArgs;
use crate::events::EventQueue;
use crate::keys::{Keys, encoding, schema_text};
use crate::{BridgeError, session};

/// Longest wait of a thread before it looks at the stop flag.
const WAIT: Duration = Duration::from_millis(20);
/// Samples taken from one topic before the next gets its turn.
const BATCH: usize = 256;
/// How often `asv/<i>/bridge` (rates and event counters) is published.
const INFO_EVERY: Duration = Duration::from_secs(1);
/// Longest wait for the plant's answer to an operator request.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);
/// Most events in one history answer.
pub const MAX_HISTORY: usize = 100_000;
/// Loop-statistics senders told apart by their `source` field (plant, controller, recorder).
const STATS_SOURCES: usize = 4;

/// What a bridge does, resolved from the options and the config once at start-up.
#[derive(Debug, Clone)]
pub struct Plan {
    /// The iceoryx2 instance (`runtime.instance`).
    pub ipc_instance: String,
    /// The vessel's name in the key space.
    pub name: String,
    pub listen: Vec<String>,
    pub connect: Vec<String>,
    pub state_hz: f64,
    pub status_hz: f64,
    pub stats_hz: f64,
    pub event_queue: usize,
    pub token: Option<Token>,
}

impl Plan {
    /// The plan of `args`: options over the config, every name and endpoint checked.
    pub fn new(args: &BridgeArgs) -> Result<Self, BridgeError> {
        let cfg = args.config.load()?;
        let pick = |opt: &[String], cfg: &[String]| {
            if opt.is_empty() {
                cfg.to_vec()
            } else {
                opt.to_vec()
            }
        };
        let listen = pick(&args.listen, &cfg.shore.listen);
        let connect = pick(&args.connect, &cfg.shore.connect);
        session::check_endpoints("--listen", &listen)?;
        session::check_endpoints("--connect", &connect)?;
        let (what, name) = match (&args.name, &cfg.shore.instance) {
            (Some(n), _) => ("--name", n.clone()),
            (None, Some(n)) => ("shore.instance", n.clone()),
            (None, None) => ("runtime.instance", cfg.runtime.instance.clone()),
        };
        if !is_key_chunk(&name) {
            return Err(BridgeError::Instance { what, name });
        }
        Ok(Self {
            ipc_instance: cfg.runtime.instance.clone(),
            name,
            listen,
            connect,
            state_hz: cfg.shore.state_hz,
            status_hz: cfg.shore.status_hz,
            stats_hz: cfg.shore.stats_hz,
            event_queue: cfg.shore.event_queue as usize,
            token: Token::load(cfg.gateway.token_file.as_deref())?,
        })
    }
}

/// Lets through at most `hz` samples per second on average: a sample is due once the next slot
/// has come, and the slots advance by whole periods (so 100 Hz in, 10 Hz out is every tenth).
#[derive(Debug, Clone, Copy)]
pub struct Decimator {
    interval_ns: u64,
    next_ns: Option<u64>,
}

impl Decimator {
    pub fn new(hz: f64) -> Self {
        Self {
            interval_ns: (1e9 / hz) as u64,
            next_ns: None,
        }
    }

    /// Whether a sample arriving at `now_ns` is due (and takes its slot if so).
    pub fn due(&mut self, now_ns: u64) -> bool {
        match self.next_ns {
            Some(next) if now_ns < next => false,
            // Far behind (a pause in the input): start again from now rather than bursting.
            Some(next) if now_ns - next >= self.interval_ns => {
                self.next_ns = Some(now_ns + self.interval_ns);
                true
            }
            Some(next) => {
                self.next_ns = Some(next + self.interval_ns);
                true
            }
            None => {
                self.next_ns = Some(now_ns + self.interval_ns);
                true
            }
        }
    }
}

/// Whether a request carrying `offered` (the query's attachment) may act.
pub fn authorise(token: Option<&Token>, offered: Option<&[u8]>) -> Result<(), &'static str> {
    match (token, offered) {
        (None, _) => Err(
            "commands are disabled: no token configured on the vessel (gateway.token_file or \
             ASV_GATEWAY_TOKEN)",
        ),
        (Some(_), None) => Err("unauthenticated: the query carries no token attachment"),
        (Some(t), Some(o)) if t.matches(o) => Ok(()),
        (Some(_), Some(_)) => Err("unauthenticated: wrong token"),
    }
}

fn telemetry_publisher(
    session: &Session,
    key: &str,
    encoding: Encoding,
) -> Result<Publisher<'static>, BridgeError> {
    session
        .declare_publisher(key.to_owned())
        .encoding(encoding)
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::DataLow)
        .wait()
        .map_err(BridgeError::zenoh(format!("declaring {key}")))
}

/// The telemetry side of the IPC loop.
struct Telemetry {
    state: (Publisher<'static>, Decimator),
    status: (Publisher<'static>, Decimator),
    stats: (Publisher<'static>, [Decimator; STATS_SOURCES]),
    info: Publisher<'static>,
    buf: Vec<u8>,
}

impl Telemetry {
    fn put<M: LogMessage>(publisher: &Publisher<'static>, buf: &mut Vec<u8>, m: &M) {
        m.encode(buf);
        if let Err(e) = publisher.put(buf.as_slice()).wait() {
            debug!(key = %publisher.key_expr(), "telemetry dropped: {e}");
        }
    }

    fn state(&mut self, s: &VesselState, now_ns: u64) {
        if self.state.1.due(now_ns) {
            Self::put(&self.state.0, &mut self.buf, s);
        }
    }

    fn status(&mut self, s: &StatusMsg, now_ns: u64) {
        if self.status.1.due(now_ns) {
            Self::put(&self.status.0, &mut self.buf, s);
        }
    }

    fn stats(&mut self, l: &LoopStats, now_ns: u64) {
        let slot = (l.source as usize).min(STATS_SOURCES - 1);
        if self.stats.1[slot].due(now_ns) {
            Self::put(&self.stats.0, &mut self.buf, l);
        }
    }
}

/// Hands `f` what `sub` holds, at most [`BATCH`] samples.
fn take<T: Message>(sub: &Sub<T>, mut f: impl FnMut(&T)) -> Result<(), BridgeError> {
    let pending = std::iter::from_fn(|| sub.try_recv().transpose()).take(BATCH);
    for sample in pending {
        f(&sample?);
    }
    Ok(())
}

/// The IPC loop: until a stop signal.
fn bus(
    plan: &Plan,
    mut tel: Telemetry,
    queue: &EventQueue,
    heartbeat: &Heartbeat,
) -> Result<(), BridgeError> {
    let settings = TopicSettings::real_time();
    let ipc = Ipc::open_exclusive(&plan.ipc_instance, "bridge", settings)?;
    let subs = RecordedSubs::open(&ipc, settings.subscriber_max_buffer)?;
    let started = Instant::now();
    let mut info_at: Option<Instant> = None;
    let mut event_buf = Vec::with_capacity(256);
    while !stop_requested() {
        let now_ns = mono_ns();
        take(&subs.state, |s| tel.state(s, now_ns))?;
        take(&subs.status, |s| tel.status(s, now_ns))?;
        take(&subs.loop_stats, |l| tel.stats(l, now_ns))?;
        take(&subs.events, |e: &Event| {
            e.encode(&mut event_buf);
            queue.push(event_buf.clone());
        })?;
        // Not bridged: read so that their buffers never fill.
        take(&subs.command, |_| {})?;
        take(&subs.reference, |_| {})?;
        take(&subs.operator, |_| {})?;
        take(&subs.settings, |_| {})?;
        let now = Instant::now();
        if info_at.is_none_or(|t| now.duration_since(t) >= INFO_EVERY) {
            let c = queue.counts();
            let info = json!({
                "name": plan.name,
                "state_hz": plan.state_hz,
                "status_hz": plan.status_hz,
                "stats_hz": plan.stats_hz,
                "events_last": c.last,
                "events_dropped": c.dropped,
                "events_kept": c.kept,
                "uptime_s": now.duration_since(started).as_secs_f64(),
            });
            if let Err(e) = tel.info.put(info.to_string()).wait() {
                debug!("bridge info dropped: {e}");
            }
            info_at = Some(now);
        }
        heartbeat.beat(mono_ns());
        subs.state.wait(WAIT)?;
        subs.drain_wakeups()?;
    }
    heartbeat.stopping();
    Ok(())
}

/// Publishes queued events in order, each once, while some subscriber matches (a shore away
/// finds them kept in the queue, and its history query fetches any lost in flight).
fn publish_events(queue: &EventQueue, publisher: &Publisher<'static>, stop: &AtomicBool) {
    let mut sent = 0u64;
    let mut batch = Vec::new();
    while !stop.load(Ordering::Relaxed) {
        if !queue.wait_newer(sent, WAIT * 5) {
            continue;
        }
        let matching = publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching());
        if !matching {
            // Nobody listens: wait for a newer event or a while, then look again.
            queue.wait_newer(queue.counts().last, WAIT * 5);
            continue;
        }
        batch.clear();
        queue.since(sent, BATCH, &mut batch);
        if batch.first().is_some_and(|(n, _)| *n > sent + 1) {
            debug!(
                from = sent + 1,
                to = batch[0].0 - 1,
                "events dropped from the queue before publishing"
            );
        }
        for (n, cdr) in batch.drain(..) {
            match publisher.put(cdr).attachment(n.to_string()).wait() {
                Ok(()) => sent = n,
                Err(e) => {
                    warn!(event = n, "publishing an event failed: {e}");
                    break;
                }
            }
        }
    }
}

/// The ack JSON of one operator query.
fn operator_answer(
    query: &Query,
    token: Option<&Token>,
    call: &mut dyn FnMut(asv_shared::operator::Request) -> Result<OperatorAckMsg, String>,
) -> Value {
    let offered = query.attachment().map(|a| a.to_bytes());
    if let Err(why) = authorise(token, offered.as_deref()) {
        return outcome_json(false, why, None);
    }
    let body = query.payload().map(|p| p.to_bytes()).unwrap_or_default();
    match any_request(&body) {
        Ok(request) => match call(request) {
            Ok(ack) => ack_json(&ack),
            Err(why) => outcome_json(false, &why, None),
        },
        Err(BodyError::Malformed(m, field)) => {
            let mut v = outcome_json(false, &m, None);
            v["field"] = json!(field);
            v
        }
        Err(BodyError::Refused(r)) => outcome_json(false, &r.to_string(), None),
    }
}

/// Answers operator queries until `stop`, forwarding them to the plant.
fn serve_operator(
    instance: &str,
    queryable: &Queryable<FifoChannelHandler<Query>>,
    token: Option<&Token>,
    stop: &AtomicBool,
) -> Result<(), BridgeError> {
    let ipc = Ipc::open(instance, "bridge-ctl", TopicSettings::real_time())?;
    let client = ipc.client::<OperatorRequestMsg, OperatorAckMsg>(topic::OPERATOR_SERVICE)?;
    let plant = format!("{instance}-plant");
    // Request ids: this process's id in the high half, a count in the low half.
    let mut count = 0u64;
    let mut call = |request: asv_shared::operator::Request| {
        count += 1;
        let id = (u64::from(std::process::id()) << 32) | count;
        if live_node_pid(&plant).is_none() {
            return Err(format!("no running plant for instance {instance:?}"));
        }
        match client.call(request.encode(id), ANSWER_TIMEOUT) {
            Ok(Some(ack)) => Ok(ack),
            Ok(None) => Err(format!(
                "the plant did not answer within {ANSWER_TIMEOUT:?}"
            )),
            Err(e) => Err(format!("request to the plant failed: {e}")),
        }
    };
    while !stop.load(Ordering::Relaxed) {
        let query = match queryable.recv_timeout(WAIT * 5) {
            Ok(Some(q)) => q,
            Ok(None) => continue,
            Err(_) => break,
        };
        let answer = operator_answer(&query, token, &mut call);
        info!(accepted = %answer["accepted"], reason = %answer["reason"], "operator query from shore");
        if let Err(e) = query
            .reply(query.key_expr().clone(), answer.to_string())
            .encoding(Encoding::APPLICATION_JSON)
            .wait()
        {
            warn!("replying to an operator query failed: {e}");
        }
    }
    Ok(())
}

/// The history and schema queryables (callbacks: each answer is a few replies from memory).
fn declare_archive(
    session: &Session,
    keys: &Keys,
    queue: &Arc<EventQueue>,
) -> Result<[Queryable<()>; 2], BridgeError> {
    let history = {
        let queue = queue.clone();
        session
            .declare_queryable(keys.history.clone())
            .callback(move |query| {
                let since = query
                    .parameters()
                    .get("since")
                    .and_then(|v| v.parse::<u64>().ok())
                    .unwrap_or(0);
                let mut out = Vec::new();
                queue.since(since, MAX_HISTORY, &mut out);
                for (n, cdr) in out {
                    let sent = query
                        .reply(query.key_expr().clone(), cdr)
                        .encoding(encoding::<Event>())
                        .attachment(n.to_string())
                        .wait();
                    if sent.is_err() {
                        break;
                    }
                }
            })
            .wait()
            .map_err(BridgeError::zenoh(format!("declaring {}", keys.history)))?
    };
    let prefix = keys.schema.trim_end_matches('*').to_owned();
    let schema = session
        .declare_queryable(keys.schema.clone())
        .callback(move |query| {
            for name in ["VesselState", "Status", "LoopStats", "Event"] {
                let key = format!("{prefix}{name}");
                let Ok(k) = KeyExpr::try_from(key) else {
                    continue;
                };
                if let Some(text) = schema_text(name)
                    && query.key_expr().intersects(&k)
                {
                    let _ = query
                        .reply(k, text)
                        .encoding(Encoding::TEXT_PLAIN.with_schema("ros2msg"))
                        .wait();
                }
            }
        })
        .wait()
        .map_err(BridgeError::zenoh(format!("declaring {}", keys.schema)))?;
    Ok([history, schema])
}

/// Runs the bridge until SIGINT or SIGTERM.
pub fn run(args: &BridgeArgs) -> Result<(), BridgeError> {
    let plan = Plan::new(args)?;
    install_stop_handler();
    let keys = Keys::new(&plan.name);
    let session = session::open(&plan.listen, &plan.connect)?;
    let tel = Telemetry {
        state: (
            telemetry_publisher(&session, &keys.state, encoding::<VesselState>())?,
            Decimator::new(plan.state_hz),
        ),
        status: (
            telemetry_publisher(&session, &keys.status, encoding::<StatusMsg>())?,
            Decimator::new(plan.status_hz),
        ),
        stats: (
            telemetry_publisher(&session, &keys.stats, encoding::<LoopStats>())?,
            [Decimator::new(plan.stats_hz); STATS_SOURCES],
        ),
        info: telemetry_publisher(&session, &keys.bridge, Encoding::APPLICATION_JSON)?,
        buf: Vec::with_capacity(512),
    };
    let events = session
        .declare_publisher(keys.events.clone())
        .encoding(encoding::<Event>())
        .congestion_control(CongestionControl::Block)
        .priority(Priority::Data)
        .wait()
        .map_err(BridgeError::zenoh(format!("declaring {}", keys.events)))?;
    let operator = session
        .declare_queryable(keys.operator.clone())
        .wait()
        .map_err(BridgeError::zenoh(format!("declaring {}", keys.operator)))?;
    let queue = Arc::new(EventQueue::new(plan.event_queue));
    let archive = declare_archive(&session, &keys, &queue)?;

    let detail = format!(
        "asv/{} listen {:?} connect {:?}",
        plan.name, plan.listen, plan.connect
    );
    let heartbeat = Heartbeat::from_env(&format!("bridging {detail}"), &detail)?;
    let stop = Arc::new(AtomicBool::new(false));
    let events_thread = {
        let (queue, stop) = (queue.clone(), stop.clone());
        std::thread::Builder::new()
            .name("bridge-events".into())
            .spawn(move || publish_events(&queue, &events, &stop))
            .map_err(BridgeError::io("starting the event thread"))?
    };
    let operator_thread = {
        let (stop, instance, token) = (stop.clone(), plan.ipc_instance.clone(), plan.token.clone());
        std::thread::Builder::new()
            .name("bridge-operator".into())
            .spawn(move || serve_operator(&instance, &operator, token.as_ref(), &stop))
            .map_err(BridgeError::io("starting the operator thread"))?
    };
    info!(name = %plan.name, listen = ?plan.listen, connect = ?plan.connect, instance = %plan.ipc_instance, commands = plan.token.is_some(), "bridge running");

    let result = bus(&plan, tel, &queue, &heartbeat);
    stop.store(true, Ordering::Relaxed);
    if events_thread.join().is_err() {
        warn!("the event thread panicked");
    }
    let operator_result = operator_thread.join();
    drop(archive);
    if let Err(e) = session.close().wait() {
        warn!("closing the Zenoh session: {e}");
    }
    result?;
    match operator_result {
        Ok(r) => r?,
        Err(_) => warn!("the operator thread panicked"),
    }
    info!("bridge stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_the_rate() {
        // 100 Hz in for 10 s, 10 Hz out: 100 samples, every tenth.
        let mut d = Decimator::new(10.0);
        let due: Vec<u64> = (0..1000u64).filter(|k| d.due(k * 10_000_000)).collect();
        assert_eq!(due.len(), 100);
        assert!(due.windows(2).all(|w| w[1] - w[0] == 10), "{due:?}");
        // With ±3 ms jitter on arrival the average still holds.
        let mut d = Decimator::new(10.0);
        let n = (0..1000u64)
            .filter(|k| d.due(k * 10_000_000 + (k % 7) * 1_000_000))
            .count();
        assert!((99..=101).contains(&n), "{n}");
        // A pause of 5 s gives one sample, not a burst of 50.
        let mut d = Decimator::new(10.0);
        assert!(d.due(0));
        assert!(d.due(5_000_000_000));
        assert!(!d.due(5_010_000_000));
    }

    #[test]
    fn authorisation() {
        let t = Token::new("s3cret");
        assert!(
            authorise(None, Some(b"s3cret")).is_err(),
            "no token: disabled"
        );
        assert!(authorise(t.as_ref(), None).is_err());
        assert!(authorise(t.as_ref(), Some(b"s3cre")).is_err());
        assert!(authorise(t.as_ref(), Some(b"")).is_err());
        assert_eq!(authorise(t.as_ref(), Some(b"s3cret")), Ok(()));
    }
}
