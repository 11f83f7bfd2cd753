//! Readiness and liveness for a supervisor: the sd_notify protocol (a datagram of `KEY=VALUE`
//! lines to the unix socket named by `$NOTIFY_SOCKET`), written here rather than pulled in.
//! systemd (`Type=notify`, `WatchdogSec=`) and `asv run` both read it.
//!
//! A daemon builds one [`Heartbeat`] at start-up, calls [`Heartbeat::beat`] from inside its loop
//! (the first call announces `READY=1`, later ones send `WATCHDOG=1` at most every
//! `WATCHDOG_USEC / 4`) and [`Heartbeat::stopping`] on a clean stop. Every datagram is built
//! before the loop and the socket is non-blocking, so a beat neither allocates, formats nor
//! waits for a slow supervisor. Without `$NOTIFY_SOCKET` nothing is sent.

use std::cell::Cell;
use std::ffi::{OsStr, OsString};
use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::ffi::OsStrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};

use crate::daemon::READY_ENV;

/// The socket a supervisor reads notifications on: an absolute path, or `@name` for a name in
/// the abstract namespace.
pub const NOTIFY_SOCKET_ENV: &str = "NOTIFY_SOCKET";
/// The supervisor's watchdog timeout in microseconds; no `WATCHDOG=1` is sent without it.
pub const WATCHDOG_USEC_ENV: &str = "WATCHDOG_USEC";
/// The pid the watchdog is meant for; a process with another pid sends no `WATCHDOG=1`.
pub const WATCHDOG_PID_ENV: &str = "WATCHDOG_PID";
/// The field of the `READY=1` datagram that carries the daemon's detail (the recorder's log
/// file, the others' instance): `asv run` reads it, systemd ignores it.
pub const DETAIL_FIELD: &str = "X_ASV_DETAIL";

/// Watchdog pings are sent at most this often per watchdog timeout.
const PINGS_PER_TIMEOUT: u64 = 4;

const WATCHDOG: &[u8] = b"WATCHDOG=1\n";
const STOPPING: &[u8] = b"STOPPING=1\n";

/// Why the notification settings in the environment cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum NotifyError {
    /// `$NOTIFY_SOCKET` is neither an absolute path nor an abstract name (`@...`).
    #[error(
        "{NOTIFY_SOCKET_ENV}={value:?} is neither an absolute path nor an abstract socket name ('@name')"
    )]
    Address { value: OsString },
    /// The socket address is valid in form but not usable (too long for a unix socket, or a
    /// socket could not be created).
    #[error("{NOTIFY_SOCKET_ENV}={value:?}: {source}")]
    Socket { value: OsString, source: io::Error },
    /// `$WATCHDOG_USEC` is not a positive whole number.
    #[error("{WATCHDOG_USEC_ENV}={value:?} is not a positive whole number of microseconds")]
    WatchdogUsec { value: OsString },
}

/// The notification variables, read once (or given by a test).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct NotifyEnv {
    /// `$NOTIFY_SOCKET`.
    pub socket: Option<OsString>,
    /// `$WATCHDOG_USEC`.
    pub watchdog_usec: Option<OsString>,
    /// `$WATCHDOG_PID`.
    pub watchdog_pid: Option<OsString>,
    /// Whether [`READY_ENV`] asks for the `READY <detail>` line on stdout as well (test harnesses).
    pub ready_line: bool,
}

impl NotifyEnv {
    /// The variables of this process.
    pub fn current() -> Self {
        Self {
            socket: std::env::var_os(NOTIFY_SOCKET_ENV),
            watchdog_usec: std::env::var_os(WATCHDOG_USEC_ENV),
            watchdog_pid: std::env::var_os(WATCHDOG_PID_ENV),
            ready_line: std::env::var_os(READY_ENV).is_some(),
        }
    }

    /// The watchdog timeout meant for this process, in nanoseconds (`None`: no watchdog).
    fn watchdog_ns(&self) -> Result<Option<u64>, NotifyError> {
        let Some(value) = &self.watchdog_usec else {
            return Ok(None);
        };
        let usec = value
            .to_str()
            .and_then(|s| s.parse::<u64>().ok())
            .filter(|&u| u > 0)
            .ok_or_else(|| NotifyError::WatchdogUsec {
                value: value.clone(),
            })?;
        let for_us = match &self.watchdog_pid {
            None => true,
            Some(pid) => {
                pid.to_str().and_then(|p| p.parse::<u32>().ok()) == Some(std::process::id())
            }
        };
        Ok(for_us.then(|| usec.saturating_mul(1000)))
    }
}

