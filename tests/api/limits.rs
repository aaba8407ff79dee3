//! Overload limits, each answered in problem+json. The settings each test runs with are set
//! beside it (the defaults — 10 s head, 30 s request, 512 requests at once, 6000 requests a
//! minute per key with a burst of 1000, power-up exempt — are too generous to provoke here).

use super::support::*;
use std::time::{Duration, Instant};
use tokio::io::AsyncWriteExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_slow_request_head_gets_408_and_the_server_stays_healthy() {
    // Settings: header timeout 1 s.
    let app = spawn_app_with(|c| c.header_timeout_s = 1).await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let started = Instant::now();
    // Half a head, then nothing: the slowloris shape.
    let (status, text) = head_only(&addr, "GET /v1/units HTTP/1.1\r\nHost: x\r\n").await;
    assert_eq!(status, 408, "{text}");
    assert!(
        text.contains("application/problem+json")
            && text.contains("urn:recal:problem:header-timeout"),
        "{text}"
    );
    assert!(started.elapsed() < Duration::from_secs(5));
    assert_eq!(app.get("/healthz").await.status(), 200);
    app.stop().await;
}

/// A request that promises 100 bytes of body and sends 8.
fn stalled_request() -> String {
    format!(
        "POST /v1/aircraft HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"regis"
    )
}

/// Opens a request whose body never finishes (it holds a request slot until its timeout).
async fn stalled_post(addr: &str) -> tokio::net::TcpStream {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(stalled_request().as_bytes()).await.unwrap();
    s
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_slower_than_the_timeout_gets_408() {
    // Settings: request timeout 1 s.
    let app = spawn_app_with(|c| c.request_timeout_s = 1).await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let (status, text) = head_only(&addr, &stalled_request()).await;
    assert_eq!(status, 408, "{text}");
    assert!(text.contains("urn:recal:problem:timeout"), "{text}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn past_the_concurrency_limit_requests_get_503_with_retry_after() {
    // Settings: 2 requests at once, request timeout 5 s.
    let app = spawn_app_with(|c| {
        c.max_concurrent_requests = 2;
        c.request_timeout_s = 5;
    })
    .await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let _a = stalled_post(&addr).await;
    let _b = stalled_post(&addr).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let r = app.get("/v1/units").await;
    assert_eq!(r.headers()["retry-after"], "1");
    assert_problem(r, 503, "overloaded", "retry").await;
    drop((_a, _b));
    // The slots come back when the stalled requests end.
    let mut ok = false;
    for _ in 0..100 {
        if app.get("/v1/units").await.status() == 200 {
            ok = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ok, "slots never freed");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_key_over_its_rate_gets_429_with_retry_after_but_power_up_is_exempt() {
    // Settings: 60 requests a minute per key, burst 5; power-up exempt (the default).
    let app = spawn_app_with(|c| {
        c.rate_limit_per_min = 60;
        c.rate_limit_burst = 5;
    })
    .await;
    app.unit_on_aircraft("SN-RATE", "UR-RTE").await; // 3 requests of the admin's 5
    let viewer = app.key("viewer", None, "vic").await;
    for _ in 0..5 {
        assert_eq!(
            viewer
                .get(app.url("/v1/units"))
                .send()
                .await
                .unwrap()
                .status(),
            200
        );
    }
    let r = viewer.get(app.url("/v1/units")).send().await.unwrap();
    let wait: u64 = r.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!((1..=2).contains(&wait), "{wait}");
    assert_problem(r, 429, "rate-limited", "retry in").await;
    // Another key has its own bucket; the unit's power-up reads are not counted.
    let unit = app.key("unit", Some("SN-RATE"), "SN-RATE").await;
    for _ in 0..50 {
        let s = unit
            .get(app.url("/v1/units/SN-RATE/compensation"))
            .send()
            .await
            .unwrap()
            .status();
        assert_eq!(s, 404, "no set published yet, and never 429");
    }
    // Guessing keys is rate-limited too: wrong keys cost the client address its tokens.
    let guesser = client_with_key(&format!("recal_{}", "e".repeat(64)));
    let mut statuses = Vec::new();
    for _ in 0..6 {
        statuses.push(
            guesser
                .get(app.url("/v1/units"))
                .send()
                .await
                .unwrap()
                .status()
                .as_u16(),
        );
    }
    assert_eq!(statuses, [401, 401, 401, 401, 401, 429]);
    // The bucket refills at the configured rate.
    tokio::time::sleep(Duration::from_millis(1100)).await;
    assert_eq!(
        viewer
            .get(app.url("/v1/units"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    app.stop().await;

    // Settings: the same, with the power-up GET rate-limited too.
    let app = spawn_app_with(|c| {
        c.rate_limit_per_min = 60;
        c.rate_limit_burst = 5;
        c.rate_limit_power_up = true;
    })
    .await;
    app.unit_on_aircraft("SN-RATE", "UR-RTE").await;
    let unit = app.key("unit", Some("SN-RATE"), "SN-RATE").await;
    let mut statuses = Vec::new();
    for _ in 0..7 {
        statuses.push(
            unit.get(app.url("/v1/units/SN-RATE/compensation"))
                .send()
                .await
                .unwrap()
                .status()
                .as_u16(),
        );
    }
    assert_eq!(statuses, [404, 404, 404, 404, 404, 429, 429]);
    app.stop().await;
}
