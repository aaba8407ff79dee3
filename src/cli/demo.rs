//! `recal demo`: the service on the embedded default with a simulated fleet — 4 aircraft ×
//! 3 units, a history of hop-1h flights per unit (binary logs, zstd), ageing compressed so
//! that drift shows over a few dozen flights, turn-on repeatability and navigation-class
//! noise on, one unit degrading fast, one flight with too short a final stop — uploaded
//! through the real HTTP API, then serving until Ctrl-C.

use super::progress;
use crate::log::{LogFormat, LogHeader, LogWriter};
use crate::nav::sensor_class::NAVIGATION;
use crate::service::config::ServeConfig;
use crate::sim::profile::ProfileParams;
use crate::sim::sensors::{BiasSet, SensorErrors};
use crate::sim::{SimConfig, simulate};
use crate::store::{SetSource, SetStatus};
use anyhow::{Context, Result, bail};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{Value, json};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(clap::Args, Debug)]
pub struct DemoArgs {
    #[arg(long, env = "RECAL_BIND", default_value = "127.0.0.1:8080")]
    bind: SocketAddr,
    /// Data directory (default: ./data in the current directory).
    #[arg(long, env = "RECAL_DATA", default_value = "./data")]
    data: PathBuf,
    /// Flights simulated per unit.
    #[arg(long, default_value_t = 16)]
    flights_per_unit: usize,
    /// Seed of the fleet's sensors.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// hop-1h routes whose closing system is well conditioned (condition number 12–35; other
/// routes of this short profile reach 100+ and would be refused as ill-conditioned).
const ROUTES: [u64; 6] = [2, 3, 4, 6, 7, 8];
/// Operating hours one simulated flight stands for (ageing compressed).
const HOURS_PER_FLIGHT: f64 = 60.0;

struct UnitPlan {
    serial: String,
    bias0: BiasSet,
    /// Per 1000 operating hours, °/h and µg.
    rate: BiasSet,
}

/// Registration and type of each aircraft.
type AircraftPlan = Vec<(String, String)>;
/// Each unit's sensors, aircraft, position and part number.
type UnitsPlan = Vec<(UnitPlan, String, i64, String)>;

fn plan_fleet(seed: u64) -> (AircraftPlan, UnitsPlan) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let aircraft: Vec<(String, String)> = ["UR-DMA", "UR-DMB", "UR-DMC", "UR-DMD"]
        .iter()
        .zip(["B777-200ER", "B777-200ER", "A330-300", "A330-300"])
        .map(|(r, t)| (r.to_string(), t.to_string()))
        .collect();
    let mut units = Vec::new();
    for (a, (reg, _)) in aircraft.iter().enumerate() {
        for (k, pos) in (1..=3).enumerate() {
            let n = a * 3 + k + 1;
            let mut r = |scale: f64| rng.gen_range(-1.0..1.0) * scale;
            let bias0 = BiasSet {
                gyro_deg_h: [r(0.012), r(0.012), r(0.012)],
                accel_ug: [r(40.0), 0.0, r(40.0)],
            };
            let mut rate = BiasSet {
                gyro_deg_h: [r(0.004), r(0.004), r(0.004)],
                accel_ug: [r(12.0), 0.0, r(12.0)],
            };
            if n == 7 {
                // The fast degrader: gyro X heads for its 0.03 °/h limit.
                rate.gyro_deg_h[0] = 0.025;
            }
            let part = if a < 2 { "HG-9900" } else { "LN-100G" };
            units.push((
                UnitPlan {
                    serial: format!("SN-D{n:02}"),
                    bias0,
                    rate,
                },
                reg.clone(),
                pos,
                part.to_string(),
            ));
        }
    }
    (aircraft, units)
}

