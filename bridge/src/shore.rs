//! The shore tool `asv-shore`: `watch` keeps a fleet table from what arrives under `asv/**`
//! (recovering missed events from each vessel's history queryable, in order), `ctl` sends one
//! authenticated request to one vessel and prints its acknowledgement.

use std::collections::BTreeMap;
use std::collections::VecDeque;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use asv_recorder::format::LogMessage;
use asv_recorder::writer::{LogWriter, RunInfo};
use asv_shared::auth::Token;
use asv_shared::config::{LawKind, is_key_chunk};
use asv_shared::messages::{Event, LoopStats, PlantMode, StatusMsg, VesselState};
use asv_shared::timing::{install_stop_handler, mono_ns, stop_requested, wall_ns};
use serde_json::{Value, json};
use tracing::debug;
use zenoh::query::ConsolidationMode;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

use crate::args::{CtlArgs, Link, ShoreArgs, ShoreCommand, WatchArgs};
use crate::keys::{ROOT, split};
use crate::{BridgeError, session};

/// Environment variable holding the token when no `--token-file` is given.
pub const TOKEN_ENV: &str = "ASV_SHORE_TOKEN";
/// Longest wait for a vessel's event history.
const HISTORY_TIMEOUT: Duration = Duration::from_secs(3);
/// A vessel silent this long is back from a partition when it speaks again.
const SILENCE: Duration = Duration::from_secs(1);
/// Telemetry rate assumed before a vessel's `bridge` record says its own.
const DEFAULT_STATE_HZ: f64 = 10.0;

/// What the shore knows of one vessel.
#[derive(Default)]
struct Vessel {
    state: Option<VesselState>,
    status: Option<StatusMsg>,
    info: Option<Value>,
    last_rx: Option<Instant>,
    state_rx: VecDeque<Instant>,
    /// Number of the last event taken, in order.
    events_last: u64,
    events: Vec<(u64, Event)>,
    stats: u64,
    /// The MCAP of what arrived (`--record`).
    log: Option<LogWriter<File>>,
}

impl std::fmt::Debug for Vessel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Vessel")
            .field("events_last", &self.events_last)
            .field("recording", &self.log.is_some())
            .finish_non_exhaustive()
    }
}

/// A chunk of a shore recording is closed at least this often (s).
const RECORD_CHUNK_S: f64 = 1.0;

/// The fleet, by vessel name.
#[derive(Debug, Default)]
struct Fleet {
    vessels: BTreeMap<String, Vessel>,
    /// Where each vessel's MCAP goes (`--record`).
    record: Option<PathBuf>,
    /// The first recording failure (recording stops for that vessel; watching goes on).
    record_error: Option<BridgeError>,
}

