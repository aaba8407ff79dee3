//! Fair and reserved capacity, each refusal in problem+json:
//! - two lanes of request slots — the power-up GET, `/healthz` and `/readyz` have a lane of
//!   their own that no flood of other routes can take — each answered `503` + `Retry-After`
//!   when full (never an unbounded queue);
//! - requests in flight bounded per client (its API key, else its address) in each lane:
//!   `429 too-many-in-flight`;
//! - a floor under every request body's transfer rate: a body that brings less than the
//!   configured bytes in any window (10 s by default, the first included) is cut, `408
//!   body-too-slow`;
//! - a token bucket per client (`429 rate-limited`), and a separate one per address charged by
//!   wrong keys only, which locks that address out of key checks for a while and never touches
//!   public health and sign-in pages;
//! - the client address from a configured trusted proxy's header, else the peer.
//!
//! The keyed state lives in sharded maps (`governor` over `dashmap`): no global lock per
//! request, memory bounded by forgetting idle clients.

use crate::nav::count::to_u64;
use crate::service::config::ServeConfig;
use crate::service::http::problem::ApiError;
use axum::body::Body;
use axum::http::{HeaderMap, Method, StatusCode};
use bytes::Bytes;
use dashmap::DashMap;
use governor::clock::{Clock, DefaultClock};
use governor::{DefaultKeyedRateLimiter, Quota};
use ipnet::IpNet;
use std::net::IpAddr;
use std::num::NonZeroU32;
use std::pin::Pin;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::task::{Context, Poll};
use std::time::{Duration, Instant};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Who a limit is counted against: an API key, or (without a known key) an address.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub enum Client {
    Key(String),
    Address(IpAddr),
}

/// The client address as decided at admission (peer, or the trusted proxy's header).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClientAddr(pub IpAddr);

/// The capacity a request draws on.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Lane {
    /// Power-up GET, `/healthz`, `/readyz`: cheap, cached, and what must never starve.
    Reserved,
    General,
}

impl Lane {
    /// The lane of a request, from its method and path (before routing).
    pub fn of(method: &Method, path: &str) -> Lane {
        if method != Method::GET && method != Method::HEAD {
            return Lane::General;
        }
        // The first six segments, without collecting them (this runs on every request).
        let mut parts = path.trim_end_matches('/').split('/');
        let segments: [Option<&str>; 6] = std::array::from_fn(|_| parts.next());
        match segments {
            [Some(""), Some("healthz" | "readyz"), None, ..] => Lane::Reserved,
            [
                Some(""),
                Some("v1"),
                Some("units"),
                Some(serial),
                Some("compensation"),
                None,
            ] if !serial.is_empty() => Lane::Reserved,
            _ => Lane::General,
        }
    }
}

/// The networks whose connections may name the client in a header.
#[derive(Clone, Debug, Default)]
pub struct TrustedProxies {
    nets: Vec<IpNet>,
    header: String,
}

