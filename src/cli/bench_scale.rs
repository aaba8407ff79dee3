//! `recal bench-scale`: the fleet service at airline scale (issue 11). Builds a database of
//! N units × M flights through the store layer — synthetic estimates with the core's
//! covariance and a realistic drift, the fleet ledger computed by the same code as the
//! worker's — then starts the real service on it and times each read route (median after a
//! warm-up, p99 of the power-up GET and the unit trend), and one flight's fleet update.
//! Prints a table with the database size and the process RSS.

use super::fleet_template::template_estimate;
use crate::fleet::calendar::unix_ms;
use crate::fleet::ledger::{NewEntry, Source};
use crate::nav::sensor_class::NAVIGATION;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::service::config::{AuthMode, ServeConfig};
use crate::service::fleet::state as fleet_state;
use crate::store::{NewEstimate, NewFlight, NewUnit, Publication, Store};
use crate::wire::EstimateJson;
use anyhow::{Context, Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct BenchScaleArgs {
    /// Units in the fleet.
    #[arg(long, default_value_t = 100)]
    units: usize,
    /// Flights per unit.
    #[arg(long, default_value_t = 100)]
    flights: usize,
    /// Where the database is built (emptied first, kept); default a temporary directory,
    /// removed at the end.
    #[arg(long)]
    dir: Option<PathBuf>,
    /// Timed requests per route (the median is reported).
    #[arg(long, default_value_t = 7)]
    runs: usize,
    /// Build and query once, print no timings (the CI's smoke run).
    #[arg(long)]
    smoke: bool,
    /// Also time each route once with a cold page cache: `sync` and
    /// `echo 3 > /proc/sys/vm/drop_caches` before the request (Linux, as root).
    #[arg(long)]
    cold: bool,
    /// Keep the fleet a run with the same `--dir`, `--units` and `--flights` built before
    /// (its start then also applies any newer migration): a 10 M fleet is built once.
    #[arg(long, requires = "dir")]
    reuse: bool,
    /// Build the fleet in this PostgreSQL database (`postgres://…`, emptied first unless
    /// `--reuse`) instead of the SQLite file under `--dir`.
    #[arg(long)]
    database: Option<String>,
    /// Seconds of `wrk -t1 -c8 --latency` load on the power-up GET and the unit trend, for
    /// their p99 under concurrent load (0: none). Needs `wrk` on the PATH (Debian's `wrk`).
    #[arg(long, default_value_t = 10)]
    wrk_s: u64,
}

/// What a reusable build leaves beside its database.
const MARKER: &str = "bench-scale-fleet.json";

/// Bytes the database takes per flight, at most (the free-space check before building).
const BYTES_PER_FLIGHT_BOUND: u64 = 4 * 1024;

/// Flights per write transaction while building.
const BATCH: usize = 2_000;

pub fn run(a: BenchScaleArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    rt.block_on(bench(a))
}

async fn bench(a: BenchScaleArgs) -> Result<ExitCode> {
    let total = a.units * a.flights;
    let owned = a.dir.is_none();
    let dir = a.dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("recal-bench-scale-{}", std::process::id()))
    });
    let marker = dir.join(MARKER);
    let reused: Option<BuiltFleet> = match std::fs::read(&marker) {
        Ok(bytes) if a.reuse => Some(serde_json::from_slice(&bytes).context("the build's marker")?)
            .filter(|f: &BuiltFleet| (f.units, f.flights) == (a.units, a.flights)),
        _ => None,
    };
    if reused.is_none() {
        if dir.exists() {
            std::fs::remove_dir_all(&dir).with_context(|| format!("emptying {}", dir.display()))?;
        }
        std::fs::create_dir_all(&dir)?;
        check_free_space(&dir, total as u64 * BYTES_PER_FLIGHT_BOUND)?;
    }
    let mut o = std::io::stdout().lock();
    writeln!(o, "machine: {}", super::bench_machine::machine())?;
    writeln!(
        o,
        "fleet: {} units × {} flights = {} estimates, {}",
        a.units,
        a.flights,
        total,
        match &a.database {
            Some(_) => "PostgreSQL".to_string(),
            None => format!("SQLite at {}", dir.display()),
        }
    )?;
    let data = dir.join("data");
    std::fs::create_dir_all(&data)?;
    let url = a
        .database
        .clone()
        .unwrap_or_else(|| format!("sqlite://{}", data.join("recal.db").display()));
    if reused.is_none() && a.database.is_some() {
        empty_postgres(&url).await?;
    }
    let store = crate::store::open(&url).await?;
    let mut fleet = match reused {
        Some(mut f) => {
            f.template = Some(template_estimate()?.0);
            writeln!(
                o,
                "reused the fleet built before in {:.1} s ({:.0} flights/s, batched transactions of {BATCH})",
                f.build_s,
                total as f64 / f.build_s
            )?;
            f
        }
        None => {
            let built = Instant::now();
            let mut fleet = build(&*store, a.units, a.flights).await?;
            fleet.build_s = built.elapsed().as_secs_f64();
            writeln!(
                o,
                "built in {:.1} s ({:.0} flights/s, batched transactions of {BATCH})",
                fleet.build_s,
                total as f64 / fleet.build_s
            )?;
            fleet
        }
    };
    let update = time_fleet_update(&*store, &fleet, a.runs).await?;
    // The timed updates added flights to the first unit: a reuse starts after them.
    fleet.next_at_ms += a.runs.max(1) as i64 * 6 * 3_600_000;
    std::fs::write(&marker, serde_json::to_vec(&fleet)?)?;
    let rebuild = time_rebuild(&*store, &url, a.flights).await?;
    drop(store);

    let mut cfg = ServeConfig::with_data(data.clone());
    cfg.store.database = a.database.clone();
    cfg.workers = Some(1);
    // The dashboard pages without a session: the routes' own cost, not the sign-in's.
    cfg.auth = AuthMode::Off;
    cfg.rate_limit_per_min = u32::MAX / 2;
    cfg.rate_limit_burst = u32::MAX / 2;
    let started = Instant::now();
    let running = crate::service::start(cfg).await?;
    let start_s = started.elapsed().as_secs_f64();
    let base = format!("http://{}", running.addr);
    let client = reqwest::Client::new();
    let unit = &fleet.first_serial;
    let routes = [
        ("power-up GET", format!("/v1/units/{unit}/compensation")),
        ("unit trend", format!("/v1/units/{unit}/trend")),
        ("fleet alerts", "/v1/fleet/alerts".to_string()),
        ("fleet trends", "/v1/fleet/trends".to_string()),
        ("dashboard fleet page", "/".to_string()),
        ("unit page", format!("/ui/units/{unit}")),
        (
            "flight page",
            format!("/ui/flights/{}", fleet.last_flight_id),
        ),
    ];
    let mut table = Vec::new();
    for (name, path) in &routes {
        let url = format!("{base}{path}");
        let (status, bytes) = fetch(&client, &url).await?;
        if status != 200 {
            bail!("{name} {path} answered {status}");
        }
        if a.smoke {
            table.push((name.to_string(), None, None, None, None, bytes));
            continue;
        }
        let cold = if a.cold {
            drop_page_cache()?;
            let t = Instant::now();
            fetch(&client, &url).await?;
            Some(t.elapsed())
        } else {
            None
        };
        let median = median_of(&client, &url, a.runs).await?;
        let loaded = name.contains("power-up") || name.contains("unit trend");
        let p99 = if loaded {
            Some(p99_of(&client, &url, 200).await?)
        } else {
            None
        };
        let under_wrk = if loaded && a.wrk_s > 0 {
            Some(wrk_load(&url, a.wrk_s).await?)
        } else {
            None
        };
        table.push((name.to_string(), Some(median), p99, under_wrk, cold, bytes));
    }
    let rss_mb = rss_mb();
    running.stop().await?;
    let db_bytes = db_size(&data, a.database.as_deref()).await?;
    writeln!(
        o,
        "service start (migrations, fleet-state check): {start_s:.2} s"
    )?;
    writeln!(o)?;
    writeln!(
        o,
        "| route | median | p99 (200 sequential) | under wrk -t1 -c8 -d{}s: p99, req/s | cold page cache (one request) | body |",
        a.wrk_s
    )?;
    writeln!(o, "|---|---|---|---|---|---|")?;
    for (name, median, p99, under_wrk, cold, bytes) in &table {
        let ms = |d: &Option<Duration>| {
            d.map_or("—".to_string(), |d| {
                format!("{:.2} ms", d.as_secs_f64() * 1e3)
            })
        };
        let loaded = under_wrk.as_ref().map_or("—".to_string(), |w| {
            format!("{:.2} ms, {:.0} req/s", w.p99_ms, w.requests_per_s)
        });
        writeln!(
            o,
            "| {name} | {} | {} | {loaded} | {} | {bytes} B |",
            ms(median),
            ms(p99),
            ms(cold)
        )?;
    }
    if !a.smoke {
        writeln!(
            o,
            "| one flight's fleet update through the store: plan, write, summary (of which the plan: read, replay, smooth) | {:.2} ms ({:.2} ms) | — | — | — |",
            update.0.as_secs_f64() * 1e3,
            update.1.as_secs_f64() * 1e3
        )?;
    }
    if !a.smoke {
        writeln!(
            o,
            "| start-up rebuild of stale fleet states from the stored estimates ({} units) | {:.0} flights/s | — | — | — |",
            rebuild.0, rebuild.1
        )?;
    }
    writeln!(o)?;
    writeln!(
        o,
        "database: {:.1} MB, {:.0} B per flight all in; process RSS at the end: {rss_mb:.0} MB",
        db_bytes as f64 / 1e6,
        db_bytes as f64 / total.max(1) as f64
    )?;
    if owned {
        std::fs::remove_dir_all(&dir)?;
    }
    Ok(ExitCode::SUCCESS)
}

