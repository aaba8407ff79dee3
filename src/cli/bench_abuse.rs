//! `recal bench-abuse`: the service under hundreds of slow clients (issue 13, item 1). Starts
//! the real service with its default limits, then keeps three kinds of attacker busy for the
//! run — slow request heads (no key), slow sign-in bodies (no key, one address) and slow
//! uploads spread over several unit keys, each sending a byte a second and coming back when
//! cut or refused — while a unit that is not attacking does its power-up GET on a fresh
//! connection every 20 ms and a load balancer reads `/healthz` every 100 ms. Prints the
//! power-up GET's median and p99, health's statuses, and what the attackers got; exits 1
//! when the p99 passes `--max-p99-ms` or health ever answers other than 200.

use crate::nav::count::to_usize;
use crate::service::config::ServeConfig;
use anyhow::{Context, Result, bail};
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

#[derive(clap::Args, Debug)]
pub struct BenchAbuseArgs {
    /// Slow clients in all, a third of each kind.
    #[arg(long, default_value_t = 300)]
    slow: usize,
    /// Unit keys the slow uploads are spread over.
    #[arg(long, default_value_t = 10)]
    keys: usize,
    /// Seconds of attack (the measurement runs through it).
    #[arg(long, default_value_t = 30)]
    seconds: u64,
    /// Fails the run when the power-up GET's p99 is above this [ms].
    #[arg(long, default_value_t = 50.0)]
    max_p99_ms: f64,
    /// First runs the same attack against the server with its fairness limits off (one
    /// shared pool of request slots, no per-client share, no body-rate floor), for a
    /// same-run comparison; only the run with the limits on can fail the benchmark.
    #[arg(long)]
    baseline: bool,
}

/// The first admin token of the benchmark's server.
const ADMIN: &str = "recal_00000000000000000000000000000000000000000000000000000000000000ad";

pub fn run(a: BenchAbuseArgs) -> Result<ExitCode> {
    tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?
        .block_on(bench(a))
}

/// What the attackers' requests ended in (`cut`, `closed`, or the status).
type Outcomes = Arc<Mutex<BTreeMap<String, u64>>>;

