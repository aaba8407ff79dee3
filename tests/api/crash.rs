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

/// The servers' stderr, appended to `<data>.server.log` (shown when a start fails).
fn server_log(data: &std::path::Path) -> Stdio {
    std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(data.with_extension("server.log"))
        .map(Stdio::from)
        .unwrap_or_else(|_| Stdio::null())
}

/// Starts `recal serve` with `extra` flags; returns the child, its base URL and the lines it
/// printed at start (the rest of its stdout is drained so that it never blocks).
pub fn start_binary_with(
    data: &std::path::Path,
    crash_at: Option<&str>,
    extra: &[&str],
    admin_env: bool,
) -> (Child, String, Vec<String>) {
    match launch(data, crash_at, extra, admin_env) {
        Ok(started) => started,
        Err(mut child) => {
            let _ = child.wait();
            let log =
                std::fs::read_to_string(data.with_extension("server.log")).unwrap_or_default();
            panic!("the server exited at start:\n{log}");
        }
    }
}

/// Starts `recal serve`; `Err(child)` when it exits before listening (a crash point at start).
pub fn launch(
    data: &std::path::Path,
    crash_at: Option<&str>,
    extra: &[&str],
    admin_env: bool,
) -> Result<(Child, String, Vec<String>), Child> {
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
    .args(crate::support::logs_args(data))
    .env("RECAL_LOG", "warn")
    .stdout(Stdio::piped())
    .stderr(server_log(data));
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
        if out.read_line(&mut line).unwrap_or(0) == 0 {
            return Err(child);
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
    Ok((child, base, lines))
}

/// Uploads one log to a server that aborts right after a worker claims it, and waits for it to
/// die: the flight is left `processing`.
async fn a_flight_claimed_when_the_server_died(data: &std::path::Path, client: &reqwest::Client) {
    let (mut child, base) = start_binary(data, Some("after-claim"));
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
    // the row is committed first, so either way the flight exists.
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
}

/// The one flight of SN-CRASH once it has left queued/processing.
async fn the_one_flight_when_settled(base: &str, client: &reqwest::Client) -> Value {
    let page: Value = client
        .get(format!("{base}/v1/units/SN-CRASH/flights"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let flights = page["items"].as_array().unwrap();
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
    flight
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_while_processing_resumes_to_done_with_one_estimate_and_no_attempt_used() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let client = client_with_key(ADMIN_TOKEN);
    a_flight_claimed_when_the_server_died(&data, &client).await;
    let (mut child, base) = start_binary(&data, None);
    let flight = the_one_flight_when_settled(&base, &client).await;
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(flight["status"], "done", "{flight}");
    assert_eq!(
        flight["attempts"], 0,
        "a claim cut short by a crash is not an attempt"
    );
    let db = crate::support::TestDb::of(&data).await;
    assert_eq!(db.count("SELECT COUNT(*) FROM estimates").await, 1);
    db.assert_sound().await;
    db.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_log_over_todays_caps_is_rejected_once_not_retried() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let client = client_with_key(ADMIN_TOKEN);
    a_flight_claimed_when_the_server_died(&data, &client).await;
    // Restarted with a sample cap below the stored log's 1 h at 100 Hz.
    let (mut child, base, _) = start_binary_with(&data, None, &["--max-samples", "100000"], true);
    let flight = the_one_flight_when_settled(&base, &client).await;
    child.kill().unwrap();
    child.wait().unwrap();
    assert_eq!(flight["status"], "rejected", "{flight}");
    assert_eq!(flight["attempts"], 0, "no attempt spent on it: {flight}");
    assert_eq!(
        flight["problem_type"], "urn:recal:problem:log-too-long",
        "{flight}"
    );
    assert!(
        flight["reason"].as_str().unwrap().contains("100000"),
        "{flight}"
    );
}

/// The logs of the crash test: one simulated flight under many start times (distinct flights).
fn crash_logs(n: usize) -> Vec<(String, Vec<u8>)> {
    use recal::log::{LogFormat, LogHeader, LogWriter};
    use recal::sim::profile::ProfileParams;
    use recal::sim::sensors::{BiasSet, SensorErrors};
    use recal::sim::{SimConfig, simulate};
    let f = simulate(&SimConfig {
        profile: ProfileParams {
            seed: 4,
            ..ProfileParams::hop_1h()
        },
        sensors: SensorErrors {
            bias: BiasSet::named("table1:1").unwrap(),
            ..Default::default()
        },
        ..SimConfig::default()
    });
    (0..n)
        .map(|k| {
            let started =
                time::macros::datetime!(2026-06-01 06:00 UTC) + time::Duration::days(k as i64);
            let mut h = LogHeader::new("SN-KILL", started, 100.0, f.start_lat_deg, f.start_lon_deg);
            h.aircraft = Some("UR-KIL".into());
            let mut w = LogWriter::new(Vec::new(), &h, LogFormat::Binary, true).unwrap();
            w.write_samples(&f.samples).unwrap();
            let at = started
                .format(&time::format_description::well_known::Rfc3339)
                .unwrap();
            (at, zstd(&w.finish().unwrap()))
        })
        .collect()
}

/// Uploads the logs `which` concurrently; returns (log index, flight id) for each acknowledged.
async fn upload_all(
    client: &reqwest::Client,
    base: &str,
    logs: &[(String, Vec<u8>)],
    which: &[usize],
) -> Vec<(usize, String)> {
    let tasks: Vec<_> = which
        .iter()
        .map(|&k| {
            let (client, url, body) = (
                client.clone(),
                format!("{base}/v1/units/SN-KILL/flights"),
                logs[k].1.clone(),
            );
            tokio::spawn(async move {
                // As a unit would: a 429 or 503 (its key's share of requests in flight, a
                // full queue) is tried again after its Retry-After — also when the refusal
                // came while the body was still going out and broke the connection. A
                // server that is not there (killed) ends the attempt.
                let mut tries = 0;
                let r = loop {
                    tries += 1;
                    let sent = client
                        .post(&url)
                        .header("content-type", "application/zstd")
                        .body(body.clone())
                        .send()
                        .await;
                    let r = match sent {
                        Ok(r) => r,
                        Err(e) if !e.is_connect() && tries <= 30 => {
                            tokio::time::sleep(std::time::Duration::from_secs(1)).await;
                            continue;
                        }
                        Err(_) => return None,
                    };
                    let busy = r.status() == 429 || r.status() == 503;
                    if !busy || tries > 30 {
                        break r;
                    }
                    let wait: u64 = r
                        .headers()
                        .get("retry-after")
                        .and_then(|v| v.to_str().ok()?.parse().ok())
                        .unwrap_or(1);
                    tokio::time::sleep(std::time::Duration::from_secs(wait)).await;
                };
                if r.status() != 202 && r.status() != 200 {
                    return None;
                }
                let v: Value = r.json().await.ok()?;
                Some((k, v["id"].as_str()?.to_string()))
            })
        })
        .collect();
    let mut acked = Vec::new();
    for t in tasks {
        if let Ok(Some(a)) = t.await {
            acked.push(a);
        }
    }
    acked
}

/// The unit's flights as (started_at, id, status).
async fn flights_of(client: &reqwest::Client, base: &str) -> Vec<(String, String, String)> {
    let page: Value = client
        .get(format!("{base}/v1/units/SN-KILL/flights?limit=200"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    page["items"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            (
                f["started_at"].as_str().unwrap().to_string(),
                f["id"].as_str().unwrap().to_string(),
                f["status"].as_str().unwrap().to_string(),
            )
        })
        .collect()
}

fn wait_exit(child: &mut Child, within: std::time::Duration) -> Option<std::process::ExitStatus> {
    let until = std::time::Instant::now() + within;
    while std::time::Instant::now() < until {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    None
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn named_crash_points_and_random_kills_lose_and_duplicate_nothing() {
    use rand::{Rng, SeedableRng};
    use std::collections::{BTreeMap, BTreeSet};
    let kills: usize = std::env::var("RECAL_CRASH_KILLS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let seed: u64 = std::env::var("RECAL_CRASH_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20_261_213);
    eprintln!(
        "crash test: seed {seed}, {kills} random kills (RECAL_CRASH_SEED, RECAL_CRASH_KILLS)"
    );
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let started = std::time::Instant::now();
    let logs = crash_logs(30);
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let client = client_with_key(ADMIN_TOKEN);
    let (mut child, base) = start_binary(&data, None);
    for (path, body) in [
        (
            "/v1/aircraft",
            json!({"registration": "UR-KIL", "aircraft_type": "A330"}),
        ),
        (
            "/v1/units",
            json!({"serial": "SN-KILL", "part_number": "P", "sensor_class": "navigation"}),
        ),
    ] {
        let r = client
            .post(format!("{base}{path}"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let mut acked: BTreeMap<usize, String> = BTreeMap::new();
    let mut sent: BTreeSet<usize> = BTreeSet::new();
    let mut next_log = 0;
    let fresh = |n: usize, next_log: &mut usize| -> Vec<usize> {
        let v: Vec<usize> = (*next_log..(*next_log + n).min(logs.len())).collect();
        *next_log += v.len();
        v
    };
    let record = |got: Vec<(usize, String)>, acked: &mut BTreeMap<usize, String>| {
        for (k, id) in got {
            if let Some(old) = acked.insert(k, id.clone()) {
                assert_eq!(old, id, "log {k} acknowledged as two flights");
            }
        }
    };
    // Named crash points, each hit by a real abort (SIGABRT), then a restart.
    let points = [
        "during-streaming",
        "after-parse",
        "after-temp-fsync",
        "after-rename",
        "before-commit",
        "after-commit",
        "after-claim",
        "during-processing",
    ];
    let mut hit = Vec::new();
    for point in points {
        // A worker's crash point can fire at start, on a flight an earlier phase queued.
        let (mut child, batch) = match launch(&data, Some(point), &[], true) {
            Ok((child, base, _)) => {
                let batch = fresh(2, &mut next_log);
                sent.extend(&batch);
                let got = upload_all(&client, &base, &logs, &batch).await;
                if !matches!(point, "after-commit" | "after-claim" | "during-processing") {
                    assert!(
                        got.is_empty(),
                        "{point}: nothing is acknowledged before the commit"
                    );
                }
                record(got, &mut acked);
                (child, batch)
            }
            Err(child) => (child, Vec::new()),
        };
        let before_commit = !matches!(point, "after-commit" | "after-claim" | "during-processing");
        let status = tokio::task::spawn_blocking(move || {
            let s = wait_exit(&mut child, std::time::Duration::from_secs(120));
            if s.is_none() {
                let _ = child.kill();
            }
            s
        })
        .await
        .unwrap()
        .unwrap_or_else(|| panic!("{point} was never reached"));
        #[cfg(unix)]
        {
            use std::os::unix::process::ExitStatusExt;
            assert_eq!(
                status.signal(),
                Some(6),
                "{point}: the process must abort there, got {status:?}"
            );
        }
        hit.push(point);
        // Restarted: an upload cut before its commit left no row.
        let (mut child, base) = start_binary(&data, None);
        let rows: BTreeSet<String> = flights_of(&client, &base)
            .await
            .into_iter()
            .map(|f| f.0)
            .collect();
        for k in &batch {
            if before_commit {
                assert!(
                    !rows.contains(&logs[*k].0),
                    "{point}: an unacknowledged upload left a row"
                );
            }
        }
        child.kill().unwrap();
        child.wait().unwrap();
    }
    // kill -9 on a seeded schedule while uploads stream in and workers run.
    for _ in 0..kills {
        let (mut child, base) = start_binary(&data, None);
        let mut batch: Vec<usize> = sent
            .iter()
            .copied()
            .filter(|k| !acked.contains_key(k))
            .collect();
        let new = fresh(rng.gen_range(1..=3), &mut next_log);
        sent.extend(&new);
        batch.extend(new);
        if batch.is_empty() {
            batch.push(rng.gen_range(0..logs.len().min(next_log.max(1))));
        }
        let delay = std::time::Duration::from_millis(rng.gen_range(20..1500));
        let uploads = {
            let (client, base, logs, batch) =
                (client.clone(), base.clone(), logs.clone(), batch.clone());
            tokio::spawn(async move { upload_all(&client, &base, &logs, &batch).await })
        };
        tokio::time::sleep(delay).await;
        child.kill().unwrap();
        child.wait().unwrap();
        record(uploads.await.unwrap(), &mut acked);
    }
    // The end: retry what was never acknowledged (as a unit would), let the queue drain.
    let (mut child, base) = start_binary(&data, None);
    let retry: Vec<usize> = sent
        .iter()
        .copied()
        .filter(|k| !acked.contains_key(k))
        .collect();
    let got = upload_all(&client, &base, &logs, &retry).await;
    assert_eq!(got.len(), retry.len(), "every retry is acknowledged");
    record(got, &mut acked);
    let mut flights = Vec::new();
    for _ in 0..2400 {
        flights = flights_of(&client, &base).await;
        if flights
            .iter()
            .all(|f| f.2 != "queued" && f.2 != "processing")
        {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    child.kill().unwrap();
    child.wait().unwrap();
    // Every acknowledged upload exists exactly once, done or rejected; nothing else exists.
    assert_eq!(acked.len(), sent.len());
    let by_start: BTreeMap<&str, Vec<&(String, String, String)>> =
        flights.iter().fold(BTreeMap::new(), |mut m, f| {
            m.entry(f.0.as_str()).or_default().push(f);
            m
        });
    assert_eq!(
        flights.len(),
        sent.len(),
        "one flight per log sent, no more"
    );
    for (k, id) in &acked {
        let rows = by_start
            .get(logs[*k].0.as_str())
            .cloned()
            .unwrap_or_default();
        assert_eq!(rows.len(), 1, "log {k}: {rows:?}");
        assert_eq!(&rows[0].1, id);
        assert!(
            rows[0].2 == "done" || rows[0].2 == "rejected",
            "{:?}",
            rows[0]
        );
    }
    // No orphan or partial file; the database is sound.
    let db = crate::support::TestDb::of(&data).await;
    let referenced: BTreeSet<String> = db.referenced_logs().await;
    let files = stored_logs(&data).await;
    assert_eq!(
        files, referenced,
        "the log store holds exactly the flights' logs"
    );
    assert_eq!(
        std::fs::read_dir(data.join("tmp")).unwrap().count(),
        0,
        "no partial upload left"
    );
    db.assert_sound().await;
    let estimates = db.count("SELECT COUNT(*) FROM estimates").await;
    db.close().await;
    let done = flights.iter().filter(|f| f.2 == "done").count() as i64;
    assert_eq!(estimates, done, "one estimate per done flight");
    eprintln!(
        "crash test: {} named points hit ({}), {kills} kills at seeded times, {} logs sent, {} flights ({} done), {} files, integrity ok, {:.0} s",
        hit.len(),
        hit.join(", "),
        sent.len(),
        flights.len(),
        done,
        files.len(),
        started.elapsed().as_secs_f64()
    );
}

/// The names of the stored logs, read off the directory or the bucket (not through recal).
async fn stored_logs(data: &std::path::Path) -> std::collections::BTreeSet<String> {
    let Some(bucket) = crate::support::test_logs_location(data) else {
        return std::fs::read_dir(data.join("logs"))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
            .collect();
    };
    crate::support::bucket_objects(&bucket)
        .await
        .into_iter()
        .map(|(name, _)| name)
        .filter(|n| !n.starts_with("tmp/"))
        .collect()
}

/// Another process's claims in the same database (docs/scale-out.md §1): one whose lease
/// expired — its worker vanished — is taken over by this server's workers within the sweep
/// interval and finished, not counted as an attempt; one whose lease is alive is left alone.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_claim_whose_worker_vanished_is_taken_over_once_its_lease_expires() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-LOST", "UR-LOS").await;
    let mut ids = Vec::new();
    for day in [1, 2] {
        // Rejected by the core (no final rest window): the flight carries no fleet entry, so
        // that running it again changes nothing but its status.
        let log = flight_log(
            "SN-LOST",
            &format!("2026-12-{day:02}T06:00:00Z"),
            "table2:1",
            Some(47.0),
            LogFormat::Binary,
        );
        let r = app.upload("SN-LOST", log, "application/octet-stream").await;
        assert_eq!(r.status(), 202);
        let location = r.headers()["location"].to_str().unwrap().to_string();
        assert_eq!(app.wait_done(&location).await["status"], "rejected");
        ids.push(location.rsplit('/').next().unwrap().to_string());
    }
    // A second connection to the file plays the other process: its worker claimed both
    // flights, then died holding the first (lease run out) while the second's is alive.
    let other = crate::support::TestDb::of(&app.dir.path().join("data")).await;
    let now_ms = recal::store::Timestamp::now().unix_ms();
    for (id, expires_in_ms) in [(&ids[0], -1_000), (&ids[1], 3_600_000)] {
        let expires = recal::store::Timestamp::from_unix_ms(now_ms + expires_in_ms);
        sqlx::query(other.sql(
            "UPDATE flights SET status = 'processing', problem_type = NULL, reason = NULL, \
             lease_token = 'other-process', lease_expires_at = ? WHERE id = ?",
        ))
        .bind(expires.stored())
        .bind(id.as_str())
        .execute(&other.pool)
        .await
        .unwrap();
    }
    let taken_over = app.wait_done(&format!("/v1/flights/{}", ids[0])).await;
    assert_eq!(taken_over["status"], "rejected", "{taken_over}");
    let row = |id: String| {
        let pool = other.pool.clone();
        let sql = other
            .sql("SELECT status, attempts, lost_leases, lease_token FROM flights WHERE id = ?");
        async move {
            sqlx::query_as::<_, (String, i64, i64, Option<String>)>(sql)
                .bind(id)
                .fetch_one(&pool)
                .await
                .unwrap()
        }
    };
    assert_eq!(
        row(ids[0].clone()).await,
        ("rejected".into(), 0, 1, None),
        "finished by this server, one lost lease, no attempt"
    );
    // Past another sweep or two: the live claim is still the other process's.
    tokio::time::sleep(std::time::Duration::from_secs(6)).await;
    assert_eq!(
        row(ids[1].clone()).await,
        ("processing".into(), 0, 0, Some("other-process".into()))
    );
    other.close().await;
    app.stop().await;
}