/// What the benchmark needs to know of the fleet it built (kept beside a reusable build).
#[derive(serde::Serialize, serde::Deserialize)]
struct BuiltFleet {
    units: usize,
    flights: usize,
    /// How long the build took [s].
    build_s: f64,
    first_serial: String,
    first_unit_id: i64,
    last_flight_id: String,
    /// Not kept: a reused build recomputes it (same code, same seed).
    #[serde(skip)]
    template: Option<EstimateJson>,
    /// Take-off of the next flight of the first unit (ms), for the update timing.
    next_at_ms: i64,
}

/// Builds the fleet through the store: aircraft of three units each, one published set per
/// unit, and per unit `flights` flights four a day, each estimate its unit's true biases
/// (drifting linearly at up to a limit per 10 000 h) plus the template's noise.
async fn build(store: &dyn Store, units: usize, flights: usize) -> Result<BuiltFleet> {
    let (template, track) = template_estimate()?;
    let cov = template
        .covariance_si
        .context("the template estimate has a covariance")?;
    let cov =
        crate::fleet::filter::symmetric(&nalgebra::SMatrix::<f64, 5, 5>::from_fn(|i, j| cov[i][j]));
    let chol = cov
        .cholesky()
        .context("the template covariance is positive definite")?
        .l();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let t0 = time::macros::datetime!(2026-01-01 06:00:00 UTC);
    let duration_s = 5400.0;
    let mut first = None;
    let mut last_flight_id = String::new();
    let mut pending: Vec<(NewFlight, NewEstimate)> = Vec::with_capacity(BATCH);
    let mut pending_units: Vec<(crate::store::Unit, Vec<NewEntry>)> = Vec::new();
    for u in 0..units {
        let serial = crate::store::Serial::parse(&format!("SN-S{u:05}"))?;
        let reg = crate::store::Registration::parse(&format!("UR-S{:04}", u / 3))?;
        if u % 3 == 0 {
            store.create_aircraft(&reg, "A320").await?;
        }
        let unit = store
            .create_unit(&NewUnit {
                serial: serial.clone(),
                part_number: ["HG-9900", "LN-100G"][u % 2].into(),
                sensor_class: NAVIGATION,
                limit_gyro_deg_h: NAVIGATION.limit_gyro_deg_h,
                limit_accel_ug: NAVIGATION.limit_accel_ug,
            })
            .await?;
        if let Some(a) = store.get_aircraft(&reg).await? {
            store
                .install(
                    unit.id,
                    Some((a.id, (u % 3) as i64 + 1)),
                    crate::store::Timestamp::now(),
                )
                .await?;
        }
        let set = store
            .propose_compensation(&crate::store::NewCompensation {
                unit_id: unit.id,
                gyro_deg_h: [0.0; 3],
                accel_ug: [0.0; 3],
                source: crate::store::SetSource::Explicit,
                method: "bench".into(),
                source_flight_id: None,
                proposed_by: "bench-scale".into(),
                note: None,
            })
            .await?;
        store
            .publish_compensation(
                unit.id,
                set.version,
                &Publication {
                    by: "bench-scale",
                    work_order: &crate::store::WorkOrder::parse("WO-BENCH")?,
                    approved_by: None,
                    as_found_json: None,
                },
            )
            .await?;
        let limits = [
            NAVIGATION.limit_gyro_deg_h * DEG_PER_H,
            NAVIGATION.limit_gyro_deg_h * DEG_PER_H,
            NAVIGATION.limit_gyro_deg_h * DEG_PER_H,
            NAVIGATION.limit_accel_ug * MICRO_G,
            NAVIGATION.limit_accel_ug * MICRO_G,
        ];
        let gauss = |rng: &mut ChaCha8Rng| -> f64 { StandardNormal.sample(rng) };
        let b0: [f64; 5] = std::array::from_fn(|i| 0.3 * limits[i] * gauss(&mut rng));
        let rate: [f64; 5] = std::array::from_fn(|i| limits[i] / 10_000.0 * gauss(&mut rng));
        let mut entries = Vec::with_capacity(flights);
        for k in 0..flights {
            let started = t0 + time::Duration::hours(6 * k as i64);
            let hours = k as f64 * duration_s / 3600.0;
            let noise = chol * nalgebra::SVector::<f64, 5>::from_fn(|_, _| gauss(&mut rng));
            let z: [f64; 5] = std::array::from_fn(|i| b0[i] + rate[i] * hours + noise[i]);
            let mut e = template.clone();
            // Fused as accepted estimates, so stored as such: the template's short hop is one
            // the core marks suspect, and a rebuild from the stored verdicts must agree.
            e.quality.verdict = "accepted".into();
            e.quality.reasons.clear();
            e.unit_serial = serial.to_string();
            e.started_at = started.format(&time::format_description::well_known::Rfc3339)?;
            e.gyro_drift_rad_s.x = z[0];
            e.gyro_drift_rad_s.y = z[1];
            e.gyro_drift_rad_s.z = z[2];
            e.accel_bias_m_s2.x = z[3];
            e.accel_bias_m_s2.z = z[4];
            e.gyro_drift_deg_h.x = z[0] / DEG_PER_H;
            e.gyro_drift_deg_h.y = z[1] / DEG_PER_H;
            e.gyro_drift_deg_h.z = z[2] / DEG_PER_H;
            e.accel_bias_ug.x = z[3] / MICRO_G;
            e.accel_bias_ug.z = z[4] / MICRO_G;
            let flight = NewFlight {
                unit_id: unit.id,
                aircraft_registration: Some(reg.clone()),
                started_at: crate::store::Timestamp::at(started),
                unit_hour_meter_h: None,
                compensation_version: Some(set.version),
                samples_sha256: format!("{:064x}", (u * flights + k) as u128),
                log_sha256: format!("{:064x}", (u * flights + k) as u128),
                log_size_bytes: 0,
                sample_count: 360_001,
                duration_s,
                sample_kind: "rate".into(),
                earth_model: "wgs84".into(),
            };
            let record = NewEstimate {
                estimate: e.clone(),
                ground_track_deg: track.clone(),
            };
            entries.push((e, started));
            pending.push((flight, record));
        }
        let entries: Vec<NewEntry> = entries
            .into_iter()
            .map(|(e, started)| NewEntry {
                at_ms: unix_ms(started),
                source: Source::Flight {
                    id: String::new(), // the id comes from the import
                    duration_h: duration_s / 3600.0,
                    meter_h: None,
                    z: e.epsilon_si(),
                    cov,
                    core_suspect: false,
                },
            })
            .collect();
        if first.is_none() {
            first = Some((serial.to_string(), unit.id));
        }
        pending_units.push((unit, entries));
        if pending.len() >= BATCH || u + 1 == units {
            let ids = store.import_estimated(&pending).await?;
            if let Some(id) = ids.last() {
                last_flight_id = id.clone();
            }
            let mut ids = ids.into_iter();
            for (unit, entries) in pending_units.drain(..) {
                write_ledger(
                    store,
                    &unit,
                    entries,
                    &mut ids,
                    Some(set_version_of(&pending, &unit)),
                )
                .await?;
            }
            pending.clear();
        }
    }
    let (first_serial, first_unit_id) = first.context("at least one unit")?;
    Ok(BuiltFleet {
        units,
        flights,
        build_s: 0.0,
        first_serial,
        first_unit_id,
        last_flight_id,
        template: Some(template),
        next_at_ms: unix_ms(t0 + time::Duration::hours(6 * flights as i64)),
    })
}