fn record_error(path: &Path, e: impl std::fmt::Display) -> BridgeError {
    BridgeError::Record {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

/// A new MCAP for vessel `name` in `dir`: `<name>-<wall ns>.mcap`.
fn create_log(dir: &Path, name: &str) -> Result<LogWriter<File>, BridgeError> {
    let start = wall_ns();
    let path = dir.join(format!("{name}-{start}.mcap"));
    let info = RunInfo {
        config_toml: String::new(),
        version: env!("CARGO_PKG_VERSION").to_owned(),
        instance: name.to_owned(),
        start_wall_ns: start,
        part: 0,
    };
    LogWriter::create(&path, &info, RECORD_CHUNK_S).map_err(|e| record_error(&path, e))
}

fn open(link: &Link) -> Result<Session, BridgeError> {
    session::check_endpoints("--connect", &link.connect)?;
    session::check_endpoints("--listen", &link.listen)?;
    session::open(&link.listen, &link.connect)
}

fn event_number(sample: &Sample) -> Option<u64> {
    sample.attachment()?.try_to_string().ok()?.parse().ok()
}

/// What one sample was, for the recording.
enum Arrived {
    State(VesselState),
    Status(StatusMsg),
    Stats(LoopStats),
    Event(Event),
}

impl Vessel {
    /// Writes `what` into the recording, if any; the first failure ends it and is returned.
    fn record(&mut self, what: &Arrived) -> Result<(), BridgeError> {
        let Some(log) = &mut self.log else {
            return Ok(());
        };
        let (t, m) = (wall_ns(), mono_ns());
        let written = match what {
            Arrived::State(s) => log.write_state(s, t, m),
            Arrived::Status(s) => log.write_status(s, t, m),
            Arrived::Stats(l) => log.write_loop_stats(l, t, m),
            Arrived::Event(e) => log.write_event(e, t, m),
        }
        .and_then(|()| log.close_chunk_if_due(m).map(|_| ()));
        let Err(e) = written else {
            return Ok(());
        };
        let path = log.path().to_owned();
        self.log = None;
        Err(record_error(&path, e))
    }

    fn take_event(&mut self, n: u64, e: Event) -> Result<(), BridgeError> {
        self.events.push((n, e));
        self.events_last = n;
        self.record(&Arrived::Event(e))
    }
}

impl Fleet {
    /// Takes one sample; returns the vessel whose events need a history query, if any.
    fn take(&mut self, sample: &Sample, now: Instant) -> Option<String> {
        let key = sample.key_expr().as_str();
        let (name, topic) = split(key)?;
        if !self.vessels.contains_key(name) {
            let log = match self
                .record
                .as_deref()
                .map(|d| create_log(d, name))
                .transpose()
            {
                Ok(log) => log,
                Err(e) => {
                    self.record_error.get_or_insert(e);
                    None
                }
            };
            let v = Vessel {
                log,
                ..Vessel::default()
            };
            self.vessels.insert(name.to_owned(), v);
        }
        let v = self.vessels.get_mut(name)?;
        let back = v.last_rx.is_none_or(|t| now.duration_since(t) >= SILENCE);
        v.last_rx = Some(now);
        let bytes = sample.payload().to_bytes();
        let arrived = match topic {
            "state" => VesselState::decode(&bytes).ok().map(|s| {
                v.state = Some(s);
                v.state_rx.push_back(now);
                Arrived::State(s)
            }),
            "status" => StatusMsg::decode(&bytes).ok().map(|s| {
                v.status = Some(s);
                Arrived::Status(s)
            }),
            "stats" => LoopStats::decode(&bytes).ok().map(|l| {
                v.stats += 1;
                Arrived::Stats(l)
            }),
            "bridge" => {
                v.info = serde_json::from_slice(&bytes).ok();
                None
            }
            "events" => {
                let n = event_number(sample)?;
                if n > v.events_last + 1 {
                    return Some(name.to_owned());
                }
                match Event::decode(&bytes) {
                    Ok(e) if n == v.events_last + 1 => {
                        if let Err(err) = v.take_event(n, e) {
                            self.record_error.get_or_insert(err);
                        }
                    }
                    _ => {}
                }
                None
            }
            _ => None,
        };
        if let Some(a) = arrived
            && let Err(e) = v.record(&a)
        {
            self.record_error.get_or_insert(e);
        }
        back.then(|| name.to_owned())
    }

    /// Fetches the events of `name` numbered above the last taken, in order.
    fn recover(&mut self, session: &Session, name: &str) {
        let Some(v) = self.vessels.get_mut(name) else {
            return;
        };
        let selector = format!("{ROOT}/{name}/events/history?since={}", v.events_last);
        // Every reply has the same key: Zenoh's default (latest-value) consolidation would keep
        // only the newest event of the answer.
        let replies = match session
            .get(&selector)
            .consolidation(ConsolidationMode::None)
            .timeout(HISTORY_TIMEOUT)
            .wait()
        {
            Ok(r) => r,
            Err(e) => {
                debug!("history of {name}: {e}");
                return;
            }
        };
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else {
                continue;
            };
            let Some(n) = event_number(sample) else {
                continue;
            };
            if n > v.events_last
                && let Ok(e) = Event::decode(&sample.payload().to_bytes())
                && let Err(err) = v.take_event(n, e)
            {
                self.record_error.get_or_insert(err);
            }
        }
    }

    /// Finishes every recording; the first failure, if any.
    fn finish(&mut self) -> Result<(), BridgeError> {
        for v in self.vessels.values_mut() {
            if let Some(log) = v.log.take() {
                let path = log.path().to_owned();
                if let Err(e) = log.finish() {
                    self.record_error.get_or_insert(record_error(&path, e));
                }
            }
        }
        self.record_error.take().map_or(Ok(()), Err)
    }

    /// The table: one object per vessel.
    fn table(&mut self, now: Instant, window: Duration) -> Value {
        let mut rows = Vec::new();
        for (name, v) in &mut self.vessels {
            while v
                .state_rx
                .front()
                .is_some_and(|t| now.duration_since(*t) > window)
            {
                v.state_rx.pop_front();
            }
            let hz = v
                .info
                .as_ref()
                .and_then(|i| i["state_hz"].as_f64())
                .unwrap_or(DEFAULT_STATE_HZ);
            let expected = hz * window.as_secs_f64();
            let mode = v
                .state
                .and_then(|s| PlantMode::from_u32(s.mode))
                .map(PlantMode::name);
            let law = v.status.and_then(|s| {
                LawKind::from_id(s.command_law).or_else(|| LawKind::from_id(s.settings_law))
            });
            rows.push(json!({
                "vessel": name,
                "mode": mode,
                "mode_id": v.state.map(|s| s.mode),
                "law": law.map(LawKind::name),
                "position": v.state.map(|s| s.eta),
                "tau_applied": v.state.map(|s| s.tau_applied),
                "heartbeat_age_s": v.last_rx.map(|t| now.duration_since(t).as_secs_f64()),
                "link_quality": (v.state_rx.len() as f64 / expected).min(1.0),
                "states_in_window": v.state_rx.len(),
                "events": v.events.len(),
                "events_last": v.events_last,
                "event_texts": v.events.iter().rev().take(3).map(|(n, e)| json!({"n": n, "code": e.code, "text": e.text()})).collect::<Vec<_>>(),
                "events_dropped_at_vessel": v.info.as_ref().map(|i| i["events_dropped"].clone()),
                "stats": v.stats,
            }));
        }
        json!({ "vessels": rows, "window_s": window.as_secs_f64() })
    }
}

fn opt_num(v: &Value, digits: usize) -> String {
    v.as_f64().map_or("-".into(), |x| format!("{x:.digits$}"))
}

/// The table as text.
fn render(table: &Value) -> String {
    let mut out = format!(
        "{:<16} {:<8} {:<12} {:>9} {:>9} {:>7} {:>7} {:>5} {:>7}\n",
        "vessel", "mode", "law", "x m", "y m", "psi", "age s", "link", "events"
    );
    for r in table["vessels"].as_array().into_iter().flatten() {
        let pos = &r["position"];
        out += &format!(
            "{:<16} {:<8} {:<12} {:>9} {:>9} {:>7} {:>7} {:>4.0}% {:>7}\n",
            r["vessel"].as_str().unwrap_or("?"),
            r["mode"].as_str().unwrap_or("-"),
            r["law"].as_str().unwrap_or("-"),
            opt_num(&pos[0], 2),
            opt_num(&pos[1], 2),
            opt_num(&pos[2], 3),
            opt_num(&r["heartbeat_age_s"], 1),
            r["link_quality"].as_f64().unwrap_or(0.0) * 100.0,
            r["events"],
        );
    }
    out
}

fn seconds(option: &'static str, s: f64) -> Result<Duration, BridgeError> {
    Duration::try_from_secs_f64(s)
        .ok()
        .filter(|d| !d.is_zero())
        .ok_or_else(|| BridgeError::Request {
            words: format!("{option} {s}"),
            reason: "must be a positive number of seconds".into(),
        })
}

/// `asv shore watch`.
fn watch(a: &WatchArgs) -> Result<(), BridgeError> {
    if let Some(dir) = &a.record {
        std::fs::create_dir_all(dir)
            .map_err(BridgeError::io(format!("creating {}", dir.display())))?;
    }
    let window = seconds("--window", a.window)?;
    let until = a.duration.map(|d| seconds("--duration", d)).transpose()?;
    install_stop_handler();
    let session = open(&a.link)?;
    let sub = session
        .declare_subscriber(format!("{ROOT}/**"))
        .wait()
        .map_err(BridgeError::zenoh("subscribing to asv/**"))?;
    let mut fleet = Fleet {
        record: a.record.clone(),
        ..Fleet::default()
    };
    let start = Instant::now();
    let mut drawn = start;
    let print = |fleet: &mut Fleet, now: Instant| {
        let table = fleet.table(now, window);
        if a.json {
            println!("{table}");
        } else {
            // Clear the screen and redraw from the top (plain ANSI, no terminal library).
            print!("\x1b[2J\x1b[H{}", render(&table));
        }
    };
    while !stop_requested() {
        let now = Instant::now();
        if a.once && now.duration_since(start) >= window {
            break;
        }
        if until.is_some_and(|d| now.duration_since(start) >= d) {
            break;
        }
        if !a.once && now.duration_since(drawn) >= Duration::from_secs(1) {
            print(&mut fleet, now);
            drawn = now;
        }
        match sub.recv_timeout(Duration::from_millis(50)) {
            Ok(Some(sample)) => {
                if let Some(name) = fleet.take(&sample, Instant::now()) {
                    fleet.recover(&session, &name);
                }
            }
            Ok(None) => {}
            Err(_) => break,
        }
    }
    print(&mut fleet, Instant::now());
    drop(sub);
    let _ = session.close().wait();
    fleet.finish()
}

/// The JSON body of a command-line request.
pub fn request_body(words: &[String]) -> Result<Value, BridgeError> {
    let w: Vec<&str> = words.iter().map(String::as_str).collect();
    let num = |s: &str| {
        s.parse::<f64>().map_err(|_| BridgeError::Request {
            words: words.join(" "),
            reason: format!("{s:?} is not a number"),
        })
    };
    Ok(match w.as_slice() {
        [m @ ("estop" | "auto" | "hold")] | ["mode", m] => json!({ "mode": m }),
        ["law", l] => json!({ "law": l }),
        ["paper"] | ["reference", "paper"] => json!({ "reference": "paper" }),
        ["station", x, y, psi] | ["reference", "station", x, y, psi] => {
            json!({ "reference": "station", "x": num(x)?, "y": num(y)?, "psi": num(psi)? })
        }
        ["gains", pairs @ ..] if !pairs.is_empty() => {
            let mut gains = serde_json::Map::new();
            for p in pairs {
                let (k, v) = p.split_once('=').ok_or_else(|| BridgeError::Request {
                    words: words.join(" "),
                    reason: format!("{p:?} is not KEY=VALUE"),
                })?;
                gains.insert(k.to_owned(), json!(num(v)?));
            }
            json!({ "gains": gains })
        }
        _ => {
            return Err(BridgeError::Request {
                words: words.join(" "),
                reason: "expected estop | auto | hold | law NAME | paper | station X Y PSI | \
                         gains KEY=VALUE..."
                    .into(),
            });
        }
    })
}

/// `asv shore ctl`.
fn ctl(a: &CtlArgs) -> Result<(), BridgeError> {
    if !is_key_chunk(&a.vessel) {
        return Err(BridgeError::Instance {
            what: "vessel",
            name: a.vessel.clone(),
        });
    }
    let body = request_body(&a.request)?;
    let timeout = seconds("--timeout", a.timeout)?;
    let token = match &a.token_file {
        Some(path) => Token::load(Some(&path.to_string_lossy()))?,
        None => std::env::var(TOKEN_ENV).ok().and_then(|t| Token::new(&t)),
    };
    let session = open(&a.link)?;
    let key = format!("{ROOT}/{}/operator", a.vessel);
    let deadline = Instant::now() + timeout;
    // The vessel may not be reachable yet (the session dials in the background): ask again
    // until it answers or the deadline passes.
    let answer = loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            break None;
        }
        let mut get = session
            .get(&key)
            .payload(body.to_string())
            .timeout(left.min(Duration::from_secs(2)));
        if let Some(t) = &token {
            get = get.attachment(t.expose());
        }
        let replies = get
            .wait()
            .map_err(BridgeError::zenoh(format!("querying {key}")))?;
        if let Some(v) = replies
            .recv()
            .ok()
            .and_then(|r| r.result().ok().map(|s| s.payload().to_bytes().into_owned()))
            .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
        {
            break Some(v);
        }
    };
    let _ = session.close().wait();
    let Some(ack) = answer else {
        return Err(BridgeError::NoAnswer {
            vessel: a.vessel.clone(),
            timeout_s: timeout.as_secs_f64(),
        });
    };
    println!("{ack}");
    if ack["accepted"] == true {
        Ok(())
    } else {
        Err(BridgeError::Refused {
            vessel: a.vessel.clone(),
            reason: ack["reason"].as_str().unwrap_or("").to_owned(),
        })
    }
}

