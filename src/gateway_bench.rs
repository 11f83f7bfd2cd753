//! `asv bench gateway`: what the network gateway costs the control loop. Rounds alternate a
//! quiet phase (gateway up, no clients) with a loaded one (HTTP keep-alive clients on
//! `/api/status` and `/metrics` plus Foxglove WebSocket clients on every channel), each a real
//! controller and plant in real time; the report gives each phase's deadline misses and wake
//! jitter, the loaded/quiet ratios (median over rounds), the gateway's request rate and latency,
//! the WebSocket message rate and the gateway's CPU share. Loopback only; every client stops
//! with its phase (and after a hard time bound).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::process::{Child, Command};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use asv_shared::DaemonError;
use asv_shared::cli::ConfigArgs;
use serde::Serialize;

use crate::bench::{check_phase, emit, loop_phase, median};
use crate::launcher::{gateway_addresses, spawn_ready, terminate};
use crate::log::Percentiles;

#[derive(Debug, Clone, clap::Args)]
pub struct GatewayBenchArgs {
    /// Scenario config of the loop (its rate and real-time settings)
    #[command(flatten)]
    pub config: ConfigArgs,
    /// Length of each phase (s)
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub phase: f64,
    /// Quiet/loaded pairs
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub rounds: u32,
    /// Concurrent HTTP keep-alive connections in a loaded phase
    #[arg(long, default_value_t = 200, value_name = "N")]
    pub connections: usize,
    /// Foxglove WebSocket clients in a loaded phase
    #[arg(long, default_value_t = 8, value_name = "N")]
    pub ws_clients: usize,
    /// Nice value of the load generator's threads (0–19). They stand in for clients on other
    /// computers of the vessel's network; the default 19 keeps them from competing with the
    /// loop on this machine's cores, 0 makes them compete as local processes would
    #[arg(long, default_value_t = 19, value_parser = clap::value_parser!(i32).range(0..=19), value_name = "N")]
    pub client_nice: i32,
    /// Print one JSON object
    #[arg(long)]
    pub json: bool,
}

/// The loop's figures in one phase.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct LoopFigures {
    pub deadline_misses: u64,
    pub ticks: usize,
    pub wake_jitter_p99_us: f64,
    pub state_to_command_p99_us: f64,
}

/// The load side of a loaded phase.
#[derive(Debug, Clone, Serialize)]
pub struct LoadFigures {
    pub http_requests_per_s: f64,
    pub http_errors: u64,
    pub http_latency_us: Percentiles,
    pub ws_messages_per_s: f64,
    /// Gateway CPU time over the phase's wall time (1.0 = one core).
    pub gateway_cpu_fraction: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct Round {
    pub quiet: LoopFigures,
    pub quiet_gateway_cpu_fraction: f64,
    pub loaded: LoopFigures,
    pub load: LoadFigures,
}

#[derive(Debug, Clone, Serialize)]
pub struct GatewayReport {
    pub rate_hz: f64,
    pub phase_s: f64,
    pub connections: usize,
    pub ws_clients: usize,
    /// Nice value of the load generator's threads.
    pub client_nice: i32,
    pub rounds: Vec<Round>,
    /// Medians over the rounds of loaded / quiet.
    pub median_wake_p99_ratio: f64,
    pub median_deadline_miss_difference: f64,
    pub median_http_requests_per_s: f64,
    pub median_http_p99_us: f64,
    pub median_ws_messages_per_s: f64,
    pub median_gateway_cpu_fraction_quiet: f64,
    pub median_gateway_cpu_fraction_loaded: f64,
}

/// CPU seconds (user + system) a process used so far, from /proc.
fn process_cpu_s(pid: u32) -> f64 {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return 0.0;
    };
    // Fields after the parenthesised command name: state is field 3, utime 14, stime 15.
    let Some((_, rest)) = stat.rsplit_once(')') else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok()).unwrap_or(0.0);
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    (ticks(11) + ticks(12)) / hz
}