/// The log of flight `k` of a unit, as `.rlog.zst` bytes.
fn flight_bytes(p: &UnitPlan, k: usize, per_unit: usize, reg: &str, seed: u64) -> Result<Vec<u8>> {
    let hours = 1000.0 + k as f64 * HOURS_PER_FLIGHT;
    let aged = |b: f64, r: f64| b + r * (hours - 1000.0) / 1000.0;
    let bias = BiasSet {
        gyro_deg_h: std::array::from_fn(|i| aged(p.bias0.gyro_deg_h[i], p.rate.gyro_deg_h[i])),
        accel_ug: std::array::from_fn(|i| aged(p.bias0.accel_ug[i], p.rate.accel_ug[i])),
    };
    let mut profile =
        ProfileParams::named_with_route("hop-1h", ROUTES[(k + p.serial.len()) % ROUTES.len()])
            .map_err(anyhow::Error::msg)?;
    if p.serial == "SN-D03" && k == per_unit.min(6) - 1 {
        profile.park_end_s = 47.0; // too short a final stop: this flight ends rejected
    }
    let c = NAVIGATION;
    let f = simulate(&SimConfig {
        profile,
        sensors: SensorErrors {
            bias,
            arw_deg_sqrt_h: c.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: c.vrw_ug_sqrt_hz,
            repeatability_gyro_deg_h: c.repeatability_gyro_deg_h,
            repeatability_accel_ug: c.repeatability_accel_ug,
            ..Default::default()
        },
        seed: seed * 100_000 + (k as u64) * 100 + p.serial.bytes().map(u64::from).sum::<u64>(),
        ..SimConfig::default()
    });
    // One flight every 36 h, the last one yesterday.
    let now = time::OffsetDateTime::now_utc()
        .replace_nanosecond(0)
        .unwrap_or_else(|_| time::OffsetDateTime::now_utc());
    let start = now - time::Duration::hours(36 * (per_unit - k) as i64)
        + time::Duration::minutes(7 * p.serial.len() as i64);
    let mut h = LogHeader::new(&p.serial, start, 100.0, f.start_lat_deg, f.start_lon_deg);
    h.aircraft = Some(reg.to_string());
    h.unit_hour_meter_h = Some(hours);
    // Level 1: the seeding is CPU-bound; level 3 took a fifth of it and made these noisy logs no
    // smaller (a 1 h log: 18.0 MB at 3, 17.8 MB at 1, 25.9 MB plain).
    let enc = zstd::stream::write::Encoder::new(Vec::new(), 1)?;
    let mut w = LogWriter::new(enc, &h, LogFormat::Binary, true)?;
    w.write_samples(&f.samples)?;
    Ok(w.finish()?.finish()?)
}

/// The demo's units that show each due state and a pending approval (by index).
const OVERDUE_UNIT: usize = 0;
const DUE_SOON_UNIT: usize = 1;
const PENDING_UNIT: usize = 3;

/// The demo's due interval [operating hours]: a little over one flight's.
pub const DEMO_DUE_AFTER_HOURS: f64 = 1.05 * HOURS_PER_FLIGHT;

/// GETs JSON (whatever the status: the caller reads what it needs).
async fn get_json(client: &reqwest::Client, base: &str, path: &str) -> Result<Value> {
    Ok(client
        .get(format!("{base}{path}"))
        .send()
        .await?
        .json()
        .await?)
}

/// Waits until the workers have estimated every uploaded flight.
async fn settle(client: &reqwest::Client, base: &str) -> Result<()> {
    loop {
        let ready = get_json(client, base, "/readyz").await?;
        if ready["queue_depth"].as_i64() == Some(0) {
            return Ok(());
        }
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    }
}

/// Publishes a unit's newest fused proposal if it is still live; a change above the bound is
/// approved by a second operator (auth is off, so the operator header names them).
async fn publish_latest_fused(
    client: &reqwest::Client,
    base: &str,
    serial: &str,
    n: usize,
) -> Result<()> {
    // History is newest first: the first fused version is the newest.
    let path = format!("/v1/units/{serial}/compensation/history");
    let history = list(client, base, &path, |c| {
        c["source"] == SetSource::Fused.as_str()
    })
    .await?;
    let Some(v) = history.last().filter(|c| {
        c["source"] == SetSource::Fused.as_str() && c["status"] == SetStatus::Proposed.as_str()
    }) else {
        return Ok(());
    };
    let version = v["version"].as_i64().unwrap_or(0);
    let set = post(
        client,
        base,
        &format!("/v1/units/{serial}/compensation/{version}/publish"),
        json!({"work_order": format!("WO-DEMO-{:03}", n + 1)}),
    )
    .await?;
    if set["approval"].is_object() {
        let r = client
            .post(format!(
                "{base}/v1/units/{serial}/compensation/{version}/approve"
            ))
            .header("x-recal-operator", "second operator (demo)")
            .json(&json!({"note": "checked in the demo"}))
            .send()
            .await?;
        if !r.status().is_success() {
            bail!("approving {serial} version {version}: {}", r.status());
        }
    }
    Ok(())
}

