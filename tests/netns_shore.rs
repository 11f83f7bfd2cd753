//! The shore link's acceptance across two network namespaces joined by a veth pair (issue 15).
//! The vessel — `asv run --shore ENDPOINT` — runs in namespace A, the shore — `asv shore watch
//! --record`, `asv shore ctl` — in namespace B. The link is limited to 256 kbit/s with tbf, taken
//! down for a 10 s partition, or run through the test's own UDP relay (in B) that delays every
//! datagram by 100 ms and drops a seeded 5 %. What the shore received is read from its MCAP
//! (arrival wall time per message); what the vessel did, from the recorder's MCAP and the run's
//! summary. Needs root; a machine without namespaces skips, saying so. Every wait is bounded.

mod common;

use std::collections::VecDeque;
use std::fs::File;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use asv_recorder::reader::{Payload, read_log, scan};
use asv_shared::messages::{Event, PlantMode, VesselState};
use asv_shared::operator::RequestKind;
use asv_shared::timing::wall_ns;
use common::netns::{ADDR, Netns, Proc, Side};
use common::{Probe, TempDir, instance, the_log_in};
use serde_json::Value;

const TOKEN: &str = "netns-shore-token-0123456789";
/// The bridge's port: each vessel has a namespace of its own, so every test uses the same.
const PORT: u16 = 7447;
/// `shore.state_hz` of the default config.
const STATE_HZ: f64 = 10.0;
/// The control period of the default config (100 Hz).
const PERIOD_NS: u64 = 10_000_000;
/// The bandwidth limit of every test (kbit/s, each way).
const RATE_KBIT: u32 = 256;
/// Longest wait for the link to come up or a shore to see something.
const WAIT: Duration = Duration::from_secs(30);

/// `asv run --shore ENDPOINT` in namespace A, until stopped, commands enabled by the token.
struct Vessel {
    run: Proc,
    out: TempDir,
    inst: String,
}

fn vessel(net: &Netns, test: &str, proto: &str) -> Vessel {
    let endpoint = format!("{proto}/{}:{PORT}", ADDR[0]);
    vessel_with(net, test, &["--shore", &endpoint])
}

/// The same vessel without the bridge: the baseline a bridged run's loop is compared with.
fn vessel_without_bridge(net: &Netns, test: &str) -> Vessel {
    vessel_with(net, test, &[])
}

fn vessel_with(net: &Netns, test: &str, extra: &[&str]) -> Vessel {
    let inst = instance(test);
    let out = TempDir::new(&format!("{test}-vessel"));
    let mut cmd = net.command(Side::A, common::asv());
    cmd.args(["run", "--duration", "0", "--no-gateway", "--json"])
        .args(extra)
        .args(["--instance", &inst, "--out"])
        .arg(out.path())
        .env("ASV_GATEWAY_TOKEN", TOKEN);
    let run = Proc::spawn(&format!("vessel {test}"), cmd);
    Vessel { run, out, inst }
}

impl Vessel {
    /// SIGTERM; the run must end cleanly. Its summary (`asv run --json`) and recorder log.
    fn stop(self) -> (Value, asv_recorder::reader::Log) {
        let summary = self.run.stop_run();
        let log = read_log(&the_log_in(self.out.path())).expect("the vessel's log reads");
        (summary, log)
    }
}

/// `asv shore watch --json --record DIR --connect ENDPOINT` in namespace B.
fn shore(net: &Netns, test: &str, connect: &str, record: &Path) -> Proc {
    let mut cmd = net.command(Side::B, common::asv());
    cmd.args([
        "shore",
        "watch",
        "--json",
        "--window",
        "2",
        "--connect",
        connect,
    ])
    .arg("--record")
    .arg(record);
    Proc::spawn(&format!("shore {test}"), cmd)
}

/// The vessel's row of one table line of `asv shore watch --json`, if it has one.
fn row(line: &str, vessel: &str) -> Option<Value> {
    let v: Value = serde_json::from_str(line).ok()?;
    v["vessels"]
        .as_array()?
        .iter()
        .find(|r| r["vessel"] == vessel)
        .cloned()
}

/// Waits until the shore's table shows states of `vessel`; the wall time it saw them.
fn first_states(shore: &mut Proc, vessel: &str) -> u64 {
    shore
        .line_where(WAIT, |l| {
            row(l, vessel).is_some_and(|r| r["states_in_window"].as_u64() > Some(0))
        })
        .unwrap_or_else(|| panic!("the shore saw no state of {vessel} within {WAIT:?}"));
    wall_ns()
}

