//! Start-up, serving and a clean stop on SIGINT/SIGTERM.

use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

use asv_shared::notify::Heartbeat;
use tokio::signal::unix::{SignalKind, signal};
use tracing::{error, info};

use crate::args::GatewayArgs;
use crate::auth::Token;
use crate::http::{AppState, RateLimiter, router};
use crate::hub::Hub;
use crate::live::{CLIENT_BACKLOG, LiveView};
use crate::{GatewayError, bus, rpc};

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
    let ws = Arc::new(ws);

    let listener = tokio::net::TcpListener::bind(addrs.http)
        .await
        .map_err(io(format!("binding {}", addrs.http)))?;
    let http_addr = listener
        .local_addr()
        .map_err(io("reading the HTTP address"))?;

    // Readiness and watchdog pings (sd_notify) come from the bus thread's loop: a hung bus is a
    // hung gateway.
    let detail = format!("http://{http_addr} ws://{ws_addr}");
    let heartbeat = Heartbeat::from_env(&format!("serving {detail}"), &detail)?;
    let hub = Arc::new(Mutex::new(Hub::default()));
    let stop = Arc::new(AtomicBool::new(false));
    let bus_thread = {
        let (hub, stop, instance) = (hub.clone(), stop.clone(), instance.clone());
        std::thread::Builder::new()
            .name("gateway-bus".into())
            .spawn(move || bus::run(&instance, &hub, live, &stop, &heartbeat))
            .map_err(io("starting the bus thread"))?
    };
    let (rpc_tx, rpc_rx) = tokio::sync::mpsc::channel(rpc::QUEUE);
    let rpc_thread = {
        let instance = instance.clone();
        std::thread::Builder::new()
            .name("gateway-rpc".into())
            .spawn(move || rpc::run(&instance, rpc_rx))
            .map_err(io("starting the operator request thread"))?
    };
    let clients = {
        let ws = ws.clone();
        Box::new(move || ws.client_count())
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
    });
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
    // The router (and with it the last request sender) is gone: the rpc thread ends.
    drop(state);
    if let Ok(ws) = Arc::try_unwrap(ws) {
        ws.stop().wait().await;
    }
    let bus_result = bus_thread.join();
    let rpc_result = rpc_thread.join();
    for (name, r) in [("bus", bus_result), ("rpc", rpc_result)] {
        match r {
            Ok(Ok(())) => {}
            Ok(Err(e)) => error!(thread = name, "{e}"),
            Err(_) => error!(thread = name, "thread panicked"),
        }
    }
    served?;
    info!("gateway stopped");
    Ok(())
}
