//! Overload and abuse limits, each answered in problem+json. The settings each test runs with
//! are set beside it (the defaults — 10 s head, 30 s request, 512 + 256 reserved requests at
//! once, 16 in flight per client, bodies ≥ 1 KiB/s over 10 s windows, 6000 requests a minute
//! per key with a burst of 1000, 30 wrong keys a minute per address, power-up exempt — are too
//! generous to provoke here).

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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn wrong_keys_lock_their_address_out_of_key_checks_but_never_out_of_health_or_sign_in() {
    // Settings: 5 wrong keys a minute per address; the default request rate.
    let app = spawn_app_with(|c| c.wrong_keys_per_min = 5).await;
    let guesser = client_with_key(&format!("recal_{}", "e".repeat(64)));
    let mut statuses = Vec::new();
    for _ in 0..6 {
        let r = guesser.get(app.url("/v1/units")).send().await.unwrap();
        statuses.push(r.status().as_u16());
        if r.status() == 429 {
            assert!(r.headers().contains_key("retry-after"));
            assert_problem(r, 429, "too-many-wrong-keys", "not checked").await;
        }
    }
    assert_eq!(statuses, [401, 401, 401, 401, 401, 429]);
    // Locked out, the address gets no key check at all (a right guess would look the same)…
    let r = app.get("/v1/units").await;
    assert_problem(r, 429, "too-many-wrong-keys", "not checked").await;
    let r = reqwest::Client::new()
        .post(app.url("/ui/sign-in"))
        .form(&[("api_key", ADMIN_TOKEN)])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 429, "the sign-in form is a key check too");
    // …but health and the sign-in page still answer it, again and again.
    for _ in 0..50 {
        assert_eq!(app.get("/healthz").await.status(), 200);
        assert_eq!(app.get("/readyz").await.status(), 200);
        assert_eq!(app.get("/ui/sign-in").await.status(), 200);
    }
    app.stop().await;
}