/// One HTTP/1.1 keep-alive connection asking `paths` in turn until `stop`; latencies in µs and
/// the number of failed requests (a failure reconnects).
fn http_client(
    addr: SocketAddr,
    paths: &[&str],
    stop: &AtomicBool,
    hard: Instant,
) -> (Vec<f64>, u64) {
    let mut latencies = Vec::new();
    let mut errors = 0;
    let mut conn: Option<(TcpStream, BufReader<TcpStream>)> = None;
    let mut i = 0;
    while !stop.load(Ordering::Relaxed) && Instant::now() < hard {
        if conn.is_none() {
            conn = TcpStream::connect_timeout(&addr, Duration::from_secs(5))
                .and_then(|s| {
                    s.set_read_timeout(Some(Duration::from_secs(5)))?;
                    s.set_nodelay(true)?;
                    Ok((s.try_clone()?, BufReader::new(s)))
                })
                .ok();
            if conn.is_none() {
                errors += 1;
                std::thread::sleep(Duration::from_millis(10)); // back-off before reconnecting
                continue;
            }
        }
        let Some((w, r)) = conn.as_mut() else {
            continue;
        };
        let path = paths[i % paths.len()];
        i += 1;
        let t = Instant::now();
        match http_get(w, r, addr, path) {
            Ok(200) => latencies.push(t.elapsed().as_secs_f64() * 1e6),
            _ => {
                errors += 1;
                conn = None;
            }
        }
    }
    (latencies, errors)
}

/// One GET on a kept-alive connection; the status code (the body is read and dropped).
fn http_get(
    w: &mut TcpStream,
    r: &mut BufReader<TcpStream>,
    addr: SocketAddr,
    path: &str,
) -> std::io::Result<u16> {
    write!(w, "GET {path} HTTP/1.1\r\nHost: {addr}\r\n\r\n")?;
    let mut line = String::new();
    r.read_line(&mut line)?;
    let code = line
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let mut length = 0usize;
    for _ in 0..64 {
        line.clear();
        r.read_line(&mut line)?;
        if line == "\r\n" || line.is_empty() {
            break;
        }
        if let Some((k, v)) = line.split_once(':')
            && k.eq_ignore_ascii_case("content-length")
        {
            length = v.trim().parse().unwrap_or(0);
        }
    }
    std::io::copy(&mut r.by_ref().take(length as u64), &mut std::io::sink())?;
    Ok(code)
}