impl TrustedProxies {
    /// `nets` like `10.0.0.0/8` or a bare address; `header` like `X-Forwarded-For`.
    pub fn parse(nets: &[String], header: &str) -> Result<Self, String> {
        let nets = nets
            .iter()
            .flat_map(|n| n.split(','))
            .map(str::trim)
            .filter(|n| !n.is_empty())
            .map(|n| {
                n.parse::<IpNet>()
                    .or_else(|_| n.parse::<IpAddr>().map(IpNet::from))
                    .map_err(|_| format!("`{n}` is not an address or a network (a.b.c.d/n)"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            nets,
            header: header.to_ascii_lowercase(),
        })
    }

    fn trusts(&self, a: IpAddr) -> bool {
        self.nets.iter().any(|n| n.contains(&a))
    }

    /// The client's address: the peer, unless the peer is a trusted proxy — then the
    /// rightmost address in the header that is not itself a trusted proxy (the left part of
    /// the header is whatever the client wrote, so it is never believed).
    pub fn client_addr(&self, peer: IpAddr, headers: &HeaderMap) -> IpAddr {
        if !self.trusts(peer) {
            return peer;
        }
        let hops = headers
            .get_all(self.header.as_str())
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .map(str::trim)
            .collect::<Vec<_>>();
        for hop in hops.iter().rev() {
            match hop.parse::<IpAddr>() {
                Ok(a) if self.trusts(a) => continue,
                Ok(a) => return a,
                // A hop that is not an address: nothing left of it can be trusted.
                Err(_) => return peer,
            }
        }
        peer
    }
}

/// The body-rate floor: at least `min_bytes` in every `window`.
#[derive(Clone, Copy, Debug)]
pub struct BodyFloor {
    pub min_bytes: u64,
    pub window: Duration,
}

/// Every limit's state.
pub struct Limits {
    general: Arc<Semaphore>,
    reserved: Option<Arc<Semaphore>>,
    per_client: usize,
    in_flight: Arc<DashMap<(Lane, Client), usize>>,
    rate: Option<DefaultKeyedRateLimiter<Client>>,
    /// `None` when the lockout is off (`--wrong-keys-per-min 0`).
    guesses: Option<DefaultKeyedRateLimiter<IpAddr>>,
    /// Addresses locked out of key checks, until when.
    locked: DashMap<IpAddr, Instant>,
    checks: AtomicU64,
    pub body_floor: Option<BodyFloor>,
    pub proxies: TrustedProxies,
}

/// A held place: a lane slot and the client's in-flight count, both given back on drop.
pub struct Admitted {
    _slot: OwnedSemaphorePermit,
    in_flight: Arc<DashMap<(Lane, Client), usize>>,
    key: (Lane, Client),
}

impl Drop for Admitted {
    fn drop(&mut self) {
        release(&self.in_flight, &self.key);
    }
}

/// One request of `key` fewer in flight; the entry goes at zero, so that the map holds only
/// clients with work in flight.
fn release(in_flight: &DashMap<(Lane, Client), usize>, key: &(Lane, Client)) {
    in_flight.remove_if_mut(key, |_, n| {
        *n = n.saturating_sub(1);
        *n == 0
    });
}

fn quota(per_min: u32, burst: u32) -> Option<Quota> {
    let per_min = NonZeroU32::new(per_min)?;
    let burst = NonZeroU32::new(burst.max(1))?;
    Some(Quota::per_minute(per_min).allow_burst(burst))
}

/// How often (in checks) idle clients are forgotten.
const FORGET_EVERY: u64 = 4096;

impl Limits {
    pub fn new(c: &ServeConfig) -> Result<Self, String> {
        Ok(Self {
            general: Arc::new(Semaphore::new(c.max_concurrent_requests.max(1))),
            // 0: no lane of their own — the reserved routes share the general one (the
            // benchmark's baseline; a deployment has no reason to want it).
            reserved: match c.reserved_concurrent_requests {
                0 => None,
                n => Some(Arc::new(Semaphore::new(n))),
            },
            per_client: c.max_in_flight_per_client.max(1),
            in_flight: Arc::new(DashMap::new()),
            rate: quota(c.rate_limit_per_min, c.rate_limit_burst)
                .map(DefaultKeyedRateLimiter::dashmap),
            guesses: quota(c.wrong_keys_per_min, c.wrong_keys_per_min)
                .map(DefaultKeyedRateLimiter::dashmap),
            locked: DashMap::new(),
            checks: AtomicU64::new(0),
            body_floor: (c.min_body_rate_bytes_s > 0).then(|| BodyFloor {
                min_bytes: c
                    .min_body_rate_bytes_s
                    .saturating_mul(c.body_rate_window_s.max(1)),
                window: Duration::from_secs(c.body_rate_window_s.max(1)),
            }),
            proxies: TrustedProxies::parse(&c.trusted_proxies, &c.client_ip_header)?,
        })
    }

    /// A place in `lane` for `client`, or the refusal: `429` when the client already has its
    /// share in flight (judged first: the abuser hears about its own excess), `503` when the
    /// lane is full.
    pub fn admit(&self, lane: Lane, client: Client) -> Result<Admitted, ApiError> {
        let key = (lane, client);
        {
            let mut n = self.in_flight.entry(key.clone()).or_insert(0);
            // A refusal needs n ≥ 1, so it never leaves a fresh zero entry behind.
            if *n >= self.per_client {
                return Err(too_many_in_flight(self.per_client));
            }
            *n += 1;
        }
        let semaphore = match (lane, &self.reserved) {
            (Lane::Reserved, Some(reserved)) => reserved,
            _ => &self.general,
        };
        let Ok(slot) = semaphore.clone().try_acquire_owned() else {
            release(&self.in_flight, &key);
            return Err(overloaded());
        };
        Ok(Admitted {
            _slot: slot,
            in_flight: self.in_flight.clone(),
            key,
        })
    }

    /// A token from `client`'s bucket, or the wait in seconds.
    pub fn take(&self, client: &Client) -> Result<(), u64> {
        self.maybe_forget();
        let Some(rate) = &self.rate else {
            return Ok(());
        };
        rate.check_key(client)
            .map_err(|n| wait_s(n.wait_time_from(DefaultClock::default().now())))
    }

    /// Is `addr` locked out of key checks (after too many wrong keys)? The wait if so.
    pub fn locked_out(&self, addr: IpAddr) -> Option<u64> {
        let until = *self.locked.get(&addr)?;
        let now = Instant::now();
        if until <= now {
            self.locked.remove(&addr);
            return None;
        }
        Some(wait_s(until - now))
    }

    /// Charges a wrong key to `addr`; over its quota, locks the address out and says how long.
    pub fn wrong_key(&self, addr: IpAddr) -> Option<u64> {
        self.maybe_forget();
        let guesses = self.guesses.as_ref()?;
        match guesses.check_key(&addr) {
            Ok(()) => None,
            Err(n) => {
                let wait = n.wait_time_from(DefaultClock::default().now());
                self.locked.insert(addr, Instant::now() + wait);
                Some(wait_s(wait))
            }
        }
    }

    /// Now and then, forgets clients whose buckets are full again (bounded memory under a
    /// flood of distinct keys or addresses).
    fn maybe_forget(&self) {
        if self.checks.fetch_add(1, Ordering::Relaxed) % FORGET_EVERY != 0 {
            return;
        }
        if let Some(rate) = &self.rate {
            rate.retain_recent();
            rate.shrink_to_fit();
        }
        if let Some(guesses) = &self.guesses {
            guesses.retain_recent();
            guesses.shrink_to_fit();
        }
        let now = Instant::now();
        self.locked.retain(|_, until| *until > now);
    }
}

fn wait_s(d: Duration) -> u64 {
    to_u64(d.as_secs_f64().ceil().max(1.0))
}

/// The `429` of a client over its rate.
pub fn rate_limited(retry_after_s: u64) -> ApiError {
    let mut e = ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "rate-limited",
        format!("too many requests for this key; retry in {retry_after_s} s"),
    );
    e.retry_after_s = Some(retry_after_s);
    e
}

/// The `429` of an address locked out after too many wrong keys.
pub fn locked_out(retry_after_s: u64) -> ApiError {
    let mut e = ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too-many-wrong-keys",
        format!(
            "too many unknown or revoked keys from this address; keys are not checked for {retry_after_s} s"
        ),
    );
    e.retry_after_s = Some(retry_after_s);
    e
}