fn set_version_of(pending: &[(NewFlight, NewEstimate)], unit: &crate::store::Unit) -> i64 {
    pending
        .iter()
        .find(|(f, _)| f.unit_id == unit.id)
        .and_then(|(f, _)| f.compensation_version)
        .unwrap_or(1)
}

/// A unit's ledger from its flights in time order (the worker's code, without replays), as
/// one replacing write.
async fn write_ledger(
    store: &dyn Store,
    unit: &crate::store::Unit,
    entries: Vec<NewEntry>,
    ids: &mut impl Iterator<Item = String>,
    version: Option<i64>,
) -> Result<()> {
    let model = crate::service::fleet::views::model_of(unit);
    let mut news = Vec::with_capacity(entries.len());
    for mut n in entries {
        if let Source::Flight { id, .. } = &mut n.source {
            *id = ids.next().context("an id per imported flight")?;
        }
        news.push((n, version));
    }
    let flights = news.len() as i64;
    store
        // The summaries: rewritten for every unit at the service's start.
        .write_fleet(
            &fleet_state::rebuilt(&model, unit.id, news, (flights, 0)),
            None,
        )
        .await?;
    Ok(())
}

/// Median of `runs` fleet updates of one new flight on the first unit: the worker's plan
/// (state, entries around the place, replay, smoothing), its write and the unit's summary
/// rewrite, through the store.
async fn time_fleet_update(
    store: &dyn Store,
    fleet: &BuiltFleet,
    runs: usize,
) -> Result<(Duration, Duration)> {
    let template = fleet.template.as_ref().context("the template estimate")?;
    let unit = store
        .list_units()
        .await?
        .into_iter()
        .find(|u| u.id == fleet.first_unit_id)
        .context("the first unit")?;
    let mut times = Vec::new();
    for k in 0..runs.max(1) {
        let at_ms = fleet.next_at_ms + k as i64 * 6 * 3_600_000;
        let started_at = crate::store::Timestamp::from_unix_ms(at_ms);
        let imported = store
            .import_estimated(&[(
                NewFlight {
                    unit_id: unit.id,
                    aircraft_registration: None,
                    started_at,
                    unit_hour_meter_h: None,
                    compensation_version: Some(1),
                    samples_sha256: format!("update-{k}"),
                    log_sha256: format!("update-{k}"),
                    log_size_bytes: 0,
                    sample_count: 0,
                    duration_s: 5400.0,
                    sample_kind: "rate".into(),
                    earth_model: "wgs84".into(),
                },
                NewEstimate {
                    estimate: template.clone(),
                    ground_track_deg: Vec::new(),
                },
            )])
            .await?;
        let entry = NewEntry {
            at_ms,
            source: Source::Flight {
                id: imported[0].clone(),
                duration_h: 1.5,
                meter_h: None,
                z: template.epsilon_si(),
                cov: crate::fleet::filter::symmetric(&nalgebra::SMatrix::<f64, 5, 5>::from_fn(
                    |i, j| template.covariance_si.map_or(0.0, |c| c[i][j]),
                )),
                core_suspect: false,
            },
        };
        let t = Instant::now();
        let (write, _) = fleet_state::plan(store, &unit, entry, (1, 0), Some(1)).await?;
        let planned = t.elapsed();
        // With the unit's summary, in the same transaction, as the worker writes it.
        store
            .write_fleet(
                &write,
                Some(&crate::service::fleet::summary::job(
                    &unit,
                    crate::fleet::due::DuePolicy::default(),
                )),
            )
            .await?;
        times.push((t.elapsed(), planned));
    }
    times.sort();
    Ok(times[times.len() / 2])
}

