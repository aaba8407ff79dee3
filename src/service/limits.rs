//! Overload limits, each answered in problem+json: a concurrency limit over all requests
//! (`503` + `Retry-After` when full, never an unbounded queue) and a per-key rate limit
//! (`429` + `Retry-After`; token bucket per API key, or per client address without one). The
//! cached power-up GET is exempt from the rate limit by default: a fleet of units at power-up
//! is a thundering herd.

use super::problem::ApiError;
use axum::http::StatusCode;
use std::collections::HashMap;
use std::sync::Mutex;
use std::time::Instant;

/// A token bucket per client.
pub struct RateLimiter {
    per_s: f64,
    burst: f64,
    buckets: Mutex<HashMap<String, (f64, Instant)>>,
}

impl RateLimiter {
    /// `per_min` requests a minute sustained, `burst` at once; `per_min = 0` disables it.
    pub fn new(per_min: u32, burst: u32) -> Self {
        Self {
            per_s: f64::from(per_min) / 60.0,
            burst: f64::from(burst.max(1)),
            buckets: Mutex::new(HashMap::new()),
        }
    }

    /// Takes a token for `client`, or says in how many seconds one will be there.
    pub fn take(&self, client: &str) -> Result<(), u64> {
        if self.per_s <= 0.0 {
            return Ok(());
        }
        let now = Instant::now();
        let Ok(mut m) = self.buckets.lock() else {
            return Ok(());
        };
        if m.len() > 100_000 {
            // Bounded memory under a flood of distinct clients: forget full buckets.
            let (per_s, burst) = (self.per_s, self.burst);
            m.retain(|_, (t, at)| *t + now.duration_since(*at).as_secs_f64() * per_s < burst);
        }
        let (tokens, at) = m.entry(client.to_string()).or_insert((self.burst, now));
        *tokens = (*tokens + now.duration_since(*at).as_secs_f64() * self.per_s).min(self.burst);
        *at = now;
        if *tokens >= 1.0 {
            *tokens -= 1.0;
            Ok(())
        } else {
            Err(((1.0 - *tokens) / self.per_s).ceil().max(1.0) as u64)
        }
    }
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

/// The `503` when every request slot is taken.
pub fn overloaded() -> ApiError {
    ApiError::unavailable(
        "overloaded",
        "the service is answering as many requests as it is configured for; retry shortly",
        1,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_allows_its_burst_then_refuses_with_the_wait() {
        let r = RateLimiter::new(60, 3);
        for _ in 0..3 {
            assert!(r.take("k").is_ok());
        }
        assert_eq!(r.take("k"), Err(1));
        assert!(r.take("other").is_ok(), "buckets are per client");
        assert!(RateLimiter::new(0, 1).take("k").is_ok(), "0 disables");
    }
}