/// The address of `$NOTIFY_SOCKET` (`None` when unset or empty).
pub fn socket_address(value: Option<&OsStr>) -> Result<Option<SocketAddr>, NotifyError> {
    let Some(value) = value.filter(|v| !v.is_empty()) else {
        return Ok(None);
    };
    let bytes = value.as_bytes();
    let addr = match bytes.first() {
        Some(b'/') => SocketAddr::from_pathname(value),
        Some(b'@') => SocketAddr::from_abstract_name(&bytes[1..]),
        _ => {
            return Err(NotifyError::Address {
                value: value.to_owned(),
            });
        }
    };
    addr.map(Some).map_err(|source| NotifyError::Socket {
        value: value.to_owned(),
        source,
    })
}

/// An unbound, non-blocking datagram socket and the supervisor's address.
struct Channel {
    socket: UnixDatagram,
    to: SocketAddr,
}

/// A daemon's side of the protocol: readiness once, watchdog pings from the loop, stopping.
pub struct Heartbeat {
    channel: Option<Channel>,
    /// `READY=1` with the status and the detail, built at start-up.
    ready_datagram: Vec<u8>,
    /// `READY <detail>\n` for a harness that set [`READY_ENV`] (empty otherwise).
    ready_line: Vec<u8>,
    /// The shortest time between two watchdog pings (`None`: no watchdog).
    ping_every_ns: Option<u64>,
    ready_sent: Cell<bool>,
    last_ping_ns: Cell<Option<u64>>,
    /// Datagrams the supervisor did not take (its queue full or its socket gone).
    unsent: Cell<u64>,
}

impl Heartbeat {
    /// A heartbeat for `env`: `status` is the human-readable `STATUS=` (systemctl status shows
    /// it), `detail` what a harness needs (the log file, the instance). Line breaks in either
    /// become spaces.
    pub fn new(env: &NotifyEnv, status: &str, detail: &str) -> Result<Self, NotifyError> {
        let channel = match socket_address(env.socket.as_deref())? {
            None => None,
            Some(to) => {
                let socket = UnixDatagram::unbound()
                    .and_then(|s| s.set_nonblocking(true).map(|()| s))
                    .map_err(|source| NotifyError::Socket {
                        value: env.socket.clone().unwrap_or_default(),
                        source,
                    })?;
                Some(Channel { socket, to })
            }
        };
        let one_line = |s: &str| s.replace(['\n', '\r'], " ");
        let ready_datagram = format!(
            "READY=1\nSTATUS={}\n{DETAIL_FIELD}={}\n",
            one_line(status),
            one_line(detail)
        )
        .into_bytes();
        let ready_line = if env.ready_line {
            format!("READY {}\n", one_line(detail)).into_bytes()
        } else {
            Vec::new()
        };
        let ping_every_ns = env
            .watchdog_ns()?
            .filter(|_| channel.is_some())
            .map(|ns| (ns / PINGS_PER_TIMEOUT).max(1));
        Ok(Self {
            channel,
            ready_datagram,
            ready_line,
            ping_every_ns,
            ready_sent: Cell::new(false),
            last_ping_ns: Cell::new(None),
            unsent: Cell::new(0),
        })
    }

    /// [`Heartbeat::new`] with this process's environment.
    pub fn from_env(status: &str, detail: &str) -> Result<Self, NotifyError> {
        Self::new(&NotifyEnv::current(), status, detail)
    }

    /// One iteration of the daemon's loop ran at `now_ns` (CLOCK_MONOTONIC): the first call
    /// announces readiness; later calls send a watchdog ping if the last is at least
    /// `WATCHDOG_USEC / 4` old. No allocation, no formatting, never blocks.
    pub fn beat(&self, now_ns: u64) {
        if !self.ready_sent.get() {
            self.ready_sent.set(true);
            self.write_ready_line();
            self.send(&self.ready_datagram);
        }
        let Some(every) = self.ping_every_ns else {
            return;
        };
        let due = self
            .last_ping_ns
            .get()
            .is_none_or(|last| now_ns.saturating_sub(last) >= every);
        if due {
            self.last_ping_ns.set(Some(now_ns));
            self.send(WATCHDOG);
        }
    }

    /// The daemon is stopping cleanly (its supervisor stops expecting pings).
    pub fn stopping(&self) {
        self.send(STOPPING);
    }

