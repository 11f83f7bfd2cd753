//! Start-up, serving and a clean stop on SIGINT/SIGTERM.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use asv_shared::notify::Heartbeat;
use tokio::signal::unix::{SignalKind, signal};
use tracing::{error, info, warn};

use crate::args::GatewayArgs;
use crate::auth::Token;
use crate::http::{AppState, RateLimiter, router};
use crate::hub::Hub;
use crate::live::{CLIENT_BACKLOG, LiveView};
use crate::watchdog::BusAlive;
use crate::{GatewayError, bus, rpc, watchdog};

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> GatewayError {
    let what = what.into();
    move |source| GatewayError::Io { what, source }
}

/// Runs the gateway until SIGINT or SIGTERM.
pub fn run(args: &GatewayArgs) -> Result<(), GatewayError> {
    let cfg = args.config.load()?;
    // Before any thread starts, so that every thread of the gateway has it.
    if let Err(e) = asv_shared::timing::set_nice(cfg.gateway.nice) {
        tracing::warn!("gateway.nice = {} not applied: {e}", cfg.gateway.nice);
    }
    let addrs = args.addresses(&cfg)?;
    let token = Token::load(cfg.gateway.token_file.as_deref())?;
    if token.is_none() {
        for addr in [addrs.http, addrs.foxglove] {
            if !addr.ip().is_loopback() {
                return Err(GatewayError::NoTokenOffLoopback { addr });
            }
        }
    }
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(io("starting the tokio runtime"))?;
    runtime.block_on(serve(cfg, addrs, token))
}

async fn serve(
    cfg: asv_shared::Config,
    addrs: crate::args::Addresses,
    token: Option<Token>,
) -> Result<(), GatewayError> {
    let instance = cfg.runtime.instance.clone();
    // Signals first, so that a stop request during start-up is not lost.
    let mut term = signal(SignalKind::terminate()).map_err(io("installing SIGTERM"))?;
    let mut int = signal(SignalKind::interrupt()).map_err(io("installing SIGINT"))?;

    let fault = Fault::from_env()?;
    let ctx = foxglove::Context::new();
    let live = LiveView::new(&ctx, cfg.gateway.max_rate_hz)?;
    let ws = ctx
        .websocket_server()
        .name("asv-gateway")
        .bind(addrs.foxglove.ip().to_string(), addrs.foxglove.port())
        .message_backlog_size(CLIENT_BACKLOG)
        .start()
        .await?;
    let ws_addr = SocketAddr::new(addrs.foxglove.ip(), ws.port());

    let listener = tokio::net::TcpListener::bind(addrs.http)
        .await
        .map_err(io(format!("binding {}", addrs.http)))?;
    let http_addr = listener
        .local_addr()
        .map_err(io("reading the HTTP address"))?;

    // Readiness and watchdog pings (sd_notify) come from the watchdog thread, while both
    // servers answer over loopback and the bus thread runs.
    let detail = format!("http://{http_addr} ws://{ws_addr}");
    let heartbeat = Heartbeat::from_env(&format!("serving {detail}"), &detail)?;
    let hub = Arc::new(Mutex::new(Hub::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let bus_alive = Arc::new(BusAlive::default());
    let bus_thread = {
        let (hub, stop, instance, alive) = (
            hub.clone(),
            stop.clone(),
            instance.clone(),
            bus_alive.clone(),
        );
        std::thread::Builder::new()
            .name("gateway-bus".into())
            .spawn(move || bus::run(&instance, &hub, live, &stop, &alive))
            .map_err(io("starting the bus thread"))?
    };
    let (watchdog_stop, watchdog_stopped) = std::sync::mpsc::channel::<()>();
    let watchdog_thread = {
        let servers = watchdog::Servers {
            http: http_addr,
            foxglove: ws_addr,
        };
        std::thread::Builder::new()
            .name("gateway-watchdog".into())
            .spawn(move || watchdog::run(&heartbeat, servers, &bus_alive, &watchdog_stopped))
            .map_err(io("starting the watchdog thread"))?
    };
    let (rpc_tx, rpc_rx) = tokio::sync::mpsc::channel(rpc::QUEUE);
    let rpc_thread = {
        let instance = instance.clone();
        std::thread::Builder::new()
            .name("gateway-rpc".into())
            .spawn(move || rpc::run(&instance, rpc_rx))
            .map_err(io("starting the operator request thread"))?
    };
    // The live view's server belongs to one task, which stops it at the end (or, for an
    // injected fault, early); the metrics read its client count while it lives.
    let ws = Arc::new(ws);
    let clients = {
        let ws = Arc::downgrade(&ws);
        Box::new(move || ws.upgrade().map_or(0, |ws| ws.client_count()))
    };
    let state = Arc::new(AppState {
        hub,
        token,
        rpc: rpc_tx,
        limiter: Mutex::new(RateLimiter::new(
            cfg.gateway.rate_limit_per_s,
            cfg.gateway.rate_limit_burst,
        )),
        clients,
        hung: AtomicBool::new(false),
    });
    let (ws_stop, ws_stop_rx) = tokio::sync::oneshot::channel::<()>();
    let ws_task = tokio::spawn(live_view_server(ws, fault, state.clone(), ws_stop_rx));
    let app = router(state.clone()).into_make_service_with_connect_info::<SocketAddr>();

    // On a terminal the two addresses go to stdout; under a supervisor (asv run, systemd) the
    // READY notification carries them (and stdout is the supervisor's, e.g. `asv run --json`).
    let supervised = [
        asv_shared::daemon::READY_ENV,
        asv_shared::notify::NOTIFY_SOCKET_ENV,
    ]
    .iter()
    .any(|v| std::env::var_os(v).is_some());
    if !supervised {
        println!("gateway http://{http_addr}");
        println!("foxglove ws://{ws_addr}");
    }
    info!(http = %http_addr, foxglove = %ws_addr, instance = %instance, commands = state.token.is_some(), "gateway listening");

    let stop_signal = async move {
        tokio::select! {
            _ = term.recv() => info!("SIGTERM: stopping"),
            _ = int.recv() => info!("SIGINT: stopping"),
        }
    };
    let served = axum::serve(listener, app)
        .with_graceful_shutdown(stop_signal)
        .await
        .map_err(io("serving HTTP"));

    stop.store(true, Ordering::Relaxed);
    drop(watchdog_stop);
    // The router (and with it the last request sender) is gone: the rpc thread ends.
    drop(state);
    let _ = ws_stop.send(());
    let ws_result = ws_task.await;
    let bus_result = bus_thread.join();
    let rpc_result = rpc_thread.join();
    for (name, r) in [("bus", bus_result), ("rpc", rpc_result)] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => error!(thread = name, "{e}"),
            Err(_) => error!(thread = name, "thread panicked"),
        }
    }
    for (name, panicked) in [
        ("watchdog", watchdog_thread.join().is_err()),
        ("live view", ws_result.is_err()),
    ] {
        if panicked {
            error!(thread = name, "panicked");
        }
    }
    served?;
    info!("gateway stopped");
    Ok(())
}

