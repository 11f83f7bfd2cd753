//! What the gateway knows of the running system, updated by the bus thread and read by the HTTP
//! handlers: the latest status, a bounded ring of recent events, and the metrics' counters and
//! histograms. Everything is fixed-size or bounded.

use std::collections::VecDeque;
use std::fmt::Write as _;
use std::time::Instant;

use asv_recorder::seq::TopicSeq;
use asv_shared::messages::{
    Event, LoopStats, Severity, Source, StatusMsg, ThrustCommand, VesselState, topic,
};
use serde_json::{Value, json};

/// Events kept for `GET /api/events`.
pub const EVENT_RING: usize = 256;
/// States remembered to pair commands with (by seq).
const STATE_RING: usize = 64;
/// A status older than this is no status (s).
pub const STATUS_STALE_S: f64 = 2.0;

/// Upper bounds (s) of the latency and jitter histogram buckets.
pub const BUCKETS_S: [f64; 12] = [
    25e-6, 50e-6, 100e-6, 250e-6, 500e-6, 1e-3, 2.5e-3, 5e-3, 10e-3, 25e-3, 50e-3, 100e-3,
];

/// A Prometheus histogram with [`BUCKETS_S`].
#[derive(Debug, Clone, Copy, Default)]
pub struct Histogram {
    counts: [u64; BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

impl Histogram {
    pub fn observe(&mut self, s: f64) {
        if let Some(i) = BUCKETS_S.iter().position(|b| s <= *b) {
            self.counts[i] += 1;
        }
        self.count += 1;
        self.sum_s += s;
    }

    pub fn count(&self) -> u64 {
        self.count
    }

    fn render(&self, out: &mut String, name: &str, help: &str) {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} histogram");
        let mut cumulative = 0;
        for (b, c) in BUCKETS_S.iter().zip(self.counts) {
            cumulative += c;
            let _ = writeln!(out, "{name}_bucket{{le=\"{b}\"}} {cumulative}");
        }
        let _ = writeln!(out, "{name}_bucket{{le=\"+Inf\"}} {}", self.count);
        let _ = writeln!(
            out,
            "{name}_sum {}\n{name}_count {}",
            self.sum_s, self.count
        );
    }
}

/// The daemons whose liveness is reported.
pub const DAEMONS: [&str; 3] = ["plant", "controller", "recorder"];

/// Topics whose sequence gaps are counted, in [`Hub::seqs`] order.
pub const SEQ_TOPICS: [&str; 4] = [
    topic::STATE,
    topic::COMMAND,
    topic::EVENTS,
    topic::LOOP_STATS,
];

/// The shared state.
#[derive(Debug)]
pub struct Hub {
    status: Option<(StatusMsg, Instant)>,
    events: VecDeque<(u64, Event)>,
    next_event_seq: u64,
    pub seqs: [TopicSeq; 4],
    states: [(u64, u64); STATE_RING],
    pub latency: Histogram,
    pub jitter: Histogram,
    deadline_misses: u64,
    mode: Option<u32>,
    pub daemons_up: [bool; 3],
    pub messages: u64,
}

impl Default for Hub {
    fn default() -> Self {
        Self {
            status: None,
            events: VecDeque::with_capacity(EVENT_RING),
            next_event_seq: 1,
            seqs: Default::default(),
            states: [(u64::MAX, 0); STATE_RING],
            latency: Histogram::default(),
            jitter: Histogram::default(),
            deadline_misses: 0,
            mode: None,
            daemons_up: [false; 3],
            messages: 0,
        }
    }
}

fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

impl Hub {
    pub fn on_state(&mut self, s: &VesselState) {
        self.messages += 1;
        self.seqs[0].observe(0, s.seq);
        self.states[(s.seq % STATE_RING as u64) as usize] = (s.seq, s.publish_ns);
        self.jitter
            .observe(ns_to_s(s.tick_wake_ns.saturating_sub(s.tick_target_ns)));
        self.deadline_misses = self.deadline_misses.max(u64::from(s.deadline_misses));
        self.mode = Some(s.mode);
    }

    pub fn on_command(&mut self, c: &ThrustCommand) {
        self.messages += 1;
        self.seqs[1].observe(0, c.seq);
        let (seq, publish_ns) = self.states[(c.state_seq % STATE_RING as u64) as usize];
        if seq == c.state_seq && c.publish_ns >= publish_ns {
            self.latency.observe(ns_to_s(c.publish_ns - publish_ns));
        }
    }

    pub fn on_event(&mut self, e: &Event) {
        self.messages += 1;
        self.seqs[2].observe(e.source, e.seq);
        if self.events.len() == EVENT_RING {
            self.events.pop_front();
        }
        self.events.push_back((self.next_event_seq, *e));
        self.next_event_seq += 1;
    }

    pub fn on_loop_stats(&mut self, l: &LoopStats) {
        self.messages += 1;
        self.seqs[3].observe(l.source, l.seq);
    }

    pub fn on_status(&mut self, s: &StatusMsg, now: Instant) {
        self.messages += 1;
        self.deadline_misses = self.deadline_misses.max(s.deadline_misses);
        self.mode = Some(s.mode);
        self.status = Some((*s, now));
    }

    /// The latest status if it is fresh.
    pub fn status(&self, now: Instant) -> Option<StatusMsg> {
        self.status
            .filter(|(_, at)| now.duration_since(*at).as_secs_f64() < STATUS_STALE_S)
            .map(|(s, _)| s)
    }