async fn bench(a: BenchAbuseArgs) -> Result<ExitCode> {
    let dir = std::env::temp_dir().join(format!("recal-bench-abuse-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    if a.baseline {
        let result = attack(&a, &dir, false).await;
        let _ = std::fs::remove_dir_all(&dir);
        result?;
        println!();
    }
    let result = attack(&a, &dir, true).await;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(if result? {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}

/// One attack on a fresh server, its fairness limits on or off; whether it held.
async fn attack(a: &BenchAbuseArgs, dir: &std::path::Path, limits: bool) -> Result<bool> {
    let mut cfg = ServeConfig::with_data(dir.join("data"));
    cfg.workers = Some(1);
    cfg.admin_token = Some(ADMIN.into());
    if !limits {
        cfg.reserved_concurrent_requests = 0;
        cfg.max_in_flight_per_client = usize::MAX;
        cfg.min_body_rate_bytes_s = 0;
    }
    let running = crate::service::start(cfg).await?;
    let base = format!("http://{}", running.addr);
    let addr = running.addr.to_string();
    let keys = a.keys.max(1);
    let tokens = set_up(&base, keys + 1).await?;
    let (quiet, attackers) = tokens.split_first().context("no unit keys")?;

    let outcomes: Outcomes = Arc::default();
    let stop_at = Instant::now() + Duration::from_secs(a.seconds);
    let third = a.slow / 3;
    let mut tasks = Vec::new();
    for i in 0..a.slow {
        let (head, kind) = if i < third {
            (
                "GET /v1/units HTTP/1.1\r\nHost: x\r\n".to_string(),
                "slow head",
            )
        } else if i < 2 * third {
            (
                "POST /ui/sign-in HTTP/1.1\r\nHost: x\r\nContent-Type: application/x-www-form-urlencoded\r\nContent-Length: 1000000\r\n\r\napi_key=".to_string(),
                "slow sign-in body",
            )
        } else {
            let (serial, token) = &attackers[i % attackers.len()];
            (
                format!(
                    "POST /v1/units/{serial}/flights HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer {token}\r\nContent-Type: text/csv\r\nContent-Length: 100000000\r\n\r\n# recal"
                ),
                "slow upload (unit key)",
            )
        };
        tasks.push(tokio::spawn(slow_client(
            addr.clone(),
            head,
            kind,
            stop_at,
            outcomes.clone(),
        )));
    }
    // Let every attacker get its place before measuring.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let health = tokio::spawn(health_checks(base.clone(), stop_at));
    let latencies = power_ups(&base, &quiet.0, &quiet.1, stop_at).await?;
    let health = health.await??;
    for t in tasks {
        t.abort();
    }
    running.stop().await?;

    let mut sorted = latencies.iter().map(|(d, _)| *d).collect::<Vec<_>>();
    sorted.sort();
    let pct = |p: f64| sorted[to_usize(((sorted.len() - 1) as f64 * p).round())];
    let (median, p99, max) = (pct(0.5), pct(0.99), pct(1.0));
    let bad_power_ups = latencies.iter().filter(|(_, s)| *s != 200).count();
    let mut power_up_statuses = BTreeMap::new();
    for (_, s) in &latencies {
        *power_up_statuses.entry(*s).or_insert(0u64) += 1;
    }
    println!(
        "## bench-abuse: {} slow clients ({} keys) for {} s, fairness limits {}",
        a.slow,
        keys,
        a.seconds,
        if limits { "on" } else { "off (baseline)" }
    );
    println!();
    println!("| what | figure |");
    println!("|---|---|");
    println!(
        "| power-up GET, fresh connection, every 20 ms | {} requests ({}); median {:.2} ms, p99 {:.2} ms, max {:.1} ms |",
        latencies.len(),
        counts(&power_up_statuses),
        ms(median),
        ms(p99),
        ms(max)
    );
    println!("| /healthz every 100 ms | {} |", counts(&health));
    let outcomes = outcomes.lock().map(|m| m.clone()).unwrap_or_default();
    for (what, n) in &outcomes {
        println!("| attackers: {what} | {n} |");
    }
    let health_ok = health.keys().all(|s| *s == 200);
    let held = health_ok && bad_power_ups == 0 && ms(p99) <= a.max_p99_ms;
    if limits && !held {
        eprintln!(
            "FAIL: health {health:?}, power-up not 200: {bad_power_ups}, p99 {:.2} ms (bound {} ms)",
            ms(p99),
            a.max_p99_ms
        );
    }
    Ok(held)
}

/// `n × status` for each status seen (0: no answer).
fn counts(statuses: &BTreeMap<u16, u64>) -> String {
    statuses
        .iter()
        .map(|(s, n)| format!("{n} × {s}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// Aircraft, `n` units each with a unit key, and a published set for the first; the
/// (serial, token) pairs.
async fn set_up(base: &str, n: usize) -> Result<Vec<(String, String)>> {
    let mut headers = reqwest::header::HeaderMap::new();
    headers.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {ADMIN}").parse()?,
    );
    let admin = reqwest::Client::builder()
        .default_headers(headers)
        .build()?;
    let post = |path: String, body: Value| {
        let admin = admin.clone();
        async move { super::demo::post(&admin, base, &path, body).await }
    };
    post(
        "/v1/aircraft".into(),
        json!({"registration": "UR-ABU", "aircraft_type": "B777-200ER"}),
    )
    .await?;
    let mut out = Vec::new();
    for i in 0..n {
        let serial = format!("SN-ABUSE-{i:03}");
        post(
            "/v1/units".into(),
            json!({"serial": serial, "part_number": "HG-9900", "sensor_class": "navigation"}),
        )
        .await?;
        let key = post(
            "/v1/keys".into(),
            json!({"role": "unit", "unit_serial": serial, "name": serial}),
        )
        .await?;
        let token = key["token"].as_str().context("no token")?.to_string();
        out.push((serial, token));
    }
    let first = &out[0].0;
    let set = post(
        format!("/v1/units/{first}/compensation"),
        json!({"values": {"gyro_drift_deg_h": {"x": 0.001, "y": 0.0, "z": 0.0},
                          "accel_bias_ug": {"x": 1.0, "y": 0.0, "z": 0.0}}}),
    )
    .await?;
    let version = set["version"].as_i64().context("no version")?;
    post(
        format!("/v1/units/{first}/compensation/{version}/publish"),
        json!({"work_order": "WO-BENCH"}),
    )
    .await?;
    Ok(out)
}

/// One slow client: sends `head`, then a byte a second, until answered or closed; records
/// what it got; waits a second (the `Retry-After`) and comes back, until `stop_at`.
async fn slow_client(addr: String, head: String, kind: &str, stop_at: Instant, out: Outcomes) {
    while Instant::now() < stop_at {
        let outcome = one_slow_request(&addr, &head, stop_at).await;
        if let Ok(mut m) = out.lock() {
            *m.entry(format!("{kind} → {outcome}")).or_insert(0) += 1;
        }
        tokio::time::sleep(Duration::from_secs(1)).await;
    }
}

async fn one_slow_request(addr: &str, head: &str, stop_at: Instant) -> String {
    let Ok(mut s) = tokio::net::TcpStream::connect(addr).await else {
        return "connect failed".into();
    };
    let mut bytes = head.as_bytes().iter();
    // A slow head: its first bytes at once, then a byte a second. A slow body: the whole head
    // (which ends the blank line) at once, then the body a byte a second.
    let at_once = memchr::memmem::find(head.as_bytes(), b"\r\n\r\n").map_or(8, |i| i + 4);
    let first: Vec<u8> = bytes.by_ref().take(at_once).copied().collect();
    if s.write_all(&first).await.is_err() {
        return "closed".into();
    }
    let mut buf = [0u8; 512];
    loop {
        if Instant::now() >= stop_at {
            return "still held at the end".into();
        }
        tokio::select! {
            n = s.read(&mut buf) => {
                return match n {
                    Ok(n) if n > 0 => {
                        let text = String::from_utf8_lossy(&buf[..n]);
                        text.split_whitespace().nth(1).unwrap_or("?").to_string()
                    }
                    _ => "closed".into(),
                };
            }
            _ = tokio::time::sleep(Duration::from_secs(1)) => {
                let b = bytes.next().copied().unwrap_or(b'x');
                if s.write_all(&[b]).await.is_err() {
                    return "closed".into();
                }
            }
        }
    }
}

/// `/healthz` every 100 ms until `stop_at`: how many of each status.
async fn health_checks(base: String, stop_at: Instant) -> Result<BTreeMap<u16, u64>> {
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .timeout(Duration::from_secs(5))
        .build()?;
    let mut statuses = BTreeMap::new();
    while Instant::now() < stop_at {
        let s = match client.get(format!("{base}/healthz")).send().await {
            Ok(r) => r.status().as_u16(),
            Err(_) => 0,
        };
        *statuses.entry(s).or_insert(0) += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    Ok(statuses)
}

/// The quiet unit's power-up GET on a fresh connection every 20 ms until `stop_at`.
async fn power_ups(
    base: &str,
    serial: &str,
    token: &str,
    stop_at: Instant,
) -> Result<Vec<(Duration, u16)>> {
    let client = reqwest::Client::builder()
        .pool_max_idle_per_host(0)
        .timeout(Duration::from_secs(5))
        .build()?;
    let url = format!("{base}/v1/units/{serial}/compensation");
    let mut out = Vec::new();
    while Instant::now() < stop_at {
        let t0 = Instant::now();
        let status = match client.get(&url).bearer_auth(token).send().await {
            Ok(r) => {
                let s = r.status().as_u16();
                let _ = r.bytes().await;
                s
            }
            Err(_) => 0,
        };
        out.push((t0.elapsed(), status));
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if out.is_empty() {
        bail!("no power-up GET was timed");
    }
    Ok(out)
}
