//! The HTTP API: status, events and metrics for anyone who can reach it; operator requests only
//! with the bearer token. Every answer, errors included, is JSON (metrics: Prometheus text).

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use asv_shared::operator::Request;
use asv_shared::operator::json::{
    BodyError, ack_json, gains_request, law_request, mode_request, outcome_json, parse_body,
    reference_request, status_json,
};
use axum::Router;
use axum::body::Body;
use axum::extract::{ConnectInfo, RawQuery, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use serde_json::{Value, json};
use tokio::sync::{mpsc, oneshot};

use crate::auth::{Token, bearer};
use crate::hub::Hub;
use crate::rpc::{Job, Outcome};

/// Largest request body (bytes).
pub const MAX_BODY_BYTES: usize = 16 << 10;
/// Client addresses tracked by the rate limiter; the stalest is forgotten beyond.
const MAX_TRACKED_CLIENTS: usize = 4096;

/// Per-address token buckets.
#[derive(Debug)]
pub struct RateLimiter {
    per_s: f64,
    burst: f64,
    buckets: HashMap<IpAddr, (f64, Instant)>,
}

impl RateLimiter {
    pub fn new(per_s: f64, burst: u32) -> Self {
        Self {
            per_s,
            burst: f64::from(burst),
            buckets: HashMap::new(),
        }
    }

    /// Whether `ip` may make a request at `now` (and takes one token if so).
    pub fn allow(&mut self, ip: IpAddr, now: Instant) -> bool {
        if self.buckets.len() >= MAX_TRACKED_CLIENTS && !self.buckets.contains_key(&ip) {
            let stalest = self
                .buckets
                .iter()
                .min_by_key(|(_, (_, t))| *t)
                .map(|(k, _)| *k);
            if let Some(k) = stalest {
                self.buckets.remove(&k);
            }
        }
        let (tokens, at) = self.buckets.entry(ip).or_insert((self.burst, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * self.per_s).min(self.burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// What the handlers share.
pub struct AppState {
    pub hub: Arc<Mutex<Hub>>,
    pub token: Option<Token>,
    pub rpc: mpsc::Sender<Job>,
    pub limiter: Mutex<RateLimiter>,
    /// Connected live-view clients (read when rendering metrics).
    pub clients: Box<dyn Fn() -> usize + Send + Sync>,
    /// Set by an injected fault (`ASV_GATEWAY_FAULT=http@S`, tests of the watchdog): from then
    /// on every request hangs, as in a server whose handlers deadlocked.
    pub hung: AtomicBool,
}

/// A JSON error answer.
fn error(code: StatusCode, message: impl Into<String>) -> Response {
    (code, axum::Json(json!({ "error": message.into() }))).into_response()
}

fn error_field(code: StatusCode, message: String, field: Option<String>) -> Response {
    (
        code,
        axum::Json(json!({ "error": message, "field": field })),
    )
        .into_response()
}

/// The router of the API. `/healthz` (the watchdog's probe, answered from no state) is outside
/// the per-address rate limit, so the probe never spends a local client's budget.
pub fn router(state: Arc<AppState>) -> Router {
    let limited = Router::new()
        .route("/api/status", get(get_status))
        .route("/api/events", get(get_events))
        .route("/metrics", get(get_metrics))
        .route("/api/mode", post(post_mode))
        .route("/api/law", post(post_law))
        .route("/api/reference", post(post_reference))
        .route("/api/gains", post(post_gains))
        .fallback(|| async { error(StatusCode::NOT_FOUND, "no such route") })
        .method_not_allowed_fallback(|| async {
            error(
                StatusCode::METHOD_NOT_ALLOWED,
                "method not allowed on this route",
            )
        })
        .layer(middleware::from_fn_with_state(state.clone(), rate_limit));
    Router::new()
        .route(
            "/healthz",
            get(|| async { axum::Json(json!({ "ok": true })) }),
        )
        .merge(limited)
        .layer(middleware::from_fn_with_state(state.clone(), fault))
        .with_state(state)
}

/// An injected fault ([`AppState::hung`]): every request hangs.
async fn fault(
    State(st): State<Arc<AppState>>,
    request: axum::extract::Request,
    next: Next,
) -> Response {
    if st.hung.load(Ordering::Relaxed) {
        return std::future::pending().await;
    }
    next.run(request).await
}

async fn rate_limit(
    State(st): State<Arc<AppState>>,
    ConnectInfo(peer): ConnectInfo<SocketAddr>,
    request: axum::extract::Request,
    next: Next,
) -> Response {
    let allowed = st
        .limiter
        .lock()
        .map(|mut l| l.allow(peer.ip(), Instant::now()))
        .unwrap_or(false);
    if !allowed {
        return error(
            StatusCode::TOO_MANY_REQUESTS,
            "rate limit exceeded for this client address",
        );
    }
    next.run(request).await
}

async fn get_status(State(st): State<Arc<AppState>>) -> Response {
    let status = st.hub.lock().ok().and_then(|h| h.status(Instant::now()));
    match status {
        Some(s) => axum::Json(status_json(&s)).into_response(),
        None => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "no status from a running plant (none received in the last 2 s)",
        ),
    }
}

async fn get_events(State(st): State<Arc<AppState>>, RawQuery(query): RawQuery) -> Response {
    let mut since = 0;
    for pair in query
        .as_deref()
        .unwrap_or("")
        .split('&')
        .filter(|p| !p.is_empty())
    {
        match pair.split_once('=') {
            Some(("since", v)) => match v.parse() {
                Ok(n) => since = n,
                Err(_) => {
                    return error_field(
                        StatusCode::BAD_REQUEST,
                        format!("since={v:?} is not a non-negative integer"),
                        Some("since".into()),
                    );
                }
            },
            _ => {
                return error_field(
                    StatusCode::BAD_REQUEST,
                    format!("unknown query parameter {pair:?} (expected since=SEQ)"),
                    Some(pair.split('=').next().unwrap_or(pair).to_owned()),
                );
            }
        }
    }
    match st.hub.lock() {
        Ok(h) => axum::Json(h.events_json(since)).into_response(),
        Err(_) => error(StatusCode::INTERNAL_SERVER_ERROR, "state unavailable"),
    }
}

async fn get_metrics(State(st): State<Arc<AppState>>) -> Response {
    let clients = (st.clients)();
    match st.hub.lock() {
        Ok(h) => (
            [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
            h.metrics_text(clients),
        )
            .into_response(),
        Err(_) => error(StatusCode::INTERNAL_SERVER_ERROR, "state unavailable"),
    }
}

async fn post_mode(st: State<Arc<AppState>>, h: HeaderMap, body: Body) -> Response {
    command(st, h, body, mode_request).await
}
async fn post_law(st: State<Arc<AppState>>, h: HeaderMap, body: Body) -> Response {
    command(st, h, body, law_request).await
}
async fn post_reference(st: State<Arc<AppState>>, h: HeaderMap, body: Body) -> Response {
    command(st, h, body, reference_request).await
}
async fn post_gains(st: State<Arc<AppState>>, h: HeaderMap, body: Body) -> Response {
    command(st, h, body, gains_request).await
}

/// Authorise, read, parse and validate a command, send it to the plant, answer its ack.
async fn command<B: serde::de::DeserializeOwned>(
    State(st): State<Arc<AppState>>,
    headers: HeaderMap,
    body: Body,
    build: fn(B) -> Result<Request, BodyError>,
) -> Response {
    let Some(token) = &st.token else {
        return error(
            StatusCode::FORBIDDEN,
            "commands are disabled: no token configured (gateway.token_file or ASV_GATEWAY_TOKEN)",
        );
    };
    let offered = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| bearer(v.as_bytes()));
    match offered {
        None => {
            return error(
                StatusCode::UNAUTHORIZED,
                "missing Authorization: Bearer TOKEN",
            );
        }
        Some(t) if !token.matches(t) => return error(StatusCode::UNAUTHORIZED, "wrong token"),
        Some(_) => {}
    }
    let Ok(bytes) = axum::body::to_bytes(body, MAX_BODY_BYTES).await else {
        return error(
            StatusCode::PAYLOAD_TOO_LARGE,
            format!("body larger than {MAX_BODY_BYTES} bytes"),
        );
    };
    let request = match parse_body(&bytes, build) {
        Ok(r) => r,
        Err(BodyError::Malformed(m, field)) => {
            return error_field(StatusCode::BAD_REQUEST, m, field);
        }
        Err(BodyError::Refused(r)) => {
            return (
                StatusCode::UNPROCESSABLE_ENTITY,
                axum::Json(outcome_json(false, &r.to_string(), None)),
            )
                .into_response();
        }
    };
    let (tx, rx) = oneshot::channel();
    if st.rpc.try_send((request, tx)).is_err() {
        return error(
            StatusCode::SERVICE_UNAVAILABLE,
            "too many operator requests in flight",
        );
    }
    match rx.await {
        Ok(Outcome::Ack(ack)) => {
            let code = if ack.accepted == 1 {
                StatusCode::OK
            } else {
                StatusCode::UNPROCESSABLE_ENTITY
            };
            (code, axum::Json::<Value>(ack_json(&ack))).into_response()
        }
        Ok(Outcome::Unavailable(why)) => error(StatusCode::SERVICE_UNAVAILABLE, why),
        Err(_) => error(
            StatusCode::SERVICE_UNAVAILABLE,
            "the operator request thread stopped",
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn token_buckets() {
        let mut l = RateLimiter::new(10.0, 3);
        let ip: IpAddr = [127, 0, 0, 1].into();
        let other: IpAddr = [127, 0, 0, 2].into();
        let t0 = Instant::now();
        assert!((0..3).all(|_| l.allow(ip, t0)));
        assert!(!l.allow(ip, t0));
        assert!(l.allow(other, t0), "per address");
        // 0.1 s at 10/s refills one.
        assert!(l.allow(ip, t0 + Duration::from_millis(100)));
        assert!(!l.allow(ip, t0 + Duration::from_millis(100)));
    }
}
