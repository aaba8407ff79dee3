//! Processes by role on one database (docs/scale-out.md §3): two `api` and then `worker`
//! processes of the real binary — on one SQLite file and data directory (WAL, one host), or,
//! in the test command's PostgreSQL + S3 pass, on one PostgreSQL database and one bucket, each
//! process with a data directory of its own (scratch only, as on hosts of their own).
//! Uploads go to both APIs; a worker is killed with -9 while it holds a claim, and two more
//! finish the queue. Every acknowledged flight ends done exactly once, the dead worker's claim
//! comes back when its lease (3 s here) runs out without costing an attempt, and a publish
//! through one API is served at power-up by the other within a second.

use super::crash::start_binary_with;
use super::support::*;
use recal::log::LogFormat;
use serde_json::Value;
use std::process::Child;
use std::time::{Duration, Instant};

/// Kills the processes it holds when dropped, so that a failing test leaves none running.
struct Processes(Vec<Child>);

impl Processes {
    /// Starts `recal serve` of the deployment at `data` with `flags`: its index here and a
    /// client of it.
    fn start(&mut self, data: &std::path::Path, flags: &[&str]) -> (usize, TestApp) {
        let own = own_data(data, self.0.len());
        let (child, base, _) = start_binary_with(&own, None, flags, true);
        self.0.push(child);
        (self.0.len() - 1, app_at(&base))
    }
}

impl Drop for Processes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The data directory process `n` of the deployment at `data` is given: `data` itself where
/// the database or the logs live in it; else one of its own, naming the deployment's database
/// and bucket prefix as `data` names them (the suite's support reads them there).
fn own_data(data: &std::path::Path, n: usize) -> std::path::PathBuf {
    let shared = logs_args(data);
    if !(on_postgres() && test_logs_location(data).is_some()) || shared.is_empty() {
        return data.to_path_buf();
    }
    let own = data.with_file_name(format!("process-{n}"));
    std::fs::create_dir_all(&own).unwrap();
    for name in ["test-database", "test-logs-prefix"] {
        std::fs::copy(data.join(name), own.join(name)).unwrap();
    }
    own
}

/// A client of the process at `base`, as the admin (the support helpers on a server that
/// this test did not start in-process).
fn app_at(base: &str) -> TestApp {
    TestApp {
        base: base.to_string(),
        client: client_with_key(ADMIN_TOKEN),
        running: None,
        dir: tempfile::tempdir().unwrap(),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_api_and_two_worker_processes_lose_and_duplicate_nothing_when_a_worker_is_killed() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let worker = ["--role", "worker", "--lease-s", "3"];
    // The first API makes the database, the admin key and the signing key; the other joins.
    // Workers start once the uploads are queued, so that which process holds what is known.
    let mut procs = Processes(Vec::new());
    let (_, api1) = procs.start(&data, &["--role", "api"]);
    let (_, api2) = procs.start(&data, &["--role", "api"]);
    // An API process is ready without workers.
    assert_eq!(api1.get("/readyz").await.status(), 200);

    api1.unit_on_aircraft("SN-MP", "UR-MPX").await;
    let mut locations = Vec::new();
    for day in 1..=6 {
        let log = flight_log(
            "SN-MP",
            &format!("2026-11-{day:02}T06:00:00Z"),
            "table2:10",
            None,
            LogFormat::Binary,
        );
        let api = if day % 2 == 0 { &api2 } else { &api1 };
        let r = api.upload("SN-MP", log, "application/octet-stream").await;
        assert_eq!(r.status(), 202, "upload {day}");
        locations.push(r.headers()["location"].to_str().unwrap().to_string());
    }
    let db = crate::support::TestDb::of(&data).await;
    let processing = || db.count("SELECT COUNT(*) FROM flights WHERE status = 'processing'");
    // One worker process, alone, killed with -9 as soon as it holds a claim (counted after
    // the kill: with no other worker running, what is still `processing` is its dead claim).
    let mut dead_claims = 0;
    for _ in 0..3 {
        let (doomed, w) = procs.start(&data, &worker);
        // A worker process serves operations only.
        assert_eq!(w.get("/readyz").await.status(), 200);
        assert_eq!(w.get("/v1/units").await.status(), 404);
        let t0 = Instant::now();
        while processing().await == 0 {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "the worker never claimed a flight"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
        procs.0[doomed].kill().unwrap();
        procs.0[doomed].wait().unwrap();
        dead_claims = processing().await;
        if dead_claims > 0 {
            break; // else it was killed between two flights: once more
        }
    }
    assert_eq!(dead_claims, 1, "the killed worker held a claim");
    // Two workers finish the rest, the dead claim once its lease runs out.
    procs.start(&data, &worker);
    procs.start(&data, &worker);

    for location in &locations {
        let done = api1
            .wait_done_within(location, Duration::from_secs(60))
            .await;
        assert_eq!(done["status"], "done", "{done}");
    }
    let (flights, estimates, attempts, lost): (i64, i64, i64, i64) = sqlx::query_as(
        "SELECT COUNT(*), (SELECT COUNT(*) FROM estimates), CAST(SUM(attempts) AS BIGINT), \
         CAST(SUM(lost_leases) AS BIGINT) FROM flights",
    )
    .fetch_one(&db.pool)
    .await
    .unwrap();
    assert_eq!((flights, estimates), (6, 6), "each flight estimated once");
    assert_eq!(attempts, 0, "a lost worker is not an attempt");
    assert_eq!(
        lost, dead_claims,
        "the killed worker's claim was taken back"
    );

    // A publish through one API is served at power-up by the other within a second.
    let unit = client_with_key(&api1.key_token("unit", Some("SN-MP"), "SN-MP").await);
    let served_by_api2 = || async {
        let r = unit
            .get(api2.url("/v1/units/SN-MP/compensation"))
            .send()
            .await
            .unwrap();
        (
            r.status().as_u16(),
            r.json::<Value>().await.unwrap_or(Value::Null),
        )
    };
    let v1 = api1
        .propose("SN-MP", [0.001, 0.0, 0.0], [1.0, 0.0, 0.0])
        .await;
    assert_eq!(api1.publish("SN-MP", v1, "WO-MP-1").await.status(), 200);
    assert_eq!(served_by_api2().await.1["version"], v1);
    let v2 = api1
        .propose("SN-MP", [0.002, 0.0, 0.0], [2.0, 0.0, 0.0])
        .await;
    assert_eq!(api1.publish("SN-MP", v2, "WO-MP-2").await.status(), 200);
    let t0 = Instant::now();
    loop {
        let (status, body) = served_by_api2().await;
        if status == 200 && body["version"] == v2 {
            break;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "api2 still serves {body} a second after the publish on api1"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
    db.close().await;
}
