//! The power-up read's own path: `GET /v1/units/{serial}/compensation` with a known key and a
//! cached set, answered from memory before the application's middleware stack — the one
//! request every unit makes at every start (issue 17 item 3). It keeps what the stack gives
//! every route: the request id (the client's own or a new one) in the answer and in the debug
//! log, the route's metrics, the key check and role, the client's lane and rate limit. Every
//! other case — no or unknown key, a locked-out address, a refused admission or rate, a set
//! not cached or older than the unit's `If-None-Match`, a query or body, auth off — goes to
//! the application, which answers it as it answers every request; so this path can only ever
//! answer what the handler would.

use crate::service::access::key_ring::{TokenHash, known_key};
use crate::service::access::roles::{Need, check_role};
use crate::service::access::route_table::need_of;
use crate::service::api::compensation::power_up_answer;
use crate::service::http::limits::{Client, Lane};
use crate::service::http::listener::FastPath;
use crate::service::http::request_id::RequestIds;
use crate::service::state::Shared;
use axum::http::{Method, Request, StatusCode};
use axum::response::Response;
use hyper::body::Incoming;
use std::net::SocketAddr;
use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// The route as the route table and the metrics name it.
const ROUTE: &str = "/v1/units/{serial}/compensation";

/// The metric handles of the route's answers, resolved once (a lookup by labels per request is
/// what this path is for avoiding).
struct Handles {
    ok: metrics::Counter,
    not_modified: metrics::Counter,
    latency: metrics::Histogram,
}

impl Handles {
    fn new() -> Self {
        let counter = |status: &'static str| metrics::counter!("recal_http_requests_total", "route" => ROUTE, "method" => "GET", "status" => status);
        Self {
            ok: counter("200"),
            not_modified: counter("304"),
            latency: metrics::histogram!("recal_http_request_duration_seconds", "route" => ROUTE, "method" => "GET"),
        }
    }
}

/// The fast path of the power-up read (a [`FastPath`] of the accept loop).
pub struct PowerUpPath {
    state: Shared,
    /// The route table's cell of the route (looked up once).
    need: Need,
    ids: RequestIds,
    handles: OnceLock<Handles>,
    answered: AtomicU64,
}

impl PowerUpPath {
    pub fn new(state: Shared) -> Self {
        Self {
            state,
            need: need_of(&Method::GET, ROUTE),
            ids: RequestIds::new(),
            handles: OnceLock::new(),
            answered: AtomicU64::new(0),
        }
    }

    /// How many reads this path answered (the rest went to the application).
    pub fn answered(&self) -> u64 {
        self.answered.load(Ordering::Relaxed)
    }
}

/// The serial of a power-up path (`/v1/units/{serial}/compensation`), when it is one plainly:
/// no percent-escapes (the router decodes those), no further segment.
fn power_up_serial(path: &str) -> Option<&str> {
    let serial = path
        .strip_prefix("/v1/units/")?
        .strip_suffix("/compensation")?;
    let plain = !serial.is_empty() && !serial.contains(['/', '%']);
    plain.then_some(serial)
}

impl FastPath for PowerUpPath {
    fn answer(&self, peer: SocketAddr, req: &Request<Incoming>) -> Option<Response> {
        let started = Instant::now();
        if req.method() != Method::GET || req.uri().query().is_some() {
            return None;
        }
        let serial = power_up_serial(req.uri().path())?;
        let s = &self.state;
        // A worker process serves no API, so this path answers nothing there either.
        if !s.config.role.serves_api()
            || !s.config.auth_enabled()
            || !http_body::Body::is_end_stream(req.body())
        {
            return None;
        }
        let addr = s.limits.proxies.client_addr(peer.ip(), req.headers());
        if s.limits.locked_out(addr).is_some() {
            return None;
        }
        let key = known_key(&s.keys, &TokenHash::of_headers(req.headers())?)?;
        check_role(
            key.role,
            key.unit_serial.as_deref(),
            self.need,
            Some(serial),
        )
        .ok()?;
        let cached = s.cache.get(serial).filter(|c| !c.behind(req.headers()))?;
        // Admission and the rate last: a refusal here consumed nothing, and the application
        // refuses the request again, with its answer.
        let client = Client::Key(key.id.clone());
        let _admitted = s.limits.admit(Lane::Reserved, client.clone()).ok()?;
        if s.config.rate_limit_power_up {
            s.limits.take(&client).ok()?;
        }
        let mut r = power_up_answer(&cached, req.headers());
        let id = match req.headers().get("x-request-id") {
            Some(theirs) => Some(theirs.clone()),
            None => self.ids.next_header(),
        };
        if let Some(id) = &id {
            r.headers_mut().insert("x-request-id", id.clone());
        }
        self.answered.fetch_add(1, Ordering::Relaxed);
        let h = self.handles.get_or_init(Handles::new);
        if r.status() == StatusCode::NOT_MODIFIED {
            h.not_modified.increment(1);
        } else {
            h.ok.increment(1);
        }
        let elapsed = started.elapsed();
        h.latency.record(elapsed.as_secs_f64());
        tracing::debug!(
            request_id = id.as_ref().and_then(|v| v.to_str().ok()).unwrap_or("-"),
            route = ROUTE,
            status = r.status().as_u16(),
            latency_s = elapsed.as_secs_f64(),
            "power-up read answered from memory"
        );
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::power_up_serial;

    #[test]
    fn only_a_plain_power_up_path_is_taken() {
        assert_eq!(power_up_serial("/v1/units/SN-1/compensation"), Some("SN-1"));
        for other in [
            "/v1/units//compensation",
            "/v1/units/SN-1/compensation/",
            "/v1/units/SN-1/compensation/history",
            "/v1/units/SN%2D1/compensation",
            "/v1/units/a/b/compensation",
            "/v1/units/SN-1",
        ] {
            assert_eq!(power_up_serial(other), None, "{other}");
        }
    }
}
