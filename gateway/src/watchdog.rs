//! The gateway's readiness and watchdog pings (sd_notify). They prove the whole gateway answers,
//! not one thread of it: each round, over loopback, the HTTP server must answer a request and
//! the Foxglove server must complete a WebSocket handshake, and the bus thread must have run
//! its loop within [`BUS_STALE`]. A round that fails sends no ping, so a gateway whose HTTP or
//! WebSocket server hangs while the rest runs is killed and restarted by its supervisor
//! (`asv run` or systemd) like one that hangs whole.
//!
//! Without a watchdog (no `WATCHDOG_USEC`) the thread announces readiness at the first round
//! that passes and stops probing.

use std::io::{Read, Write};
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, TcpStream};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::Duration;

use asv_shared::notify::Heartbeat;
use asv_shared::timing::mono_ns;
use tracing::{info, warn};

/// The bus thread counts as hung when its loop has not run for this long (it waits at most
/// 20 ms per iteration).
pub const BUS_STALE: Duration = Duration::from_secs(1);
/// Rounds without a watchdog, until the first passes.
const READY_ROUND: Duration = Duration::from_millis(50);
/// Longest wait for one server's answer.
const ANSWER_TIMEOUT: Duration = Duration::from_millis(500);
/// A gateway not ready after this long says why (once), then keeps trying.
const NOT_READY_WARN: Duration = Duration::from_secs(5);

/// When the bus thread last ran its loop (CLOCK_MONOTONIC ns; 0 = not yet).
#[derive(Debug, Default)]
pub struct BusAlive(AtomicU64);

impl BusAlive {
    pub fn mark(&self, now_ns: u64) {
        self.0.store(now_ns, Ordering::Relaxed);
    }
    fn fresh(&self, now_ns: u64) -> bool {
        let at = self.0.load(Ordering::Relaxed);
        at != 0 && now_ns.saturating_sub(at) < BUS_STALE.as_nanos() as u64
    }
}

/// What failed in a round.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Failed {
    Bus,
    Http,
    WebSocket,
}

impl Failed {
    fn what(self) -> &'static str {
        match self {
            Self::Bus => "the bus thread has not run its loop for 1 s",
            Self::Http => "the HTTP server does not answer",
            Self::WebSocket => "the Foxglove WebSocket server does not complete a handshake",
        }
    }
}

/// The addresses to probe.
#[derive(Debug, Clone, Copy)]
pub struct Servers {
    pub http: SocketAddr,
    pub foxglove: SocketAddr,
}

