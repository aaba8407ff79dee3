//! Uploads: one flight per log whatever its encoding or racing twin, refusals that leave no
//! file (caps, dates, decompression bombs, a full queue, over-size bodies chunked or not), and a
//! log the estimator rejects saying why.

use super::support::*;
use recal::log::LogFormat;
use recal::sim::sensors::BiasSet;
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_log_plain_zstd_or_racing_gives_one_flight() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-2002", "UR-PSB").await;
    let csv = flight_log(
        "SN-2002",
        "2026-12-02T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Csv,
    );
    let first = app.upload("SN-2002", csv.clone(), "text/csv").await;
    assert_eq!(first.status(), 202);
    let id: Value = first.json().await.unwrap();
    let again = app.upload("SN-2002", zstd(&csv), "application/zstd").await;
    assert_eq!(again.status(), 200);
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], id["id"]);
    // The binary encoding of the same samples is the same flight too.
    let rlog = flight_log(
        "SN-2002",
        "2026-12-02T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Binary,
    );
    let bin: Value = app
        .upload("SN-2002", rlog, "application/octet-stream")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(bin["id"], id["id"]);
    // Two identical new uploads racing.
    let other = gzip(&flight_log(
        "SN-2002",
        "2026-12-03T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Csv,
    ));
    let (a, b) = tokio::join!(
        app.upload("SN-2002", other.clone(), "application/gzip"),
        app.upload("SN-2002", other, "application/gzip")
    );
    let mut statuses = [a.status().as_u16(), b.status().as_u16()];
    statuses.sort();
    let (a, b): (Value, Value) = (a.json().await.unwrap(), b.json().await.unwrap());
    assert_eq!(a["id"], b["id"]);
    assert_eq!(statuses, [200, 202]);
    let page: Value = app
        .get("/v1/units/SN-2002/flights?limit=1")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
    let cursor = page["next_cursor"].as_str().unwrap();
    let page2: Value = app
        .get(&format!(
            "/v1/units/SN-2002/flights?limit=5&cursor={cursor}"
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page2["items"].as_array().unwrap().len(), 1);
    assert!(page2["next_cursor"].is_null());
    assert_eq!(
        page["items"][0]["started_at"], "2026-12-03T06:00:00Z",
        "newest first"
    );
    // A different log whose time span overlaps an existing flight of the unit is flagged.
    let overlapping = flight_log(
        "SN-2002",
        "2026-12-02T06:30:00Z",
        "table2:4",
        None,
        LogFormat::Csv,
    );
    let r = app
        .upload("SN-2002", zstd(&overlapping), "application/zstd")
        .await;
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["overlaps_flight_id"], id["id"], "{v}");
    // Three flights, three logs: the re-uploads in other bytes left no file, nothing pending.
    let logs = app.files_in("logs").await;
    assert_eq!(logs.0, 3, "{logs:?}");
    assert_eq!(app.files_in("tmp").await, (0, 0));
    app.stop().await;
}