/// POSTs JSON and returns the answer's JSON; an error status is an error naming the path.
pub(super) async fn post(
    client: &reqwest::Client,
    base: &str,
    path: &str,
    body: Value,
) -> Result<Value> {
    let r = client
        .post(format!("{base}{path}"))
        .json(&body)
        .send()
        .await?;
    let status = r.status();
    let v: Value = r.json().await.unwrap_or(Value::Null);
    if !status.is_success() {
        bail!("{path}: {status}: {v}");
    }
    Ok(v)
}

/// Pages of a list route, followed by `next_cursor` until `stop` says enough (or the last
/// page): the items seen, in order.
async fn list(
    client: &reqwest::Client,
    base: &str,
    path: &str,
    mut stop: impl FnMut(&Value) -> bool,
) -> Result<Vec<Value>> {
    let sep = if path.contains('?') { '&' } else { '?' };
    let mut out = Vec::new();
    let mut cursor: Option<String> = None;
    loop {
        let url = match &cursor {
            None => format!("{base}{path}{sep}limit=1000"),
            Some(c) => format!("{base}{path}{sep}limit=1000&cursor={c}"),
        };
        let r = client.get(&url).send().await?;
        let status = r.status();
        let page: Value = r.json().await.unwrap_or(Value::Null);
        if !status.is_success() {
            bail!("{path}: {status}: {page}");
        }
        for item in page["items"].as_array().into_iter().flatten() {
            out.push(item.clone());
            if stop(item) {
                return Ok(out);
            }
        }
        match page["next_cursor"].as_str() {
            Some(c) => cursor = Some(c.to_string()),
            None => return Ok(out),
        }
    }
}

pub fn run(a: DemoArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?;
    rt.block_on(demo(a))
}

async fn demo(a: DemoArgs) -> Result<ExitCode> {
    eprintln!(
        "recal demo: access control is OFF — every caller may read and change everything (a demo, not a deployment)"
    );
    let mut cfg = ServeConfig::with_data(a.data.clone());
    cfg.bind = a.bind;
    cfg.auth = crate::service::config::AuthMode::Off;
    // Due by operating hours, so that the seeded fleet shows units due soon and overdue.
    cfg.policy.due_after_hours = Some(DEMO_DUE_AFTER_HOURS);
    let running = crate::service::start(cfg).await?;
    let base = format!("http://{}", running.addr);
    let client = reqwest::Client::new();
    let existing = list(&client, &base, "/v1/units", |_| true).await?;
    if !existing.is_empty() {
        eprintln!(
            "{} already holds a fleet: serving it as it is",
            a.data.display()
        );
    } else {
        seed_fleet(&client, &base, a.flights_per_unit, a.seed).await?;
    }
    let alerts = list(&client, &base, "/v1/fleet/alerts", |_| false).await?;
    println!("dashboard: {base}/");
    println!("API docs:  {base}/docs/");
    println!("alerts ({}):", alerts.len());
    for al in &alerts {
        println!(
            "  {} {}: {}",
            al["unit_serial"].as_str().unwrap_or(""),
            al["kind"].as_str().unwrap_or(""),
            al["reason"].as_str().unwrap_or("")
        );
    }
    println!("serving until Ctrl-C");
    let _ = tokio::signal::ctrl_c().await;
    running.stop().await?;
    Ok(ExitCode::SUCCESS)
}

