//! Crash recovery with the real binary: killed at a named crash point while a flight is
//! processing, restarted on the same data dir, the flight ends done with exactly one estimate
//! and no attempt consumed.

use super::support::*;
use recal::log::LogFormat;
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

/// Starts `recal serve` on a free loopback port (admin token from `RECAL_ADMIN_TOKEN`);
/// returns the child and its base URL.
pub fn start_binary(data: &std::path::Path, crash_at: Option<&str>) -> (Child, String) {
    let (child, base, _) = start_binary_with(data, crash_at, &[], true);
    (child, base)
}

/// Starts `recal serve` with `extra` flags; returns the child, its base URL and the lines it
/// printed at start (the rest of its stdout is drained so that it never blocks).
pub fn start_binary_with(
    data: &std::path::Path,
    crash_at: Option<&str>,
    extra: &[&str],
    admin_env: bool,
) -> (Child, String, Vec<String>) {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_recal"));
    cmd.args([
        "serve",
        "--bind",
        "127.0.0.1:0",
        "--data",
        data.to_str().unwrap(),
        "--workers",
        "1",
    ])
    .args(extra)
    .env("RECAL_LOG", "warn")
    .stdout(Stdio::piped())
    .stderr(Stdio::null());
    if admin_env {
        cmd.env("RECAL_ADMIN_TOKEN", ADMIN_TOKEN);
    } else {
        cmd.env_remove("RECAL_ADMIN_TOKEN");
    }
    match crash_at {
        Some(p) => cmd.env("RECAL_CRASH_AT", p),
        None => cmd.env_remove("RECAL_CRASH_AT"),
    };
    let mut child = cmd.spawn().unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let mut lines = Vec::new();
    loop {
        let mut line = String::new();
        if out.read_line(&mut line).unwrap() == 0 {
            panic!("the server exited at start: {lines:?}");
        }
        let announced = line.starts_with("access control") || line.starts_with("  use it");
        lines.push(line.trim_end().to_string());
        if announced {
            break;
        }
    }
    std::thread::spawn(move || std::io::copy(&mut out, &mut std::io::sink()));
    let base = lines[0]
        .strip_prefix("recal listening on ")
        .unwrap_or_else(|| panic!("unexpected first line `{}`", lines[0]))
        .to_string();
    (child, base, lines)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_while_processing_resumes_to_done_with_one_estimate_and_no_attempt_used() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let client = client_with_key(ADMIN_TOKEN);
    let (mut child, base) = start_binary(&data, Some("after-claim"));
    let post = |path: &str, body: Value| client.post(format!("{base}{path}")).json(&body).send();
    assert_eq!(
        post(
            "/v1/aircraft",
            json!({"registration": "UR-CRS", "aircraft_type": "A330"})
        )
        .await
        .unwrap()
        .status(),
        201
    );
    assert_eq!(
        post(
            "/v1/units",
            json!({"serial": "SN-CRASH", "part_number": "P", "sensor_class": "navigation"})
        )
        .await
        .unwrap()
        .status(),
        201
    );
    let log = zstd(&flight_log(
        "SN-CRASH",
        "2026-12-01T06:00:00Z",
        "table2:5",
        None,
        LogFormat::Binary,
    ));
    let r = client
        .post(format!("{base}/v1/units/SN-CRASH/flights"))
        .header("content-type", "application/zstd")
        .body(log)
        .send()
        .await;
    // The worker may claim the flight — and abort the process — before the 202 reaches us:
    // the row is committed first, so either way the flight exists and must end done.
    if let Ok(r) = &r {
        assert_eq!(r.status(), 202, "acknowledged before the crash");
    }
    // The worker claims it and the process aborts at the crash point.
    let status = tokio::task::spawn_blocking(move || child.wait().unwrap())
        .await
        .unwrap();
    assert!(
        !status.success(),
        "the server must have died at the crash point"
    );

    let (mut child, base) = start_binary(&data, None);
    let page: Value = client
        .get(format!("{base}/v1/units/SN-CRASH/flights"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let flights = page["flights"].as_array().unwrap();
    assert_eq!(flights.len(), 1, "exactly one flight: {page}");
    let location = format!("/v1/flights/{}", flights[0]["id"].as_str().unwrap());
    let mut flight = Value::Null;
    for _ in 0..400 {
        flight = client
            .get(format!("{base}{location}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if flight["status"] != "queued" && flight["status"] != "processing" {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(flight["status"], "done", "{flight}");
    assert_eq!(
        flight["attempts"], 0,
        "a claim cut short by a crash is not an attempt"
    );
    let url = format!("sqlite://{}", data.join("recal.db").display());
    let store = recal::store::sqlite::SqliteStore::open(&url).await.unwrap();
    let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM estimates")
        .fetch_one(store.pool())
        .await
        .unwrap();
    assert_eq!(n, 1);
    assert_eq!(store.integrity_check().await.unwrap(), "ok");
}