/// Flights (units) whose stale state the rebuild measurement redoes: enough for a steady
/// rate, few enough for a 10 M fleet.
const REBUILD_SAMPLE_FLIGHTS: usize = 100_000;

/// The start-up rebuild's rate: the first units' watermarks made stale (as an interrupted
/// upgrade leaves them), then the service's own `rebuild_stale`, timed. Returns the units and
/// the flights per second.
async fn time_rebuild(
    store: &dyn Store,
    url: &str,
    flights_per_unit: usize,
) -> Result<(usize, f64)> {
    let units = (REBUILD_SAMPLE_FLIGHTS / flights_per_unit.max(1)).max(1) as i64;
    // Straight to the database: no store operation makes a state stale on purpose.
    const STALE: &str = "UPDATE unit_fleet SET flights_done = -1 \
         WHERE unit_id IN (SELECT id FROM units ORDER BY id LIMIT $1)";
    if url.starts_with("postgres") {
        let pool = sqlx::PgPool::connect(url).await?;
        sqlx::query(STALE).bind(units).execute(&pool).await?;
        pool.close().await;
    } else {
        let pool = sqlx::SqlitePool::connect(url).await?;
        sqlx::query(STALE).bind(units).execute(&pool).await?;
        pool.close().await;
    }
    let t = Instant::now();
    let (rebuilt, entries) = fleet_state::rebuild_stale(store).await?;
    Ok((rebuilt, entries as f64 / t.elapsed().as_secs_f64()))
}