/// The `429` of a client with as many requests in flight as it may have.
fn too_many_in_flight(n: usize) -> ApiError {
    let mut e = ApiError::new(
        StatusCode::TOO_MANY_REQUESTS,
        "too-many-in-flight",
        format!("this client already has {n} requests in flight; retry when one has finished"),
    );
    e.retry_after_s = Some(1);
    e
}

/// The `503` when every request slot of a lane is taken.
pub fn overloaded() -> ApiError {
    ApiError::unavailable(
        "overloaded",
        "the service is answering as many requests as it is configured for; retry shortly",
        1,
    )
}

/// The `408` of a body cut for coming too slowly.
pub fn body_too_slow(f: BodyFloor) -> ApiError {
    ApiError::new(
        StatusCode::REQUEST_TIMEOUT,
        "body-too-slow",
        format!(
            "the request body came slower than {} bytes in {} s; it was cut",
            f.min_bytes,
            f.window.as_secs()
        ),
    )
}

/// A request body under the [`BodyFloor`]: when a window passes with fewer bytes than the
/// floor, the body ends in an error and `cut` is set (the admission layer then answers 408,
/// whatever the handler made of the error).
pub struct FlooredBody {
    inner: Body,
    floor: BodyFloor,
    window_end: Instant,
    in_window: u64,
    timer: Pin<Box<tokio::time::Sleep>>,
    pub cut: Arc<AtomicBool>,
}

/// The error a cut body ends with.
#[derive(Debug, thiserror::Error)]
#[error("the request body came too slowly and was cut")]
pub struct BodyTooSlow;

impl FlooredBody {
    pub fn new(inner: Body, floor: BodyFloor) -> Self {
        let window_end = Instant::now() + floor.window;
        Self {
            inner,
            floor,
            window_end,
            in_window: 0,
            timer: Box::pin(tokio::time::sleep_until(window_end.into())),
            cut: Arc::new(AtomicBool::new(false)),
        }
    }

    /// Closes every window that has passed; false when one fell under the floor.
    fn windows_ok(&mut self, now: Instant) -> bool {
        if now < self.window_end {
            return true;
        }
        if self.in_window < self.floor.min_bytes {
            return false;
        }
        self.in_window = 0;
        self.window_end = now + self.floor.window;
        self.timer.as_mut().reset(self.window_end.into());
        true
    }
}