/// What the shore recorded, in file order: (arrival wall ns, message).
fn recorded(dir: &Path) -> Vec<(u64, Payload)> {
    let path = the_log_in(dir);
    let file = File::open(&path).expect("open the shore's log");
    let mut got = Vec::new();
    scan(file, &path, |m| {
        got.push((m.log_time_ns, m.payload));
        Ok(())
    })
    .expect("the shore's MCAP reads");
    got
}

fn states(log: &[(u64, Payload)]) -> Vec<(u64, VesselState)> {
    log.iter()
        .filter_map(|(t, p)| match p {
            Payload::State(s) => Some((*t, *s)),
            _ => None,
        })
        .collect()
}

/// States that arrived in `[from, from + secs)` over what `STATE_HZ` gives in that time.
fn rate_fraction(states: &[(u64, VesselState)], from: u64, secs: f64) -> f64 {
    let to = from + (secs * 1e9) as u64;
    let n = states
        .iter()
        .filter(|(t, _)| (from..to).contains(t))
        .count();
    n as f64 / (STATE_HZ * secs)
}

/// Nearest-rank percentile `q` (0–1) of `xs` (sorted here).
fn percentile(xs: &mut [f64], q: f64) -> f64 {
    xs.sort_by(f64::total_cmp);
    let rank = ((q * xs.len() as f64).ceil() as usize).clamp(1, xs.len());
    xs[rank - 1]
}

/// The plant's deadline misses and wake jitter from the run's summary.
fn loop_figures(summary: &Value) -> (u64, Value) {
    let stats = &summary["stats"];
    let misses = stats["deadline_misses"]
        .as_u64()
        .unwrap_or_else(|| panic!("no deadline_misses in {summary}"));
    (misses, stats["wake_jitter_us"].clone())
}

/// Ticks the run's summary covers.
fn ticks(summary: &Value) -> f64 {
    summary["stats"]["duration_s"]
        .as_f64()
        .unwrap_or_else(|| panic!("no duration_s in {summary}"))
        * 1e9
        / PERIOD_NS as f64
}