async fn fetch(client: &reqwest::Client, url: &str) -> Result<(u16, usize)> {
    let r = client.get(url).send().await?;
    let status = r.status().as_u16();
    let body = r.bytes().await?;
    Ok((status, body.len()))
}

async fn median_of(client: &reqwest::Client, url: &str, runs: usize) -> Result<Duration> {
    fetch(client, url).await?; // warm-up
    let mut v = Vec::new();
    for _ in 0..runs.max(5) {
        let t = Instant::now();
        fetch(client, url).await?;
        v.push(t.elapsed());
    }
    v.sort();
    Ok(v[v.len() / 2])
}

async fn p99_of(client: &reqwest::Client, url: &str, n: usize) -> Result<Duration> {
    let mut v = Vec::with_capacity(n);
    for _ in 0..n {
        let t = Instant::now();
        fetch(client, url).await?;
        v.push(t.elapsed());
    }
    v.sort();
    Ok(v[(v.len() * 99 / 100).min(v.len() - 1)])
}

/// What `wrk --latency` measured.
#[derive(Debug, PartialEq)]
struct WrkFigures {
    p99_ms: f64,
    requests_per_s: f64,
}

/// `wrk -t1 -c8 -d<secs>s --latency url` (one load thread, eight connections: the server's
/// two cores are shared with it, as a loaded machine shares them). Fails when wrk is missing
/// or any response was not a 2xx.
async fn wrk_load(url: &str, secs: u64) -> Result<WrkFigures> {
    let out = tokio::process::Command::new("wrk")
        .args(["-t1", "-c8", &format!("-d{secs}s"), "--latency", url])
        .output()
        .await
        .context("running wrk (Debian's `wrk`; --wrk-s 0 to go without)")?;
    let text = String::from_utf8_lossy(&out.stdout);
    if !out.status.success() {
        bail!("wrk failed: {}", String::from_utf8_lossy(&out.stderr));
    }
    parse_wrk(&text).with_context(|| format!("reading wrk's report:\n{text}"))
}

