//! The bus thread: reads every topic as a plain subscriber (lossy, never holding a publisher
//! back) and feeds the hub and the live view. It only ever waits on the state topic's wake-ups,
//! with a timeout, so a stop request is seen within [`WAIT`], and marks each loop for the
//! watchdog thread ([`crate::watchdog`]).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use asv_recorder::topics::RecordedSubs;
use asv_shared::ipc::{Ipc, IpcError, Message, Sub, TopicSettings, live_nodes};
use asv_shared::timing::mono_ns;

use crate::hub::{DAEMONS, Hub};
use crate::live::LiveView;
use crate::watchdog::BusAlive;

/// Longest wait for a wake-up.
const WAIT: Duration = Duration::from_millis(20);
/// Samples taken from one topic before the next gets its turn.
const BATCH: usize = 256;
/// How often daemon liveness is refreshed.
const LIVENESS_EVERY: Duration = Duration::from_secs(1);

fn take<T: Message>(sub: &Sub<T>, mut f: impl FnMut(&T)) -> Result<(), IpcError> {
    for _ in 0..BATCH {
        match sub.try_recv()? {
            Some(v) => f(&v),
            None => break,
        }
    }
    Ok(())
}

/// Runs until `stop` is set. The IPC node is `<instance>-gateway` (one gateway per instance).
pub fn run(
    instance: &str,
    hub: &Mutex<Hub>,
    mut live: LiveView,
    stop: &Arc<AtomicBool>,
    alive: &BusAlive,
) -> Result<(), IpcError> {
    let settings = TopicSettings::real_time();
    let ipc = Ipc::open_exclusive(instance, "gateway", settings)?;
    let subs = RecordedSubs::open(&ipc, settings.subscriber_max_buffer)?;
    let mut liveness_at: Option<Instant> = None;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if liveness_at.is_none_or(|t| now.duration_since(t) >= LIVENESS_EVERY) {
            let nodes = live_nodes(instance);
            let up = DAEMONS.map(|d| nodes.iter().any(|n| *n == format!("{instance}-{d}")));
            if let Ok(mut h) = hub.lock() {
                h.daemons_up = up;
            }
            liveness_at = Some(now);
        }
        drain(&subs, hub, &mut live)?;
        alive.mark(mono_ns());
        subs.state.wait(WAIT)?;
        subs.drain_wakeups()?;
    }
    Ok(())
}

fn drain(subs: &RecordedSubs, hub: &Mutex<Hub>, live: &mut LiveView) -> Result<(), IpcError> {
    let Ok(mut h) = hub.lock() else {
        return Ok(());
    };
    let now_ns = mono_ns();
    take(&subs.state, |s| {
        h.on_state(s);
        live.state(s, now_ns);
    })?;
    take(&subs.command, |c| {
        h.on_command(c);
        live.command(c, now_ns);
    })?;
    take(&subs.reference, |r| live.reference(r, now_ns))?;
    take(&subs.events, |e| {
        h.on_event(e);
        live.event(e, now_ns);
    })?;
    take(&subs.loop_stats, |l| {
        h.on_loop_stats(l);
        live.loop_stats(l, now_ns);
    })?;
    let now = Instant::now();
    take(&subs.status, |s| {
        h.on_status(s, now);
        live.status(s, now_ns);
    })?;
    take(&subs.operator, |a| live.audit(a, now_ns))?;
    take(&subs.settings, |s| live.settings(s, now_ns))
}