/// A refused upload leaves nothing behind: every refusal after the body was read (a wrong
/// take-off time, another aircraft) comes before the log is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_over_the_sample_or_duration_cap_is_refused_while_read_and_leaves_no_file() {
    // Settings: at most 100 000 samples (1000 s at 100 Hz), then at most 0.1 h.
    let app = spawn_app_with(|c| c.max_samples = 100_000).await;
    app.unit_on_aircraft("SN-2011", "UR-CAP").await;
    let log = flight_log(
        "SN-2011",
        "2026-01-01T08:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    let v = assert_problem(
        app.upload("SN-2011", log.clone(), "text/csv").await,
        413,
        "log-too-long",
        "more than the 100000 samples",
    )
    .await;
    assert!(v["line"].as_u64().is_some(), "names where: {v}");
    assert_eq!(
        app.files_in("logs").await,
        (0, 0),
        "a refused log leaves no file"
    );
    app.stop().await;
    let app = spawn_app_with(|c| c.max_flight_h = 0.1).await;
    app.unit_on_aircraft("SN-2011", "UR-CAP").await;
    let v = assert_problem(
        app.upload("SN-2011", log, "text/csv").await,
        413,
        "log-too-long",
        "longer than the 360 s",
    )
    .await;
    assert_eq!(v["field"], "t_s", "{v}");
    assert_eq!(app.files_in("logs").await, (0, 0));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_take_off_before_2000_or_over_a_day_ahead_is_refused_and_leaves_no_file() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-2010", "UR-PSA").await;
    let at = |t: time::OffsetDateTime| {
        t.replace_nanosecond(0)
            .unwrap()
            .format(&time::format_description::well_known::Rfc3339)
            .unwrap()
    };
    let now = time::OffsetDateTime::now_utc();
    for (started, says) in [
        ("1999-12-31T23:00:00Z".to_string(), "before 2000-01-01"),
        (at(now + time::Duration::hours(25)), "more than a day ahead"),
        ("9999-12-31T23:00:00Z".to_string(), "more than a day ahead"),
    ] {
        let log = flight_log("SN-2010", &started, "table2:1", None, LogFormat::Binary);
        let v = assert_problem(
            app.upload("SN-2010", zstd(&log), "application/zstd").await,
            422,
            "invalid-started-at",
            says,
        )
        .await;
        assert_eq!(v["field"], "started_at", "{v}");
    }
    // A compensation version the unit never had: the estimate's prior would be a guess.
    let log = flight_log_of(&Flight {
        compensation_version: Some(7),
        ..Flight::new(
            "SN-2010",
            &at(now - time::Duration::HOUR),
            BiasSet::named("table2:1").unwrap(),
        )
    });
    let v = assert_problem(
        app.upload("SN-2010", log, "application/octet-stream").await,
        422,
        "unknown-compensation-version",
        "version 7",
    )
    .await;
    assert_eq!(v["field"], "compensation_version", "{v}");
    // Another aircraft than the installation's: 409, and no file either.
    let r = app
        .post_json(
            "/v1/aircraft",
            json!({"registration": "UR-PSX", "aircraft_type": "B777-200ER"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let r = app
        .client
        .put(app.url("/v1/units/SN-2010/installation"))
        .json(&json!({"aircraft_registration": "UR-PSX", "position": 2}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let log = flight_log_of(
        &Flight::new(
            "SN-2010",
            &at(now + time::Duration::HOUR),
            BiasSet::named("table2:1").unwrap(),
        )
        .on("UR-PSA"),
    );
    assert_problem(
        app.upload("SN-2010", log, "application/octet-stream").await,
        409,
        "aircraft-mismatch",
        "UR-PSX",
    )
    .await;
    assert_eq!(app.files_in("logs").await, (0, 0));
    assert_eq!(app.files_in("tmp").await, (0, 0));
    // Within the day ahead is accepted (a recorder's clock may run fast).
    app.client
        .put(app.url("/v1/units/SN-2010/installation"))
        .json(&json!({"aircraft_registration": "UR-PSA", "position": 3}))
        .send()
        .await
        .unwrap();
    let log = flight_log(
        "SN-2010",
        &at(now + time::Duration::hours(23)),
        "table2:1",
        None,
        LogFormat::Binary,
    );
    let r = app.upload("SN-2010", log, "application/octet-stream").await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    assert_eq!(app.files_in("logs").await.0, 1);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_decompression_bomb_is_413_at_the_decoded_cap() {
    let app = spawn_app_with(|c| c.max_decoded_mb = 1).await;
    app.unit_on_aircraft("SN-6006", "UR-PSF").await;
    let csv = flight_log(
        "SN-6006",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    let packed = zstd(&csv);
    assert!(
        packed.len() < (1 << 20) * 20 && csv.len() > 10 << 20,
        "{} {}",
        packed.len(),
        csv.len()
    );
    assert_problem(
        app.upload("SN-6006", packed, "application/zstd").await,
        413,
        "payload-too-large",
        "limit",
    )
    .await;
    let page: Value = app
        .get("/v1/units/SN-6006/flights")
        .await
        .json()
        .await
        .unwrap();
    assert!(page["items"].as_array().unwrap().is_empty());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_503_with_retry_after() {
    let app = spawn_app_with(|c| {
        c.queue_limit = 0;
    })
    .await;
    app.unit_on_aircraft("SN-4004", "UR-PSD").await;
    let r = app
        .upload("SN-4004", b"# recal-log: 1\n".to_vec(), "text/csv")
        .await;
    assert_eq!(r.headers()["retry-after"], "30");
    assert_problem(r, 503, "queue-full", "waiting").await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_without_a_final_rest_window_ends_rejected_saying_which() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-5005", "UR-PSE").await;
    let log = flight_log(
        "SN-5005",
        "2026-12-01T06:00:00Z",
        "table2:1",
        Some(47.0),
        LogFormat::Binary,
    );
    let r = app.upload("SN-5005", zstd(&log), "application/zstd").await;
    assert_eq!(r.status(), 202);
    let f = app
        .wait_done(r.headers()["location"].to_str().unwrap())
        .await;
    assert_eq!(f["status"], "rejected");
    assert_eq!(f["problem_type"], "urn:recal:problem:no-final-rest-window");
    assert!(
        f["reason"]
            .as_str()
            .unwrap()
            .contains("no final rest window: the longest still stretch near the end lasts 4"),
        "{f}"
    );
    assert!(f["estimate"].is_null());
    app.stop().await;
}

/// Writes `raw` to a fresh connection and reads until the server closes it or 10 s pass.
async fn raw_exchange(addr: &str, raw: &[u8]) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    // The server may answer (and close) before it has read everything: a write error then
    // is the answer arriving early, not a failure.
    let _ = s.write_all(raw).await;
    let mut got = Vec::new();
    let _ = tokio::time::timeout(std::time::Duration::from_secs(10), s.read_to_end(&mut got)).await;
    String::from_utf8_lossy(&got).to_string()
}

fn chunked(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for c in body.chunks(64 << 10) {
        out.extend_from_slice(format!("{:x}\r\n", c.len()).as_bytes());
        out.extend_from_slice(c);
        out.extend_from_slice(b"\r\n");
    }
    out.extend_from_slice(b"0\r\n\r\n");
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_over_size_body_is_payload_too_large_chunked_or_not_and_hyper_answers_its_own_bare() {
    let app = spawn_app_with(|c| c.max_upload_mb = 1).await;
    app.unit_on_aircraft("SN-BIG", "UR-BIG").await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let auth = format!("Authorization: Bearer {ADMIN_TOKEN}\r\n");
    let is_413_problem = |text: &str| {
        text.starts_with("HTTP/1.1 413")
            && text.contains("application/problem+json")
            && text.contains("urn:recal:problem:payload-too-large")
    };
    // A JSON body over the 2 MiB JSON limit, declared and chunked.
    let json = format!("{{\"note\":\"{}\"}}", "a".repeat(3 << 20));
    for framing in ["declared", "chunked"] {
        let mut raw = format!(
            "POST /v1/units/SN-BIG/compensation HTTP/1.1\r\nHost: x\r\n{auth}Content-Type: application/json\r\n"
        )
        .into_bytes();
        if framing == "declared" {
            raw.extend_from_slice(format!("Content-Length: {}\r\n\r\n", json.len()).as_bytes());
            raw.extend_from_slice(json.as_bytes());
        } else {
            raw.extend_from_slice(b"Transfer-Encoding: chunked\r\n\r\n");
            raw.extend_from_slice(&chunked(json.as_bytes()));
        }
        let text = raw_exchange(&addr, &raw).await;
        assert!(
            is_413_problem(&text),
            "JSON {framing}: {}",
            &text[..text.len().min(600)]
        );
    }
    // An upload over the 1 MiB compressed cap, chunked (no Content-Length to refuse it by).
    let log = flight_log(
        "SN-BIG",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    assert!(log.len() > 2 << 20, "{}", log.len());
    let mut raw = format!(
        "POST /v1/units/SN-BIG/flights HTTP/1.1\r\nHost: x\r\n{auth}Content-Type: text/csv\r\nTransfer-Encoding: chunked\r\n\r\n"
    )
    .into_bytes();
    raw.extend_from_slice(&chunked(&log));
    let text = raw_exchange(&addr, &raw).await;
    assert!(
        is_413_problem(&text),
        "chunked upload: {}",
        &text[..text.len().min(600)]
    );
    // Before any handler, hyper answers alone — bare, empty, and closing (README says so):
    // a head over its limits is 431, a head that does not parse 400.
    let many = (0..200)
        .map(|i| format!("X-H{i}: v\r\n"))
        .collect::<String>();
    let text = raw_exchange(
        &addr,
        format!("GET /healthz HTTP/1.1\r\nHost: x\r\n{many}\r\n").as_bytes(),
    )
    .await;
    assert!(text.starts_with("HTTP/1.1 431"), "{text}");
    assert!(
        text.contains("content-length: 0") && text.contains("connection: close"),
        "{text}"
    );
    let text = raw_exchange(
        &addr,
        b"POST /v1/aircraft HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\nContent-Length: 7\r\n\r\nhello",
    )
    .await;
    assert!(text.starts_with("HTTP/1.1 400"), "{text}");
    assert!(
        text.contains("content-length: 0") && text.contains("connection: close"),
        "{text}"
    );
    // Nothing was stored by any of it.
    let page: Value = app
        .get("/v1/units/SN-BIG/flights")
        .await
        .json()
        .await
        .unwrap();
    assert!(page["items"].as_array().unwrap().is_empty(), "{page}");
    app.stop().await;
}

/// A stream of what `rx` receives (a request body sent piece by piece).
fn tokio_stream_of(
    rx: tokio::sync::mpsc::Receiver<Result<Vec<u8>, std::io::Error>>,
) -> impl futures_util::Stream<Item = Result<Vec<u8>, std::io::Error>> {
    futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|v| (v, rx)) })
}

/// A TCP relay to `upstream` that can be cut (every connection, current and new, refused)
/// and restored: the bucket "going away" under a running server.
struct Relay {
    addr: std::net::SocketAddr,
    open: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl Relay {
    async fn to(upstream: String) -> Relay {
        use std::sync::atomic::Ordering;
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let open = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
        let gate = open.clone();
        tokio::spawn(async move {
            loop {
                let (mut inbound, _) = listener.accept().await.unwrap();
                if !gate.load(Ordering::SeqCst) {
                    continue; // dropped: the connection is closed at once
                }
                let (upstream, gate) = (upstream.clone(), gate.clone());
                tokio::spawn(async move {
                    let mut out = tokio::net::TcpStream::connect(&upstream).await.unwrap();
                    let (mut ri, mut wi) = inbound.split();
                    let (mut ro, mut wo) = out.split();
                    // Both directions until either ends, or until the relay is cut.
                    let cut = async {
                        while gate.load(Ordering::SeqCst) {
                            tokio::time::sleep(std::time::Duration::from_millis(20)).await;
                        }
                    };
                    tokio::select! {
                        _ = tokio::io::copy(&mut ri, &mut wo) => {}
                        _ = tokio::io::copy(&mut ro, &mut wi) => {}
                        _ = cut => {}
                    }
                });
            }
        });
        Relay { addr, open }
    }

    fn set_open(&self, open: bool) {
        self.open.store(open, std::sync::atomic::Ordering::SeqCst);
    }
}

/// With the logs in a bucket (the suite's S3 pass; on the default directory there is no
/// bucket to lose, and the test says so): the bucket unreachable — before an upload, or in
/// the middle of its body — makes it `503 log-store-unavailable` with `Retry-After` (the
/// store's fault, not a malformed-log 400) within seconds, and nothing is stored; back, the
/// same upload is accepted. A fresh
/// temporary another process is writing survives a start (the sweep waits an hour).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_bucket_that_goes_away_is_503_and_nothing_is_lost_when_it_is_back() {
    let probe = tempfile::tempdir().unwrap();
    if test_logs_location(probe.path()).is_none() {
        eprintln!("logs on the default directory: no bucket to lose (run under scripts/with-s3)");
        return;
    }
    let endpoint = std::env::var("AWS_ENDPOINT_URL").unwrap();
    let relay = Relay::to(endpoint.trim_start_matches("http://").to_string()).await;
    let relayed = format!("http://{}", relay.addr);
    let app = spawn_app_with(|c| c.store.s3_endpoint = Some(relayed.clone())).await;
    app.post_json(
        "/v1/units",
        json!({"serial": "SN-S3", "part_number": "P", "sensor_class": "navigation"}),
    )
    .await;
    let log = flight_log(
        "SN-S3",
        "2026-03-01T08:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    relay.set_open(false);
    let started = std::time::Instant::now();
    let r = app
        .client
        .post(app.url("/v1/units/SN-S3/flights"))
        .header("content-type", "text/csv")
        .body(log.clone())
        .send()
        .await
        .unwrap();
    assert!(r.headers().contains_key("retry-after"));
    assert_problem(r, 503, "log-store-unavailable", "send it again later").await;
    let took = started.elapsed();
    assert!(took.as_secs() < 30, "the refusal took {took:?}");
    // Cut in mid-body: the upload began (its multipart upload started, 1 MiB read), then a
    // part cannot be sent.
    relay.set_open(true);
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<Vec<u8>, std::io::Error>>(4);
    let body = reqwest::Body::wrap_stream(tokio_stream_of(rx));
    let sending = tokio::spawn({
        let (client, url) = (app.client.clone(), app.url("/v1/units/SN-S3/flights"));
        async move {
            client
                .post(url)
                .header("content-type", "text/csv")
                .body(body)
                .send()
                .await
                .unwrap()
        }
    });
    assert!(
        log.len() > 12 << 20,
        "the log spans parts: {} bytes",
        log.len()
    );
    tx.send(Ok(log[..1 << 20].to_vec())).await.unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    relay.set_open(false);
    for chunk in log[1 << 20..].chunks(1 << 20) {
        if tx.send(Ok(chunk.to_vec())).await.is_err() {
            break;
        }
    }
    drop(tx);
    let r = sending.await.unwrap();
    assert!(r.headers().contains_key("retry-after"));
    assert_problem(r, 503, "log-store-unavailable", "send it again later").await;
    relay.set_open(true);
    assert_eq!(app.files_in("logs").await.0, 0, "nothing stored");
    let r = app
        .client
        .post(app.url("/v1/units/SN-S3/flights"))
        .header("content-type", "text/csv")
        .body(log)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "accepted once the bucket is back");
    let flight: Value = r.json().await.unwrap();
    let done = app
        .wait_done(&format!("/v1/flights/{}", flight["id"].as_str().unwrap()))
        .await;
    assert_eq!(done["status"], "done", "{done}");
    assert_eq!(app.files_in("logs").await.0, 1);
    // What is left is the one multipart upload the cut bucket could not be told to abort:
    // no object, no temp file — the bucket's lifecycle rule aborts it (README).
    assert_eq!(app.files_in("tmp").await, (1, 0));
    // A fresh temporary (another process's upload, complete but not yet copied) survives
    // a start: the sweep leaves it an hour.
    let bucket = test_logs_location(&app.dir.path().join("data")).unwrap();
    put_object(
        &bucket,
        "tmp/upload-of-another-process",
        &b"in progress"[..],
    )
    .await;
    let replica = spawn_replica_of(&app).await;
    let names: Vec<String> = bucket_objects(&bucket)
        .await
        .into_iter()
        .map(|o| o.0)
        .collect();
    assert!(
        names.contains(&"tmp/upload-of-another-process".to_string()),
        "{names:?}"
    );
    eprintln!("bucket unreachable: 503 after {took:?}");
    replica.stop().await;
    app.stop().await;
}