/// The p99 and the request rate of a `wrk --latency` report; refuses one with non-2xx
/// responses or socket errors.
fn parse_wrk(report: &str) -> Result<WrkFigures> {
    if let Some(line) = report
        .lines()
        .find(|l| l.contains("Non-2xx") || l.contains("Socket errors"))
    {
        bail!("wrk saw errors: {}", line.trim());
    }
    let field = |prefix: &str| {
        report
            .lines()
            .map(str::trim)
            .find_map(|l| l.strip_prefix(prefix).map(str::trim))
    };
    let p99 = field("99%").context("no 99% line (was --latency given?)")?;
    let rate = field("Requests/sec:").context("no Requests/sec line")?;
    Ok(WrkFigures {
        p99_ms: wrk_duration_ms(p99)?,
        requests_per_s: rate.parse().context("Requests/sec")?,
    })
}

/// wrk's durations: `812.00us`, `1.23ms`, `2.01s`, `1.5m`.
fn wrk_duration_ms(s: &str) -> Result<f64> {
    let split = s
        .find(|c: char| c.is_ascii_alphabetic())
        .with_context(|| format!("no unit in {s:?}"))?;
    let (value, unit) = s.split_at(split);
    let value: f64 = value.parse().with_context(|| format!("duration {s:?}"))?;
    let scale = match unit {
        "us" => 1e-3,
        "ms" => 1.0,
        "s" => 1e3,
        "m" => 60e3,
        _ => bail!("unknown unit in {s:?}"),
    };
    Ok(value * scale)
}