    /// How often the loop must beat at least (`None`: no watchdog asked for).
    pub fn ping_interval_ns(&self) -> Option<u64> {
        self.ping_every_ns
    }

    /// Datagrams that could not be delivered so far.
    pub fn unsent(&self) -> u64 {
        self.unsent.get()
    }

    fn send(&self, datagram: &[u8]) {
        if let Some(c) = &self.channel
            && c.socket.send_to_addr(datagram, &c.to).is_err()
        {
            self.unsent.set(self.unsent.get() + 1);
        }
    }

    /// The `READY <detail>` line on stdout, written with one write(2): no lock on Rust's stdout.
    fn write_ready_line(&self) {
        if self.ready_line.is_empty() {
            return;
        }
        // SAFETY: writes initialised bytes of a live buffer to fd 1; a failure is ignored (the
        // harness then times out and says so).
        unsafe {
            libc::write(
                libc::STDOUT_FILENO,
                self.ready_line.as_ptr().cast(),
                self.ready_line.len(),
            )
        };
    }
}

/// One datagram as a supervisor reads it.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Notice {
    /// `READY=1`.
    pub ready: bool,
    /// `WATCHDOG=1`.
    pub watchdog: bool,
    /// `STOPPING=1`.
    pub stopping: bool,
    /// `STATUS=`.
    pub status: Option<String>,
    /// [`DETAIL_FIELD`].
    pub detail: Option<String>,
}