/// Runs `asv-shore`.
pub fn run(args: &ShoreArgs) -> Result<(), BridgeError> {
    match &args.command {
        ShoreCommand::Watch(a) => watch(a),
        ShoreCommand::Ctl(a) => ctl(a),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn words(s: &str) -> Vec<String> {
        s.split_whitespace().map(str::to_owned).collect()
    }

    #[test]
    fn command_line_requests() {
        let b = |s: &str| request_body(&words(s)).ok();
        assert_eq!(b("estop"), Some(json!({"mode": "estop"})));
        assert_eq!(b("mode hold"), Some(json!({"mode": "hold"})));
        assert_eq!(b("law stsmc"), Some(json!({"law": "stsmc"})));
        assert_eq!(
            b("station 1 2 0.5"),
            Some(json!({"reference": "station", "x": 1.0, "y": 2.0, "psi": 0.5}))
        );
        assert_eq!(
            b("gains k1.surge=2"),
            Some(json!({"gains": {"k1.surge": 2.0}}))
        );
        for bad in [
            "",
            "fly",
            "station 1 2",
            "station a b c",
            "gains",
            "gains k1",
        ] {
            assert!(request_body(&words(bad)).is_err(), "{bad}");
        }
        // Every body the shore builds is one the vessel parses.
        for ok in [
            "estop",
            "law stsmc",
            "paper",
            "station 1 2 0.5",
            "gains k1.surge=2",
        ] {
            let body = request_body(&words(ok)).expect("body").to_string();
            assert!(
                asv_shared::operator::json::any_request(body.as_bytes()).is_ok(),
                "{ok}: {body}"
            );
        }
    }
}