/// Sends `head`, then one body byte every `every` until the server answers; the answer.
async fn trickle(addr: &str, head: &str, every: Duration) -> (u16, String, Duration) {
    use tokio::io::AsyncReadExt;
    let started = Instant::now();
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(head.as_bytes()).await.unwrap();
    let mut got = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        tokio::select! {
            n = s.read(&mut buf) => {
                let n = n.unwrap_or(0);
                if n == 0 { break }
                got.extend_from_slice(&buf[..n]);
                let text = String::from_utf8_lossy(&got);
                if text.contains("\r\n\r\n") && text.trim_end().ends_with('}') { break }
            }
            _ = tokio::time::sleep(every) => {
                if s.write_all(b"x").await.is_err() { break }
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "no answer to a trickled body"
        );
    }
    let text = String::from_utf8_lossy(&got).to_string();
    let status = text
        .split_whitespace()
        .nth(1)
        .unwrap_or("0")
        .parse()
        .unwrap_or(0);
    (status, text, started.elapsed())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_body_slower_than_the_floor_is_cut_with_408_on_uploads_and_json_routes_alike() {
    // Settings: bodies must bring 200 bytes in every 1 s window; request timeout 30 s.
    let app = spawn_app_with(|c| {
        c.min_body_rate_bytes_s = 200;
        c.body_rate_window_s = 1;
    })
    .await;
    app.unit_on_aircraft("SN-SLOW", "UR-SLW").await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let upload = format!(
        "POST /v1/units/SN-SLOW/flights HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: text/csv\r\nContent-Length: 1000000\r\n\r\n# recal"
    );
    let (status, text, took) = trickle(&addr, &upload, Duration::from_millis(20)).await;
    assert_eq!(status, 408, "{text}");
    assert!(text.contains("urn:recal:problem:body-too-slow"), "{text}");
    assert!(
        took < Duration::from_secs(5),
        "cut after its first window, not at the end: {took:?}"
    );
    assert_eq!(
        app.files_in("logs").await.0,
        0,
        "a cut upload leaves no file"
    );
    let json = format!(
        "POST /v1/aircraft HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: application/json\r\nContent-Length: 5000\r\n\r\n{{"
    );
    let (status, text, _) = trickle(&addr, &json, Duration::from_millis(20)).await;
    assert_eq!(status, 408, "{text}");
    assert!(text.contains("urn:recal:problem:body-too-slow"), "{text}");
    // A body over the floor goes through.
    let mut ok = tokio::net::TcpStream::connect(&addr).await.unwrap();
    let body = br#"{"registration":"UR-FAST","aircraft_type":"A320"}"#;
    ok.write_all(format!("POST /v1/aircraft HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n", body.len()).as_bytes()).await.unwrap();
    ok.write_all(body).await.unwrap();
    let mut answer = String::new();
    tokio::io::AsyncReadExt::read_to_string(&mut ok, &mut answer)
        .await
        .unwrap();
    assert!(answer.starts_with("HTTP/1.1 201"), "{answer}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_client_holds_only_its_share_and_health_and_power_up_keep_a_lane_of_their_own() {
    // Settings: 2 general requests at once, 2 in flight per client, request timeout 5 s.
    let app = spawn_app_with(|c| {
        c.max_concurrent_requests = 2;
        c.max_in_flight_per_client = 2;
        c.request_timeout_s = 5;
    })
    .await;
    app.unit_on_aircraft("SN-LANE", "UR-LNE").await;
    let unit = app.key("unit", Some("SN-LANE"), "SN-LANE").await;
    let viewer = app.key("viewer", None, "vic").await;
    let addr = app.base.trim_start_matches("http://").to_string();
    // The admin key stalls two bodies: its share, and every general slot.
    let _a = stalled_post(&addr).await;
    let _b = stalled_post(&addr).await;
    tokio::time::sleep(Duration::from_millis(200)).await;
    let r = app.get("/v1/units").await;
    assert_problem(r, 429, "too-many-in-flight", "in flight").await;
    let r = viewer.get(app.url("/v1/units")).send().await.unwrap();
    assert_problem(r, 503, "overloaded", "retry").await;
    // The reserved lane answers all the same.
    for _ in 0..20 {
        assert_eq!(app.get("/healthz").await.status(), 200);
        let s = unit
            .get(app.url("/v1/units/SN-LANE/compensation"))
            .send()
            .await
            .unwrap()
            .status();
        assert_eq!(s, 404, "no set yet — answered, not 503");
    }
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_client_address_comes_from_a_trusted_proxys_header_only() {
    // Settings: 60 requests a minute per client, burst 2; then the loopback as trusted proxy.
    async fn statuses(app: &TestApp, forwarded_for: &str, n: usize) -> Vec<u16> {
        let mut out = Vec::new();
        for _ in 0..n {
            let r = reqwest::Client::new()
                .get(app.url("/openapi.json"))
                .header("x-forwarded-for", forwarded_for)
                .send()
                .await
                .unwrap();
            out.push(r.status().as_u16());
        }
        out
    }
    let tight = |c: &mut recal::service::config::ServeConfig| {
        c.rate_limit_per_min = 60;
        c.rate_limit_burst = 2;
    };
    let app = spawn_app_with(tight).await;
    assert_eq!(statuses(&app, "203.0.113.1", 2).await, [200, 200]);
    assert_eq!(
        statuses(&app, "203.0.113.2", 1).await,
        [429],
        "from an untrusted peer the header is the client's own word, and ignored"
    );
    app.stop().await;
    let app = spawn_app_with(|c| {
        tight(c);
        c.trusted_proxies = vec!["127.0.0.0/8".into()];
    })
    .await;
    assert_eq!(statuses(&app, "203.0.113.1", 3).await, [200, 200, 429]);
    assert_eq!(
        statuses(&app, "203.0.113.2", 2).await,
        [200, 200],
        "behind the proxy, each client has its own bucket"
    );
    assert_eq!(
        statuses(&app, "203.0.113.2, 203.0.113.1", 1).await,
        [429],
        "the rightmost hop is the one the proxy saw"
    );
    app.stop().await;
}