impl Notice {
    /// Parses the `KEY=VALUE` lines of one datagram; unknown keys and malformed lines are
    /// ignored, as systemd does.
    pub fn parse(datagram: &[u8]) -> Self {
        let mut n = Self::default();
        for line in datagram.split(|&b| b == b'\n') {
            let Some(eq) = line.iter().position(|&b| b == b'=') else {
                continue;
            };
            let (key, value) = (&line[..eq], &line[eq + 1..]);
            let text = || String::from_utf8_lossy(value).into_owned();
            match key {
                b"READY" => n.ready |= value == b"1",
                b"WATCHDOG" => n.watchdog |= value == b"1",
                b"STOPPING" => n.stopping |= value == b"1",
                b"STATUS" => n.status = Some(text()),
                k if k == DETAIL_FIELD.as_bytes() => n.detail = Some(text()),
                _ => {}
            }
        }
        n
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    const MS: u64 = 1_000_000;

    fn env(socket: &str, watchdog_usec: Option<&str>) -> NotifyEnv {
        NotifyEnv {
            socket: Some(socket.into()),
            watchdog_usec: watchdog_usec.map(Into::into),
            ..NotifyEnv::default()
        }
    }

    /// A supervisor's socket bound by the test at a fresh path.
    fn supervisor(name: &str) -> (UnixDatagram, std::path::PathBuf) {
        let path = std::env::temp_dir().join(format!("asv-notify-{}-{name}", std::process::id()));
        let _ = std::fs::remove_file(&path);
        let sock = UnixDatagram::bind(&path).expect("bind");
        sock.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
        (sock, path)
    }

    fn recv(sock: &UnixDatagram) -> Notice {
        let mut buf = [0u8; 4096];
        let n = sock.recv(&mut buf).expect("a datagram within 5 s");
        Notice::parse(&buf[..n])
    }

    /// Every datagram queued now, without waiting.
    fn queued(sock: &UnixDatagram) -> Vec<Notice> {
        sock.set_nonblocking(true).expect("nonblocking");
        let mut buf = [0u8; 4096];
        let mut out = Vec::new();
        while let Ok(n) = sock.recv(&mut buf) {
            out.push(Notice::parse(&buf[..n]));
        }
        sock.set_nonblocking(false).expect("blocking");
        out
    }

    #[test]
    fn ready_once_then_watchdog_pings_at_most_every_quarter_timeout() {
        let (sock, path) = supervisor("rate");
        let e = env(path.to_str().expect("utf-8"), Some("400000")); // 400 ms
        let hb = Heartbeat::new(&e, "recording x.mcap", "logs/x.mcap").expect("heartbeat");
        assert_eq!(hb.ping_interval_ns(), Some(100 * MS));
        hb.beat(1_000 * MS);
        let first = recv(&sock);
        assert!(first.ready && !first.watchdog);
        assert_eq!(first.status.as_deref(), Some("recording x.mcap"));
        assert_eq!(first.detail.as_deref(), Some("logs/x.mcap"));
        assert!(recv(&sock).watchdog, "the first beat pings as well");
        // 1 000 beats 1 ms apart over 1 s: a ping at 100, 200, ... 1 000 ms after the first.
        for k in 1..=1_000 {
            hb.beat(1_000 * MS + k * MS);
        }
        let pings = queued(&sock);
        assert_eq!(pings.len(), 10, "{pings:?}");
        assert!(pings.iter().all(|n| n.watchdog && !n.ready));
        hb.stopping();
        assert!(recv(&sock).stopping);
        assert_eq!(hb.unsent(), 0);
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn abstract_socket_names_start_with_an_at_sign() {
        let name = format!("asv-notify-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).expect("abstract addr");
        let sock = UnixDatagram::bind_addr(&addr).expect("bind abstract");
        sock.set_read_timeout(Some(Duration::from_secs(5)))
            .expect("timeout");
        let hb = Heartbeat::new(&env(&format!("@{name}"), None), "up", "asv").expect("heartbeat");
        assert_eq!(hb.ping_interval_ns(), None, "no WATCHDOG_USEC: no pings");
        hb.beat(0);
        hb.beat(10_000 * MS);
        let n = recv(&sock);
        assert!(n.ready);
        assert!(queued(&sock).is_empty(), "nothing but the READY");
    }

    #[test]
    fn nothing_is_sent_without_notify_socket() {
        let hb = Heartbeat::new(&NotifyEnv::default(), "up", "asv").expect("heartbeat");
        hb.beat(0);
        hb.stopping();
        assert_eq!(hb.unsent(), 0);
        assert_eq!(hb.ping_interval_ns(), None);
    }

    #[test]
    fn a_watchdog_for_another_pid_is_not_ours() {
        let (_sock, path) = supervisor("pid");
        let mut e = env(path.to_str().expect("utf-8"), Some("1000000"));
        e.watchdog_pid = Some("1".into());
        let hb = Heartbeat::new(&e, "up", "asv").expect("heartbeat");
        assert_eq!(hb.ping_interval_ns(), None);
        e.watchdog_pid = Some(std::process::id().to_string().into());
        let hb = Heartbeat::new(&e, "up", "asv").expect("heartbeat");
        assert_eq!(hb.ping_interval_ns(), Some(250 * MS));
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn a_gone_or_full_supervisor_never_blocks_the_loop() {
        let (sock, path) = supervisor("full");
        let hb = Heartbeat::new(&env(path.to_str().expect("utf-8"), Some("4")), "up", "asv")
            .expect("heartbeat");
        // A ping every nanosecond into a socket nobody reads: the queue fills, beats go on.
        for k in 0..100_000 {
            hb.beat(k);
        }
        assert!(hb.unsent() > 0, "the queue never filled");
        drop(sock);
        let _ = std::fs::remove_file(&path);
        hb.beat(200_000);
        hb.stopping();
    }

    #[test]
    fn bad_settings_are_named() {
        let e = env("relative/path", None);
        let err = Heartbeat::new(&e, "up", "asv").err().expect("refused");
        assert!(matches!(err, NotifyError::Address { .. }));
        assert!(err.to_string().contains("relative/path"), "{err}");
        let long = format!("/{}", "x".repeat(200));
        let err = Heartbeat::new(&env(&long, None), "up", "asv").err();
        assert!(matches!(err, Some(NotifyError::Socket { .. })), "{err:?}");
        for bad in ["0", "-5", "1.5s", ""] {
            let err = Heartbeat::new(&env("@x", Some(bad)), "up", "asv").err();
            assert!(
                matches!(err, Some(NotifyError::WatchdogUsec { .. })),
                "{bad}: {err:?}"
            );
        }
    }

    #[test]
    fn notices_parse_like_systemd_reads_them() {
        let n = Notice::parse(b"READY=1\nSTATUS=a=b\nbogus\nX_ASV_DETAIL=/x.mcap\nWATCHDOG=0\n");
        assert!(n.ready && !n.watchdog && !n.stopping);
        assert_eq!(n.status.as_deref(), Some("a=b"));
        assert_eq!(n.detail.as_deref(), Some("/x.mcap"));
        assert_eq!(
            Notice::parse(b"WATCHDOG=1"),
            Notice {
                watchdog: true,
                ..Notice::default()
            }
        );
        let hb = Heartbeat::new(&NotifyEnv::default(), "two\nlines", "d").expect("heartbeat");
        assert_eq!(
            Notice::parse(&hb.ready_datagram).status.as_deref(),
            Some("two lines")
        );
    }
}