/// Empties the kernel's page cache (after writing back dirty pages), or says why it cannot.
fn drop_page_cache() -> Result<()> {
    let synced = std::process::Command::new("sync").status()?;
    if !synced.success() {
        bail!("sync failed");
    }
    std::fs::write("/proc/sys/vm/drop_caches", "3\n")
        .context("--cold needs to write /proc/sys/vm/drop_caches (Linux, as root)")
}

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(0.0, |kb| kb / 1024.0)
}

/// The database's size on disk: the SQLite file and its WAL, or PostgreSQL's own count.
async fn db_size(data: &Path, postgres: Option<&str>) -> Result<u64> {
    if let Some(url) = postgres {
        let pool = sqlx::PgPool::connect(url).await?;
        let n: i64 = sqlx::query_scalar("SELECT pg_database_size(current_database())")
            .fetch_one(&pool)
            .await?;
        pool.close().await;
        return Ok(u64::try_from(n).unwrap_or(0));
    }
    Ok(["recal.db", "recal.db-wal", "recal.db-shm"]
        .iter()
        .filter_map(|f| std::fs::metadata(data.join(f)).ok())
        .map(|m| m.len())
        .sum())
}

/// Empties the PostgreSQL database at `url` for a new build (its tables dropped with the
/// schema; the store's migrations make them again).
async fn empty_postgres(url: &str) -> Result<()> {
    let pool = sqlx::PgPool::connect(url).await?;
    sqlx::query("DROP SCHEMA public CASCADE")
        .execute(&pool)
        .await?;
    sqlx::query("CREATE SCHEMA public").execute(&pool).await?;
    pool.close().await;
    Ok(())
}

/// Refuses to start when the disk cannot hold the database (`df` on the directory).
fn check_free_space(dir: &Path, need: u64) -> Result<()> {
    let out = std::process::Command::new("df")
        .arg("-Pk")
        .arg(dir)
        .output()
        .context("running df")?;
    let text = String::from_utf8_lossy(&out.stdout);
    let free_kb: u64 = text
        .lines()
        .nth(1)
        .and_then(|l| l.split_whitespace().nth(3)?.parse().ok())
        .context("reading df's free space")?;
    if free_kb * 1024 < need {
        bail!(
            "{} has {:.1} GB free; this fleet needs up to {:.1} GB",
            dir.display(),
            free_kb as f64 / 1e6,
            need as f64 / 1e9
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A report as wrk 4.1 prints it with `--latency`.
    const REPORT: &str = "Running 10s test @ http://127.0.0.1:41235/v1/units/SN-S00000/compensation
  1 threads and 8 connections
  Thread Stats   Avg      Stdev     Max   +/- Stdev
    Latency   412.33us  200.11us   8.12ms   93.21%
    Req/Sec    19.50k     1.20k   21.30k    72.00%
  Latency Distribution
     50%  380.00us
     75%  450.00us
     90%  550.00us
     99%    1.20ms
  194000 requests in 10.00s, 150.00MB read
Requests/sec:  19400.12
Transfer/sec:     15.00MB
";

    #[test]
    fn a_wrk_report_gives_its_p99_and_rate() {
        let f = parse_wrk(REPORT).unwrap();
        assert_eq!(
            f,
            WrkFigures {
                p99_ms: 1.2,
                requests_per_s: 19400.12
            }
        );
        assert!((wrk_duration_ms("812.00us").unwrap() - 0.812).abs() < 1e-12);
        assert!((wrk_duration_ms("2.01s").unwrap() - 2010.0).abs() < 1e-9);
        assert!(wrk_duration_ms("3.0h").is_err());
    }

    #[test]
    fn a_wrk_report_with_errors_is_refused() {
        let bad = REPORT.replace(
            "Requests/sec",
            "  Non-2xx or 3xx responses: 12\nRequests/sec",
        );
        let e = parse_wrk(&bad).unwrap_err().to_string();
        assert!(e.contains("Non-2xx"), "{e}");
        assert!(parse_wrk("Running 10s test\n").is_err());
    }
}