/// A Foxglove WebSocket client on a plain TCP socket (RFC 6455, unfragmented server frames):
/// subscribes to every advertised channel and counts message-data frames until `stop`.
fn ws_client(addr: SocketAddr, stop: &AtomicBool, hard: Instant) -> u64 {
    let Ok(mut c) = FoxgloveClient::connect(addr) else {
        return 0;
    };
    let mut count = 0;
    let mut next_id = 1u32;
    while !stop.load(Ordering::Relaxed) && Instant::now() < hard {
        let Ok((op, payload)) = c.frame() else {
            break;
        };
        match op {
            1 => {
                let Ok(v) = serde_json::from_slice::<serde_json::Value>(&payload) else {
                    continue;
                };
                if v["op"] != "advertise" {
                    continue;
                }
                let subs: Vec<_> = v["channels"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter_map(|ch| ch["id"].as_u64())
                    .map(|channel| {
                        next_id += 1;
                        serde_json::json!({"id": next_id, "channelId": channel})
                    })
                    .collect();
                let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                if c.send_text(&msg.to_string()).is_err() {
                    break;
                }
            }
            2 if payload.first() == Some(&1) => count += 1,
            _ => {}
        }
    }
    count
}

/// A minimal Foxglove WebSocket client (the protocol as published; independent of the SDK the
/// gateway serves with).
pub struct FoxgloveClient {
    reader: BufReader<TcpStream>,
    writer: TcpStream,
    /// The server's handshake answer (status line and headers).
    pub handshake: String,
}

impl FoxgloveClient {
    pub fn connect(addr: SocketAddr) -> std::io::Result<Self> {
        let s = TcpStream::connect_timeout(&addr, Duration::from_secs(5))?;
        s.set_read_timeout(Some(Duration::from_secs(5)))?;
        let mut writer = s.try_clone()?;
        write!(
            writer,
            "GET / HTTP/1.1\r\nHost: {addr}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
             Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
             Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        )?;
        let mut reader = BufReader::new(s);
        let mut handshake = String::new();
        for _ in 0..64 {
            let mut line = String::new();
            reader.read_line(&mut line)?;
            if line == "\r\n" || line.is_empty() {
                break;
            }
            handshake.push_str(&line);
        }
        if !handshake.starts_with("HTTP/1.1 101") {
            return Err(std::io::Error::other(format!(
                "WebSocket upgrade refused: {handshake}"
            )));
        }
        Ok(Self {
            reader,
            writer,
            handshake,
        })
    }

    /// The next server frame: opcode and payload (at most 16 MiB).
    pub fn frame(&mut self) -> std::io::Result<(u8, Vec<u8>)> {
        let mut h = [0u8; 2];
        self.reader.read_exact(&mut h)?;
        let len = match h[1] & 0x7f {
            126 => {
                let mut b = [0u8; 2];
                self.reader.read_exact(&mut b)?;
                u64::from(u16::from_be_bytes(b))
            }
            127 => {
                let mut b = [0u8; 8];
                self.reader.read_exact(&mut b)?;
                u64::from_be_bytes(b)
            }
            n => u64::from(n),
        };
        if len >= 16 << 20 {
            return Err(std::io::Error::other(format!("a frame of {len} bytes")));
        }
        let mut payload = vec![0u8; len as usize];
        self.reader.read_exact(&mut payload)?;
        Ok((h[0] & 0x0f, payload))
    }

    /// Sends a text frame (masked, as a client must; the zero mask leaves the bytes as they are).
    pub fn send_text(&mut self, text: &str) -> std::io::Result<()> {
        let n = text.len();
        let mut f = vec![0x81u8];
        if n < 126 {
            f.push(0x80 | n as u8);
        } else if n <= usize::from(u16::MAX) {
            f.push(0x80 | 126);
            f.extend_from_slice(&(n as u16).to_be_bytes());
        } else {
            f.push(0x80 | 127);
            f.extend_from_slice(&(n as u64).to_be_bytes());
        }
        f.extend_from_slice(&[0; 4]);
        f.extend_from_slice(text.as_bytes());
        self.writer.write_all(&f)
    }
}

pub(crate) fn loop_figures(a: &crate::log::LoopAnalysis) -> LoopFigures {
    LoopFigures {
        deadline_misses: a.deadline_misses,
        ticks: a.ticks,
        wake_jitter_p99_us: a.wake_jitter_us.p99,
        state_to_command_p99_us: a.state_to_command_us.p99,
    }
}

/// Starts the gateway of `instance` on free loopback ports with rate limits high enough for the
/// load (all its clients share one address).
fn start_gateway(
    exe: &Path,
    instance: &str,
    dir: &Path,
) -> Result<(Child, SocketAddr, SocketAddr), DaemonError> {
    let cfg = dir.join("gateway-bench.toml");
    std::fs::write(
        &cfg,
        "[gateway]\nrate_limit_per_s = 100000.0\nrate_limit_burst = 100000\n",
    )
    .map_err(|e| DaemonError::io(format!("writing {}", cfg.display()), e))?;
    let mut cmd = Command::new(exe.with_file_name("asv-gateway"));
    cmd.arg("--config")
        .arg(&cfg)
        .args(["--instance", instance])
        .args([
            "--gateway-listen",
            "127.0.0.1:0",
            "--foxglove-listen",
            "127.0.0.1:0",
        ]);
    let (mut child, detail) = spawn_ready(cmd, "gateway")?;
    match gateway_addresses(&detail) {
        Some((http, ws)) => Ok((child, http, ws)),
        None => {
            terminate(&mut child, "gateway", Duration::from_secs(5));
            Err(DaemonError::Usage(format!(
                "the gateway's READY line names no addresses: {detail:?}"
            )))
        }
    }
}

/// One loaded phase: the loop runs while the clients load the gateway.
fn loaded_phase(
    args: &GatewayBenchArgs,
    exe: &Path,
    instance: &str,
    gateway: &Child,
    http: SocketAddr,
    ws: SocketAddr,
) -> Result<(LoopFigures, LoadFigures), DaemonError> {
    let stop = AtomicBool::new(false);
    let hard = Instant::now() + Duration::from_secs_f64(args.phase + 60.0);
    let cpu0 = process_cpu_s(gateway.id());
    let t0 = Instant::now();
    let (analysis, http_results, ws_counts) = std::thread::scope(|s| {
        let stop = &stop;
        let nice = args.client_nice;
        let https: Vec<_> = (0..args.connections)
            .map(|_| {
                s.spawn(move || {
                    let _ = asv_shared::timing::set_nice(nice);
                    http_client(http, &["/api/status", "/metrics"], stop, hard)
                })
            })
            .collect();
        let wss: Vec<_> = (0..args.ws_clients)
            .map(|_| {
                s.spawn(move || {
                    let _ = asv_shared::timing::set_nice(nice);
                    ws_client(ws, stop, hard)
                })
            })
            .collect();
        let analysis = loop_phase(exe, &args.config, instance, args.phase);
        stop.store(true, Ordering::Relaxed);
        let http_results: Vec<_> = https.into_iter().filter_map(|h| h.join().ok()).collect();
        let ws_counts: Vec<u64> = wss.into_iter().filter_map(|h| h.join().ok()).collect();
        (analysis, http_results, ws_counts)
    });
    let wall = t0.elapsed().as_secs_f64();
    let cpu = process_cpu_s(gateway.id()) - cpu0;
    let (a, _) = analysis?;
    let mut latencies: Vec<f64> = Vec::new();
    let mut errors = 0;
    for (l, e) in http_results {
        latencies.extend(l);
        errors += e;
    }
    let requests = latencies.len() as f64;
    Ok((
        loop_figures(&a),
        LoadFigures {
            http_requests_per_s: requests / wall,
            http_errors: errors,
            http_latency_us: Percentiles::of(&mut latencies),
            ws_messages_per_s: ws_counts.iter().sum::<u64>() as f64 / wall,
            gateway_cpu_fraction: cpu / wall,
        },
    ))
}

/// Runs `asv bench gateway`.
pub fn run(args: &GatewayBenchArgs) -> Result<(), DaemonError> {
    let cfg = args.config.load()?;
    check_phase(args.phase)?;
    if !(1..=100).contains(&args.rounds) || args.connections > 10_000 || args.ws_clients > 1000 {
        return Err(DaemonError::Usage(
            "--rounds 1–100, --connections at most 10000, --ws-clients at most 1000".into(),
        ));
    }
    asv_shared::timing::install_stop_handler();
    let exe =
        std::env::current_exe().map_err(|e| DaemonError::io("locating the asv executable", e))?;
    let dir = std::env::temp_dir().join(format!("asv-bench-gateway-{}", std::process::id()));
    std::fs::create_dir_all(&dir)
        .map_err(|e| DaemonError::io(format!("creating {}", dir.display()), e))?;
    let instance = format!("bench-gw-{}", std::process::id());
    let (mut gateway, http, ws) = start_gateway(&exe, &instance, &dir)?;
    let mut rounds = Vec::new();
    let result = (|| {
        for round in 1..=args.rounds {
            tracing::info!("round {round}: quiet phase, {} s", args.phase);
            let cpu0 = process_cpu_s(gateway.id());
            let t0 = Instant::now();
            let (quiet, _) = loop_phase(&exe, &args.config, &instance, args.phase)?;
            let quiet_cpu = (process_cpu_s(gateway.id()) - cpu0) / t0.elapsed().as_secs_f64();
            tracing::info!(
                "round {round}: loaded phase, {} HTTP connections and {} WebSocket clients",
                args.connections,
                args.ws_clients
            );
            let (loaded, load) = loaded_phase(args, &exe, &instance, &gateway, http, ws)?;
            rounds.push(Round {
                quiet: loop_figures(&quiet),
                quiet_gateway_cpu_fraction: quiet_cpu,
                loaded,
                load,
            });
        }
        Ok::<(), DaemonError>(())
    })();
    terminate(&mut gateway, "gateway", Duration::from_secs(5));
    let _ = std::fs::remove_dir_all(&dir);
    result?;
    let of = |f: &dyn Fn(&Round) -> f64| median(rounds.iter().map(f).collect());
    let report = GatewayReport {
        rate_hz: cfg.rates.control_hz,
        phase_s: args.phase,
        connections: args.connections,
        ws_clients: args.ws_clients,
        client_nice: args.client_nice,
        median_wake_p99_ratio: of(&|r| r.loaded.wake_jitter_p99_us / r.quiet.wake_jitter_p99_us),
        median_deadline_miss_difference: of(&|r| {
            r.loaded.deadline_misses as f64 - r.quiet.deadline_misses as f64
        }),
        median_http_requests_per_s: of(&|r| r.load.http_requests_per_s),
        median_http_p99_us: of(&|r| r.load.http_latency_us.p99),
        median_ws_messages_per_s: of(&|r| r.load.ws_messages_per_s),
        median_gateway_cpu_fraction_quiet: of(&|r| r.quiet_gateway_cpu_fraction),
        median_gateway_cpu_fraction_loaded: of(&|r| r.load.gateway_cpu_fraction),
        rounds,
    };
    emit(&report, args.json, print_report)
}

fn print_report(r: &GatewayReport) {
    println!(
        "gateway under load: {} HTTP keep-alive connections + {} WebSocket clients (nice {}), {} s phases at {} Hz\n",
        r.connections, r.ws_clients, r.client_nice, r.phase_s, r.rate_hz
    );
    println!(
        "| round | misses quiet | misses loaded | wake p99 quiet (µs) | wake p99 loaded (µs) | HTTP req/s | HTTP p99 (µs) | errors | WS msg/s | gateway CPU quiet / loaded |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for (i, x) in r.rounds.iter().enumerate() {
        println!(
            "| {} | {} | {} | {:.0} | {:.0} | {:.0} | {:.0} | {} | {:.0} | {:.1} % / {:.1} % |",
            i + 1,
            x.quiet.deadline_misses,
            x.loaded.deadline_misses,
            x.quiet.wake_jitter_p99_us,
            x.loaded.wake_jitter_p99_us,
            x.load.http_requests_per_s,
            x.load.http_latency_us.p99,
            x.load.http_errors,
            x.load.ws_messages_per_s,
            100.0 * x.quiet_gateway_cpu_fraction,
            100.0 * x.load.gateway_cpu_fraction
        );
    }
    println!(
        "\nmedians: wake p99 loaded/quiet {:.2}, deadline misses loaded − quiet {:.0}, {:.0} req/s (p99 {:.0} µs), {:.0} WS msg/s, gateway CPU {:.1} % quiet / {:.1} % loaded",
        r.median_wake_p99_ratio,
        r.median_deadline_miss_difference,
        r.median_http_requests_per_s,
        r.median_http_p99_us,
        r.median_ws_messages_per_s,
        100.0 * r.median_gateway_cpu_fraction_quiet,
        100.0 * r.median_gateway_cpu_fraction_loaded
    );
}