/// Runs until `stop` is closed; then tells the supervisor the gateway is stopping.
pub fn run(heartbeat: &Heartbeat, servers: Servers, bus: &BusAlive, stop: &Receiver<()>) {
    let round = heartbeat
        .ping_interval_ns()
        .map_or(READY_ROUND, Duration::from_nanos);
    let mut failing: Option<Failed> = None;
    let mut ready = false;
    let started = mono_ns();
    let mut said_not_ready = false;
    loop {
        let now = mono_ns();
        let result = check(servers, bus, now);
        match (result, failing) {
            (Ok(()), Some(_)) if ready || said_not_ready => {
                info!("the gateway answers again: watchdog pings resume");
            }
            (Err(f), last) if last != Some(f) && ready => {
                warn!("{}: no watchdog ping until it does", f.what());
            }
            (Err(f), _)
                if !ready
                    && !said_not_ready
                    && now.saturating_sub(started) >= NOT_READY_WARN.as_nanos() as u64 =>
            {
                warn!(
                    "not ready after {} s: {} (probed at {} and {}); no READY until it does",
                    NOT_READY_WARN.as_secs(),
                    f.what(),
                    reachable(servers.http),
                    reachable(servers.foxglove)
                );
                said_not_ready = true;
            }
            _ => {}
        }
        failing = result.err();
        if result.is_ok() {
            heartbeat.beat(now);
            ready = true;
        }
        // Without a watchdog, nothing more to prove once ready.
        let wait = if ready && heartbeat.ping_interval_ns().is_none() {
            Duration::MAX
        } else if ready {
            round
        } else {
            READY_ROUND
        };
        match stop.recv_timeout(wait) {
            Err(RecvTimeoutError::Timeout) => {}
            Ok(()) | Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    heartbeat.stopping();
}

fn check(servers: Servers, bus: &BusAlive, now_ns: u64) -> Result<(), Failed> {
    if !bus.fresh(now_ns) {
        return Err(Failed::Bus);
    }
    answers(servers.http, HTTP_PROBE, b"HTTP/1.1 ").map_err(|()| Failed::Http)?;
    answers(servers.foxglove, WS_PROBE, b"HTTP/1.1 101").map_err(|()| Failed::WebSocket)?;
    Ok(())
}

/// The HTTP server's health route (outside the rate limit; any answer shows it serves).
const HTTP_PROBE: &[u8] = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nConnection: close\r\n\r\n";
/// A Foxglove WebSocket handshake (RFC 6455's sample key; the answer is not checked beyond its
/// status line).
const WS_PROBE: &[u8] = b"GET / HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\n\
    Connection: Upgrade\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n\
    Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n";
/// A masked WebSocket close frame with no payload: the probe leaves as a client should.
const WS_CLOSE: &[u8] = &[0x88, 0x80, 0, 0, 0, 0];

/// Whether the server at `addr` answers `request` with a response starting with `expect`
/// within [`ANSWER_TIMEOUT`] each for connecting, writing and reading.
fn answers(addr: SocketAddr, request: &[u8], expect: &[u8]) -> Result<(), ()> {
    let mut s = TcpStream::connect_timeout(&reachable(addr), ANSWER_TIMEOUT).map_err(drop)?;
    s.set_read_timeout(Some(ANSWER_TIMEOUT)).map_err(drop)?;
    s.set_write_timeout(Some(ANSWER_TIMEOUT)).map_err(drop)?;
    s.write_all(request).map_err(drop)?;
    let mut got = [0u8; 16];
    let mut n = 0;
    while n < expect.len() {
        match s.read(&mut got[n..]) {
            Ok(0) | Err(_) => return Err(()),
            Ok(k) => n += k,
        }
    }
    if !got[..n].starts_with(expect) {
        return Err(());
    }
    if request == WS_PROBE {
        leave_websocket(&mut s);
    }
    Ok(())
}

/// Closes a probe's WebSocket as a client should, so the server logs no error: waits for the
/// server's first frame after the handshake (its server info), sends a close frame, and reads
/// to the server's end of the connection (each read bounded by [`ANSWER_TIMEOUT`]).
fn leave_websocket(s: &mut TcpStream) {
    let mut buf = [0u8; 4096];
    let mut seen = Vec::new();
    // The rest of the handshake's answer, then at least one byte of a frame.
    while !seen
        .windows(4)
        .position(|w| w == b"\r\n\r\n")
        .is_some_and(|at| seen.len() > at + 4)
    {
        match s.read(&mut buf) {
            Ok(0) | Err(_) => return,
            Ok(k) if seen.len() < 64 << 10 => seen.extend_from_slice(&buf[..k]),
            Ok(_) => return,
        }
    }
    if s.write_all(WS_CLOSE).is_err() {
        return;
    }
    // The server's frames until its close and end of stream (bounded: 1 MiB).
    let mut left = 1usize << 20;
    while let Ok(k @ 1..) = s.read(&mut buf) {
        left = left.saturating_sub(k);
        if left == 0 {
            return;
        }
    }
}

/// `addr` with an unspecified IP (a server listening on every interface) replaced by loopback.
fn reachable(addr: SocketAddr) -> SocketAddr {
    match addr.ip() {
        IpAddr::V4(ip) if ip.is_unspecified() => {
            SocketAddr::new(Ipv4Addr::LOCALHOST.into(), addr.port())
        }
        IpAddr::V6(ip) if ip.is_unspecified() => {
            SocketAddr::new(Ipv6Addr::LOCALHOST.into(), addr.port())
        }
        _ => addr,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::TcpListener;

    #[test]
    fn a_listener_that_never_answers_fails_the_probe() {
        let l = TcpListener::bind("127.0.0.1:0").expect("bind");
        let addr = l.local_addr().expect("addr");
        // Accepted by the kernel's backlog, never read: the read times out.
        assert_eq!(answers(addr, HTTP_PROBE, b"HTTP/1.1 "), Err(()));
        drop(l);
        // Nobody listening: refused.
        assert_eq!(answers(addr, HTTP_PROBE, b"HTTP/1.1 "), Err(()));
    }

    #[test]
    fn an_answer_passes_and_a_wrong_status_fails() {
        let l = TcpListener::bind("127.0.0.1:0").expect("bind");
        let addr = l.local_addr().expect("addr");
        let server = std::thread::spawn(move || {
            for answer in [
                &b"HTTP/1.1 429 Too Many Requests\r\n\r\n"[..],
                b"HTTP/1.1 400 Bad\r\n\r\n",
            ] {
                let (mut c, _) = l.accept().expect("accept");
                let mut buf = [0u8; 512];
                let _ = c.read(&mut buf).expect("request");
                c.write_all(answer).expect("answer");
            }
        });
        assert_eq!(answers(addr, HTTP_PROBE, b"HTTP/1.1 "), Ok(()));
        assert_eq!(answers(addr, WS_PROBE, b"HTTP/1.1 101"), Err(()));
        server.join().expect("server");
    }

    #[test]
    fn unspecified_addresses_are_probed_on_loopback() {
        let a: SocketAddr = "0.0.0.0:7070".parse().expect("addr");
        assert_eq!(reachable(a), "127.0.0.1:7070".parse().expect("addr"));
        let b: SocketAddr = "[::]:7070".parse().expect("addr");
        assert_eq!(reachable(b), "[::1]:7070".parse().expect("addr"));
        let c: SocketAddr = "192.0.2.1:7070".parse().expect("addr");
        assert_eq!(reachable(c), c);
    }

    #[test]
    fn a_stale_bus_fails_before_any_server_is_asked() {
        let bus = BusAlive::default();
        assert!(!bus.fresh(mono_ns()), "never ran");
        bus.mark(mono_ns());
        assert!(bus.fresh(mono_ns()));
        assert!(!bus.fresh(mono_ns() + 2 * BUS_STALE.as_nanos() as u64));
    }
}