/// Owns the live view's server until the gateway stops (then stops it and waits for its
/// clients to be closed), or, with an injected fault, until the fault is due.
async fn live_view_server(
    ws: Arc<foxglove::WebSocketServerHandle>,
    fault: Option<Fault>,
    http: Arc<AppState>,
    mut stop: tokio::sync::oneshot::Receiver<()>,
) {
    if let Some(fault) = fault {
        tokio::select! {
            _ = &mut stop => {}
            () = tokio::time::sleep(fault.after) => {
                warn!("injected fault ({FAULT_ENV}): the {} server stops answering", fault.server.name());
                match fault.server {
                    FaultServer::Http => http.hung.store(true, Ordering::Relaxed),
                    FaultServer::WebSocket => {
                        if let Ok(ws) = Arc::try_unwrap(ws) {
                            ws.stop().wait().await;
                        }
                        return;
                    }
                }
                let _ = (&mut stop).await;
            }
        }
    } else {
        let _ = stop.await;
    }
    drop(http);
    if let Ok(ws) = Arc::try_unwrap(ws) {
        ws.stop().wait().await;
    }
}

/// The environment variable that injects a fault for tests of the watchdog: `http@S` or `ws@S`
/// make that server stop answering S seconds after the gateway starts serving (the HTTP server
/// hangs every request; the WebSocket server stops), while the rest of the gateway runs.
pub const FAULT_ENV: &str = "ASV_GATEWAY_FAULT";

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FaultServer {
    Http,
    WebSocket,
}

impl FaultServer {
    fn name(self) -> &'static str {
        match self {
            Self::Http => "HTTP",
            Self::WebSocket => "Foxglove WebSocket",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Fault {
    server: FaultServer,
    after: Duration,
}

impl Fault {
    fn from_env() -> Result<Option<Self>, GatewayError> {
        match std::env::var(FAULT_ENV) {
            Ok(v) => Self::parse(&v)
                .map(Some)
                .ok_or_else(|| GatewayError::Fault { value: v }),
            Err(_) => Ok(None),
        }
    }

    fn parse(v: &str) -> Option<Self> {
        let (server, after) = v.split_once('@')?;
        let server = match server {
            "http" => FaultServer::Http,
            "ws" => FaultServer::WebSocket,
            _ => return None,
        };
        let after: f64 = after.parse().ok()?;
        (after.is_finite() && (0.0..=3600.0).contains(&after)).then(|| Self {
            server,
            after: Duration::from_secs_f64(after),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn faults_parse_and_bad_ones_are_refused() {
        assert_eq!(
            Fault::parse("http@2.5"),
            Some(Fault {
                server: FaultServer::Http,
                after: Duration::from_millis(2500)
            })
        );
        assert_eq!(
            Fault::parse("ws@0").map(|f| f.server),
            Some(FaultServer::WebSocket)
        );
        for bad in ["http", "tcp@1", "ws@-1", "ws@nan", "http@1e9", ""] {
            assert_eq!(Fault::parse(bad), None, "{bad}");
        }
    }
}