/// `asv <args>` in namespace `side`, to completion: (exit code, stdout).
fn asv_in(net: &Netns, side: Side, args: &[&str], env: &[(&str, &str)]) -> (Option<i32>, String) {
    let out = net
        .command(side, common::asv())
        .args(args)
        .envs(env.iter().copied())
        .output()
        .expect("run asv in the namespace");
    eprintln!(
        "[asv {}] {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

/// A UDP relay from local clients to `upstream` and back, like a NAT: each client address gets
/// an upstream socket of its own (so a client that dials again is a new peer to the vessel),
/// each datagram waits `delay`, and a seeded fraction `loss` is dropped, both ways.
struct Relay {
    port: u16,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<RelayCounts>>,
}

/// Datagrams forwarded and dropped, toward the vessel and back.
#[derive(Debug, Default, Clone, Copy)]
struct RelayCounts {
    up: (u64, u64),
    down: (u64, u64),
}

/// splitmix64: a seeded stream of uniform numbers in [0, 1).
fn uniform(state: &mut u64) -> f64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    (z ^ (z >> 31)) as f64 / 2f64.powi(64)
}

impl Relay {
    /// Starts it in namespace `side` of `net`: clients send to 127.0.0.1:`port`.
    fn start(net: &Netns, side: Side, upstream: SocketAddr, delay: Duration, loss: f64) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let (tx, rx) = mpsc::channel();
        let thread = net.spawn_in(side, move || {
            let client = UdpSocket::bind("127.0.0.1:0").expect("bind the relay");
            let _ = tx.send(client.local_addr().expect("relay address").port());
            relay(&client, upstream, delay, loss, &flag)
        });
        let port = rx
            .recv_timeout(Duration::from_secs(10))
            .expect("the relay started");
        Self {
            port,
            stop,
            thread: Some(thread),
        }
    }

    fn finish(mut self) -> RelayCounts {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .expect("running")
            .join()
            .expect("relay thread")
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// The relay's loop, until `stop` or two minutes: every socket non-blocking, looked at every
/// millisecond.
fn relay(
    client: &UdpSocket,
    upstream: SocketAddr,
    delay: Duration,
    loss: f64,
    stop: &AtomicBool,
) -> RelayCounts {
    client.set_nonblocking(true).expect("non-blocking");
    let mut seed = 0x5EED_0015_u64;
    let mut counts = RelayCounts::default();
    // Per client: its address and its own upstream socket.
    let mut peers: Vec<(SocketAddr, UdpSocket)> = Vec::new();
    // Waiting datagrams: (due, peer index, toward the vessel, bytes), in arrival order.
    let mut queue: VecDeque<(Instant, usize, bool, Vec<u8>)> = VecDeque::new();
    let mut buf = vec![0u8; 65_536];
    let end = Instant::now() + Duration::from_secs(120);
    while !stop.load(Ordering::Relaxed) && Instant::now() < end {
        let mut arrived = Vec::new();
        while let Ok((n, from)) = client.recv_from(&mut buf) {
            let i = match peers.iter().position(|(a, _)| *a == from) {
                Some(i) => i,
                None => {
                    let up = UdpSocket::bind("0.0.0.0:0").expect("bind upstream");
                    up.connect(upstream).expect("connect upstream");
                    up.set_nonblocking(true).expect("non-blocking");
                    peers.push((from, up));
                    peers.len() - 1
                }
            };
            arrived.push((i, true, buf[..n].to_vec()));
        }
        for (i, (_, up)) in peers.iter().enumerate() {
            // A refused datagram (the vessel not listening yet) is an error here: skip it.
            while let Ok(n) = up.recv(&mut buf) {
                arrived.push((i, false, buf[..n].to_vec()));
            }
        }
        let now = Instant::now();
        for (i, toward, bytes) in arrived {
            let lane = if toward {
                &mut counts.up
            } else {
                &mut counts.down
            };
            if uniform(&mut seed) < loss {
                lane.1 += 1;
            } else {
                queue.push_back((now + delay, i, toward, bytes));
            }
        }
        while queue.front().is_some_and(|(due, ..)| *due <= now) {
            let Some((_, i, toward, bytes)) = queue.pop_front() else {
                break;
            };
            let (addr, up) = &peers[i];
            if toward {
                let _ = up.send(&bytes);
                counts.up.0 += 1;
            } else {
                let _ = client.send_to(&bytes, addr);
                counts.down.0 += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    counts
}

/// Tests that need root (scripts/test.sh runs them as root with `-- --ignored needs_root::`;
/// they fail, never skip, where they cannot do their job).
mod needs_root {
    use super::*;

    #[test]
    #[ignore = "needs root: network namespaces (ip netns)"]
    fn at_256_kbit_the_telemetry_keeps_its_rate_and_an_estop_from_shore_stops_within_a_period() {
        let net = Netns::create("at_256_kbit");
        net.limit_rate(Side::A, RATE_KBIT);
        net.limit_rate(Side::B, RATE_KBIT);
        let v = vessel(&net, "ns-rate", "tcp");
        let record = TempDir::new("ns-rate-shore");
        let endpoint = format!("tcp/{}:{PORT}", ADDR[0]);
        let mut watch = shore(&net, "ns-rate", &endpoint, record.path());
        let from = first_states(&mut watch, &v.inst) + 1_000_000_000;
        // The measurement window: 8 s of telemetry, starting a second after the first states.
        let window_s = 8.0;
        std::thread::sleep(Duration::from_secs_f64(window_s + 1.0));

        // Without the token: refused by the bridge, nothing reaches the plant.
        let ctl = |token: Option<&str>| {
            let env: Vec<(&str, &str)> =
                token.map(|t| ("ASV_SHORE_TOKEN", t)).into_iter().collect();
            let args = [
                "shore",
                "ctl",
                "--timeout",
                "10",
                "--connect",
                &endpoint,
                &v.inst,
                "estop",
            ];
            asv_in(&net, Side::B, &args, &env)
        };
        let (code, out) = ctl(None);
        assert_eq!(code, Some(1), "refused: {out}");
        let sent = Instant::now();
        let (code, out) = ctl(Some(TOKEN));
        let round_trip = sent.elapsed();
        assert_eq!(code, Some(0), "accepted: {out}");
        let ack: Value = serde_json::from_str(out.trim()).expect("ack JSON");
        assert_eq!(ack["status"]["mode"], "estop", "{ack}");
        watch
            .line_where(WAIT, |l| {
                row(l, &v.inst).is_some_and(|r| r["mode"] == "estop")
            })
            .expect("the shore sees the estop");
        let (status, _) = watch.stop(Duration::from_secs(30));
        assert!(status.success(), "the shore's watch ended cleanly");
        let (summary, log) = v.stop();

        let got = states(&recorded(record.path()));
        let fraction = rate_fraction(&got, from, window_s);
        // The one audit record is the accepted estop: the refused request never reached the plant.
        let [audit] = log.operator.as_slice() else {
            panic!("expected one audit record: {:?}", log.operator);
        };
        let audit = *audit;
        assert_eq!(
            (audit.kind, audit.accepted, audit.mode),
            (RequestKind::Mode as u32, 1, PlantMode::Estop as u32)
        );
        let estop = log
            .states
            .iter()
            .find(|s| s.tick_target_ns >= audit.recv_ns && s.mode == PlantMode::Estop as u32)
            .expect("an estop state after the request");
        assert_eq!(
            estop.tau_applied, [0.0; 3],
            "the first estop state has zero thrust"
        );
        let due = estop.tick_target_ns - audit.recv_ns;
        let published = estop.publish_ns - audit.recv_ns;
        // Every state due a period after the request: estop, zero thrust.
        for s in log
            .states
            .iter()
            .filter(|s| s.tick_target_ns >= audit.recv_ns + PERIOD_NS)
        {
            assert_eq!(
                (s.mode, s.tau_applied),
                (PlantMode::Estop as u32, [0.0; 3]),
                "state {}",
                s.seq
            );
        }
        let (misses, jitter) = loop_figures(&summary);
        eprintln!(
            "FIGURES tbf {RATE_KBIT} kbit/s: telemetry {:.1} % of {STATE_HZ} Hz over {window_s} s; \
             estop: first zero-thrust estop state due {:.2} ms and published {:.2} ms after the \
             plant received it (period {} ms); shore ctl round trip {:.0} ms; plant deadline misses \
             {misses}, wake jitter µs {jitter}",
            100.0 * fraction,
            due as f64 / 1e6,
            published as f64 / 1e6,
            PERIOD_NS / 1_000_000,
            round_trip.as_secs_f64() * 1e3,
        );
        assert!(
            fraction >= 0.9,
            "telemetry at {:.1} % of its rate",
            100.0 * fraction
        );
        // The acceptance is the loop above, as in tests/operator.rs: every state due a period or
        // more after the arrival has zero thrust. The plant applies the estop from the first
        // substep starting at or after the arrival in the period it takes it at; a request handed
        // over just after a tick's wake (stamped before that tick, seen once: first estop state
        // due 10.2 ms after) is taken at the next tick, and zero thrust then holds from the start
        // of that period — still within a period of the arrival, but reported one state later.
        assert!(due <= 2 * PERIOD_NS, "estop due {due} ns after arrival");
    }

    #[test]
    #[ignore = "needs root: network namespaces (ip netns)"]
    fn a_10_s_partition_loses_no_event_and_telemetry_resumes_within_2_s() {
        let net = Netns::create("a_10_s_partition");
        let v = vessel(&net, "ns-part", "tcp");
        // Beside it, over the same seconds, the same vessel without the bridge: the host's own
        // deadline misses and jitter, which the bridged loop's are compared with.
        let baseline = vessel_without_bridge(&net, "ns-base");
        let record = TempDir::new("ns-part-shore");
        let endpoint = format!("tcp/{}:{PORT}", ADDR[0]);
        let mut watch = shore(&net, "ns-part", &endpoint, record.path());
        first_states(&mut watch, &v.inst);
        let probe = Probe::new(&v.inst);

        // The partition: the vessel's end of the link goes down for 10 s. Operator requests made on
        // the vessel meanwhile emit events (accepted, mode changes) the shore cannot receive yet.
        let drain = |probe: &Probe| -> Vec<Event> {
            std::iter::from_fn(|| probe.events.try_recv().expect("recv")).collect()
        };
        drain(&probe);
        net.set_link(Side::A, false);
        let down = wall_ns();
        let started = Instant::now();
        let requests = [
            ["mode", "hold"],
            ["law", "stsmc"],
            ["mode", "auto"],
            ["law", "mp-stsmc"],
        ];
        for (i, words) in requests.iter().enumerate() {
            let mut args = vec!["ctl", "--instance", &v.inst];
            args.extend(words);
            let (code, out) = asv_in(&net, Side::A, &args, &[]);
            assert_eq!(code, Some(0), "{words:?}: {out}");
            // Spread over the partition.
            let at = Duration::from_secs(2 * (i as u64 + 1));
            std::thread::sleep(at.saturating_sub(started.elapsed()));
        }
        std::thread::sleep(Duration::from_secs(10).saturating_sub(started.elapsed()));
        let during = drain(&probe);
        net.set_link(Side::A, true);
        let up = wall_ns();
        assert!(
            during.len() >= requests.len(),
            "events during the partition: {during:?}"
        );
        let last = during.last().expect("events").text().to_owned();
        watch
            .line_where(WAIT, |l| {
                row(l, &v.inst).is_some_and(|r| {
                    r["event_texts"]
                        .as_array()
                        .is_some_and(|t| t.iter().any(|e| e["text"] == last.as_str()))
                })
            })
            .unwrap_or_else(|| panic!("the shore never received {last:?}"));
        let (status, shore_out) = watch.stop(Duration::from_secs(30));
        assert!(status.success(), "the shore's watch ended cleanly");
        let table = shore_out.lines().last().unwrap_or_default().to_owned();
        let v_name = v.inst.clone();
        let (summary, _) = v.stop();
        let (base_summary, _) = baseline.stop();

        let log = recorded(record.path());
        let got = states(&log);
        // The link was really down: nothing arrived from half a second into it until it came back.
        let in_partition = got
            .iter()
            .filter(|(t, _)| (down + 500_000_000..up).contains(t))
            .count();
        assert_eq!(in_partition, 0, "states arrived during the partition");
        let resumed = got
            .iter()
            .find(|(t, _)| *t > up)
            .map(|(t, _)| (t - up) as f64 / 1e9)
            .expect("telemetry after the partition");
        // Every event of the partition, in order, each once.
        let events: Vec<Event> = log
            .iter()
            .filter_map(|(_, p)| match p {
                Payload::Event(e) => Some(*e),
                _ => None,
            })
            .collect();
        let key = |e: &Event| (e.source, e.seq);
        let mut seen = std::collections::HashSet::new();
        assert!(
            events.iter().all(|e| seen.insert(key(e))),
            "an event twice: {events:?}"
        );
        let positions: Vec<usize> = during
            .iter()
            .map(|d| {
                events
                    .iter()
                    .position(|e| key(e) == key(d))
                    .unwrap_or_else(|| {
                        let list = |es: &[Event]| -> Vec<String> {
                            es.iter()
                                .map(|e| format!("{}/{} {}: {}", e.source, e.seq, e.code, e.text()))
                                .collect()
                        };
                        panic!(
                            "event lost: {} {:?}\nduring: {:#?}\nshore: {:#?}\nits table: {table}",
                            d.seq,
                            d.text(),
                            list(&during),
                            list(&events)
                        )
                    })
            })
            .collect();
        // In order: each sender numbers its events, and the shore has each sender's in that order
        // (the probe's interleaving of two senders is not an order to compare with).
        for source in during.iter().map(|e| e.source) {
            let theirs: Vec<usize> = during
                .iter()
                .zip(&positions)
                .filter(|(e, _)| e.source == source)
                .map(|(_, p)| *p)
                .collect();
            assert!(
                theirs.windows(2).all(|w| w[0] < w[1]),
                "source {source} out of order: {theirs:?}"
            );
        }
        // Nothing skipped on shore: every bridge number up to the last was taken.
        let row = row(&table, &v_name).expect("the vessel in the last table");
        assert_eq!(row["events"], row["events_last"], "{row}");
        let (misses, jitter) = loop_figures(&summary);
        let (base_misses, base_jitter) = loop_figures(&base_summary);
        let p99 = |j: &Value| j["p99"].as_f64().unwrap_or_else(|| panic!("no p99 in {j}"));
        eprintln!(
            "FIGURES 10 s partition: {} events during it, all delivered in order; telemetry resumed \
             {resumed:.2} s after link up; plant deadline misses {misses} with the bridge vs \
             {base_misses} without it beside it, wake jitter p99 {:.0} vs {:.0} µs \
             (with: {jitter}; without: {base_jitter})",
            during.len(),
            p99(&jitter),
            p99(&base_jitter),
        );
        assert!(
            resumed <= 2.0,
            "telemetry resumed {resumed:.2} s after the link"
        );
        // The loop is not held up by the partition. A plant waiting on the bridge would miss most
        // ticks and wake late by whole periods; the host's own noise is what the run beside it
        // shows (on a loaded 2-core host, up to 46 misses of about 2,000 ticks). The figures above
        // are the measurement; the bounds catch a loop the bridge holds up (most ticks missed,
        // wakes a period late) and leave room for a stall that hits one vessel and not the other.
        let ticks = ticks(&summary);
        assert!(
            (misses as f64) <= base_misses as f64 + 0.03 * ticks,
            "{misses} deadline misses with the bridge against {base_misses} without, {ticks:.0} ticks"
        );
        assert!(
            p99(&jitter) <= 2.0 * p99(&base_jitter) + 0.5 * PERIOD_NS as f64 / 1e3,
            "wake jitter p99 {jitter} with the bridge against {base_jitter} without"
        );
    }

    #[test]
    #[ignore = "needs root: network namespaces (ip netns)"]
    fn with_100_ms_delay_and_5_percent_loss_the_telemetry_keeps_its_rate() {
        let net = Netns::create("with_100_ms_delay");
        net.limit_rate(Side::A, RATE_KBIT);
        net.limit_rate(Side::B, RATE_KBIT);
        let v = vessel(&net, "ns-lossy", "udp");
        let upstream: SocketAddr = format!("{}:{PORT}", ADDR[0]).parse().expect("address");
        let relay = Relay::start(&net, Side::B, upstream, Duration::from_millis(100), 0.05);
        let record = TempDir::new("ns-lossy-shore");
        let connect = format!("udp/127.0.0.1:{}", relay.port);
        let mut watch = shore(&net, "ns-lossy", &connect, record.path());
        let from = first_states(&mut watch, &v.inst) + 1_000_000_000;
        let window_s = 8.0;
        std::thread::sleep(Duration::from_secs_f64(window_s + 1.5));
        let (status, _) = watch.stop(Duration::from_secs(30));
        assert!(status.success(), "the shore's watch ended cleanly");
        let RelayCounts {
            up: (up_fwd, up_drop),
            down: (down_fwd, down_drop),
        } = relay.finish();
        let (summary, _) = v.stop();

        let got = states(&recorded(record.path()));
        let fraction = rate_fraction(&got, from, window_s);
        // Vessel → shore latency: arrival on shore against the plant's publish (one host clock).
        let to = from + (window_s * 1e9) as u64;
        let mut latency_ms: Vec<f64> = got
            .iter()
            .filter(|(t, _)| (from..to).contains(t))
            .map(|(t, s)| (*t as f64 - s.publish_wall_ns as f64) / 1e6)
            .collect();
        assert!(!latency_ms.is_empty(), "no states in the window");
        let p50 = percentile(&mut latency_ms, 0.5);
        let p99 = percentile(&mut latency_ms, 0.99);
        let (misses, _) = loop_figures(&summary);
        eprintln!(
            "FIGURES relay 100 ms each way, 5 % loss, tbf {RATE_KBIT} kbit/s, Zenoh over UDP: \
             telemetry {:.1} % of {STATE_HZ} Hz over {window_s} s; vessel→shore latency p50 \
             {p50:.1} ms, p99 {p99:.1} ms ({} states); relay to vessel {up_fwd} forwarded / \
             {up_drop} dropped, to shore {down_fwd} / {down_drop}; plant deadline misses {misses}",
            100.0 * fraction,
            latency_ms.len(),
        );
        assert!(
            fraction >= 0.9,
            "telemetry at {:.1} % of its rate",
            100.0 * fraction
        );
        // The relay was in the path: nothing arrives sooner than its delay.
        assert!(p50 >= 100.0, "p50 {p50:.1} ms is below the relay's delay");
        // And adds little to it (measured p50 102 ms, p99 102–108 ms): telemetry held back by
        // batching, a queue that grows or retransmission stalls push these far out.
        assert!(
            p50 <= 150.0,
            "p50 {p50:.1} ms: more than 50 ms beyond the relay's delay"
        );
        assert!(p99 <= 400.0, "p99 {p99:.1} ms: telemetry is held back");
        // It dropped about 5 % (few datagrams go toward the vessel: count both ways).
        let (sent, dropped) = (up_fwd + down_fwd + up_drop + down_drop, up_drop + down_drop);
        assert!(
            dropped > 0 && dropped * 5 < sent,
            "{dropped} of {sent} dropped"
        );
    }
}