    /// Events numbered above `since` (the gateway's own numbering, from 1), oldest first, and
    /// the number to ask from next.
    pub fn events_json(&self, since: u64) -> Value {
        let events: Vec<Value> = self
            .events
            .iter()
            .filter(|(n, _)| *n > since)
            .map(|(n, e)| {
                json!({
                    "seq": n,
                    "source": Source::from_u32(e.source).map_or("unknown", Source::name),
                    "severity": severity_name(e.severity),
                    "code": e.code,
                    "text": e.text(),
                    "stamp_wall_ns": e.stamp_wall_ns,
                })
            })
            .collect();
        json!({ "events": events, "next": self.next_event_seq - 1 })
    }

    /// The Prometheus text exposition of the metrics.
    pub fn metrics_text(&self, clients: usize) -> String {
        let mut out = String::with_capacity(4096);
        let _ = writeln!(
            out,
            "# HELP asv_deadline_misses_total Plant control deadlines missed since it started.\n\
             # TYPE asv_deadline_misses_total counter\nasv_deadline_misses_total {}",
            self.deadline_misses
        );
        self.latency.render(
            &mut out,
            "asv_state_to_command_latency_seconds",
            "From the plant publishing a state to the controller publishing its command.",
        );
        self.jitter.render(
            &mut out,
            "asv_wake_jitter_seconds",
            "Plant tick wake-up after its target time.",
        );
        let _ = writeln!(
            out,
            "# HELP asv_messages_lost_total Messages missing in sequence gaps, seen by the gateway.\n\
             # TYPE asv_messages_lost_total counter"
        );
        for (t, s) in SEQ_TOPICS.iter().zip(&self.seqs) {
            let _ = writeln!(
                out,
                "asv_messages_lost_total{{topic=\"{t}\"}} {}",
                s.counts.missing
            );
        }
        let _ = writeln!(
            out,
            "# HELP asv_mode Plant mode (0 running, 1 safe, 2 diverged, 3 estop, 4 hold; -1 unknown).\n\
             # TYPE asv_mode gauge\nasv_mode {}",
            self.mode.map_or(-1, i64::from)
        );
        let _ = writeln!(
            out,
            "# HELP asv_daemon_up Whether the daemon's IPC node is alive.\n# TYPE asv_daemon_up gauge"
        );
        for (d, up) in DAEMONS.iter().zip(self.daemons_up) {
            let _ = writeln!(out, "asv_daemon_up{{daemon=\"{d}\"}} {}", u8::from(up));
        }
        let _ = writeln!(
            out,
            "# HELP asv_gateway_clients Connected Foxglove live-view clients.\n\
             # TYPE asv_gateway_clients gauge\nasv_gateway_clients {clients}"
        );
        out
    }
}

fn severity_name(v: u32) -> &'static str {
    match v {
        x if x == Severity::Info as u32 => "info",
        x if x == Severity::Warning as u32 => "warning",
        x if x == Severity::Error as u32 => "error",
        _ => "unknown",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use asv_shared::messages::EventCode;

    #[test]
    fn latency_pairs_commands_with_their_state() {
        let mut hub = Hub::default();
        hub.on_state(&VesselState {
            seq: 5,
            publish_ns: 1_000_000,
            tick_target_ns: 0,
            tick_wake_ns: 30_000,
            deadline_misses: 2,
            ..Default::default()
        });
        hub.on_command(&ThrustCommand {
            seq: 1,
            state_seq: 5,
            publish_ns: 1_200_000,
            ..Default::default()
        });
        // A command for a state not seen is not paired.
        hub.on_command(&ThrustCommand {
            seq: 2,
            state_seq: 6,
            publish_ns: 9_000_000,
            ..Default::default()
        });
        assert_eq!(hub.latency.count(), 1);
        let text = hub.metrics_text(3);
        // 200 µs: in the 250 µs bucket, not in the 100 µs one.
        assert!(text.contains("asv_state_to_command_latency_seconds_bucket{le=\"0.0001\"} 0"));
        assert!(text.contains("asv_state_to_command_latency_seconds_bucket{le=\"0.00025\"} 1"));
        assert!(text.contains("asv_wake_jitter_seconds_bucket{le=\"0.00005\"} 1"));
        assert!(text.contains("asv_deadline_misses_total 2\n"));
        assert!(text.contains("asv_gateway_clients 3\n"));
        assert!(text.contains("asv_mode 0\n"));
    }

    #[test]
    fn gaps_and_event_ring() {
        let mut hub = Hub::default();
        for seq in [0, 1, 4] {
            hub.on_state(&VesselState {
                seq,
                ..Default::default()
            });
        }
        assert!(
            hub.metrics_text(0)
                .contains("asv_messages_lost_total{topic=\"/asv/state\"} 2\n")
        );
        for i in 0..(EVENT_RING as u64 + 10) {
            let mut e = Event::new(Source::Plant, Severity::Info, EventCode::Started, "x");
            e.seq = i;
            hub.on_event(&e);
        }
        let all = hub.events_json(0);
        assert_eq!(all["events"].as_array().map(Vec::len), Some(EVENT_RING));
        assert_eq!(all["events"][0]["seq"], 11);
        assert_eq!(all["next"], EVENT_RING as u64 + 10);
        let recent = hub.events_json(EVENT_RING as u64 + 8);
        assert_eq!(recent["events"].as_array().map(Vec::len), Some(2));
        assert_eq!(recent["events"][0]["source"], "plant");
    }
}