impl http_body::Body for FlooredBody {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<http_body::Frame<Bytes>, axum::Error>>> {
        let this = &mut *self;
        if this.cut.load(Ordering::Relaxed) {
            return Poll::Ready(Some(Err(axum::Error::new(BodyTooSlow))));
        }
        match Pin::new(&mut this.inner).poll_frame(cx) {
            Poll::Ready(Some(Ok(frame))) => {
                if let Some(d) = frame.data_ref() {
                    this.in_window += d.len() as u64;
                }
                if !this.windows_ok(Instant::now()) {
                    this.cut.store(true, Ordering::Relaxed);
                    return Poll::Ready(Some(Err(axum::Error::new(BodyTooSlow))));
                }
                Poll::Ready(Some(Ok(frame)))
            }
            Poll::Ready(end) => Poll::Ready(end),
            Poll::Pending => {
                // Waiting for the client: wake at the window's end to judge it.
                while this.timer.as_mut().poll(cx).is_ready() {
                    if !this.windows_ok(Instant::now()) {
                        this.cut.store(true, Ordering::Relaxed);
                        return Poll::Ready(Some(Err(axum::Error::new(BodyTooSlow))));
                    }
                }
                Poll::Pending
            }
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> http_body::SizeHint {
        self.inner.size_hint()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> ServeConfig {
        ServeConfig::with_data(std::path::PathBuf::from("/nonexistent"))
    }

    #[test]
    fn the_power_up_get_and_health_have_the_reserved_lane() {
        assert_eq!(
            Lane::of(&Method::GET, "/v1/units/SN-1/compensation"),
            Lane::Reserved
        );
        assert_eq!(Lane::of(&Method::GET, "/healthz"), Lane::Reserved);
        assert_eq!(Lane::of(&Method::GET, "/readyz"), Lane::Reserved);
        assert_eq!(
            Lane::of(&Method::POST, "/v1/units/SN-1/compensation"),
            Lane::General
        );
        assert_eq!(
            Lane::of(&Method::GET, "/v1/units/SN-1/compensation/history"),
            Lane::General
        );
        assert_eq!(
            Lane::of(&Method::GET, "/v1/units//compensation"),
            Lane::General
        );
        assert_eq!(Lane::of(&Method::GET, "/v1/fleet/alerts"), Lane::General);
    }

    #[test]
    fn a_client_holds_at_most_its_share_and_gets_it_back() {
        let mut c = config();
        c.max_in_flight_per_client = 2;
        let l = Limits::new(&c).expect("limits");
        let me = Client::Key("k1".into());
        let a = l.admit(Lane::General, me.clone()).expect("first");
        let _b = l.admit(Lane::General, me.clone()).expect("second");
        let third = l
            .admit(Lane::General, me.clone())
            .err()
            .expect("third refused");
        assert_eq!(third.problem.status, 429);
        assert!(
            l.admit(Lane::Reserved, me.clone()).is_ok(),
            "the reserved lane is counted apart"
        );
        assert!(l.admit(Lane::General, Client::Key("k2".into())).is_ok());
        drop(a);
        assert!(
            l.admit(Lane::General, me).is_ok(),
            "a finished request frees its place"
        );
    }

    #[test]
    fn with_no_reserved_slots_the_reserved_routes_share_the_general_lane() {
        let mut c = config();
        c.max_concurrent_requests = 1;
        c.reserved_concurrent_requests = 0;
        let l = Limits::new(&c).expect("limits");
        let _held = l
            .admit(Lane::General, Client::Key("a".into()))
            .expect("slot");
        let full = l
            .admit(Lane::Reserved, Client::Key("b".into()))
            .err()
            .expect("the one shared slot is taken");
        assert_eq!(full.problem.status, 503);
    }

    #[test]
    fn a_full_lane_is_503_and_leaves_the_other_lane_and_the_counts_alone() {
        let mut c = config();
        c.max_concurrent_requests = 1;
        let l = Limits::new(&c).expect("limits");
        let _held = l
            .admit(Lane::General, Client::Key("a".into()))
            .expect("slot");
        let full = l
            .admit(Lane::General, Client::Key("b".into()))
            .err()
            .expect("full");
        assert_eq!(full.problem.status, 503);
        assert!(l.admit(Lane::Reserved, Client::Key("b".into())).is_ok());
        assert!(
            !l.in_flight
                .contains_key(&(Lane::General, Client::Key("b".into()))),
            "a refused request holds no count"
        );
    }

    #[test]
    fn a_bucket_allows_its_burst_then_refuses_with_the_wait() {
        let mut c = config();
        c.rate_limit_per_min = 60;
        c.rate_limit_burst = 3;
        let l = Limits::new(&c).expect("limits");
        let k = Client::Key("k".into());
        for _ in 0..3 {
            assert!(l.take(&k).is_ok());
        }
        assert_eq!(l.take(&k), Err(1));
        assert!(
            l.take(&Client::Key("other".into())).is_ok(),
            "buckets are per client"
        );
        c.rate_limit_per_min = 0;
        assert!(
            Limits::new(&c).expect("limits").take(&k).is_ok(),
            "0 disables"
        );
    }

    #[test]
    fn wrong_keys_lock_out_only_their_address() {
        let mut c = config();
        c.wrong_keys_per_min = 3;
        let l = Limits::new(&c).expect("limits");
        let bad: IpAddr = "192.0.2.7".parse().expect("ip");
        let good: IpAddr = "192.0.2.8".parse().expect("ip");
        for _ in 0..3 {
            assert_eq!(l.wrong_key(bad), None);
        }
        assert!(
            l.locked_out(bad).is_none(),
            "not locked before the quota is spent"
        );
        let wait = l.wrong_key(bad).expect("over the quota");
        assert!(wait >= 1);
        assert!(l.locked_out(bad).is_some());
        assert!(l.locked_out(good).is_none());
        c.wrong_keys_per_min = 0;
        let off = Limits::new(&c).expect("limits");
        for _ in 0..100 {
            assert_eq!(off.wrong_key(bad), None, "0 turns the lockout off");
        }
        assert!(off.locked_out(bad).is_none());
    }

    #[test]
    fn only_a_trusted_proxy_names_the_client() {
        let p = TrustedProxies::parse(
            &["10.0.0.0/8".into(), "192.0.2.1".into()],
            "X-Forwarded-For",
        )
        .expect("parse");
        let mut h = HeaderMap::new();
        h.insert(
            "x-forwarded-for",
            "6.6.6.6, 203.0.113.9, 10.1.1.1".parse().expect("hv"),
        );
        let proxy: IpAddr = "10.0.0.2".parse().expect("ip");
        let stranger: IpAddr = "198.51.100.4".parse().expect("ip");
        assert_eq!(
            p.client_addr(proxy, &h),
            "203.0.113.9".parse::<IpAddr>().expect("ip"),
            "the rightmost hop that is not a proxy; the client-written left part is ignored"
        );
        assert_eq!(
            p.client_addr(stranger, &h),
            stranger,
            "an untrusted peer's header is ignored"
        );
        assert_eq!(p.client_addr(proxy, &HeaderMap::new()), proxy);
        assert!(TrustedProxies::parse(&["not-a-net".into()], "x").is_err());
    }

    #[tokio::test]
    async fn a_body_under_the_floor_is_cut_and_a_fast_one_is_not() {
        let floor = BodyFloor {
            min_bytes: 100,
            window: Duration::from_millis(200),
        };
        let (tx, rx) = tokio::sync::mpsc::channel::<Result<Bytes, std::io::Error>>(4);
        let slow = Body::from_stream(tokio_stream_of(rx));
        let body = FlooredBody::new(slow, floor);
        let cut = body.cut.clone();
        let sender = tokio::spawn(async move {
            for _ in 0..20 {
                if tx.send(Ok(Bytes::from_static(b"x"))).await.is_err() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        });
        let r = axum::body::to_bytes(Body::new(body), usize::MAX).await;
        assert!(
            r.is_err(),
            "a byte every 50 ms is under 100 bytes in 200 ms"
        );
        assert!(cut.load(Ordering::Relaxed));
        sender.abort();

        let fast = FlooredBody::new(Body::from(vec![7u8; 10_000]), floor);
        let cut = fast.cut.clone();
        let bytes = axum::body::to_bytes(Body::new(fast), usize::MAX)
            .await
            .expect("fast body");
        assert_eq!(bytes.len(), 10_000);
        assert!(!cut.load(Ordering::Relaxed));
    }

    fn tokio_stream_of(
        mut rx: tokio::sync::mpsc::Receiver<Result<Bytes, std::io::Error>>,
    ) -> impl futures_util::Stream<Item = Result<Bytes, std::io::Error>> {
        futures_util::stream::poll_fn(move |cx| rx.poll_recv(cx))
    }
}