async fn seed_fleet(
    client: &reqwest::Client,
    base: &str,
    per_unit: usize,
    seed: u64,
) -> Result<()> {
    let (aircraft, units) = plan_fleet(seed);
    for (reg, ty) in &aircraft {
        post(
            client,
            base,
            "/v1/aircraft",
            json!({"registration": reg, "aircraft_type": ty}),
        )
        .await?;
    }
    // Installed before the first flight (36 h apart, the last one yesterday), so that every
    // upload is checked against its installation.
    let installed_at = (time::OffsetDateTime::now_utc()
        - time::Duration::hours(36 * (per_unit as i64 + 1)))
    .replace_nanosecond(0)
    .ok()
    .and_then(|t| {
        t.format(&time::format_description::well_known::Rfc3339)
            .ok()
    });
    for (u, reg, pos, part) in &units {
        post(
            client,
            base,
            "/v1/units",
            json!({"serial": u.serial, "part_number": part, "sensor_class": "navigation"}),
        )
        .await?;
        let r = client
            .put(format!("{base}/v1/units/{}/installation", u.serial))
            .json(&json!({"aircraft_registration": reg, "position": pos, "installed_at": installed_at}))
            .send()
            .await?;
        if !r.status().is_success() {
            bail!("installing {}: {}", u.serial, r.status());
        }
    }
    let total = units.len() * per_unit;
    let pb = progress::bar(total as u64, "uploading");
    let sim_slots = Arc::new(tokio::sync::Semaphore::new(2));
    let units = Arc::new(units);
    let mut tasks = tokio::task::JoinSet::new();
    for k in 0..per_unit {
        for i in 0..units.len() {
            let (units, slots, client, base, pb) = (
                units.clone(),
                sim_slots.clone(),
                client.clone(),
                base.to_string(),
                pb.clone(),
            );
            tasks.spawn(async move {
                let permit = slots.acquire_owned().await?;
                let (u, reg) = (&units[i].0, units[i].1.clone());
                let serial = u.serial.clone();
                let plan = UnitPlan {
                    serial: u.serial.clone(),
                    bias0: u.bias0,
                    rate: u.rate,
                };
                let bytes = tokio::task::spawn_blocking(move || {
                    flight_bytes(&plan, k, per_unit, &reg, seed)
                })
                .await??;
                drop(permit);
                let r = client
                    .post(format!("{base}/v1/units/{serial}/flights"))
                    .header("content-type", "application/zstd")
                    .body(bytes)
                    .send()
                    .await?;
                if !(r.status().is_success()) {
                    bail!("upload of {serial} flight {k}: {}", r.status());
                }
                pb.inc(1);
                anyhow::Ok(())
            });
        }
        // Keep the flights of one unit in time order: finish a round before the next.
        while let Some(r) = tasks.join_next().await {
            r.context("upload task")??;
        }
        // Two units get their set before their last flights, so that those flights' hours
        // make one overdue (two flights, 120 h, past DEMO_DUE_AFTER_HOURS) and one due soon
        // (one flight, 60 h: within the interval's last tenth).
        for (n, flights_after) in [(OVERDUE_UNIT, 2), (DUE_SOON_UNIT, 1)] {
            if per_unit >= 3 && k + 1 + flights_after == per_unit {
                settle(client, base).await?;
                publish_latest_fused(client, base, &units[n].0.serial, n).await?;
            }
        }
    }
    pb.finish_and_clear();
    settle(client, base).await?;
    for (n, (u, _, _, _)) in units.iter().enumerate() {
        match n {
            // Published earlier (see above): due soon and overdue by operating hours.
            OVERDUE_UNIT | DUE_SOON_UNIT if per_unit >= 3 => {}
            _ => publish_latest_fused(client, base, &u.serial, n).await?,
        }
    }
    // A change far above the approval bound (0.8 of the limit on accel X from the set in
    // force), left for a second person.
    let waiting = &units[PENDING_UNIT].0.serial;
    let unit = get_json(client, base, &format!("/v1/units/{waiting}")).await?;
    let served = get_json(client, base, &format!("/v1/units/{waiting}/compensation")).await?;
    let accel_x = served["accel_bias_ug"]["x"].as_f64().unwrap_or(0.0)
        + 0.8 * unit["limit_accel_ug"].as_f64().unwrap_or(100.0);
    let set = post(
        client,
        base,
        &format!("/v1/units/{waiting}/compensation"),
        json!({"values": {"gyro_drift_deg_h": served["gyro_drift_deg_h"],
                          "accel_bias_ug": {"x": accel_x, "y": 0.0, "z": served["accel_bias_ug"]["z"]}},
               "note": "bench report: accel X recalibrated (demo)"}),
    )
    .await?;
    let version = set["version"].as_i64().unwrap_or(0);
    post(
        client,
        base,
        &format!("/v1/units/{waiting}/compensation/{version}/publish"),
        json!({"work_order": "WO-DEMO-BENCH"}),
    )
    .await?;
    eprintln!("seeded {} units with {total} flights", units.len());
    Ok(())
}
